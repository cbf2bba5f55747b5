"""The in-process bus: a python-can interface plug-in with loop-callback delivery."""

from __future__ import annotations

import asyncio

import can
import pytest

from drivers.bus import open_bus


def test_frames_reach_every_other_endpoint_and_are_snapshots() -> None:
    a, b, c = (open_bus("inproc:wire-a") for _ in range(3))
    try:
        msg = can.Message(arbitration_id=0x181, data=bytearray(b"\x01\x02"), is_extended_id=False)
        a.send(msg)
        msg.data[0] = 0xFF  # the sender reuses its message: receivers keep what was sent
        for bus in (b, c):
            got = bus.recv(1.0)
            assert got is not None and bytes(got.data) == b"\x01\x02" and got.is_rx
        assert a.recv(0) is None  # no own messages unless asked
    finally:
        for bus in (a, b, c):
            bus.shutdown()


def test_loop_callbacks_are_fifo_and_thread_free() -> None:
    async def scenario() -> list[int]:
        loop = asyncio.get_running_loop()
        tx, rx = open_bus("inproc:wire-b"), open_bus("inproc:wire-b")
        got: list[int] = []
        rx.set_callback(lambda m: got.append(m.arbitration_id), loop)
        for i in range(50):
            tx.send(can.Message(arbitration_id=i, is_extended_id=False))
        assert got == []  # delivered by the loop, not inside send()
        await asyncio.sleep(0)
        tx.shutdown()
        rx.shutdown()
        return got

    assert asyncio.run(scenario()) == list(range(50))


def test_classical_bus_refuses_fd_frames_and_closed_bus_refuses_sends() -> None:
    classical = open_bus("inproc:wire-c", fd=False)
    with pytest.raises(can.CanOperationError, match="CAN FD frame on a classical bus"):
        classical.send(can.Message(arbitration_id=1, data=bytes(12), is_fd=True))
    classical.shutdown()
    with pytest.raises(can.CanOperationError, match="send on a closed bus"):
        classical.send(can.Message(arbitration_id=1))


def test_open_by_interface_name() -> None:
    bus = can.Bus(interface="cdpr_inproc", channel="wire-d")
    assert "in-process channel wire-d" in bus.channel_info
    bus.shutdown()


def test_a_timed_wire_delivers_frames_after_their_bit_time_in_order() -> None:
    from drivers.inproc import time_channel, untime_channel
    from gateway.clock import run_lockstep

    async def main() -> list[tuple[int, float]]:
        loop = asyncio.get_running_loop()
        time_channel("wire-t", loop, 1_000_000)
        tx, rx = open_bus("inproc:wire-t", fd=False), open_bus("inproc:wire-t", fd=False)
        got: list[tuple[int, float]] = []
        rx.set_callback(lambda m: got.append((m.arbitration_id, loop.time())), loop)
        start = loop.time()
        for ident in (0x181, 0x182, 0x080):
            tx.send(
                can.Message(
                    arbitration_id=ident,
                    data=bytes(8 if ident != 0x80 else 0),
                    is_extended_id=False,
                )
            )
        await asyncio.sleep(0.01)
        untime_channel("wire-t")
        tx.shutdown()
        rx.shutdown()
        return [(i, t - start) for i, t in got]

    got = run_lockstep(main())
    # worst case 135 µs per 8-byte frame, 55 µs for an empty one, back to back
    assert [i for i, _ in got] == [0x181, 0x182, 0x080]
    assert [round(t * 1e6, 3) for _, t in got] == [135.0, 270.0, 325.0]


def test_timed_wires_interleave_with_the_loop_as_if_every_frame_had_its_own_timer() -> None:
    """Frames on two wires and a timer of the loop between them run in time order; a
    frame a callback sends on arrival queues behind the frames already on its wire."""
    from drivers.inproc import time_channel, untime_channel
    from gateway.clock import run_lockstep

    async def main() -> list[tuple[str, float]]:
        loop = asyncio.get_running_loop()
        for name in ("wire-a", "wire-b"):
            time_channel(name, loop, 1_000_000)
        a_tx, a_rx = open_bus("inproc:wire-a", fd=False), open_bus("inproc:wire-a", fd=False)
        b_tx, b_rx = open_bus("inproc:wire-b", fd=False), open_bus("inproc:wire-b", fd=False)
        start = loop.time()
        seen: list[tuple[str, float]] = []

        def on(name: str, reply: can.BusABC | None):
            def handle(msg: can.Message) -> None:
                seen.append((f"{name}{msg.arbitration_id:x}", loop.time() - start))
                if reply is not None and msg.arbitration_id == 0x181:
                    reply.send(
                        can.Message(arbitration_id=0x281, data=bytes(8), is_extended_id=False)
                    )

            return handle

        a_rx.set_callback(on("a", a_rx), loop)
        a_tx.set_callback(on("a", None), loop)
        b_rx.set_callback(on("b", None), loop)
        loop.call_at(start + 200e-6, lambda: seen.append(("timer", loop.time() - start)))
        for ident in (0x181, 0x182):
            a_tx.send(can.Message(arbitration_id=ident, data=bytes(8), is_extended_id=False))
        b_tx.send(can.Message(arbitration_id=0x183, data=bytes(0), is_extended_id=False))
        await asyncio.sleep(0.01)
        for name in ("wire-a", "wire-b"):
            untime_channel(name)
        for bus in (a_tx, a_rx, b_tx, b_rx):
            bus.shutdown()
        return [(what, round(t * 1e6, 3)) for what, t in seen]

    # 8-byte frames 135 µs, an empty one 55 µs (worst case, 1 Mbit/s); 0x281 is sent at
    # 135 µs, behind 0x182 on wire a
    assert run_lockstep(main()) == [
        ("b183", 55.0),
        ("a181", 135.0),
        ("timer", 200.0),
        ("a182", 270.0),
        ("a281", 405.0),
    ]


@pytest.mark.parametrize(
    "msg",
    [
        can.Message(arbitration_id=0x181, data=b"\x01\x02\x03", is_extended_id=False),
        can.Message(arbitration_id=0x1ABCDE, data=bytes(12), is_fd=True, bitrate_switch=True),
        can.Message(arbitration_id=0x701, is_remote_frame=True, dlc=1, is_extended_id=False),
        can.Message(arbitration_id=0x040, is_error_frame=True, data=bytes(8)),
        can.Message(arbitration_id=0x2, data=b"\xff", is_fd=True, error_state_indicator=True),
    ],
)
def test_a_plain_frame_gives_back_the_message_it_was_made_of(msg: can.Message) -> None:
    """frame_of then message: the same frame (python-can's own comparison), its data a
    bytearray of its own, a remote frame's requested length kept without data."""
    from drivers.frames import frame_of, message

    got = message(*frame_of(msg), 1.5, "wire")
    assert got.equals(msg, timestamp_delta=None, check_channel=False, check_direction=False)
    assert isinstance(got.data, bytearray) and got.dlc == msg.dlc and got.timestamp == 1.5
