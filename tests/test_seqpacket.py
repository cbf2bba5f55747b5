"""CAN frames over AF_UNIX seqpacket sockets (drivers.seqpacket): the records are
SocketCAN's, checked against python-can's own SocketCAN packing; both ends through
python-can's ``Bus`` API; garbage is counted, never raised."""

from __future__ import annotations

import asyncio
import itertools
import socket
import threading
from collections.abc import Iterator
from pathlib import Path

import can
import pytest
from can.interfaces.socketcan.socketcan import build_can_frame, dissect_can_frame
from hypothesis import given
from hypothesis import strategies as st

from drivers import frames
from drivers.bus import BusOpenError, BusPort, open_bus
from drivers.busload import FD_LENGTHS
from drivers.inproc import InProcessBus
from drivers.seqpacket import (
    CAN_MTU,
    CANFD_MTU,
    MAX_PACKET,
    SeqpacketServer,
    decode,
    encode,
)

_channels = itertools.count()


@st.composite
def messages(draw: st.DrawFn) -> can.Message:
    extended = draw(st.booleans())
    fd = draw(st.booleans())
    arbitration_id = draw(st.integers(0, 0x1FFFFFFF if extended else 0x7FF))
    if fd:
        length = draw(st.sampled_from(FD_LENGTHS))
        return can.Message(
            arbitration_id=arbitration_id,
            is_extended_id=extended,
            is_fd=True,
            bitrate_switch=draw(st.booleans()),
            error_state_indicator=draw(st.booleans()),
            data=draw(st.binary(min_size=length, max_size=length)),
        )
    if draw(st.booleans()):
        return can.Message(
            arbitration_id=arbitration_id,
            is_extended_id=extended,
            is_remote_frame=True,
            dlc=draw(st.integers(0, 8)),
        )
    return can.Message(
        arbitration_id=arbitration_id,
        is_extended_id=extended,
        data=draw(st.binary(max_size=8)),
    )


@given(st.lists(messages(), min_size=1, max_size=40))
def test_records_are_socketcans_as_python_can_packs_and_dissects_them(
    msgs: list[can.Message],
) -> None:
    """python-can's SocketCAN interface is the oracle: its packed frames, back to back,
    decode to the same frames; ours dissect to its fields (it writes the DLC into
    ``len8_dlc``, which the kernel ignores below 9, so the head is compared without it)."""
    ours = encode([frames.frame_of(m) for m in msgs])
    assert len(ours) == 1
    theirs = b"".join(build_can_frame(m) for m in msgs)
    assert decode(theirs) == [frames.frame_of(m) for m in msgs]
    pos = 0
    for msg in msgs:
        size = CANFD_MTU if msg.is_fd else CAN_MTU
        record = ours[0][pos : pos + size]
        expected = build_can_frame(msg)
        assert record[:7] + record[8:] == expected[:7] + expected[8:]
        assert dissect_can_frame(record)[:2] == dissect_can_frame(expected)[:2]
        pos += size


def test_a_batch_longer_than_a_packet_is_split_in_order() -> None:
    batch = [(0x180 + i % 64, bytes([i % 256]) * 64, frames.FD) for i in range(600)]
    packets = encode(batch)
    assert len(packets) == -(-600 * CANFD_MTU // (MAX_PACKET // CANFD_MTU * CANFD_MTU))
    assert all(len(p) <= MAX_PACKET for p in packets)
    assert [f for p in packets for f in decode(p)] == batch


@pytest.mark.parametrize(
    ("packet", "says"),
    [
        (bytes(10), "10 bytes, a frame has 16"),
        (bytes([1, 0, 0, 0, 9, 0, 0, 0]) + bytes(8), "len 9 above 8"),
        (bytes([1, 0, 0, 0, 8, 0x04, 0, 0]) + bytes(8), "an FD frame has 72"),
        (bytes([1, 0, 0, 0, 9, 0x04, 0, 0]) + bytes(64), "len 9 not in"),
    ],
)
def test_a_packet_that_is_not_whole_records_is_named(packet: bytes, says: str) -> None:
    with pytest.raises(ValueError, match=says):
        decode(packet)


@pytest.fixture
def served(tmp_path: Path) -> Iterator[tuple[str, SeqpacketServer, asyncio.AbstractEventLoop]]:
    """A server on ``inproc:CHANNEL`` in an event loop of its own thread, as the emulator
    process runs it: (channel, server, loop)."""
    channel = f"seq-{next(_channels)}"
    loop = asyncio.new_event_loop()
    thread = threading.Thread(target=loop.run_forever, daemon=True)
    thread.start()
    path = str(tmp_path / "bus.sock")
    server = asyncio.run_coroutine_threadsafe(_serve(channel, path), loop).result(5)
    yield channel, server, loop
    loop.call_soon_threadsafe(server.close)
    loop.call_soon_threadsafe(loop.stop)
    thread.join(5)
    loop.close()


async def _serve(channel: str, path: str) -> SeqpacketServer:
    return SeqpacketServer(f"inproc:{channel}", path, asyncio.get_running_loop())


def test_two_python_can_buses_on_one_served_channel_see_each_other(served) -> None:
    channel, server, _ = served
    path = server.path
    a = can.Bus(interface="cdpr_unix", channel=path)
    b = can.Bus(interface="cdpr_unix", channel=path)
    local = InProcessBus(channel)  # the serving process's own endpoint
    try:
        sent = [
            can.Message(arbitration_id=0x201, is_extended_id=False, data=b"\x01\x02"),
            can.Message(arbitration_id=0x1ABCDEF, data=bytes(range(12)), is_fd=True),
        ]
        a.send_batch(sent)
        for bus in (b, local):
            got = [bus.recv(2.0) for _ in sent]
            assert [frames.frame_of(m) for m in got] == [frames.frame_of(m) for m in sent]
        assert a.recv(0.05) is None  # not its own
        local.send(can.Message(arbitration_id=0x80, is_extended_id=False, data=b""))
        for bus in (a, b):
            msg = bus.recv(2.0)
            assert (msg.arbitration_id, msg.dlc, msg.is_extended_id) == (0x80, 0, False)
    finally:
        a.shutdown()
        b.shutdown()
        local.shutdown()


def test_garbage_from_a_client_is_counted_and_the_link_reads_on(served) -> None:
    channel, server, loop = served
    local = InProcessBus(channel)
    raw = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    raw.connect(server.path)
    try:
        raw.send(b"\xff" * 11)  # not a record
        raw.send(encode([(0x181, b"\x07", 0)])[0])
        msg = local.recv(2.0)
        assert msg is not None and (msg.arbitration_id, bytes(msg.data)) == (0x181, b"\x07")

        async def counted() -> list[int]:
            return [c.link.malformed_packets for c in server.clients]

        assert asyncio.run_coroutine_threadsafe(counted(), loop).result(2) == [1]
    finally:
        raw.close()
        local.shutdown()


def test_a_port_reads_plain_frames_in_its_loop_and_counts_a_lost_server(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """The gateway's side: the bus hands frames to the port's handlers in the loop without a
    ``can.Message``; when the server goes, every send fails, is counted and reported as an
    event, nothing raises into the cycle, and the log says it once, not once a tick."""

    async def main() -> None:
        loop = asyncio.get_running_loop()
        channel = f"seq-{next(_channels)}"
        server = SeqpacketServer(f"inproc:{channel}", str(tmp_path / "p.sock"), loop)
        local = InProcessBus(channel)
        port = BusPort("p", server.url, open_bus(server.url))
        got: list[bytes] = []
        port.subscribe(0x181, lambda data: got.append(bytes(data)))
        port.start(loop)
        await asyncio.sleep(0.01)
        local.send_frames([(0x181, b"\x01", 0), (0x182, b"\x02", 0), (0x181, b"\x03", 0)])
        for _ in range(100):
            if len(got) == 2:
                break
            await asyncio.sleep(0.005)
        assert got == [b"\x01", b"\x03"]
        assert port.counters.rx_frames == 3 and port.counters.unexpected_frames == 1
        server.close()
        await asyncio.sleep(0.02)
        with caplog.at_level("WARNING", logger="drivers.bus"):
            for _ in range(50):
                assert port.send_frames([(0x201, b"\x00", 0)]) == 0
        assert port.counters.send_failures == 50
        assert [e.kind for e in port.drain_events()] == ["send_failure"] * 50
        assert len([r for r in caplog.records if "send_failure" in r.getMessage()]) == 1
        port.close()
        local.shutdown()

    asyncio.run(main())


def test_unix_urls_are_checked_before_anything_opens(tmp_path: Path) -> None:
    with pytest.raises(BusOpenError, match="is not absolute"):
        open_bus("unix:relative.sock")
    with pytest.raises(BusOpenError, match="holds at most 107"):
        open_bus("unix:/" + "x" * 120)
    with pytest.raises(BusOpenError, match=r"cannot connect .* Is the bus served"):
        open_bus(f"unix:{tmp_path / 'nobody.sock'}")


def test_a_classical_client_refuses_an_fd_frame(served) -> None:
    _, server, _ = served
    bus = open_bus(server.url, fd=False)
    try:
        with pytest.raises(can.CanOperationError, match="CAN FD frame on a classical bus"):
            bus.send(can.Message(arbitration_id=0x10, data=bytes(12), is_fd=True))
    finally:
        bus.shutdown()


def test_only_in_process_channels_are_served(tmp_path: Path) -> None:
    async def main() -> None:
        with pytest.raises(ValueError, match="only inproc:NAME"):
            SeqpacketServer("virtual:x", str(tmp_path / "v.sock"), asyncio.get_running_loop())

    asyncio.run(main())
