"""The emulator on the bus: the gateway's real master against emulated drives, lockstep."""

from __future__ import annotations

import asyncio

import numpy as np

from drivers.driver import PowerTarget
from drivers.protocol.cia402 import PowerState
from gateway.clock import run_lockstep
from gateway.profile.loader import load_profile
from simhw.lockstep import Rig, on_inproc_buses
from tests.conftest import PROFILES


def hold_run(seed: int, ticks: int = 300):
    robot = on_inproc_buses(load_profile(PROFILES / "ipanema1.yaml"))

    async def main():
        rig = await Rig.start(robot, seed)
        try:
            await asyncio.sleep(1.0)  # the platform settles on the braked winches
            start_pose = rig.emulator.plant.pose.copy()
            hold = await rig.enable_holding()
            feedback = [await rig.tick(hold) for _ in range(ticks)]
            return rig.emulator, start_pose, feedback, rig.driver
        finally:
            rig.close()

    return run_lockstep(main())


def test_the_master_enables_and_holds_the_emulated_robot() -> None:
    emulator, start_pose, feedback, driver = hold_run(seed=3)
    last = feedback[-1]
    assert driver.reached(PowerTarget.ENABLED)
    assert all(PowerState(s) is PowerState.OPERATION_ENABLED for s in last.state)
    assert sum(fb.missing_frames for fb in feedback) == 0
    assert np.all(last.fresh) and np.all(last.fresh_aux[:8])
    # held: the platform stays where it hung before the drives were enabled
    assert np.max(np.abs(emulator.plant.pose[:3] - start_pose[:3])) < 1e-3
    # the load cells read the winch-side tension (noise 0.3 N, 1 mN resolution)
    np.testing.assert_allclose(last.tension_N[:8], emulator.plant.winch_tension_N, atol=1.5)
    assert np.all(last.tension_N[:8] > 20.0)


def test_lockstep_runs_are_deterministic_for_a_seed() -> None:
    _, _, a, _ = hold_run(seed=5, ticks=50)
    _, _, b, _ = hold_run(seed=5, ticks=50)
    for fa, fb in zip(a, b, strict=True):
        np.testing.assert_array_equal(fa.position, fb.position)
        np.testing.assert_array_equal(fa.tension_N, fb.tension_N)
        assert fa.time_s == fb.time_s


def test_drives_fault_when_the_gateway_falls_silent() -> None:
    """Heartbeat consumer: no gateway heartbeat for 3 periods → EMCY 0x8130, fault, brakes."""
    robot = on_inproc_buses(load_profile(PROFILES / "ipanema1.yaml"))

    async def main():
        rig = await Rig.start(robot, seed=4)
        try:
            hold = await rig.enable_holding()
            for _ in range(50):
                await rig.tick(hold)
            pose = rig.emulator.plant.pose.copy()
            await asyncio.sleep(0.5)  # the gateway stops: no exchange, no heartbeat
            states = [n.state for n in rig.emulator.winch_nodes]
            codes = [n.error_code for n in rig.emulator.winch_nodes]
            return pose, rig.emulator.plant.pose.copy(), states, codes, rig.emulator.plant
        finally:
            rig.close()

    pose, after, states, codes, plant = run_lockstep(main())
    assert all(s is PowerState.FAULT for s in states)
    assert codes == [0x8130] * 8
    assert not plant.enabled.any()  # brakes hold the drums
    assert np.max(np.abs(after[:3] - pose[:3])) < 2e-3


def test_a_profile_whose_frames_do_not_fit_shows_missing_tpdos() -> None:
    """ipanema1 squeezed onto one classical 1 Mbit/s bus at 1 kHz: 43 frames need 5.6 ms of
    the 1 ms period (profile check refuses it; the wire shows why)."""
    robot = load_profile(PROFILES / "ipanema1.yaml")
    one_bus = robot.can.buses[0].model_copy(update={"name": "can0", "data_bitrate": None})
    cables = [
        c.model_copy(update={"can": c.can.model_copy(update={"bus": "can0"})}) for c in robot.cables
    ]
    robot = on_inproc_buses(
        robot.model_copy(
            update={"cables": cables, "can": robot.can.model_copy(update={"buses": [one_bus]})}
        )
    )

    async def main():
        rig = await Rig.start(robot, seed=1)
        try:
            hold = await rig.enable_holding(ticks=5)
            return [await rig.tick(hold) for _ in range(20)]
        finally:
            rig.close()

    feedback = run_lockstep(main())
    assert all(fb.missing_frames > 0 for fb in feedback)
