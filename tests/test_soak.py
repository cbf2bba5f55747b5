"""False positives: nominal motion with the emulator's sensor noise (load cells, torque
estimate, encoders quantised) raises no fault and no warning. Seeded moves to random poses
around home (±0.15 m, ±0.02 rad; targets outside the wrench-feasible workspace are
refused and redrawn) at 0.1 m/s with dwells between them; every verdict reaches a
subscriber and none may be there. `make test` runs 30 simulated seconds; `make soak` the
10 minutes the issue asks for (marked long)."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from gateway.cycle import Cycle
from gateway.records import Event
from gateway.state import Mode
from simhw.lockstep import Rig
from tests.cycle_rig import ROOM, run_ready


def soak(seconds: float, seed: int) -> tuple[list[Event], int, float]:
    """Run nominal motion for ``seconds``; return the verdict events, the number of moves
    and the largest true tension seen (N)."""
    found: list[Event] = []
    moves = 0
    peak = 0.0

    async def body(rig: Rig, cycle: Cycle) -> None:
        nonlocal moves, peak
        rng = np.random.default_rng(seed)
        home = cycle.pose_cmd.position.copy()
        queue = cycle.subscribe(size=10_000)

        async def drain() -> None:  # a telemetry subscriber: every verdict is kept
            while True:
                item = await queue.get()
                if isinstance(item, Event) and item.kind == "verdict":
                    found.append(item)

        reader = asyncio.create_task(drain())
        loop = asyncio.get_running_loop()
        end = loop.time() + seconds
        while loop.time() < end:
            target = home.copy()
            target[:3] += rng.uniform(-0.15, 0.15, 3)
            target[3:] += rng.uniform(-0.02, 0.02, 3)
            reply = await cycle.command("move_to", {"pose": target.tolist(), "max_velocity": 0.1})
            if not reply.ok and "outside the accepted workspace" in reply.error:
                continue  # a target the payload case cannot hold: refused, draw another
            assert reply.ok, reply.error
            moves += 1
            while cycle.mode is Mode.MOVING:
                await asyncio.sleep(cycle.period_s)
                peak = max(peak, float(rig.emulator.plant.tension_N.max()))
            await asyncio.sleep(rng.uniform(0.2, 1.0))
            assert cycle.mode is Mode.HOLDING, cycle.mode
        await asyncio.sleep(0.1)
        reader.cancel()
        assert cycle.dropped_records == 0

    run_ready(body, seed=seed)
    return found, moves, peak


def test_thirty_seconds_of_nominal_motion_raise_nothing() -> None:
    found, moves, peak = soak(30.0, seed=11)
    assert [e.message for e in found] == []
    assert moves >= 8 and peak < ROOM.tension_limits_N[1]


@pytest.mark.long
def test_ten_minutes_of_nominal_motion_raise_nothing() -> None:
    found, moves, peak = soak(600.0, seed=12)
    assert [e.message for e in found] == []
    assert moves >= 150 and peak < ROOM.tension_limits_N[1]
