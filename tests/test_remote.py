"""python-can-remote's protocol, batched (drivers.remote): the bytes, and both unchanged peers
of the python-can-remote project as oracles."""

from __future__ import annotations

import asyncio
import itertools
import threading

import can
import pytest
from can_remote import RemoteServer
from hypothesis import given
from hypothesis import strategies as st

from drivers.bus import BusPort, open_bus, send_in_order
from drivers.remote import WireCodec, _xor
from drivers.serve import ServedBus

pytestmark = pytest.mark.realtime  # on a real clock: run alone, not beside other workers

_channels = itertools.count()


def test_masking_matches_rfc_6455_example() -> None:
    """RFC 6455 §5.7: a masked text frame "Hello" with key 37 fa 21 3d."""
    frame = WireCodec(masked=True).frame(0x1, b"Hello", bytes.fromhex("37fa213d"))
    assert frame == bytes.fromhex("818537fa213d7f9f4d5158")
    server = WireCodec(masked=False)
    server.feed(frame)
    assert server.decode() == ["Hello"]


def _frames() -> st.SearchStrategy[can.Message]:
    def build(ident: int, data: bytes, extended: bool, fd: bool, brs: bool) -> can.Message:
        return can.Message(
            timestamp=12.5,
            arbitration_id=ident if extended else ident & 0x7FF,
            data=data if fd else data[:8],
            is_extended_id=extended,
            is_fd=fd,
            bitrate_switch=fd and brs,
        )

    return st.builds(
        build,
        st.integers(0, 0x1FFFFFFF),
        st.binary(max_size=64),
        st.booleans(),
        st.booleans(),
        st.booleans(),
    )


@given(st.lists(_frames(), min_size=1, max_size=20), st.integers(1, 97), st.booleans())
def test_a_batch_decodes_to_the_same_frames_however_the_bytes_arrive(
    frames: list[can.Message], chunk: int, masked: bool
) -> None:
    data = WireCodec(masked).encode(frames)
    reader = WireCodec(not masked)
    got: list = []
    for start in range(0, len(data), chunk):  # TCP may cut anywhere
        reader.feed(data[start : start + chunk])
        got += reader.decode()
    assert len(got) == len(frames)
    for sent, received in zip(frames, got, strict=True):
        assert sent.equals(received, timestamp_delta=None, check_channel=False)
        assert received.timestamp == 12.5


def test_xor_is_its_own_inverse() -> None:
    key = b"\x01\x02\x03\x04"
    assert _xor(_xor(b"abcdefg", key), key) == b"abcdefg" and _xor(b"", key) == b""


def _roundtrip(client: can.BusABC, local: can.BusABC) -> None:
    batch = [can.Message(arbitration_id=0x200 + k, data=bytes([k] * 8)) for k in range(12)]
    send_in_order(client, batch)
    for k in range(12):
        got = local.recv(5.0)
        assert got is not None and got.arbitration_id == 0x200 + k and got.data == bytes([k] * 8)
    local.send(can.Message(arbitration_id=0x181, data=b"pong", is_extended_id=False))
    reply = client.recv(5.0)
    assert reply is not None and reply.arbitration_id == 0x181 and reply.data == b"pong"


def test_our_server_serves_python_can_remotes_own_client() -> None:
    channel = f"remote-a{next(_channels)}"
    with ServedBus(f"virtual:{channel}") as served:
        local = can.Bus(interface="virtual", channel=channel)
        stock = can.Bus(interface="remote", channel=served.url.removeprefix("remote:"))
        try:
            _roundtrip(stock, local)
        finally:
            stock.shutdown()
            local.shutdown()


def test_our_client_talks_to_python_can_remotes_own_server() -> None:
    channel = f"remote-b{next(_channels)}"
    server = RemoteServer(host="127.0.0.1", port=0, interface="virtual", channel=channel)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    local = can.Bus(interface="virtual", channel=channel)
    client = open_bus(f"remote:ws://127.0.0.1:{server.server_port}/")
    try:
        assert type(client).__name__ == "RemoteBus" and hasattr(client, "send_batch")
        _roundtrip(client, local)
    finally:
        client.shutdown()
        local.shutdown()
        server.shutdown()
        server.server_close()


def test_a_burst_larger_than_one_read_reaches_the_handler_in_full() -> None:
    """200 frames decoded by one read are more than the reader hands on per wake-up
    (READ_BURST): the rest must follow without new bytes on the socket."""

    async def scenario() -> list[int]:
        channel = f"remote-c{next(_channels)}"
        with ServedBus(f"virtual:{channel}") as served:
            local = can.Bus(interface="virtual", channel=channel)
            port = BusPort("r", served.url, open_bus(served.url))
            got: list[int] = []
            for ident in range(0x100, 0x100 + 200):
                port.subscribe(ident, lambda data, ident=ident: got.append(ident))
            port.start(asyncio.get_running_loop())
            try:
                frames = [
                    can.Message(arbitration_id=0x100 + k, is_extended_id=False) for k in range(200)
                ]
                for msg in frames:
                    local.send(msg)
                for _ in range(200):
                    if len(got) == 200:
                        break
                    await asyncio.sleep(0.01)
            finally:
                port.close()
                local.shutdown()
            return got

    assert asyncio.run(scenario()) == list(range(0x100, 0x100 + 200))


def test_a_closed_remote_bus_refuses_to_send() -> None:
    channel = f"remote-d{next(_channels)}"
    with ServedBus(f"virtual:{channel}") as served:
        client = open_bus(served.url)
        client.shutdown()
        with pytest.raises(can.CanOperationError, match="connection is closed"):
            client.send(can.Message(arbitration_id=1))


def test_a_periodic_task_asked_for_over_json_runs_on_the_served_bus() -> None:
    """python-can-remote's clients ask the server to send periodically (JSON text events):
    the batched server runs the task on its bus and stops it when asked."""
    import time

    channel = f"remote-e{next(_channels)}"
    with ServedBus(f"virtual:{channel}") as served:
        local = can.Bus(interface="virtual", channel=channel)
        client = open_bus(served.url)
        try:
            beat = can.Message(arbitration_id=0x77F, data=b"\x05", is_extended_id=False)
            task = client.send_periodic(beat, 0.01)
            got = [local.recv(2.0) for _ in range(5)]
            assert all(m is not None and m.arbitration_id == 0x77F for m in got)
            task.stop()
            time.sleep(0.1)
            while local.recv(0.0) is not None:  # what was on its way when it stopped
                pass
            assert local.recv(0.2) is None
        finally:
            client.shutdown()
            local.shutdown()


def test_a_frame_that_arrives_in_pieces_is_waited_for() -> None:
    """recv(timeout) keeps reading while only part of a frame is in (TCP may cut it)."""
    import socket
    import time

    from drivers.remote import RemoteBus

    channel = f"remote-f{next(_channels)}"
    with ServedBus(f"virtual:{channel}") as served:
        client = open_bus(served.url)
        assert isinstance(client, RemoteBus)
        # stand in for the server: half a frame now, the rest 50 ms later, on the socket
        wire = WireCodec(masked=False).encode([can.Message(arbitration_id=0x181, data=b"ab")])
        reader, writer = socket.socketpair()
        client._end.sock = reader
        try:
            writer.sendall(wire[:5])
            threading.Timer(0.05, writer.sendall, args=(wire[5:],)).start()
            start = time.monotonic()
            got = client.recv(2.0)
            assert got is not None and got.arbitration_id == 0x181 and got.data == b"ab"
            assert time.monotonic() - start < 1.0
            assert client.recv(0.0) is None  # a poll returns at once
        finally:
            reader.close()
            writer.close()
            client._end.sock = client.socket
            client.shutdown()


def test_the_plain_frame_flags_are_the_remote_protocols() -> None:
    """drivers.frames' flag bits are python-can-remote's own (its protocol module), so one
    set of bits serves the in-process wire and the websocket."""
    import can_remote.protocol as protocol

    from drivers import frames

    assert (
        frames.EXTENDED,
        frames.REMOTE,
        frames.ERROR,
        frames.FD,
        frames.BRS,
        frames.ESI,
    ) == (
        protocol.IS_EXTENDED_ID,
        protocol.IS_REMOTE_FRAME,
        protocol.IS_ERROR_FRAME,
        protocol.IS_FD,
        protocol.IS_BRS,
        protocol.IS_ESI,
    )
