"""Redundancy monitors: synthetic views with hand-set numbers, then the emulator's faults
seen through the real master (lockstep)."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from drivers.driver import Feedback
from gateway.clock import run_lockstep
from gateway.estimate import Estimator
from gateway.model.kinematics import inverse_kinematics
from gateway.poseframe import PoseFrame
from gateway.profile.loader import load_profile
from gateway.robot import RobotModel
from gateway.safety.breaks import BreakMonitor, ewma_step
from gateway.safety.comms import CommsMonitor
from gateway.safety.limits import MonitorLimits
from gateway.safety.monitors import (
    EncoderMonitor,
    LoadCellMonitor,
    SnagMonitor,
    TensionBoundsMonitor,
)
from gateway.safety.verdict import Severity
from gateway.safety.views import CableViews
from gateway.state import Mode
from gateway.supervision import MonitorSet, Watch
from simhw import faults as F  # noqa: N812 - the fault types read as F.CableBreak
from simhw.lockstep import Rig, on_inproc_buses
from tests.conftest import PROFILES

ROBOT = load_profile(PROFILES / "ipanema1.yaml")  # t in [30, 1500] N, margin 2 N, snag 50 N
MODEL = RobotModel.from_profile(ROBOT)
LIMITS = MonitorLimits.from_profile(MODEL)


def views(
    t: list[float] | np.ndarray,
    *,
    time_s: float = 0.0,
    torque=None,
    desired=None,
    drum=None,
    motor=None,
) -> CableViews:
    t = np.asarray(t, dtype=float)
    n = t.size
    return CableViews(
        time_s,
        t,
        np.asarray(torque if torque is not None else t, dtype=float),
        np.asarray(desired if desired is not None else t, dtype=float),
        np.asarray(drum if drum is not None else np.zeros(n), dtype=float),
        np.asarray(motor if motor is not None else np.zeros(n), dtype=float),
        np.zeros(n),
        np.ones(n, bool),
        np.ones(n, bool),
    )


def test_limits_come_from_the_profile() -> None:
    assert LIMITS.names[0] == "w1" and LIMITS.t_min_N[0] == 30 and LIMITS.t_max_N[0] == 1500
    assert LIMITS.slip_m[0] == 0.003 and LIMITS.snag_margin_N[0] == 50


def test_slack_and_over_tension() -> None:
    t = [100.0] * 8
    t[1], t[5] = 27.9, 1502.5  # below 30 − 2, above 1500 + 2
    none = np.zeros(8, bool)
    monitor = TensionBoundsMonitor(LIMITS)
    first = {(v.rule, v.cable) for v in monitor.update(views(t), none)}
    assert first == {("over_tension", "w6")}  # slack needs a second tick (a dead cell's 0 N)
    assert {(v.rule, v.cable) for v in monitor.update(views(t), none)} == {("slack", "w2")}
    assert monitor.update(views(t), none) == []  # said once while it lasts
    assert TensionBoundsMonitor(LIMITS).update(views([28.5] + [100.0] * 7), none) == []


def test_a_dead_load_cell_is_not_a_slack_cable() -> None:
    """Load cell 0 N while the motor still carries 100 N: disputed, left to the load cell
    monitor; once degraded, the torque view is judged (and is in the box)."""
    t, torque = [100.0] * 8, [100.0] * 8
    t[2] = 0.0
    monitor = TensionBoundsMonitor(LIMITS)
    assert monitor.update(views(t, torque=torque), np.zeros(8, bool)) == []
    degraded = np.zeros(8, bool)
    degraded[2] = True
    assert monitor.update(views(t, torque=torque), degraded) == []
    torque[2] = 0.0  # the motor unloads too: the cable is slack (for two ticks)
    assert monitor.update(views(t, torque=torque), np.zeros(8, bool)) == []
    (verdict,) = monitor.update(views(t, torque=torque), np.zeros(8, bool))
    assert verdict.rule == "slack" and verdict.cable == "w3"


def test_snag_is_measured_tension_above_the_distribution_beyond_the_band() -> None:
    """Threshold by hand for ipanema1's w4 at 100 N desired, 2.5 m of cable: margin 50 N +
    capstan (e^{0.02·1.57} − 1)·100 N = 3.19 N + 4·0.5 N cell noise + EA·δL/L =
    45e9·π·0.002²·1e-4 / 2.5 = 22.62 N → 77.81 N."""
    desired = [100.0] * 8
    drum = [2.5] * 8
    band = math.expm1(0.02 * 1.57) * 100 + 2.0 + 45e9 * math.pi * 0.002**2 * 1e-4 / 2.5
    monitor, none = SnagMonitor(LIMITS), np.zeros(8, bool)
    t = [100.0] * 8
    t[3] = 100.0 + 50.0 + band - 0.1
    assert monitor.update(views(t, desired=desired, drum=drum), none) == []
    t[3] = 100.0 + 50.0 + band + 0.1
    (verdict,) = monitor.update(views(t, desired=desired, drum=drum), none)
    assert verdict.cable == "w4" and verdict.severity is Severity.FAULT
    assert verdict.values["threshold_N"] == pytest.approx(50.0 + band)
    # said once while it lasts (held in fault, a flood of the same verdict every tick)
    assert monitor.update(views(t, desired=desired, drum=drum), none) == []
    t[3] = 100.0
    assert monitor.update(views(t, desired=desired, drum=drum), none) == []
    t[3] = 100.0 + 50.0 + band + 0.1  # back over it after it cleared: said again
    assert len(monitor.update(views(t, desired=desired, drum=drum), none)) == 1


def test_break_needs_the_torque_view_to_agree() -> None:
    """The others taking the load is not enough: a cable slackened by an upset moves them
    as much. Only the drum losing its load (the torque view) confirms a break."""
    monitor = BreakMonitor(LIMITS)
    base = np.full(8, 200.0)
    assert monitor.update(views(base)) == []
    dropped = base.copy()
    dropped[2] = 0.3
    assert monitor.update(views(dropped, torque=base, time_s=0.001)) == []  # no 2nd view yet
    redistributed = dropped + np.where(np.arange(8) == 2, 0.0, 20.0)
    assert monitor.update(views(redistributed, torque=base, time_s=0.002)) == []
    assert not monitor.broken[2]
    by_torque = BreakMonitor(LIMITS)  # the motor of the broken cable loses its load
    by_torque.update(views(base))
    torque = base.copy()
    torque[6] = 40.0
    lost = base.copy()
    lost[6] = 0.0
    (verdict,) = by_torque.update(views(lost, torque=torque))
    assert verdict.cable == "w7" and verdict.values["torque_fall_N"] == pytest.approx(160.0)
    dead = BreakMonitor(LIMITS)
    dead.update(views(base))
    quiet = base.copy()
    quiet[4] = 0.0
    for k in range(5):  # a dead load cell: its motor still holds 200 N, nothing else moves
        assert dead.update(views(quiet, torque=base, time_s=k * 0.001)) == []


def test_a_cable_an_external_load_slackened_is_told_from_a_break_by_the_others_motion() -> None:
    """ipanema1 at home, 200 N on every cable of 2.5 m (k = EA/L = 226 kN/m), w3's drum
    unloaded in both cases. The other seven cables' Δt/k fix the platform's motion; w3
    intact there would carry 200 N + k·J₃·δq. Pulled toward w3's anchor by 1.2× its
    stretch, it would carry −40 N: an external load (a snag), however little the others
    moved. Moved away by 0.3× its stretch (what its loss does), it would carry 260 N: a
    break."""
    frame_jacobian = PoseFrame(MODEL).jacobian(MODEL.home_pose)
    base, drum = np.full(8, 200.0), np.full(8, 2.5)
    k = LIMITS.axial_stiffness_N / drum
    j3 = frame_jacobian[2]

    def after(fraction: float) -> list:
        motion = fraction * 200.0 / k[2] * j3 / (j3 @ j3)  # J₃·δq = fraction·t/k
        t = base + k * (frame_jacobian @ motion)
        assert t[2] == pytest.approx(200.0 * (1 + fraction))
        t[2] = 0.2  # slack or broken: the load cell reads nothing
        torque = base.copy()
        torque[2] = 0.0
        monitor = BreakMonitor(LIMITS)
        monitor.update(views(base, drum=drum), jacobian=lambda: frame_jacobian)
        return monitor.update(views(t, torque=torque, drum=drum), jacobian=lambda: frame_jacobian)

    (pulled,) = after(-1.2)
    assert pulled.rule == "snag" and "an external load: w3 (200.0 → 0.2 N)" in pulled.message
    (broke,) = after(0.3)
    assert broke.rule == "break" and broke.cable == "w3"


def test_a_cable_slackened_by_a_break_is_not_a_second_break() -> None:
    """w3 breaks; as the rest take its load, w6 reads ~0 for a few ticks while its motor
    still holds it. The others moving — by w3's whole tension, and by the redistribution —
    confirm nothing within the settle time; w6's own torque view could."""
    monitor = BreakMonitor(LIMITS, settle_s=0.5)
    base = np.full(8, 200.0)
    monitor.update(views(base, torque=base, time_s=0.0))
    broke = base.copy()
    broke[2] = 0.3
    torque = base.copy()
    torque[2] = 20.0
    (first,) = monitor.update(views(broke, torque=torque, time_s=0.001))
    assert first.cable == "w3"
    slack = broke + np.where(np.arange(8) == 2, 0.0, 60.0)
    slack[5] = 0.5
    for k in range(2, 6):  # w6 slack, its torque view unchanged, the others up 60 N
        assert monitor.update(views(slack, torque=torque, time_s=k * 0.001)) == []
    assert monitor.broken.tolist() == [False, False, True] + [False] * 5


def test_a_dead_cell_on_a_noisy_torque_view_is_no_break() -> None:
    """Torque view with 6 N rms noise (as the emulated room winches), seed 4: over 500
    ticks a dead cell (200 N held) is never a break, while a real break — the torque view
    falls to ~0 — is caught on its first tick."""
    rng = np.random.default_rng(4)
    base = np.full(8, 200.0)

    def noisy(level: np.ndarray) -> np.ndarray:
        return level + rng.normal(scale=6.0, size=8)

    dead = BreakMonitor(LIMITS)
    for k in range(100):
        assert dead.update(views(base, torque=noisy(base), time_s=k * 1e-3)) == []
    quiet = base.copy()
    quiet[4] = 0.0
    for k in range(100, 600):
        assert dead.update(views(quiet, torque=noisy(base), time_s=k * 1e-3)) == []
    real = BreakMonitor(LIMITS)
    for k in range(100):
        real.update(views(base, torque=noisy(base), time_s=k * 1e-3))
    unloaded = base.copy()
    unloaded[4] = 0.0
    (verdict,) = real.update(views(quiet, torque=noisy(unloaded), time_s=0.1))
    assert verdict.cable == "w5" and verdict.values["torque_fall_N"] > 150


def test_load_cell_disagreement_persists_before_degrading() -> None:
    monitor = LoadCellMonitor(LIMITS, persist=3)
    torque = np.full(8, 200.0)
    bad = torque.copy()
    bad[0] = 260.0  # 60 N off, limit 30 N
    assert monitor.update(views(bad, torque=torque)) == []
    assert monitor.update(views(bad, torque=torque)) == []
    (verdict,) = monitor.update(views(bad, torque=torque))
    assert verdict.rule == "loadcell_disagrees" and monitor.degraded[0]
    assert monitor.update(views(bad, torque=torque)) == []  # said once
    full = torque.copy()
    full[7] = 3000.0
    assert [v.rule for v in LoadCellMonitor(LIMITS).update(views(full, torque=full))] == [
        "loadcell_saturated"
    ]


def test_encoder_disagreement_is_slip_with_a_tension_transient() -> None:
    monitor = EncoderMonitor(LIMITS)
    t = np.full(8, 200.0)
    monitor.arm(views(t))
    drum = np.zeros(8)
    drum[1] = 0.004  # 4 mm more paid out at the drum than the motor says
    assert monitor.update(views(t, drum=drum)) == []  # waiting for the tension transient
    assert monitor.disagreeing[1]
    slipped = t.copy()
    slipped[1] = 110.0
    (verdict,) = monitor.update(views(slipped, drum=drum))
    assert verdict.rule == "slip" and verdict.values["slip_mm"] == pytest.approx(4.0)
    other = EncoderMonitor(LIMITS, window=3)
    other.arm(views(t))
    drum2 = np.zeros(8)
    drum2[6] = -0.01
    assert other.update(views(t, drum=drum2)) == []
    assert other.update(views(t, drum=drum2)) == []
    (verdict,) = other.update(views(t, drum=drum2))  # no transient in 3 ticks
    assert verdict.rule == "encoder_disagreement" and verdict.cable == "w7"


def test_encoders_that_agree_again_the_next_tick_were_read_at_different_times() -> None:
    """A drum reading 9 ms older than the motor's beside it (a TPDO from before a stall of
    the master, CoGiRo at 0.5 m/s: 4.5 mm) with the tension moving 9 N meanwhile: agreeing
    again on the next fresh tick is no slip and no bad encoder (both stay apart)."""
    monitor = EncoderMonitor(LIMITS)
    t = np.full(8, 200.0)
    monitor.arm(views(t))
    drum = np.zeros(8)
    drum[2] = 0.0045
    moved = t.copy()
    moved[2] = 191.0
    assert monitor.update(views(moved, drum=drum)) == []
    assert monitor.disagreeing[2]
    assert monitor.update(views(moved)) == []  # together again: the tension change alone
    assert not monitor.disagreeing[2]
    for _ in range(5):
        assert monitor.update(views(t)) == []


def _views_from(feedback: Feedback, robot=ROBOT) -> CableViews:
    """What the cycle will build: load cell and torque views, drum and motor lengths."""
    n = len(robot.cables)
    rho = MODEL.drum_length_per_rad_m
    gear = np.array([c.winch.gear_ratio for c in robot.cables])
    torque_view = -feedback.torque_Nm[:n] * gear / rho
    return CableViews(
        feedback.time_s,
        feedback.tension_N[:n],
        torque_view,
        feedback.tension_N[:n],
        feedback.drum_angle_rad[:n] * rho,
        feedback.position[:n] * rho,
        np.zeros(n),
        feedback.fresh[:n],
        np.ones(n, bool),
    )


def _run(faults: list, ticks: int) -> tuple[list, int]:
    robot = on_inproc_buses(ROBOT)

    async def main():
        rig = await Rig.start(robot, seed=6)
        try:
            hold = await rig.enable_holding()
            breaks, encoders = BreakMonitor(LIMITS), EncoderMonitor(LIMITS)
            first = _views_from(await rig.tick(hold))
            breaks.update(first)
            encoders.arm(first)
            for fault in faults:
                rig.emulator.inject(fault)
            verdicts = []
            for k in range(ticks):
                v = _views_from(await rig.tick(hold))
                found = encoders.update(v)
                found += breaks.update(v, exclude=encoders.disagreeing)
                verdicts += [(k, x) for x in found]
            return verdicts
        finally:
            rig.close()

    return run_lockstep(main())


def test_an_emulated_break_is_detected_within_two_ticks() -> None:
    """The break is injected after tick 0's exchange; the load cell reads ~0 at tick 1 and
    the motor-torque view confirms at tick 2."""
    verdicts = _run([F.CableBreak(kind="cable_break", cable="w5")], ticks=20)
    breaks = [(k, v) for k, v in verdicts if v.rule == "break"]
    assert [v.cable for _, v in breaks] == ["w5"]
    assert breaks[0][0] <= 2


def test_an_emulated_dead_load_cell_is_not_a_break() -> None:
    verdicts = _run([F.LoadCellDead(kind="loadcell_dead", cable="w5")], ticks=20)
    assert [v for _, v in verdicts if v.rule == "break"] == []


def test_an_emulated_slip_is_reported_in_mm() -> None:
    verdicts = _run([F.Slip(kind="slip", cable="w2", amount_m=0.005)], ticks=20)
    (k, verdict), *_ = [(k, v) for k, v in verdicts if v.cable == "w2"]
    assert verdict.rule == "slip" and k <= 3
    assert [v for _, v in verdicts if v.rule == "break"] == []  # slack after a slip ≠ break
    assert verdict.values["slip_mm"] == pytest.approx(5.0, abs=0.2)
    assert math.isfinite(verdict.values["tension_change_N"])


def _feedback(time_s: float, fresh: list[bool], age_s: float) -> Feedback:
    m = len(fresh)
    z = np.zeros(m)
    return Feedback(
        time_s, 1, z.astype(np.uint16), np.full(m, 5, np.int8), z, z, z, z, z,
        z.astype(np.uint32), np.array(fresh), np.array(fresh), np.full(m, age_s), 0,
    )  # fmt: skip


@pytest.mark.parametrize(
    ("timeout_s", "rate_hz", "ticks"), [(0.015, 200, 3), (0.015, 500, 8), (0.015, 1000, 15),
                                        (0.001, 1000, 2), (0.004, 500, 2)]
)  # fmt: skip
def test_feedback_missing_faults_after_the_profile_timeout_in_whole_ticks(
    timeout_s: float, rate_hz: float, ticks: int
) -> None:
    """Blind on an axis for can.feedback_timeout_s: 15 ms is 3 ticks at 200 Hz, 8 at
    500 Hz; never fewer than 2 (one late frame is a warning)."""
    from gateway.safety.comms import CommsMonitor, missing_fault_ticks

    assert missing_fault_ticks(timeout_s, rate_hz) == ticks
    comms = CommsMonitor(["a", "b"], ticks)
    period = 1.0 / rate_hz
    for k in range(1, ticks):
        assert comms.update(_feedback(k * period, [True, False], k * period), [], []) == []
    (verdict,) = comms.update(_feedback(ticks * period, [True, False], ticks * period), [], [])
    assert (verdict.rule, verdict.cable, verdict.severity) == ("feedback_missing", "b",
                                                                Severity.FAULT)  # fmt: skip
    assert f"for {ticks} ticks" in verdict.message
    assert comms.ticks_with_missing == ticks and comms.missed_frames == ticks
    # the counters go out in the daemon's diagnostics as JSON
    assert json.loads(json.dumps([comms.ticks_with_missing, comms.missed_frames])) == [ticks] * 2


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ("feedback_timeout_s: -1", r"can.feedback_timeout_s.*greater than 0"),
        ("extrapolation_s: -0.01", r"can.extrapolation_s.*greater than or equal to 0"),
        ("extrapolation_s: 2", r"can.extrapolation_s.*less than or equal to 1"),
    ],
)
def test_the_feedback_timeout_and_drive_extrapolation_are_checked_profile_fields(
    tmp_path, line: str, message: str
) -> None:
    from gateway.profile.loader import ProfileError

    assert ROBOT.can.feedback_timeout_s == 0.05 and ROBOT.can.extrapolation_s == 0.05
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        (PROFILES / "ipanema1.yaml")
        .read_text()
        .replace("cycle_rate_hz: 1000", f"cycle_rate_hz: 1000\n  {line}")
    )
    with pytest.raises(ProfileError, match=message):
        load_profile(bad)


def test_torque_baseline_is_the_textbook_exponential_mean_and_variance() -> None:
    """The break monitor's baseline of the torque view against the recurrence written out
    with numpy: tracked cables update, the others (NaN, candidates) keep their value."""
    rng = np.random.default_rng(11)
    alpha = 2.0 / 21
    mean, var = rng.normal(100, 5, 8), rng.uniform(1, 9, 8)
    want_mean, want_var = mean.copy(), var.copy()
    for _ in range(50):
        x = rng.normal(100, 5, 8)
        track = rng.random(8) < 0.8
        d = x - want_mean
        want_var = np.where(track, (1 - alpha) * (want_var + alpha * d * d), want_var)
        want_mean = np.where(track, want_mean + alpha * d, want_mean)
        ewma_step(mean, var, x, track, alpha)
    np.testing.assert_allclose(mean, want_mean, rtol=1e-14)
    np.testing.assert_allclose(var, want_var, rtol=1e-13)


def test_the_break_monitors_quiet_ticks_keep_the_same_baseline_and_history() -> None:
    """On ticks where no load cell is below the floor and nothing is a candidate, the break
    monitor takes its compiled short way (:func:`quiet_step`): the torque baseline still
    follows the recurrence (NaN views keep theirs), the last cells and L0 are this tick's,
    and a cell that then falls is a candidate judged against them."""
    rng = np.random.default_rng(5)
    alpha = 2.0 / 21  # BreakMonitor's default baseline of 20 ticks
    monitor = BreakMonitor(LIMITS)
    first = rng.normal(300, 5, 8)
    assert monitor.update(views(first, torque=first)) == []  # the first tick sets the baseline
    want_mean, want_var = first.copy(), np.zeros(8)
    for k in range(40):
        t, tq = rng.normal(300, 5, 8), rng.normal(300, 5, 8)
        tq[k % 8] = np.nan  # a torque view missing this tick
        drum = rng.uniform(1, 3, 8)
        assert monitor.update(views(t, torque=tq, drum=drum, time_s=k * 1e-3)) == []
        d = np.nan_to_num(tq - want_mean)
        want_var = np.where(np.isfinite(tq), (1 - alpha) * (want_var + alpha * d * d), want_var)
        want_mean = want_mean + alpha * d
        assert not monitor.pending.any()
    np.testing.assert_allclose(monitor._tq_mean, want_mean, rtol=1e-13)
    np.testing.assert_allclose(monitor._tq_var, want_var, rtol=1e-12)
    np.testing.assert_array_equal(monitor._previous_t, t)
    np.testing.assert_array_equal(monitor._previous_l0, drum)
    fallen = t.copy()
    fallen[2] = 0.5  # below the 2 N floor, from ~300 N ≥ t_min/2
    monitor.update(views(fallen, torque=tq, drum=drum, time_s=0.05))
    assert monitor.pending.nonzero()[0].tolist() == [2]


def test_a_cable_slackened_by_an_external_load_is_a_snag_not_a_break() -> None:
    """w3 falls from 60 N to 0.3 N and its drum loses the load (the torque view agrees):
    with the others moving 10 N (its redistribution) it broke; with w6 up 151 N (more than
    twice the 60 N lost and the 50 N snag margin) a pull slackened it — one snag verdict on
    w6, naming w3, no break, and no slack of w3 meanwhile."""

    def event(rise: float) -> list:
        monitor, bounds = BreakMonitor(LIMITS), TensionBoundsMonitor(LIMITS)
        base = np.full(8, 60.0)
        monitor.update(views(base))
        after = base.copy()
        after[2], after[5] = 0.3, 60.0 + rise
        seen = views(after, torque=after, desired=base)
        out = monitor.update(seen)
        assert bounds.update(seen, np.zeros(8, bool), monitor.pending) == []  # judged there
        return out

    (broke,) = event(10.0)
    assert broke.rule == "break" and broke.cable == "w3"
    (pull,) = event(151.0)
    assert pull.rule == "snag" and pull.cable == "w6" and pull.values["slackened"] == 1.0
    assert "w3 (60.0 → " in pull.message


def test_a_stuck_load_cell_is_its_repeated_reading() -> None:
    """Readings with 0.3 N rms noise in mN counts (the emulated cells, seed 2): 2,000 ticks,
    no verdict; then w2 repeats its last count: set aside on the 5th repeat, at rest or in
    motion. A profile that says its cells have no noise never judges a repeat."""
    rng = np.random.default_rng(2)

    def reading() -> np.ndarray:
        return np.round(200.0 + rng.normal(scale=0.3, size=8), 3)

    monitor = LoadCellMonitor(LIMITS)
    moving = np.zeros(8, bool)
    for _ in range(2000):
        t = reading()
        assert monitor.update(views(t, torque=t), moving) == []
    frozen = t[1]
    for k in range(1, 6):
        t = reading()
        t[1] = frozen
        out = monitor.update(views(t, torque=t), moving)
        assert (out == []) == (k < 5), (k, out)
    (verdict,) = out
    assert verdict.rule == "loadcell_disagrees" and verdict.cable == "w2"
    assert "stuck at" in verdict.message and monitor.degraded[1]
    silent = LoadCellMonitor(dataclasses.replace(LIMITS, noise_band_N=np.zeros(8)))
    flat = np.full(8, 200.0)
    assert all(silent.update(views(flat), moving) == [] for _ in range(50))


def test_after_an_unholdable_break_a_slack_cable_is_no_second_break() -> None:
    """w3 broke and the rest cannot hold the platform (:attr:`BreakMonitor.unheld`): w6
    goes slack with its motor unloaded, for a second — left to the slack monitor."""
    monitor = BreakMonitor(LIMITS, settle_s=0.5)
    base = np.full(8, 200.0)
    monitor.update(views(base, time_s=0.0))
    monitor.unheld = True
    slack = base.copy()
    slack[5] = 0.2
    for k in range(1, 1000):
        assert monitor.update(views(slack, torque=slack, time_s=k * 1e-3)) == []
    assert not monitor.broken.any() and not monitor.pending.any()


def test_a_cable_slack_after_an_upset_is_a_break_only_if_it_outlasts_the_settle() -> None:
    """Another fault upset the platform at 0 s (:meth:`BreakMonitor.upset`): w6 reads ~0 with
    its motor unloaded. Recovered within 0.5 s: nothing; still slack at 0.5 s: a break."""
    for recovers, said in ((True, []), (False, ["w6"])):
        monitor = BreakMonitor(LIMITS, settle_s=0.5)
        base = np.full(8, 200.0)
        monitor.update(views(base, time_s=-0.001))
        monitor.upset(0.0)
        slack = base.copy()
        slack[5] = 0.2
        out = []
        for k in range(1, 700):
            now = slack if not (recovers and k > 300) else base
            out += monitor.update(views(now, torque=now, time_s=k * 1e-3))
        assert [v.cable for v in out] == said
        assert all(v.time_s >= 0.5 for v in out)


def _twin_monitor_sets() -> tuple[MonitorSet, MonitorSet, int]:
    """Two monitor sets on one referenced estimator's copy each; the second runs every
    monitor's own update every tick (its nominal stage count forced to 0)."""
    sets = []
    for _ in range(2):
        estimator = Estimator(MODEL)
        n, m = MODEL.n_cables, 2 * MODEL.n_cables
        estimator.reference(
            _tick_feedback(np.full(n, 200.0), np.zeros(m), np.zeros(n)), MODEL.home_pose
        )
        comms = CommsMonitor([f"a{k}" for k in range(m)])
        sets.append(MonitorSet(LIMITS, estimator, comms, 1.0, 0.001))
    sets[1]._first_busy = lambda end: 0
    return sets[0], sets[1], MODEL.n_cables


def _tick_feedback(cells: np.ndarray, position: np.ndarray, drum: np.ndarray, t: float = 0.0):
    m = position.size
    return Feedback(
        t,
        0,
        np.zeros(m, np.int64),
        np.full(m, 5, np.int8),
        position,
        np.zeros(m),
        np.concatenate([drum, np.full(m - drum.size, np.nan)]),
        np.concatenate([cells, np.full(m - cells.size, np.nan)]),
        np.zeros(m),
        np.zeros(m, np.int64),
        np.ones(m, bool),
        np.ones(m, bool),
        np.zeros(m),
        0,
    )


@pytest.mark.parametrize("seed", range(12))
def test_the_monitors_nominal_tick_in_one_call_says_and_keeps_what_their_own_updates_do(seed):
    """Seeded episodes of 400 ticks at 1 kHz with faults dropped in at random (a cell
    collapsing with or without its torque view, a dead cell's repeated reading, a torque
    view apart, a drum slipping, a carriage off its groove, a residual, an extra load, a
    saturated cell, a mode change): :func:`gateway.safety.nominal.nominal_tick` followed
    by the monitors' own updates from the stage it stopped at gives the verdicts, tick by
    tick, and leaves the state that the seven monitors' updates alone do."""
    rng = np.random.default_rng(seed)
    fast, oracle, n = _twin_monitor_sets()
    base = rng.uniform(100.0, 600.0, n)
    modes = [Mode.HOLDING, Mode.MOVING, Mode.ENABLED, Mode.FAULT, Mode.JOGGING]
    mode, pose_mode, cable_jog = Mode.MOVING, True, False
    events: dict[int, tuple[str, int]] = {
        int(rng.integers(20, 380)): (kind, int(rng.integers(n)))
        for kind in rng.choice(
            ["break", "dead", "stuck", "torque", "slip", "groove", "residual", "snag", "full"],
            size=4,
        )
    }
    cells, torque, slip, groove = base.copy(), base.copy(), np.zeros(n), np.zeros(n)
    residual, extra, stuck = np.zeros(n), np.zeros(n), np.zeros(n, bool)
    drum_m = inverse_kinematics(MODEL.geometry, MODEL.home_pose).lengths_m
    jacobian = PoseFrame(MODEL).jacobian(MODEL.home_pose)
    said = 0
    for k in range(400):
        time_s = k * 0.001
        if k in events:
            kind, i = events[k]
            if kind == "break":
                cells[i], torque[i] = 0.0, 0.3 * base[i]
            elif kind == "dead":
                cells[i] = 0.0
            elif kind == "stuck":
                stuck[i] = True
            elif kind == "torque":
                torque[i] += 150.0
            elif kind == "slip":
                slip[i] = 0.004
            elif kind == "groove":
                groove[i] = 0.01
            elif kind == "residual":
                residual[i] = 0.02
            elif kind == "snag":
                extra[i] = 400.0
            else:
                cells[i] = LIMITS.loadcell_range_N[i]
        if k % 97 == 0:
            mode = modes[int(rng.integers(len(modes)))]
            pose_mode, cable_jog = bool(rng.random() < 0.8), bool(rng.random() < 0.2)
        noise = rng.normal(0.0, 0.3, n)
        t = np.where(stuck, cells, np.where(cells == 0.0, 0.0, cells + extra + noise))
        views_now = CableViews(
            time_s,
            t,
            torque + extra + rng.normal(0.0, 2.0, n),
            base.copy(),
            drum_m + slip,
            drum_m.copy(),
            residual + rng.normal(0.0, 1e-5, n),
            np.ones(n, bool),
            np.ones(n, bool),
        )
        fb = _tick_feedback(t, np.concatenate([np.zeros(n), groove]), np.zeros(n), time_s)
        verdicts = []
        for monitors in (fast, oracle):
            watch = Watch(
                mode,
                pose_mode,
                cable_jog,
                np.ones(n, bool),
                base.copy(),
                np.zeros(n),
                np.ones(n, bool),
                np.zeros(n, bool),
                lambda: np.eye(n),
                lambda: jacobian,
            )
            verdicts.append(
                [
                    (v.rule, v.cable, v.message)
                    for v in monitors.update(fb, views_now, [], [], watch)
                ]
            )
        assert verdicts[0] == verdicts[1], f"tick {k}"
        said += len(verdicts[0])
        for a, b in zip(fast._staged, oracle._staged, strict=True):
            for name in ("degraded", "disagreeing", "count", "same", "judging", "broken"):
                if hasattr(a, name):
                    np.testing.assert_array_equal(getattr(a, name), getattr(b, name), name)
            assert a.busy == b.busy, (k, type(a).__name__)
    assert said > 0  # the episodes raise verdicts, not only quiet ticks
