"""Bus URLs, the per-bus reader and its counters, and serving a virtual bus to another
process over python-can-remote (real buses, no mocks)."""

from __future__ import annotations

import asyncio
import subprocess
import sys
import textwrap

import can
import pytest

from drivers.bus import BusOpenError, BusPort, BusUrl, kernel_has_can, open_bus
from drivers.serve import ServedBus

pytestmark = pytest.mark.realtime  # on a real clock: run alone, not beside other workers


@pytest.mark.parametrize(
    "url, message",
    [
        (
            "can0",
            "expected virtual:NAME, inproc:NAME, socketcan:IFACE, unix:/PATH or "
            "remote:ws://127.0.0.1:PORT/",
        ),
        ("pcan:PCAN_USBBUS1", "expected virtual:NAME"),
        ("virtual:", "expected virtual:NAME"),
        ("remote:127.0.0.1:5000", "remote needs ws://HOST:PORT/"),
        ("remote:ws://10.0.0.5:54701/", "remote buses are served on loopback only"),
        ("remote:ws://example.com:54701/", "remote buses are served on loopback only"),
        ("unix:bus.sock", "socket path 'bus.sock' is not absolute"),
    ],
)
def test_bad_urls_are_refused_with_the_rule(url: str, message: str) -> None:
    with pytest.raises(BusOpenError, match=message):
        BusUrl.parse(url)


def test_loopback_remote_urls_parse() -> None:
    for url in ("remote:ws://127.0.0.1:54701/", "remote:ws://localhost:1/", "remote:ws://[::1]:9/"):
        assert BusUrl.parse(url).scheme == "remote"


@pytest.mark.skipif(
    kernel_has_can(), reason="this kernel has SocketCAN; the no-CAN message cannot be shown"
)
def test_socketcan_without_kernel_support_says_so() -> None:
    with pytest.raises(BusOpenError, match="this kernel has no SocketCAN"):
        open_bus("socketcan:vcan0")


@pytest.mark.skipif(
    not kernel_has_can(),
    reason="the kernel has no CAN support (AF_CAN), so no vcan interface can exist here",
)
def test_socketcan_missing_interface_explains_ip_link() -> None:
    with pytest.raises(BusOpenError, match="ip link add dev vcan-missing type vcan"):
        open_bus("socketcan:vcan-missing", fd=True)


def test_remote_without_a_server_says_how_to_start_one() -> None:
    with ServedBus("virtual:probe") as served:
        port = served.port
    with pytest.raises(BusOpenError, match="Is the bus served"):
        open_bus(f"remote:ws://127.0.0.1:{port}/")


@pytest.mark.parametrize("scheme", ["virtual", "inproc"])
def test_port_dispatches_counts_and_reports_errors(scheme: str) -> None:
    """The same counters and events whether frames come as messages (python-can's virtual
    bus, a reader) or as plain frames (the in-process bus, straight into the loop); an
    extended id has its own table, an 11-bit handler does not see it."""

    async def scenario() -> None:
        url = f"{scheme}:port-test-{scheme}"
        port = BusPort("can0", url, open_bus(url))
        port.start(asyncio.get_running_loop())
        peer = open_bus(url)
        got: list[bytes] = []
        extended: list[bytes] = []
        port.subscribe(0x181, lambda data: got.append(bytes(data)))
        port.subscribe(0x181, lambda data: extended.append(bytes(data)), extended=True)
        try:
            peer.send(can.Message(arbitration_id=0x181, data=b"\x01\x02", is_extended_id=False))
            peer.send(can.Message(arbitration_id=0x181, data=b"\x03", is_extended_id=True))
            peer.send(can.Message(arbitration_id=0x555, data=b"", is_extended_id=False))
            peer.send(can.Message(arbitration_id=0x004, is_error_frame=True, data=bytes(8)))
            peer.send(can.Message(arbitration_id=0x040, is_error_frame=True, data=bytes(8)))
            for _ in range(100):
                if port.counters.rx_frames == 5:
                    break
                await asyncio.sleep(0.005)
            assert got == [b"\x01\x02"] and extended == [b"\x03"]
            c = port.counters
            assert (c.rx_frames, c.unexpected_frames, c.error_frames, c.bus_off) == (5, 1, 2, 1)
            kinds = [port.events.get_nowait().kind for _ in range(port.events.qsize())]
            assert kinds == ["error_frame", "bus_off"]
            assert port.send(can.Message(arbitration_id=0x201, data=b"\0", is_extended_id=False))
            port.bus.shutdown()  # a send on a dead bus fails: counted and reported, not raised
            assert not port.send(
                can.Message(arbitration_id=0x201, data=b"\0", is_extended_id=False)
            )
            assert not port.send_frames([(0x201, b"\0", 0)])
            assert port.counters.send_failures == 2 and port.counters.tx_frames == 1
            assert [port.events.get_nowait().kind for _ in range(2)] == ["send_failure"] * 2
        finally:
            peer.shutdown()
            port.close()

    asyncio.run(scenario())


CLIENT = textwrap.dedent("""
    import sys
    from drivers.bus import open_bus
    import can
    bus = open_bus(sys.argv[1])
    bus.send(can.Message(arbitration_id=0x123, data=b"ping", is_extended_id=False))
    reply = bus.recv(10.0)
    print(hex(reply.arbitration_id), bytes(reply.data).decode())
    bus.shutdown()
""")


def test_a_served_virtual_bus_exchanges_frames_with_another_process() -> None:
    with ServedBus("virtual:smoke") as served:
        assert served.url.startswith("remote:ws://127.0.0.1:")
        local = can.Bus(interface="virtual", channel="smoke")
        try:
            child = subprocess.Popen(
                [sys.executable, "-c", CLIENT, served.url], stdout=subprocess.PIPE, text=True
            )
            ping = local.recv(20.0)
            assert ping is not None and bytes(ping.data) == b"ping"
            local.send(can.Message(arbitration_id=0x124, data=b"pong", is_extended_id=False))
            out, _ = child.communicate(timeout=20)
            assert out.strip() == "0x124 pong"
        finally:
            local.shutdown()


def test_open_ports_opens_all_or_none() -> None:
    from drivers.bus import open_ports

    ports = open_ports([("a", "inproc:ports-a", False), ("b", "virtual:ports-b", True)])
    assert set(ports) == {"a", "b"} and ports["b"].fd
    for port in ports.values():
        port.close()
    with pytest.raises(BusOpenError, match=r"bus b: bus URL 'remote:ws://10.1.1.1:1/'"):
        open_ports([("a", "inproc:ports-c", False), ("b", "remote:ws://10.1.1.1:1/", False)])
