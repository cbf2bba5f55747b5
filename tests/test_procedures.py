"""Procedures as the cycle steps them: pretension on hand-set contexts, and where it
locates the platform on the emulator (scored on its truth)."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from gateway.clock import run_lockstep
from gateway.procedures.base import Context, Outcome
from gateway.procedures.pretension import LOOP_GAIN, Pretension
from gateway.procedures.rest import SETTLE_TIMEOUT_S, STILL_S, RestMeter
from gateway.profile.loader import load_profile
from gateway.robot import RobotModel
from gateway.state import Mode
from simhw.lockstep import Rig, on_inproc_buses, ready_cycle
from simhw.physics.truth import Truth
from tests.conftest import PROFILES

ROBOT = load_profile(PROFILES / "ipanema1.yaml")  # tolerance 15 N, gain 2e-4, timeout 20 s


def context(now_s: float, tension: float, desired: float = 200.0, drum_m: float = 1.0) -> Context:
    n = 8
    return Context(
        now_s,
        0.004,
        np.full(n, tension),
        np.full(n, desired),
        np.full(n, tension),
        np.full(n, 226e3),  # EA/L of 565 kN over 2.5 m
        np.ones(n, bool),
        np.full(n, 2.0),
        np.full(n, drum_m),
        np.full(n, 2.5),
        np.zeros(6),
        np.zeros(6),
        np.zeros(6),
        True,
        False,
        lambda fn, arg: fn(None, arg),
    )


def test_pretension_pays_in_at_the_capped_loop_gain_and_settles() -> None:
    """40 N short of 200 N: v = g·e with g capped so that k·g·T = 0.05 (the profile's 2e-4
    m/(N·s) would be k·g·T = 0.18 at 250 Hz); within 15 N for 0.2 s it is done."""
    p = Pretension(ROBOT.control, tuple(c.name for c in ROBOT.cables))
    assert p.start(context(0.0, 160.0)) is None
    step = p.step(context(0.0, 160.0))
    gain = LOOP_GAIN / (226e3 * 0.004)
    np.testing.assert_allclose(step.velocity_m_s, gain * -40.0)
    assert step.outcome is Outcome.RUNNING
    assert p.step(context(1.0, 190.0)).outcome is Outcome.RUNNING  # within: from 1.0 s
    assert p.step(context(1.1, 190.0)).outcome is Outcome.RUNNING
    assert p.step(context(1.25, 190.0)).outcome is Outcome.DONE


def test_pretension_that_never_gets_there_fails_naming_the_cable() -> None:
    p = Pretension(ROBOT.control, tuple(c.name for c in ROBOT.cables))
    p.start(context(5.0, 100.0))
    assert p.step(context(24.9, 100.0)).outcome is Outcome.RUNNING
    step = p.step(context(25.1, 100.0))
    assert step.outcome is Outcome.FAILED
    assert step.message == "pretension timed out after 20 s: cable w1 at 100.0 N, wants 200.0 N"
    assert np.all(np.abs(step.velocity_m_s) <= 2.0)
    assert step.velocity_m_s[0] == pytest.approx(LOOP_GAIN / (226e3 * 0.004) * -100.0)


def test_a_rest_measurement_waits_until_settled_then_averages() -> None:
    """Settled once within 5 N of the desired tension for 0.4 s since the last tick out of
    it (0 s); then held still for STILL_S (no sample: the drives come to rest) and ρθ and
    the tensions are averaged over 0.3 s (ticks alternating ±1 µm and ±0.5 N average to
    the middle)."""
    meter = RestMeter(settle_s=0.4, average_s=0.3, tolerance_N=5.0)
    meter.begin(0.0)
    pose = np.zeros(6)
    assert meter.update(context(0.0, 150.0), pose) is None  # 50 N off: not settled
    t, sample, k = 0.1, None, 0
    while sample is None and t < 2.0:
        sign = 1.0 if k % 2 else -1.0
        sample = meter.update(context(t, 198.0 + 0.5 * sign, drum_m=1.0 + 1e-6 * sign), pose)
        t, k = t + 0.004, k + 1
    assert sample is not None and meter.still
    assert 0.7 + STILL_S <= t < 0.71 + STILL_S  # 0.4 s settled, held, 0.3 s averaged
    np.testing.assert_allclose(sample.tension_N, 198.0, atol=0.01)
    np.testing.assert_allclose(sample.drum_length_m, 1.0, atol=2e-8)


def test_a_rest_measurement_that_never_settles_times_out() -> None:
    meter = RestMeter(settle_s=0.4, average_s=0.3, tolerance_N=5.0)
    meter.begin(0.0)
    ticks = int((SETTLE_TIMEOUT_S + 0.2) / 0.004)
    for k in range(ticks):  # drifting away from 200 N at 20 N/s: never within, never steady
        t = 0.004 * k
        assert meter.update(context(t, 210.0 + 20.0 * t), np.zeros(6)) is None
    assert meter.timed_out(SETTLE_TIMEOUT_S + 0.2)
    assert meter.worst(context(0.0, 230.0)) == (0, 30.0)


@pytest.mark.parametrize(
    ("name", "anchor_error_m", "within_m", "within_rad"),
    [("ipanema1", None, 2e-3, 2e-3), ("cogiro", 0.0, 1.6e-3, None)],
)
def test_pretension_locates_the_platform_from_the_tensions_equilibrium(
    name: str, anchor_error_m: float | None, within_m: float, within_rad: float | None
) -> None:
    """Parked within ±5 mm, ±4 mrad of home (seed 1: 5.1 mm, 2.5 mrad off): pretension's
    rest average puts the reference where Aᵀ(q)·t + w = 0 and the parking prior agree.
    ipanema1 with the emulator's ±3 mm anchor errors: measured 1.6 mm,
    1.9 mrad from the truth. CoGiRo on its surveyed anchors: 1.5 mm (seeds 1–8: 0.2–1.5 mm);
    averaged while the tension loop still paid out (~1 mm/s, inside the routing's friction
    band) it was 3.2 mm (1.1–3.2 mm), its z always high. CoGiRo's small platform leaves its
    orientation to the prior (2.3 mrad σ): homing finds it."""
    robot = on_inproc_buses(load_profile(PROFILES / f"{name}.yaml"))
    model = RobotModel.from_profile(robot)
    truth = Truth.draw(model, 1, anchor_error_m, platform_error_m=anchor_error_m)

    async def main() -> tuple[np.ndarray, np.ndarray, list[str]]:
        rig = await Rig.start(robot, seed=1, start_up=False, truth=truth)
        try:
            cycle, task = await ready_cycle(rig)
            cycle.request_stop()
            await task
            events = [e.message for e in cycle.events]
            return cycle.estimator.pose.copy(), rig.emulator.plant.pose, events
        finally:
            rig.close()

    estimate, true, events = run_lockstep(main())
    dim = 3
    assert np.linalg.norm(truth.initial_pose_error[:dim]) > 3e-3  # the assumption was this off
    error = estimate - true
    assert np.linalg.norm(error[:dim]) < within_m
    if within_rad is not None:
        assert np.max(np.abs(error[dim:])) < within_rad
    (located,) = [e for e in events if "located from the tensions" in e]
    assert "from the assumed pose (σ" in located


@pytest.mark.parametrize("leave", ["estop", "disable"])
def test_pretension_away_from_home_holds_the_platform_where_it_is(leave: str) -> None:
    """ipanema1 moved 0.3 m from home, then stopped (estop and reset, or disable and enable):
    pretension again. It distributed at the reference pose (home), and its tension loop
    dragged the platform 9 cm towards it into a timeout fault. Now it tensions where the
    lengths place the platform: ready with no verdict, the platform within 2 mm of where it
    stopped (the emulator's truth)."""
    robot = on_inproc_buses(load_profile(PROFILES / "ipanema1.yaml"))
    target = [0.2, -0.2, 0.9, 0.0, 0.0, 0.0]

    async def main() -> tuple[np.ndarray, np.ndarray, Mode, list[str]]:
        rig = await Rig.start(robot, seed=0, start_up=False)
        try:
            cycle, task = await ready_cycle(rig)
            try:
                assert (await cycle.command("move_to", {"pose": target})).ok
                while cycle.mode in (Mode.PLANNING, Mode.MOVING):
                    await asyncio.sleep(0.05)
                await asyncio.sleep(0.3)
                again = ["reset"] if leave == "estop" else ["enable"]
                for name in [leave, *again]:
                    assert (await cycle.command(name)).ok, name
                    await asyncio.sleep(0.5)
                stopped = rig.emulator.plant.pose
                assert (await cycle.command("pretension")).ok
                while cycle.mode is Mode.PRETENSIONING:
                    await asyncio.sleep(0.05)
                verdicts = [e.message for e in cycle.events if e.verdict is not None]
                return stopped, rig.emulator.plant.pose, cycle.mode, verdicts
            finally:
                cycle.request_stop()
                await task
        finally:
            rig.close()

    stopped, after, mode, verdicts = run_lockstep(main())
    assert mode is Mode.READY
    assert verdicts == []
    assert np.linalg.norm(stopped[:3] - target[:3]) < 5e-3  # it stopped at the target
    assert np.linalg.norm(after[:3] - stopped[:3]) < 2e-3
