"""The daemon's controlled stop (lockstep, room, seed 3): a signal brings a moving platform
to rest and disables the drives; a second signal during that is an estop."""

from __future__ import annotations

import asyncio
import os
import signal

import pytest

from gateway.cycle import Cycle
from gateway.daemon import _controlled_stop
from gateway.state import Mode
from simhw.lockstep import Rig
from tests.cycle_rig import ROOM, run_ready, with_control

pytestmark = pytest.mark.realtime  # on a real clock: run alone, not beside other workers

SLOW = with_control(
    ROOM,
    move_limits=ROOM.control.move_limits.model_copy(update={"linear_acceleration_m_s2": 0.05}),
)
"""Room with 0.05 m/s² moves: a stop from 0.1 m/s lasts 2 s, long enough to interrupt."""


async def _moving(cycle: Cycle) -> None:
    target = cycle.pose_cmd.position.copy()
    target[0] += 0.2
    reply = await cycle.command("move_to", {"pose": target.tolist(), "max_velocity": 0.1})
    assert reply.ok, reply.error
    await asyncio.sleep(2.5)
    assert cycle.mode is Mode.MOVING


def test_one_signal_stops_and_disables() -> None:
    said: list[str] = []

    async def body(rig: Rig, cycle: Cycle) -> None:
        await _moving(cycle)
        loop = asyncio.get_running_loop()
        assert await _controlled_stop(loop, cycle, said.append) == 0
        assert cycle.mode is Mode.CONFIGURED and said == []
        states = [e.message for e in cycle.events if e.kind == "state"][-3:]
        assert states[0].startswith("moving → stopping")
        assert states[1].startswith("stopping → holding")
        assert states[2].startswith("holding → configured")

    run_ready(body, robot=SLOW)


def test_a_second_signal_during_the_stop_is_an_estop() -> None:
    said: list[str] = []

    async def body(rig: Rig, cycle: Cycle) -> None:
        await _moving(cycle)
        loop = asyncio.get_running_loop()
        stopping = asyncio.create_task(_controlled_stop(loop, cycle, said.append))
        await asyncio.sleep(0)  # the stop has begun, its signal handlers are in place
        os.kill(os.getpid(), signal.SIGINT)
        assert await stopping == 0
        assert said == ["second signal: estop"], [e.message for e in cycle.events][-6:]
        states = [e.message for e in cycle.events if e.kind == "state"]
        assert any(m.startswith("stopping → estop") for m in states), states[-3:]
        assert cycle.mode is Mode.CONFIGURED  # then disabled

    run_ready(body, robot=SLOW)
