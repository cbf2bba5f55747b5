"""The emulator on the bus: the gateway's real master against emulated drives, lockstep."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from drivers.driver import PowerTarget
from drivers.protocol.cia402 import PowerState
from gateway.clock import run_lockstep
from gateway.profile.canplan import drive_specs
from gateway.profile.loader import load_profile
from simhw.lockstep import Rig, on_inproc_buses
from simhw.nodes.drive import FAULT_REACTION_S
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


def test_a_silent_gateway_faults_each_drive_within_a_physics_step_of_its_deadline() -> None:
    """The drives' time-driven checks run only when one can act (a heartbeat deadline, the
    end of a fault reaction), and never late: each winch drive starts its fault reaction
    within one physics step of its last gateway heartbeat + its consumer timeout (0x1016),
    and is in FAULT ``FAULT_REACTION_S`` (within a step) after that."""
    robot = on_inproc_buses(load_profile(PROFILES / "ipanema1.yaml"))

    async def main():
        rig = await Rig.start(robot, seed=4)
        try:
            hold = await rig.enable_holding()
            for _ in range(20):
                await rig.tick(hold)
            emulator, loop = rig.emulator, asyncio.get_running_loop()
            nodes = emulator.winch_nodes
            deadlines = [n.master_heartbeat_s + n.consumer_timeout_s for n in nodes]
            reacting: list[float | None] = [None] * len(nodes)
            faulted: list[float | None] = [None] * len(nodes)
            end = loop.time() + 0.5  # the gateway stops: no exchange, no heartbeat
            while loop.time() < end:
                await asyncio.sleep(emulator.dt / 8)
                for i, node in enumerate(nodes):
                    if reacting[i] is None and node.state is PowerState.FAULT_REACTION_ACTIVE:
                        reacting[i] = node.fault_since
                    if faulted[i] is None and node.state is PowerState.FAULT:
                        faulted[i] = loop.time()
            return deadlines, reacting, faulted, emulator.dt
        finally:
            rig.close()

    deadlines, reacting, faulted, dt = run_lockstep(main())
    for deadline, began, ended in zip(deadlines, reacting, faulted, strict=True):
        assert began is not None and ended is not None
        assert deadline < began <= deadline + dt + 1e-9
        assert FAULT_REACTION_S <= ended - began <= FAULT_REACTION_S + dt + dt / 8 + 1e-9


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


def test_syncs_the_loop_handled_late_together_still_begin_where_they_came() -> None:
    """Two SYNCs (2 and 3 ms, stamped at arrival) that reach the physics together, after
    its step to 2 ms ran without them, leave the drive's CSP segments as if each had come
    on time: the first from 2 ms, the second from 3 ms (the oracle: the same setpoints one
    per step)."""
    from simhw.emulator import Emulator
    from simhw.physics import kernel as kn

    def emulator() -> Emulator:
        em = Emulator(on_inproc_buses(load_profile(PROFILES / "ipanema1.yaml")), seed=1)
        node = em.winch_nodes[0]
        node.state, node.interpolation_period_s = PowerState.OPERATION_ENABLED, 0.001
        node.setpoints.append((0.001, 1000, 0))
        em._command(0.001)  # enabled at the target
        em.plant.step(em.dt)
        return em

    on_time, late = emulator(), emulator()
    for now, counts in ((0.002, 2000), (0.003, 3000)):
        on_time.winch_nodes[0].setpoints.append((now, counts, 0))
        on_time._command(now)
        on_time.plant.step(on_time.dt)
    late.plant.step(late.dt)  # the step to 2 ms: no SYNC handled yet
    late.winch_nodes[0].setpoints.extend([(0.002, 2000, 0), (0.003, 3000, 0)])
    late._command(0.003)
    late.plant.step(late.dt)
    rows = slice(kn.SEGMENT, kn.SEGMENT + 4), slice(kn.PREVIOUS, kn.PREVIOUS + 4)
    for row in rows:
        np.testing.assert_allclose(late.plant.axes[row, 0], on_time.plant.axes[row, 0])
    start = late.plant.axes[kn.SEGMENT + 2, 0] - late.plant.axes[kn.PREVIOUS + 2, 0]
    assert start == pytest.approx(0.001)  # one period apart, as they came
    for em in (on_time, late):
        em.stop()


def test_a_stopped_emulator_leaves_the_frames_still_coming_unanswered() -> None:
    """Frames that reach the emulator after its stop (a SYNC queued as the process is told
    to end) are neither answered nor an error in the loop: answering them on the closed
    bus had raised into the loop's exception handler on every shutdown of a served
    emulator."""
    from drivers.driver import Setpoints

    robot = on_inproc_buses(load_profile(PROFILES / "room-4x4x3.yaml"))
    errors: list[dict] = []

    async def main() -> int:
        asyncio.get_running_loop().set_exception_handler(lambda _loop, ctx: errors.append(ctx))
        rig = await Rig.start(robot, seed=1, timed=False)  # delivered by call_soon
        try:
            sp = Setpoints.zeros(len(rig.driver.specs))
            await rig.tick(sp)
            answered = rig.driver.missing_total
            tick = asyncio.create_task(rig.tick(sp))
            await asyncio.sleep(0)  # its SYNC is on the wire
            rig.emulator.stop()  # and reaches a stopped emulator
            await tick
            await asyncio.sleep(0.05)
            return rig.driver.missing_total - answered
        finally:
            rig.close()

    missing = run_lockstep(main())
    assert errors == []
    assert missing == sum(2 if s.winch else 1 for s in drive_specs(robot))  # none answered
