"""The control cycle against the emulator in lockstep (room-4x4x3, 200 Hz, seeded): states,
commands, moves, and the reactions to emulated faults."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from gateway.clock import run_lockstep
from gateway.cycle import Cycle
from gateway.handlers import take_pose_over
from gateway.model.kinematics import inverse_kinematics
from gateway.profile.canplan import with_rate
from gateway.profile.loader import load_profile
from gateway.robot import RobotModel
from gateway.state import Mode, refusal
from simhw import faults as F  # noqa: N812 - the fault types read as F.CableBreak
from simhw.lockstep import Rig, configured_cycle, on_inproc_buses
from tests.conftest import PROFILES
from tests.cycle_rig import ROOM, run_ready, verdicts


def test_the_state_table_names_state_and_reason() -> None:
    assert refusal("move_to", Mode.READY) is None
    assert refusal("move_to", Mode.CONFIGURED) == (
        "move_to refused in state configured: a move starts only from ready or holding"
    )
    assert refusal("reset", Mode.MOVING).startswith("reset refused in state moving")
    assert refusal("jog", Mode.STOPPING, "jog would leave the accepted workspace: x") == (
        "jog refused in state stopping (jog would leave the accepted workspace: x): "
        "a jog starts only from ready, holding or jogging"
    )
    assert "unknown command 'fly'" in refusal("fly", Mode.READY)
    assert refusal("estop", Mode.CONFIGURED) is not None  # nothing powered to stop


def test_pretension_finds_the_pose_and_tensions() -> None:
    """After pretension the estimate is within the homing error of the truth (the emulator
    rests within ±5 mm / ±4 mrad of home and its anchors are off by ±3 mm) and every cable
    is within tolerance of the distribution."""

    async def body(rig: Rig, cycle: Cycle) -> None:
        error = rig.emulator.plant.pose - cycle.estimator.pose
        assert np.abs(error[:3]).max() < 0.006
        assert np.abs(error[3:]).max() < 0.006
        measured = cycle.feedback.tension_N[: cycle.n]
        assert np.abs(measured - cycle.tension_desired_N).max() < 2 * 5.0
        assert cycle.tension_desired_N.min() >= ROOM.tension_limits_N[0] + 5.0 - 1e-6

    run_ready(body)


def test_bad_commands_are_refused_and_the_cycle_keeps_ticking() -> None:
    async def body(rig: Rig, cycle: Cycle) -> None:
        ticks = cycle.ticks
        home = cycle.pose_cmd.position.tolist()
        bad = {
            "pose.0: Input should be a finite number": {"pose": [float("nan"), *home[1:]]},
            "has 3 numbers": {"pose": home[:3]},
            "pose[2] (z) = 3.5 m outside workspace.bounds_m[2] [0.2, 2.8] m": {
                "pose": [*home[:2], 3.5, *home[3:]]
            },
            "pose[5] (c) = 0.6 rad outside workspace.angle_bounds_rad[2] [-0.5, 0.5] rad": {
                "pose": [*home[:5], 0.6]
            },
            "max_velocity = 50 above the profile limit 0.5": {"pose": home, "max_velocity": 50},
            "max_velocity: Input should be greater than 0": {"pose": home, "max_velocity": -1},
            "speed: Extra inputs are not permitted": {"pose": home, "speed": 1},
        }
        for expected, payload in bad.items():
            reply = await cycle.command("move_to", payload)
            assert not reply.ok and expected in reply.error, reply.error
        outside = [1.7, 1.7, 0.3, 0.0, 0.0, 0.0]  # a low corner: the upper cables cannot hold
        reply = await cycle.command("move_to", {"pose": outside})
        assert not reply.ok and "outside the accepted workspace" in reply.error
        reply = await cycle.command("jog", {"axis": "q", "velocity": 0.1})
        assert not reply.ok and "unknown axis 'q'" in reply.error
        reply = await cycle.command("jog", {"axis": "x", "cable": "c1", "velocity": 0.1})
        assert not reply.ok and "exactly one of axis or cable" in reply.error
        assert not (await cycle.command("reset")).ok  # not in fault
        assert not (await cycle.command("teleport")).ok
        await asyncio.sleep(0.1)
        assert cycle.ticks > ticks + 15 and cycle.mode is Mode.READY

    run_ready(body)


def test_a_move_tracks_the_plan_and_keeps_tensions_in_the_box() -> None:
    """0.1 m in x at 0.1 m/s: the true platform follows the plan's displacement within
    2 mm, the true tensions stay in [t_min − margin, t_max], and the cycle ends holding."""

    async def body(rig: Rig, cycle: Cycle) -> None:
        plant = rig.emulator.plant
        target = cycle.pose_cmd.position.copy()
        target[0] += 0.1
        reply = await cycle.command("move_to", {"pose": target.tolist(), "max_velocity": 0.1})
        assert reply.ok, reply.error
        assert reply.result["checked_poses"] > 100
        true0, cmd0 = plant.pose.copy(), cycle.pose_cmd.position.copy()
        errors, low, high = [], np.inf, 0.0
        while cycle.mode is Mode.MOVING:
            await asyncio.sleep(cycle.period_s)
            moved = (plant.pose - true0)[:3] - (cycle.pose_cmd.position - cmd0)[:3]
            errors.append(np.linalg.norm(moved))
            low, high = min(low, plant.tension_N.min()), max(high, plant.tension_N.max())
        await asyncio.sleep(0.3)
        assert cycle.mode is Mode.HOLDING, [e.message for e in cycle.events][-5:]
        assert max(errors) < 0.002
        assert np.linalg.norm((plant.pose - true0)[:3] - [0.1, 0, 0]) < 0.002
        assert low > 10.0 - 2.0 and high < 300.0

    run_ready(body)


def test_a_break_is_caught_in_two_ticks_and_the_platform_is_brought_to_rest() -> None:
    """A cuboid robot cannot balance its platform on seven cables anywhere near home (the
    model says so below), so after c5 breaks the cycle drops it and looks for the nearest
    pose the seven can hold; the true platform drops < 60 mm and no cable exceeds t_max."""
    model = RobotModel.from_profile(ROOM)
    active = np.ones(8, bool)
    active[4] = False
    at = inverse_kinematics(model.geometry, model.home_pose).structure_matrix
    w = model.external_wrench(model.home_pose)
    assert not model.distributor.solve(at, w, active=active).feasible

    async def body(rig: Rig, cycle: Cycle) -> None:
        plant = rig.emulator.plant
        before = plant.pose.copy()
        start_tick = cycle.ticks
        rig.emulator.inject(F.CableBreak(kind="cable_break", cable="c5"))
        peak = 0.0
        for _ in range(300):
            await asyncio.sleep(cycle.period_s)
            peak = max(peak, float(plant.tension_N.max()))
        (found,) = verdicts(cycle, "break")
        assert found.cable == "c5"
        assert round((found.time_s - before_time) / cycle.period_s) <= 2
        assert not cycle.active[4] and cycle.mode is Mode.FAULT
        states = [e.message for e in cycle.events if e.kind == "state"]
        assert any("cable c5 broke" in m for m in states), states
        drop = before[2] - plant.pose[2]
        assert drop < 0.06 and peak < 300.0, (drop, peak)
        assert start_tick < cycle.ticks
        reply = await cycle.command("reset")
        assert reply.ok and "c5" not in reply.result["active_cables"]

    before_time = 0.0

    async def timed(rig: Rig, cycle: Cycle) -> None:
        nonlocal before_time
        before_time = cycle.now
        await body(rig, cycle)

    run_ready(timed)


def test_a_break_where_the_other_seven_can_hold_keeps_the_platform_up() -> None:
    """8 → 7 on the suspended cogiro robot, at a pose where the model says seven cables
    hold the platform with room to spare: c1 is dropped within two ticks and the platform
    stays where it was (< 2 mm: it sank 1.3–1.5 mm at three such poses as the seven
    stretched under c1's share), the other seven active and under t_max. The
    redistribution slackens some of them for a few ticks; they are not taken for broken."""
    robot = load_profile(PROFILES / "cogiro.yaml")
    model = RobotModel.from_profile(robot)
    pose = np.array([0.0, 1.0, 2.4, 0.0, 0.0, 0.0])
    seven = np.ones(8, bool)
    seven[0] = False
    at = inverse_kinematics(model.geometry, pose).structure_matrix
    held = model.distributor.solve(at, model.external_wrench(pose), active=seven)
    assert held.feasible and held.margin_N > 40.0

    async def body(rig: Rig, cycle: Cycle) -> None:
        plant = rig.emulator.plant
        reply = await cycle.command("move_to", {"pose": pose.tolist(), "max_velocity": 0.3})
        assert reply.ok, reply.error
        while cycle.mode in (Mode.PLANNING, Mode.MOVING):
            await asyncio.sleep(0.05)
        assert cycle.mode is Mode.HOLDING
        before, start = plant.pose.copy(), cycle.now
        rig.emulator.inject(F.CableBreak(kind="cable_break", cable="c1"))
        peak, low = 0.0, before[2]
        for _ in range(400):  # 2 s
            await asyncio.sleep(cycle.period_s)
            peak, low = max(peak, float(plant.tension_N.max())), min(low, plant.pose[2])
        (found,) = verdicts(cycle, "break")
        assert found.cable == "c1" and round((found.time_s - start) / cycle.period_s) <= 2
        assert cycle.active.tolist() == [False] + [True] * 7
        states = [e.message for e in cycle.events if e.kind == "state"]
        assert "cable c1 broke: holding on 7 cables" in states[-1], states[-3:]
        assert before[2] - low < 0.002 and np.max(np.abs(plant.pose[:3] - before[:3])) < 0.002
        assert peak < model.t_max_N[0]
        assert plant.tension_N[1:].min() > model.t_min_N[1] / 2

    run_ready(body, robot=robot)


def test_a_slip_faults_and_reports_the_slipped_mm() -> None:
    async def body(rig: Rig, cycle: Cycle) -> None:
        rig.emulator.inject(F.Slip(kind="slip", cable="c2", amount_m=0.004))
        await asyncio.sleep(0.2)
        (slip,) = verdicts(cycle, "slip")
        assert slip.cable == "c2" and slip.values["slip_mm"] == pytest.approx(4.0, abs=0.3)
        assert cycle.mode is Mode.FAULT
        (fault,) = [e.message for e in cycle.events if "→ fault" in e.message]
        assert "slip c2" in fault
        # the 4 mm jump can slacken the opposite cable at once (reported as a break there,
        # a fault either way); the slipped cable itself is never taken for a broken one
        assert all(v.cable != "c2" for v in verdicts(cycle, "break"))

    run_ready(body)


def test_a_silent_node_is_a_comms_fault_and_estop_reset_recovers() -> None:
    async def body(rig: Rig, cycle: Cycle) -> None:
        rig.emulator.inject(F.NodeSilent(kind="node_silent", axis="c3"))
        await asyncio.sleep(0.3)
        rules = {v.rule for v in (e.verdict for e in cycle.events) if v is not None}
        assert "feedback_missing" in rules and cycle.mode is Mode.FAULT
        assert (await cycle.command("estop")).ok and cycle.mode is Mode.ESTOP
        assert not (await cycle.command("move_to", {"pose": [0, 0, 1.5, 0, 0, 0]})).ok

    run_ready(body)


def test_after_missed_deadlines_the_motion_resumes_where_the_drives_are() -> None:
    """Three deadlines missed mid-move (0.1 m/s) with can.extrapolation_s one period: the
    last SYNC (a period before the command's time t) carried the samples for its own
    time; the drives reached them a period later and ran them on for one period at their
    rate, then held: at the pose and lengths of t, one period short of where the unsent
    command for t would have run on to. The tick after the gap starts from there, at rest
    — in pose and in cable length — and the plan is planned again from that state to the
    same target (no stale target, no jump to where the old plan got)."""

    async def body(rig: Rig, cycle: Cycle) -> None:
        target = cycle.pose_cmd.position.copy()
        target[0] += 0.1
        assert (await cycle.command("move_to", {"pose": target.tolist(), "max_velocity": 0.1})).ok
        await asyncio.sleep(0.6)
        assert cycle.mode is Mode.MOVING and cycle.plan is not None
        assert cycle.robot.can.extrapolation_s == cycle.period_s
        t, period = cycle.motion.cmd_s, cycle.period_s
        assert cycle.interpolation.sync_s == pytest.approx(t - period)
        pose, cable = cycle.pose_cmd, cycle.cable_cmd  # made for t, never sent
        cycle._catch_up(t + 4 * period)  # the SYNC after three skipped deadlines
        np.testing.assert_allclose(cycle.pose_cmd.position, pose.position, atol=1e-9)
        # the drives' lines are straight: L0's curvature over a period is far below a µm
        np.testing.assert_allclose(cycle.cable_cmd.position, cable.position, atol=1e-6)
        assert not cycle.pose_cmd.velocity.any() and not cycle.cable_cmd.velocity.any()
        plan = cycle.plan
        assert plan.start_s == t + 4 * period and cycle.motion.cmd_s == t + 4 * period
        np.testing.assert_allclose(plan.at(plan.start_s).position, cycle.pose_cmd.position)
        np.testing.assert_allclose(plan.at(plan.start_s + plan.duration_s).position, target)

    one = ROOM.model_copy(
        update={"can": ROOM.can.model_copy(update={"extrapolation_s": 1 / ROOM.can.cycle_rate_hz})}
    )
    run_ready(body, robot=one)


def test_drives_that_extrapolated_through_the_gap_go_on_at_their_rate() -> None:
    """Two deadlines missed with the default 50 ms of extrapolation: the drives ran the
    last samples that went out on for two periods beyond them; the command goes on a
    period ahead of that at their rate, still moving (where the unsent command for t run
    on for two periods is, at cruise), the lengths at the lengths law's own rate, and the
    plan goes on from there."""

    async def body(rig: Rig, cycle: Cycle) -> None:
        target = cycle.pose_cmd.position.copy()
        target[0] += 0.1
        assert (await cycle.command("move_to", {"pose": target.tolist(), "max_velocity": 0.1})).ok
        await asyncio.sleep(0.6)
        assert cycle.robot.can.extrapolation_s == 0.05
        t, period = cycle.motion.cmd_s, cycle.period_s
        pose, cable = cycle.pose_cmd, cycle.cable_cmd
        cycle._catch_up(t + 2 * period)
        np.testing.assert_allclose(
            cycle.pose_cmd.position, pose.position + 2 * period * pose.velocity, atol=1e-9
        )
        np.testing.assert_allclose(cycle.pose_cmd.velocity, pose.velocity)
        # the lengths law's rate: the unsent command's, less its admittance step (0.1 mm/s)
        np.testing.assert_allclose(cycle.cable_cmd.velocity, cable.velocity, atol=2e-4)
        assert cycle.plan is not None and cycle.plan.start_s == t + 2 * period

    run_ready(body)


def test_deadlines_missed_as_a_move_ends_leave_it_holding_at_its_target() -> None:
    """The plan ended at its target a tick before three deadlines were missed: the drives
    ran its last segment on past the target (the default 50 ms of extrapolation). The
    command goes on from where they are and is planned back, so the robot holds at the
    target, not the run-on's sub-mm beyond it (CoGiRo's tour through 5 % overruns held a
    move 0.7 mm off, and a move that ends holding off its target is not done)."""

    async def body(rig: Rig, cycle: Cycle) -> None:
        target = cycle.pose_cmd.position.copy()
        target[0] += 0.05
        reply = await cycle.command("move_to", {"pose": target.tolist(), "max_velocity": 0.1})
        assert reply.ok, reply.error
        plan = cycle.plan
        end = plan.start_s + plan.duration_s
        while cycle.motion.cmd_s < end - 2.5 * cycle.period_s:  # the last segment's SYNC
            await asyncio.sleep(cycle.period_s / 4)
        t, period = cycle.motion.cmd_s, cycle.period_s
        assert cycle.interpolation.rate.any()  # the drives' lines still move
        cycle.motion.sample(end)  # the plan's end, made and never sent: it holds next
        cycle.motion.plan = None
        cycle._catch_up(t + 4 * period)
        assert not np.allclose(cycle.pose_cmd.position, target, atol=1e-6)  # ran on past
        assert cycle.plan is not None
        back = cycle.plan
        np.testing.assert_allclose(back.at(back.start_s + back.duration_s).position, target)
        for _ in range(400):
            await asyncio.sleep(cycle.period_s)
            if cycle.plan is None:
                break
        assert cycle.mode is Mode.HOLDING
        np.testing.assert_allclose(cycle.pose_cmd.position, target, atol=1e-9)

    run_ready(body)


def test_a_cable_jog_stops_before_another_cable_goes_slack() -> None:
    """Room from ready, c1 paid out at 2 mm/s, renewed for 1.5 s: on 8 cables for 6
    coordinates every tension moves, and c8 (21 N, 11 N above its floor) fell to slack, a
    fault (its own load cell, far from its limit, was all the jog watched). The jog stops
    with the cable that would go slack named, and the pose is found again: no verdict.
    The same jog again is refused with that reason (each renewal went on from where the
    last stopped, its reference tensions anew: c6 fell 20 → 7 N over four and went slack);
    the other way, it goes."""

    async def body(rig: Rig, cycle: Cycle) -> None:
        assert (await cycle.command("jog", {"cable": "c1", "velocity": 0.002})).ok
        for _ in range(40):  # renewed until the guard stops it (then refused in stopping)
            await asyncio.sleep(0.2)
            reply = await cycle.command("jog", {"cable": "c1", "velocity": 0.002})
            if not reply.ok:
                break
        await asyncio.sleep(1.0)
        assert cycle.mode is Mode.READY and cycle.motion.pose_mode
        again = await cycle.command("jog", {"cable": "c1", "velocity": 0.005})
        assert not again.ok and "c1 paying out was stopped: cable jog stopped" in again.error
        assert (await cycle.command("jog", {"cable": "c1", "velocity": -0.001})).ok
        await asyncio.sleep(1.0)
        assert [e.message for e in cycle.events if e.verdict is not None] == []
        states = [e.message for e in cycle.events if e.kind == "state"]
        stopped = [m for m in states if "cable jog stopped" in m]
        assert len(stopped) == 1 and "near a limit (c" in stopped[0], states

    run_ready(body)


def test_a_cable_jog_from_a_held_pose_keeps_its_tensions() -> None:
    """IPAnema held at y = 0.4 m, pitch −0.066 (w7 at 421 N, w5 at 55 N), then w3 paid
    out at 5 mm/s until the guard stops it: the distribution stays that of the held pose,
    so the drums' torque feed-forwards stay on the tensions they hold. Distributed at the
    reference pose instead (up to 290 N away), the drums gave way within 16 ms: w7's load
    cell disagreed with its torque view and w5 went slack, a fault. No verdict; the pose is
    found again where the jog left it."""

    async def body(rig: Rig, cycle: Cycle) -> None:
        held = [0.0, 0.4, 1.0, 0.0, -0.066, 0.0]
        assert (await cycle.command("move_to", {"pose": held})).ok
        while cycle.mode in (Mode.PLANNING, Mode.MOVING):
            await asyncio.sleep(0.05)
        await asyncio.sleep(0.5)
        before = cycle.tension_desired_N.copy()
        jog = {"cable": "w3", "velocity": 0.005}
        assert (await cycle.command("jog", jog)).ok
        await asyncio.sleep(cycle.period_s)
        np.testing.assert_allclose(cycle.tension_desired_N, before, atol=1.0)
        for _ in range(20):  # renewed until the guard stops it
            await asyncio.sleep(0.1)
            if not (await cycle.command("jog", jog)).ok:
                break
        await asyncio.sleep(0.5)
        assert [e.message for e in cycle.events if e.verdict is not None] == []
        assert cycle.mode is Mode.READY and cycle.motion.pose_mode
        np.testing.assert_allclose(cycle.motion.pose_cmd.position[:3], held[:3], atol=0.002)

    run_ready(body, robot=with_rate(load_profile(PROFILES / "ipanema1.yaml"), 250))


@pytest.mark.parametrize(
    ("name", "cable", "velocity"),
    [
        ("ipanema1", "w3", 0.05),
        ("ipanema1", "w3", -0.05),
        ("room-4x4x3", "c1", 0.05),
        ("cogiro", "c1", 0.05),
        ("cogiro", "c1", -0.05),
    ],
)
def test_a_fast_cable_jog_stops_where_its_stop_leaves_every_cable_in_its_box(
    name: str, cable: str, velocity: float
) -> None:
    """A cable jogged at 5 cm/s from ready (a fortieth of its winch's limit) on stiff
    cables moves the others by 10–60 N per mm: the guard takes each tension to where a stop
    begun after the drives' run-on would leave it (the held platform's payout sensitivity,
    and the change per mm seen so far), so the jog stops with room for its own stop. Going
    by the tensions' change alone, each of these stopped with 55–80 N left and went slack
    during the stop (IPAnema's w6 and w7, room's c6, CoGiRo's c8)."""
    robot = with_rate(load_profile(PROFILES / f"{name}.yaml"), 250 if name == "ipanema1" else 200)

    async def body(rig: Rig, cycle: Cycle) -> None:
        jog = {"cable": cable, "velocity": velocity}
        for _ in range(30):  # renewed until the guard stops it
            if not (await cycle.command("jog", jog)).ok:
                break
            await asyncio.sleep(0.1)
        await asyncio.sleep(1.0)
        assert [e.message for e in cycle.events if e.verdict is not None] == []
        stopped = [e.message for e in cycle.events if "cable jog stopped at" in e.message]
        assert stopped and "N at rest)" in stopped[0], stopped
        assert cycle.mode is Mode.READY

    run_ready(body, robot=robot)


def test_a_cable_jog_ends_with_the_pose_found_again_and_moves_go_on() -> None:
    """From ready, c1 is hauled in at 1 mm/s for the jog timeout (0.5 s, not renewed: the
    dead man stops it): the cable lengths moved the platform, so the cycle finds the pose
    again (FK, bumpless) and is ready in pose mode; a move then starts and ends holding.
    (Before, the stop ended in a holding state still in cable mode, where a move never
    advanced.)"""

    async def body(rig: Rig, cycle: Cycle) -> None:
        reply = await cycle.command("jog", {"cable": "c1", "velocity": -0.001})
        assert reply.ok, reply.error
        for _ in range(200):
            await asyncio.sleep(cycle.period_s)
            if cycle.mode is Mode.READY:
                break
        assert cycle.mode is Mode.READY and cycle.motion.pose_mode, [
            e.message for e in cycle.events
        ][-6:]
        states = [e.message for e in cycle.events if e.kind == "state"]
        assert any("jog not renewed" in m for m in states), states
        assert any("cable jog done" in m for m in states), states
        target = cycle.pose_cmd.position.copy()
        target[0] += 0.02
        reply = await cycle.command("move_to", {"pose": target.tolist(), "max_velocity": 0.1})
        assert reply.ok, reply.error
        for _ in range(300):
            await asyncio.sleep(cycle.period_s)
            if cycle.mode is Mode.HOLDING:
                break
        assert cycle.mode is Mode.HOLDING, [e.message for e in cycle.events][-5:]
        assert not [e for e in cycle.events if e.verdict and e.verdict.severity.name == "FAULT"]

    run_ready(body)


def test_what_an_estop_of_a_moving_platform_swings_on_its_cables_is_the_estops() -> None:
    """ipanema1 stopped by estop 0.6 s into a move at 0.5 m/s: the drives' quick stop
    swings the platform on its cables (a cable goes slack while another takes 290 N more),
    which the snag rule sees; each such verdict is reported as a consequence of the estop,
    the state stays estop (no fault reaction), and the reset clears the cause."""

    async def body(rig: Rig, cycle: Cycle) -> None:
        reply = await cycle.command("move_to", {"pose": [0.9, -0.1, 0.8, 0.0, -0.04, -0.03]})
        assert reply.ok, reply.error
        await asyncio.sleep(0.6)
        assert abs(cycle.pose_cmd.velocity[0]) > 0.4
        assert (await cycle.command("estop", {})).ok
        await asyncio.sleep(1.0)
        swung = [e.verdict for e in cycle.events if e.verdict is not None]
        assert swung and all(v.cause == "estop" for v in swung), swung
        assert cycle.mode is Mode.ESTOP
        assert (await cycle.command("reset", {})).ok
        assert cycle.causes.cause is None

    run_ready(body, seed=3, robot=load_profile(PROFILES / "ipanema1.yaml"))


def test_the_internal_force_a_cable_jog_left_eases_out_after_it_without_a_snag() -> None:
    """ipanema1 from ready, w2 hauled in at 5 mm/s for 0.8 s (4 mm: w2 at ~500 N where the
    distribution has ~230 N), then stopped. Taken over at the distribution, the snag rule
    saw w2 206 N above it at once; from the measured tensions with the feed-forward of
    before (a step of it to the measured turned the servo's integral into 70 N more on
    w2), the tensions ease to the distribution (τ 0.1 s: 1 s from 270 N to 10 mN): no
    verdict, and 1.5 s later every cable is within its snag margin of the distribution."""

    async def body(rig: Rig, cycle: Cycle) -> None:
        for _ in range(8):
            assert (await cycle.command("jog", {"cable": "w2", "velocity": -0.005})).ok
            await asyncio.sleep(0.1)
        jogged = cycle.views.tension_loadcell_N.copy()
        assert (await cycle.command("stop", {})).ok
        await asyncio.sleep(1.5)
        assert cycle.mode is Mode.READY and cycle.motion.pose_mode
        assert [e.message for e in cycle.events if e.verdict is not None] == []
        distribution = cycle.tension.result.tensions_N
        assert jogged[1] - distribution[1] > 200.0  # what the jog left on w2
        np.testing.assert_array_equal(cycle.tension.desired_N, distribution)
        assert (np.abs(cycle.views.tension_loadcell_N - distribution) < 50.0).all()

    run_ready(body, seed=5, robot=load_profile(PROFILES / "ipanema1.yaml"))


async def jog_until_guarded(cycle: Cycle, axis: str, velocity: float) -> str:
    """Jog pose ``axis`` at ``velocity`` with dead-man renewals every 0.1 s (at most 2 s)
    until the jog guard stops it; its one reason, once the platform holds. The same jog
    again (a held key's next renewal) is refused with that reason."""
    jog = {"axis": axis, "velocity": velocity}
    for _ in range(20):
        assert (await cycle.command("jog", jog)).ok
        await asyncio.sleep(0.1)
        if cycle.mode is not Mode.JOGGING:
            break
    (why,) = [e.message for e in cycle.events if "jog would leave" in e.message]
    while cycle.mode is not Mode.HOLDING:
        await asyncio.sleep(cycle.period_s)
    again = await cycle.command("jog", jog)
    assert not again.ok and f"was stopped: {why.split('workspace: ')[1]}" in again.error
    assert cycle.mode is Mode.HOLDING
    return why


def test_a_pose_jog_the_workspace_guard_stops_rests_inside_the_accepted_workspace() -> None:
    """room, yaw jogged at its 0.5 rad/s limit with dead-man renewals every 0.1 s: the
    guard stops it where a stop begun a tick later would rest outside the accepted
    workspace, so the platform rests inside it (checked after the guard had stopped it
    at 1.3 N of margin where a target keeps 5 N: every move from there was refused at
    t = 0), a renewal the other way is taken, and no verdict is raised."""

    async def body(rig: Rig, cycle: Cycle) -> None:
        await jog_until_guarded(cycle, "c", 0.5)
        rest = cycle.pose_cmd.position
        assert 0.05 < rest[5] < 0.2, rest
        assert cycle.motion.why_not(rest, cycle.active) is None
        assert (await cycle.command("jog", {"axis": "c", "velocity": -0.1})).ok
        await asyncio.sleep(0.2)
        assert [e.message for e in cycle.events if e.verdict is not None] == []

    run_ready(body)


def test_a_pose_jog_at_1_khz_is_judged_every_fourth_tick_and_still_rests_inside() -> None:
    """IPAnema at 1 kHz, yaw jogged at 0.3 rad/s with renewals every 0.1 s: the guard
    judges its rest pose every ``JOG_GUARD_PERIOD_S`` (4 ms: 4 ticks, never further apart;
    a renewal's new plan is judged on its next tick) and looks 3 ticks further ahead for
    it, so the platform rests inside the accepted workspace and nothing is raised."""
    robot = load_profile(PROFILES / "ipanema1.yaml")

    async def body(rig: Rig, cycle: Cycle) -> None:
        checker, judged = cycle.paths.inline, []
        standing = checker.standing

        def timed(pose: np.ndarray, active: np.ndarray, payload_kg: float = 0.0):
            judged.append(cycle.motion.cmd_s)
            return standing(pose, active, payload_kg)

        checker.standing = timed
        await jog_until_guarded(cycle, "c", 0.3)
        gaps = np.round(np.diff(judged) / cycle.period_s).astype(int)
        assert 100 < len(judged) < 600 and gaps.max() == 4, (len(judged), gaps.max())
        assert np.count_nonzero(gaps == 4) > 0.9 * gaps.size
        assert cycle.motion.why_not(cycle.pose_cmd.position, cycle.active) is None
        assert [e.message for e in cycle.events if e.verdict is not None] == []

    assert robot.can.cycle_rate_hz == 1000.0
    run_ready(body, seed=5, robot=robot)


def test_a_pose_jog_stops_inside_the_angle_bounds_and_jogs_back() -> None:
    """CoGiRo's yaw jogged at 0.5 rad/s with renewals: every pose to 1.49 rad is
    wrench-feasible, so the WFW guard alone never stopped it; the default ±0.5 rad angle
    bounds do, with the platform at rest inside them, the field named; the jog back in is
    taken."""

    async def body(rig: Rig, cycle: Cycle) -> None:
        why = await jog_until_guarded(cycle, "c", 0.5)
        assert "workspace.angle_bounds_rad[2] [-0.5, 0.5] rad" in why, why
        rest = cycle.pose_cmd.position[5]
        assert 0.45 < rest <= 0.5
        assert (await cycle.command("jog", {"axis": "c", "velocity": -0.2})).ok
        await asyncio.sleep(0.3)
        assert cycle.mode is Mode.JOGGING and cycle.pose_cmd.position[5] < rest - 0.01
        assert [e.message for e in cycle.events if e.verdict is not None] == []

    run_ready(body, robot=load_profile(PROFILES / "cogiro.yaml"))


def test_a_pose_jog_stops_before_two_cables_touch() -> None:
    """CoGiRo rolled at 0.3 rad/s with renewals: c7 and c8 come within their radii plus
    10 mm from 0.29 rad about home, inside the angle bounds and wrench-feasible. The jog
    guard stops it there, naming the two cables; the platform rests clear of them and a
    jog back is taken."""

    async def body(rig: Rig, cycle: Cycle) -> None:
        why = await jog_until_guarded(cycle, "a", 0.3)
        assert "cables c7 and c8 would pass" in why and "closer than 18.0 mm" in why, why
        rest = cycle.pose_cmd.position.copy()
        assert 0.2 < rest[3] < 0.3
        assert cycle.paths.inline.clearance.why_not(rest, cycle.active) is None
        assert (await cycle.command("jog", {"axis": "a", "velocity": -0.2})).ok
        await asyncio.sleep(0.3)
        assert cycle.mode is Mode.JOGGING and cycle.pose_cmd.position[3] < rest[3] - 0.01
        assert [e.message for e in cycle.events if e.verdict is not None] == []

    run_ready(body, robot=load_profile(PROFILES / "cogiro.yaml"))


def test_a_tick_names_its_root_cause_first_and_repeats_no_consequence() -> None:
    """One tick raises slack w3 and slip w3 (the slip slackened it): the slip opens the
    cause, the slack is its labelled consequence; the same slack again is not reported."""
    from gateway.safety.verdict import Severity, Verdict
    from gateway.supervision import Causes, reaction

    names = ["w1", "w2", "w3"]
    causes = Causes()
    slack = Verdict("slack", Severity.FAULT, "w3", "0.2 N below t_min", 1.0)
    slip = Verdict("slip", Severity.FAULT, "w3", "5.0 mm", 1.0)
    first = reaction([slack, slip], causes, names)
    assert [v.rule for v in first.reported] == ["slip", "slack"]
    assert first.fault is not None and first.fault.rule == "slip"
    assert first.reported[1].cause == "slip w3" and causes.cause is first.fault
    again = reaction([slack], causes, names)
    assert again.reported == [] and causes.repeated == 1
    causes.clear()
    assert [v.cause for v in reaction([slack], causes, names).reported] == [None]


def test_enabled_drives_hold_the_load_they_took_without_a_tension_loop() -> None:
    """Enabled (lengths held as read, no distribution) on CoGiRo at 200 Hz with the
    feedback a tick late, as across processes: the torque feed-forward stays the tension
    of the tick the drives took the load, and the parked platform's bounce dies out
    instead of growing (the feed-forward had followed the measured tension — a tension
    loop of unit gain through two ticks of delay — and the bounce grew from ±20 N to a
    slack cable and a false snag verdict 1.7 s after enable)."""
    cogiro = load_profile(PROFILES / "cogiro.yaml")
    robot = on_inproc_buses(
        cogiro.model_copy(
            update={
                "can": cogiro.can.model_copy(
                    update={"cycle_rate_hz": 200.0, "feedback_latency_ticks": 1}
                )
            }
        )
    )

    async def main() -> None:
        rig = await Rig.start(robot, seed=7, start_up=False)
        cycle = await configured_cycle(rig)
        task = asyncio.create_task(cycle.run())
        try:
            await asyncio.sleep(0.1)
            assert (await cycle.command("enable")).ok
            await asyncio.sleep(0.05)
            taken = cycle.tension_desired_N.copy()
            spans = []
            for _ in range(6):  # 3 s in half-second windows
                lows, highs = np.full(cycle.n, np.inf), np.full(cycle.n, -np.inf)
                for _ in range(100):
                    await asyncio.sleep(cycle.period_s)
                    t = cycle.feedback.tension_N[: cycle.n]
                    lows, highs = np.minimum(lows, t), np.maximum(highs, t)
                spans.append(float(np.max(highs - lows)))
            assert cycle.mode is Mode.ENABLED, [e.message for e in cycle.events]
            np.testing.assert_array_equal(cycle.tension_desired_N, taken)
            assert spans[-1] <= spans[0] + 5.0, spans  # dies out, never grows
            assert spans[-1] < 60.0, spans
        finally:
            cycle.request_stop()
            await task
            rig.close()

    run_lockstep(main())


@pytest.mark.parametrize("faulted", [False, True])
def test_enable_answers_once_the_drives_are_on(faulted: bool) -> None:
    """`enable` replies when every winch drive reports operation enabled, so a pretension
    sent on its reply is taken (answered at once, it was refused: "the winch drives are not
    all enabled yet"); a drive that faults on the way makes the reply say so."""
    robot = on_inproc_buses(ROOM)

    async def main() -> tuple[bool, str, int, bool]:
        rig = await Rig.start(robot, seed=3, start_up=False)
        cycle = await configured_cycle(rig)
        task = asyncio.create_task(cycle.run())
        try:
            await asyncio.sleep(0.1)
            if faulted:
                rig.emulator.inject(F.DriveFault(kind="drive_fault", axis="c3"))
            before = cycle.ticks
            reply = await cycle.command("enable")
            waited = cycle.ticks - before
            then = await cycle.command("pretension") if reply.ok else reply
            return reply.ok, reply.error, waited, then.ok
        finally:
            cycle.request_stop()
            await task
            rig.close()

    ok, error, waited, pretensioned = run_lockstep(main())
    if faulted:
        assert not ok and error.startswith("enable: the state went to fault (emcy c3"), error
    else:
        assert ok and waited >= 2 and pretensioned, (error, waited)


def test_a_pose_taken_over_where_the_cables_cannot_hold_it_stays_a_fault() -> None:
    """Taking the pose over distributes there first: at a pose outside the accepted
    workspace that faults (wfw_exit), and the cycle stays in fault — the take-over went on
    to pretensioned and ready over its own fault."""

    async def body(rig: Rig, cycle: Cycle) -> None:
        assert cycle.views is not None
        outside = cycle.model.home_pose.copy()
        outside[2] += 1.4  # far above room's accepted workspace
        take_pose_over(cycle, cycle.views, "test", outside)
        assert cycle.mode is Mode.FAULT
        assert [v.rule for v in verdicts(cycle, "wfw_exit")] == ["wfw_exit"]

    run_ready(body)
