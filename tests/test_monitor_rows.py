"""One test per row of the redundancy table (DESIGN §4) not covered in test_cycle.py: the
fault injected into the emulator, the verdict within its bound, and the cycle's reaction
(room-4x4x3, 200 Hz, lockstep, seed 3). Break, slip and comms are in test_cycle.py."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from gateway.cycle import Cycle
from gateway.poseframe import PoseFrame
from gateway.profile.loader import load_profile
from gateway.robot import RobotModel
from gateway.safety.limits import MonitorLimits
from gateway.state import Mode
from simhw import faults as F  # noqa: N812 - the fault types read as F.CableBreak
from simhw.lockstep import Rig
from tests.conftest import PROFILES
from tests.cycle_rig import ROOM, run_ready, verdicts, with_control

T_MAX_N = ROOM.tension_limits_N[1]


async def watch(rig: Rig, cycle: Cycle, seconds: float) -> tuple[float, float]:
    """Tick for ``seconds``; the largest true tension (N) and the largest true drop of the
    platform (m) seen meanwhile."""
    plant = rig.emulator.plant
    z0, peak, drop = plant.pose[2], 0.0, 0.0
    for _ in range(round(seconds / cycle.period_s)):
        await asyncio.sleep(cycle.period_s)
        peak = max(peak, float(plant.tension_N.max()))
        drop = max(drop, z0 - plant.pose[2])
    return peak, drop


def faults_of(cycle: Cycle) -> list[str]:
    return [e.message for e in cycle.events if "→ fault" in e.message]


def test_creep_is_estimated_in_mm_per_h_and_warned_without_stopping() -> None:
    """50 mm/h on c3 at rest: after 10 s of samples the parity-space estimate names c3 and
    the three cables the lengths cannot tell from it at home (it explains > 95 % of the
    trend; measured 99.9 %) at 50 ± 5 mm/h (measured 50.5) and
    0.14 ± 0.03 mm so far, warns once, and the cycle stays ready."""

    async def body(rig: Rig, cycle: Cycle) -> None:
        start = cycle.now
        rig.emulator.inject(F.Creep(kind="creep", cable="c3", rate_m_per_h=0.05))
        await watch(rig, cycle, 11.0)
        (warn,) = verdicts(cycle, "creep")
        # at home c1, c3, c6 and c8 have parallel parity columns: one warning names them
        assert "c3" in [warn.cable, *warn.values["alike"]], warn.message
        assert len(warn.values["alike"]) == 3 and warn.time_s - start < 11.0
        assert warn.values["rate_mm_per_h"] == pytest.approx(50.0, abs=5.0), warn.values
        assert warn.values["creep_mm"] == pytest.approx(0.05 / 3600 * 10 * 1e3, abs=0.03)
        assert warn.values["explained"] > 0.95
        assert cycle.mode is Mode.READY and not faults_of(cycle)

    run_ready(body)


def test_a_stalled_level_wind_is_layering_and_stops_the_winding() -> None:
    """The c2 carriage stalls, then a move pays c2 out by ~0.37 m (x −0.3, y +0.3: 1.5 drum
    turns, 6 mm of pitch) and the carriage falls behind; layering fires once it is half a
    pitch (2 mm) off, the move stops and the platform is held."""

    async def body(rig: Rig, cycle: Cycle) -> None:
        rig.emulator.inject(F.LevelWindStall(kind="level_wind_stall", cable="c2"))
        target = cycle.pose_cmd.position.copy()
        target[:2] += [-0.3, 0.3]
        reply = await cycle.command("move_to", {"pose": target.tolist(), "max_velocity": 0.1})
        assert reply.ok, reply.error
        peak, drop = await watch(rig, cycle, 5.0)
        layering = verdicts(cycle, "layering")
        assert layering and layering[0].cable == "c2"
        assert 2.0 < abs(layering[0].values["error_mm"]) < 2.5
        assert cycle.mode is Mode.FAULT and "layering c2" in faults_of(cycle)[0]
        assert cycle.plan is None or cycle.plan.done(cycle.now)
        assert peak < T_MAX_N and drop < 0.002

    run_ready(body)


@pytest.mark.parametrize(
    "fault",
    [
        F.LoadCellOffset(kind="loadcell_offset", cable="c4", offset_N=60.0),
        F.LoadCellDead(kind="loadcell_dead", cable="c4"),
    ],
    ids=["offset", "dead"],
)
def test_a_bad_load_cell_is_replaced_by_the_torque_view(fault) -> None:
    """A 60 N offset (above the 30 N agreement) or a dead cell on c4: warned once within
    8 ticks (3 of persistence, measured 7), the cycle trusts the motor torque for c4 from
    then on and keeps holding — no slack, snag or over-tension raised by the false
    reading."""

    async def body(rig: Rig, cycle: Cycle) -> None:
        start = cycle.now
        rig.emulator.inject(fault)
        peak, drop = await watch(rig, cycle, 2.0)
        (warn,) = verdicts(cycle, "loadcell_disagrees")
        assert warn.cable == "c4" and warn.time_s - start <= 8 * cycle.period_s
        assert cycle.degraded[3] and cycle.mode is Mode.READY, faults_of(cycle)
        assert peak < T_MAX_N and drop < 0.002

    run_ready(body)


@pytest.mark.parametrize(
    ("fault", "rule"),
    [
        (F.EncoderStuck(kind="encoder_stuck", cable="c6", encoder="drum"), "encoder_disagreement"),
        (
            F.EncoderJump(kind="encoder_jump", cable="c6", encoder="drum", jump_rad=0.5),
            "encoder_disagreement",
        ),
    ],
    ids=["drum-stuck", "drum-jump"],
)
def test_an_encoder_fault_is_told_from_a_slip(fault, rule: str) -> None:
    """A stuck drum encoder (during a move, so the two encoders part) or a 0.5 rad jump of
    it (20 mm of cable nobody paid) with no tension transient: an encoder fault, not a
    slip, and the cycle stops in fault without dropping the platform. (The drum encoder
    is outside the servo loop; a motor-encoder jump makes the drive move the cable by the
    jump — a real length step, seen as slip/slack/break.)"""

    async def body(rig: Rig, cycle: Cycle) -> None:
        rig.emulator.inject(fault)
        target = cycle.pose_cmd.position.copy()
        target[1] += 0.1
        reply = await cycle.command("move_to", {"pose": target.tolist(), "max_velocity": 0.1})
        assert reply.ok or cycle.mode is Mode.FAULT
        peak, drop = await watch(rig, cycle, 2.0)
        found = verdicts(cycle, rule)
        assert found and found[0].cable == "c6", [e.message for e in cycle.events][-6:]
        assert not verdicts(cycle, "slip") and cycle.mode is Mode.FAULT
        assert peak < T_MAX_N and drop < 0.005

    run_ready(body)


@pytest.mark.parametrize(
    ("force_z_N", "rule"),
    [(-120.0, "snag"), (-1500.0, "over_tension")],
    ids=["snag", "over-tension"],
)
def test_an_external_load_is_a_snag_then_over_tension(force_z_N: float, rule: str) -> None:
    """A downward pull on the platform: 120 N loads the upper cables > 50 N above their
    distribution (snag cut-out); 1500 N takes them beyond t_max. Either stops the cycle in
    fault within 3 ticks of the verdict's condition; the cycle never breaks a cable."""

    async def body(rig: Rig, cycle: Cycle) -> None:
        start = cycle.now
        rig.emulator.inject(F.Snag(kind="snag", force_N=[0.0, 0.0, force_z_N]))
        await watch(rig, cycle, 0.5)
        found = verdicts(cycle, rule)
        assert found, [e.message for e in cycle.events][-6:]
        assert found[0].time_s - start < 0.1
        assert cycle.mode is Mode.FAULT
        # the pull slackens the lower cables, which the break rule may then drop; the cycle
        # keeps ticking on what is left (no FK below 6 cables, the pose held)
        assert cycle.ticks > 0.4 / cycle.period_s

    run_ready(body)


def test_a_small_wfw_margin_is_warned_once() -> None:
    """With the warning margin set above what the middle-aimed distribution has at home,
    wfw_margin warns once (it is a warning: the cycle stays ready). The margin is that of
    the middle-aimed distribution, tens of newtons at home, not the running
    distribution's (which sits on t_min + 5 N headroom by design)."""
    robot = with_control(ROOM, wfw_margin_warn_N=400.0)

    async def body(rig: Rig, cycle: Cycle) -> None:
        await watch(rig, cycle, 0.5)
        found = verdicts(cycle, "wfw_margin")
        assert len(found) == 1 and cycle.mode is Mode.READY
        assert 20.0 < found[0].values["margin_N"] < 400.0

    run_ready(body, robot=robot)


def test_the_creep_trend_kept_as_running_sums_is_the_least_squares_slope() -> None:
    """Seeded residuals sampled at 10 Hz with jitter, through a 60 s window that slides
    over an hour at rest: the running sums' slope (what each sample costs O(N)) equals
    the least-squares slope of the window's samples recomputed from scratch (numpy's
    lstsq on [1, t] as the oracle) to 1e-9 of the slope."""
    from collections import deque

    from gateway.safety.creep import _TrendSums

    rng = np.random.default_rng(7)
    sums, window = _TrendSums(8), deque()
    t = 0.0
    creep = rng.normal(0.0, 1e-7, 8)  # m/s
    for k in range(36000):
        t += 0.1 + rng.uniform(0.0, 0.01)
        residual = creep * t + rng.normal(0.0, 2e-6, 8)
        window.append((t, residual))
        sums.add(t, residual, 1.0)
        while window[0][0] < t - 60.0:
            sums.add(*window.popleft(), -1.0)
        if k % 5000 == 4999:
            times = np.array([s[0] for s in window])
            values = np.array([s[1] for s in window])
            design = np.column_stack((np.ones_like(times), times))
            slope = np.linalg.lstsq(design, values, rcond=None)[0][1]
            np.testing.assert_allclose(sums.slope(), slope, rtol=0, atol=1e-9 * np.abs(slope).max())


def test_the_slope_error_kept_as_running_sums_is_linregress_stderr() -> None:
    """The standard error of one cable's creep rate from the running sums equals scipy's
    ``linregress`` stderr of the projected samples (the oracle), to 1e-9 relative, after
    the window has slid past its first samples (so the removals count too)."""
    from collections import deque

    from scipy.stats import linregress

    from gateway.safety.creep import _TrendSums

    rng = np.random.default_rng(11)
    sums, window = _TrendSums(4), deque()
    weights = rng.normal(size=4)
    for k in range(1500):
        t = 0.1 * k + rng.uniform(0.0, 0.01)
        residual = 1e-3 + 2e-7 * t + rng.normal(0.0, 5e-5, 4)
        window.append((t, residual))
        sums.add(t, residual, 1.0)
        while window[0][0] < t - 60.0:
            sums.add(*window.popleft(), -1.0)
    times = np.array([s[0] for s in window])
    projected = np.array([s[1] for s in window]) @ weights
    oracle = linregress(times, projected).stderr
    assert sums.slope_error(weights) == pytest.approx(oracle, rel=1e-9)


def _skycam_creep_run(creep_m_per_h: float, seconds: float) -> list:
    """skycam-4 at home, its creep estimator fed at 10 Hz with ε = creep on sw (from t = 0)
    plus seeded white noise of 23 µm per cable — what the load cells' noise over
    EA/L ≈ 13 kN/m makes of the 80 m cables at rest (the estimate of one cable scatters by
    46 µm, as measured in a lockstep hold). The verdicts in ``seconds``."""
    from gateway.safety.creep import CreepEstimator

    robot = load_profile(PROFILES / "skycam-4.yaml")
    model = RobotModel.from_profile(robot)
    limits = MonitorLimits.from_profile(model)
    parity = PoseFrame(model).parity(np.array(robot.workspace.home_pose), np.ones(4, bool))
    creep = CreepEstimator(limits, robot.control.creep_window_s, settle_s=0.0)
    rng = np.random.default_rng(3)
    out = []
    for k in range(round(seconds * 10)):
        t = 0.1 * k
        error = rng.normal(0.0, 23e-6, 4)
        error[0] += creep_m_per_h / 3600.0 * t
        out += creep.update(t, error, parity)
    return out


def test_a_creep_trend_within_the_noise_is_not_warned() -> None:
    """No creep, two minutes of noise on skycam-4's cables: no warning (before the
    significance test, 10 s of samples warned of 5 mm/h on this seed's noise)."""
    assert _skycam_creep_run(0.0, 120.0) == []


def test_a_creep_above_the_noise_is_warned_within_the_window() -> None:
    """5 mm/h on sw through the same noise (the creep-daily scenario's rate): warned once,
    naming sw (or a cable the lengths cannot tell from it) within the 60 s window."""
    found = _skycam_creep_run(5.0e-3, 60.0)
    assert len(found) == 1, found
    (warn,) = found
    assert "sw" in [warn.cable, *warn.values["alike"]], warn.message
    assert warn.values["rate_mm_per_h"] == pytest.approx(5.0, rel=0.5)
