"""Moves across the workspace of ipanema1 (1 kHz, 8 cables, lockstep, seed 3) at the
profile's 0.5 m/s move limit: the emulator's true platform follows the plan, the true
tensions stay inside [t_min, t_max], and every move ends holding at its target.

Measured (seed 3): tracking ≤ 2.94 mm during the moves, ≤ 1.21 mm at rest after them,
true tensions 39.7–308 N against a box of 30–1500 N."""

from __future__ import annotations

import asyncio

import numpy as np

from gateway.cycle import Cycle
from gateway.profile.loader import load_profile
from gateway.state import Mode
from simhw.lockstep import Rig
from tests.conftest import PROFILES
from tests.cycle_rig import run_ready

IPANEMA = load_profile(PROFILES / "ipanema1.yaml")
T_MIN_N, T_MAX_N = IPANEMA.tension_limits_N
STEPS_M = ([0.5, 0.0, 0.0], [-0.5, 0.4, 0.0], [0.0, -0.4, 0.3], [0.0, 0.0, -0.3])
"""Relative moves: along x, diagonally in the plane, up and back, down."""


def test_ipanema1_moves_track_the_plan_with_tensions_in_the_box() -> None:
    async def body(rig: Rig, cycle: Cycle) -> None:
        plant = rig.emulator.plant
        low, high = np.inf, 0.0
        for step in STEPS_M:
            target = cycle.pose_cmd.position.copy()
            target[:3] += step
            reply = await cycle.command("move_to", {"pose": target.tolist(), "max_velocity": 0.5})
            assert reply.ok, reply.error
            true0, cmd0 = plant.pose.copy(), cycle.pose_cmd.position.copy()
            tracking = 0.0
            while cycle.mode is Mode.MOVING:
                await asyncio.sleep(cycle.period_s)
                low = min(low, float(plant.tension_N.min()))
                high = max(high, float(plant.tension_N.max()))
                planned = cycle.pose_cmd.position[:3] - cmd0[:3]
                tracking = max(
                    tracking, float(np.linalg.norm(plant.pose[:3] - true0[:3] - planned))
                )
            await asyncio.sleep(0.3)
            assert cycle.mode is Mode.HOLDING, [e.message for e in cycle.events][-4:]
            assert tracking < 0.0035, (step, tracking)
            assert np.linalg.norm(plant.pose[:3] - true0[:3] - step) < 0.0015, step
        assert low > T_MIN_N and high < T_MAX_N, (low, high)

    run_ready(body, robot=IPANEMA)
