"""Stalls of the loop's thread (a collection, a page fault, another process on the core)
stall the gateway and the embedded emulator together; the physics then catches up and the
late tick goes out. In lockstep with :meth:`gateway.clock.LockstepLoop.stall`: 25 ms stalls
every 0.5 s — 5 % of the ticks at 200 Hz missed — during moves and homing raise no verdict,
and a real snag during them is still found; IPAnema at 1 kHz rides out 15 ms stalls in
moves at full speed (the drives extrapolate for ``can.extrapolation_s``, a time: ten
periods of 1 ms had held every drum at once mid-move, and a 13 ms stall had left four
cables slack and four at 300–1100 N)."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from gateway.clock import run_lockstep
from gateway.profile.canplan import with_rate
from gateway.profile.loader import load_profile
from gateway.profile.schema import Robot
from gateway.state import PROCEDURES, Mode
from simhw.faults import FAULT
from simhw.lockstep import Rig, on_inproc_buses, ready_cycle
from simhw.tour import draw_targets
from tools.commission import run_procedure

ROOM = with_rate(load_profile("profiles/room-4x4x3.yaml"), 200)
IPANEMA = with_rate(load_profile("profiles/ipanema1.yaml"), 1000)


def stalls_during(
    what: str, snag: bool = False, profile: Robot = ROOM, stall_s: float = 0.025, moves: int = 6
) -> tuple[list[str], int, Mode]:
    """Verdicts (overruns left out), overruns and the final mode of a ready ``profile``
    stalled for ``stall_s`` every 0.5 s while it homes or makes ``moves`` accepted moves
    across the workspace at the profile's velocity."""
    robot = on_inproc_buses(profile)
    targets = [t.tolist() for t in draw_targets(profile, moves, np.random.default_rng(2), 0.05)]

    async def main() -> tuple[list[str], int, Mode]:
        rig = await Rig.start(robot, seed=3, start_up=False)
        try:
            cycle, task = await ready_cycle(rig)
            loop = asyncio.get_running_loop()
            done = False

            async def stall() -> None:
                while not done:
                    await asyncio.sleep(0.5)
                    loop.stall(stall_s)

            staller = asyncio.create_task(stall())
            moved = 0
            try:
                if snag:
                    rig.emulator.inject(
                        FAULT.validate_python(
                            {"kind": "snag", "force_N": [0.0, 0.0, -150.0], "at_s": 1.0}
                        )
                    )
                if what == "home":
                    await run_procedure(cycle, "home")
                for target in targets if what == "moves" else ():
                    reply = await cycle.command("move_to", {"pose": target})
                    if not reply.ok:  # refused with its reason (the path leaves the WFW)
                        continue
                    moved += 1
                    while cycle.mode in (Mode.PLANNING, Mode.MOVING):
                        await asyncio.sleep(0.05)
                    if cycle.mode is not Mode.HOLDING:
                        break
                await asyncio.sleep(0.5)
            finally:
                done = True
                await staller
                cycle.request_stop()
                await task
        finally:
            rig.close()
        said = [e.message for e in cycle.events if e.verdict is not None]
        assert what != "moves" or snag or moved >= 3
        return [m for m in said if not m.startswith("overrun")], cycle.overruns, cycle.mode

    return run_lockstep(main())


@pytest.mark.parametrize("what", ["moves", "home"])
def test_stalls_raise_no_verdict(what: str) -> None:
    verdicts, overruns, mode = stalls_during(what)
    assert overruns >= 4
    assert verdicts == []
    assert mode in (Mode.HOLDING, Mode.READY)
    assert mode not in PROCEDURES


def test_ipanema_at_1khz_rides_out_stalls_longer_than_ten_periods() -> None:
    verdicts, overruns, mode = stalls_during("moves", profile=IPANEMA, stall_s=0.015, moves=4)
    assert overruns >= 4
    assert verdicts == []
    assert mode is Mode.HOLDING


def test_a_real_snag_during_stalls_is_found() -> None:
    verdicts, _, mode = stalls_during("moves", snag=True)
    assert mode is Mode.FAULT
    assert any(v.startswith("snag") for v in verdicts), verdicts
