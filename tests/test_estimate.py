"""The estimator's compiled per-cable views against the numpy forms of their equations
(:class:`WinchConstants` and :mod:`gateway.model.cable`), NaN handling included; the pay-out
rate the capstan correction takes, and the corrected cells against the emulator's truth."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gateway.estimate import WinchConstants, view_arrays
from gateway.model.cable import stretched_length_m
from tests.conftest import model_of


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 100_000), name=st.sampled_from(["ipanema1", "cogiro", "skycam-4"]))
def test_view_arrays_are_the_equations_of_the_views(seed: int, name: str) -> None:
    model = model_of(name)
    w = WinchConstants.from_model(model)
    n = model.n_cables
    rng = np.random.default_rng(seed)
    cell = rng.uniform(-10, 2000, n)
    cell[rng.random(n) < 0.2] = np.nan  # a cell that did not answer
    torque = rng.normal(scale=20.0, size=n)
    drum, motor = rng.uniform(-50, 50, n), rng.uniform(-50, 50, n)
    rate, accel = rng.normal(scale=0.01, size=n), rng.normal(scale=2.0, size=n)
    use_torque = rng.random(n) < 0.3
    ref_l0, ref_drum, ref_motor = rng.uniform(0.5, 30, n), rng.normal(size=n), rng.normal(size=n)
    got = view_arrays(
        cell,
        torque,
        drum,
        motor,
        rate,
        accel,
        use_torque,
        w.packed,
        np.vstack((ref_l0, ref_drum, ref_motor)),
    )
    gain = w.capstan_gain(rate)
    want_cell = cell * gain
    want_torque = w.winch_tension_N(torque, accel) * gain
    want_drum = ref_l0 + w.length_per_rad_m * (drum - ref_drum)
    want_motor = ref_l0 + w.length_per_rad_m * (motor - ref_motor)
    best = np.where(use_torque | ~np.isfinite(want_cell), want_torque, want_cell)
    want_measured = stretched_length_m(want_drum, np.nan_to_num(best), w.axial_stiffness_N)
    for have, want in zip(
        got, (want_cell, want_torque, want_drum, want_motor, want_measured), strict=True
    ):
        np.testing.assert_allclose(have, want, rtol=1e-12, atol=1e-12)


def test_the_payout_rate_is_the_motor_encoders_own() -> None:
    """ρ·Δθ/Δt per cable between two feedbacks; nothing before the first, 0 where an axis
    gave no position."""
    from drivers.driver import Feedback
    from gateway.estimate import Estimator

    model = model_of("ipanema1")
    estimator, n = Estimator(model), model.n_cables
    m = 2 * n  # winches, then level winds

    def feedback(time_s: float, position: np.ndarray) -> Feedback:
        z = np.zeros(m)
        full = np.concatenate((position, z[n:]))
        return Feedback(
            time_s, 1, z.astype(np.uint16), np.full(m, 5, np.int8), full, z, z, z, z,
            z.astype(np.uint32), np.ones(m, bool), np.ones(m, bool), z, 0,
        )  # fmt: skip

    theta = np.linspace(1.0, 2.0, n)
    assert np.all(estimator.payout_rate_m_s(feedback(0.0, theta)) == 0.0)
    moved = theta + np.linspace(-1e-3, 1e-3, n)
    moved[3] = np.nan
    rate = estimator.payout_rate_m_s(feedback(0.004, moved))
    want = estimator.winch.length_per_rad_m * (moved - theta) / 0.004
    np.testing.assert_allclose(np.delete(rate, 3), np.delete(want, 3), rtol=1e-12)
    assert rate[3] == 0.0


def test_the_trusted_tension_follows_the_cable_through_a_reversal() -> None:
    """Oracle: the emulator's true cable tensions. CoGiRo slowing into a target high in
    its workspace (seed 11 of the tour: c6 at ~850 N, μθ = 0.047 between it and its load
    cell): its drums wander through zero speed while the command still creeps one way.
    Corrected along the drums' own motion the cells stay within half the routing's band
    (e^{μθ} − 1)·t of the truth (p99 a quarter of it: the friction follows the drum's
    instantaneous speed, the rate the mean over a tick); corrected along the command they
    were 1.56 bands off (p99 1.42, ~±70 N), and the tour's snag was called on it."""
    import asyncio

    from gateway.clock import run_lockstep
    from gateway.profile.loader import load_profile
    from simhw.lockstep import Rig, on_inproc_buses, ready_cycle
    from tests.conftest import PROFILES

    robot = on_inproc_buses(load_profile(PROFILES / "cogiro.yaml"))
    target = [3.1674, 0.3435, 3.9389, -0.0295, 0.0054, -0.0016]

    async def main() -> tuple[float, float]:
        rig = await Rig.start(robot, seed=11, start_up=False)
        try:
            cycle, task = await ready_cycle(rig)
            reply = await cycle.command("move_to", {"pose": target, "max_velocity": 0.25})
            assert reply.ok, reply.error
            ratios = []
            band = np.expm1(cycle.estimator.winch.capstan_exponent)
            end = asyncio.get_running_loop().time() + reply.result["duration_s"] + 0.5
            while asyncio.get_running_loop().time() < end:
                await asyncio.sleep(cycle.period_s)
                truth = rig.emulator.plant.tension_N
                slow = np.abs(cycle.motion.cable_cmd.velocity) < 5e-3  # the friction band
                error = np.abs(cycle.views.tension_loadcell_N - truth) / (band * truth)
                ratios.extend(error[slow].tolist())
            cycle.request_stop()
            await task
            return float(np.percentile(ratios, 99)), float(np.max(ratios))
        finally:
            rig.close()

    p99, worst = run_lockstep(main())
    assert p99 < 0.3 and worst < 0.5
