"""The cycle on the emulator in lockstep, brought to ready, for the cycle's tests."""

from __future__ import annotations

from collections.abc import Awaitable, Callable

from gateway.clock import run_lockstep
from gateway.cycle import Cycle
from gateway.profile.loader import load_profile
from gateway.profile.schema import Robot
from gateway.safety.verdict import Verdict
from simhw.lockstep import Rig, on_inproc_buses, ready_cycle
from tests.conftest import PROFILES

ROOM = load_profile(PROFILES / "room-4x4x3.yaml")


def run_ready(
    body: Callable[[Rig, Cycle], Awaitable[None]], seed: int = 3, robot: Robot = ROOM
) -> None:
    """Configure, enable and pretension ``robot`` (default the room robot), then run
    ``body`` with the rig and the ticking cycle."""
    robot = on_inproc_buses(robot)

    async def main() -> None:
        rig = await Rig.start(robot, seed=seed, start_up=False)
        try:
            cycle, task = await ready_cycle(rig)
            try:
                await body(rig, cycle)
            finally:
                cycle.request_stop()
                await task
        finally:
            rig.close()

    run_lockstep(main())


def verdicts(cycle: Cycle, rule: str) -> list[Verdict]:
    return [e.verdict for e in cycle.events if e.verdict is not None and e.verdict.rule == rule]


def with_control(robot: Robot, **changes: object) -> Robot:
    """The profile with some ``control:`` settings changed."""
    control = robot.control.model_copy(update=changes)
    return robot.model_copy(update={"control": control})
