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
