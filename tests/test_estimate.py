"""The estimator's compiled per-cable views against the numpy forms of their equations
(:class:`WinchConstants` and :mod:`gateway.model.cable`), NaN handling included."""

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
