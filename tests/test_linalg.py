"""The compiled small solvers (gateway.model.linalg) against numpy's LAPACK."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gateway.model.linalg import (
    cholesky,
    cholesky_solve,
    pinv_spread,
    solve_in_place,
    surely_conditioned,
)


@settings(max_examples=60, deadline=None)
@given(size=st.integers(1, 16), seed=st.integers(0, 2**32 - 1), zero_diagonal=st.booleans())
def test_the_step_solver_agrees_with_lapack(size: int, seed: int, zero_diagonal: bool) -> None:
    """The step's own Gaussian elimination against numpy's LAPACK solve, on well-conditioned
    random systems; a zero diagonal needs its row pivoting."""
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((size, size)) + size * np.eye(size)
    if zero_diagonal and size > 1:
        a = np.roll(a, 1, axis=0)  # dominant just off the diagonal: pivots from other rows
        a[np.arange(size), np.arange(size)] = 0.0
    b = rng.standard_normal(size)
    x = solve_in_place(a.copy(), b.copy())
    expected = np.linalg.solve(a, b)
    assert np.allclose(x, expected, rtol=1e-9, atol=1e-12 * np.abs(expected).max())


@given(seed=st.integers(0, 10_000), decades=st.floats(0.0, 14.0))
def test_the_conditioning_bound_never_vouches_for_an_ill_conditioned_matrix(
    seed: int, decades: float
) -> None:
    """FK skips the eigenvalues of JᵀJ when (tr)^n/det proves cond ≤ 1e12: whenever the
    bound vouches, numpy's condition number agrees; eigenvalues within one decade always
    pass ((6·1)⁶ / 0.1⁶ ≈ 4.7e10)."""
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    eigenvalues = 10.0 ** rng.uniform(-decades, 0.0, 6)
    a = q @ np.diag(eigenvalues) @ q.T
    a = 0.5 * (a + a.T)
    if surely_conditioned(a, 1e12):
        assert np.linalg.cond(a) <= 1e12 * (1 + 1e-6)
    if decades <= 1.0:
        assert surely_conditioned(a, 1e12)


@settings(max_examples=60, deadline=None)
@given(size=st.integers(1, 12), seed=st.integers(0, 2**32 - 1))
def test_cholesky_solves_spd_systems_like_lapack(size: int, seed: int) -> None:
    """L·Lᵀ = A and A·x = b on random SPD systems (the FK's damped normal equations),
    against numpy's cholesky and solve."""
    rng = np.random.default_rng(seed)
    m = rng.standard_normal((size, size))
    a = m @ m.T + 0.1 * np.eye(size)
    b = rng.standard_normal(size)
    low, ok = cholesky(a)
    assert ok
    np.testing.assert_allclose(low, np.linalg.cholesky(a), rtol=1e-9, atol=1e-12)
    x, ok = cholesky_solve(a, b)
    assert ok
    np.testing.assert_allclose(x, np.linalg.solve(a, b), rtol=1e-8, atol=1e-10)


def test_cholesky_refuses_a_matrix_that_is_not_positive_definite() -> None:
    """diag(1, −1) has no Cholesky factor (LAPACK dpotrf's info ≠ 0): refused, not NaN."""
    a = np.diag([1.0, -1.0])
    assert not cholesky(a)[1]
    assert not cholesky_solve(a, np.ones(2))[1]
    assert not surely_conditioned(a, 1e12)


@settings(max_examples=60, deadline=None)
@given(dof=st.integers(1, 6), extra=st.integers(0, 6), seed=st.integers(0, 2**32 - 1))
def test_the_box_spread_is_numpys_pseudo_inverse_times_the_half_widths(
    dof: int, extra: int, seed: int
) -> None:
    """Σⱼ|(Aᵀ)⁺ᵢⱼ|·hⱼ of the WFW's sufficient test against numpy's pinv, on random
    structure matrices (dof, dof + extra) of full row rank; a rank-deficient one (a row
    repeated) is refused."""
    rng = np.random.default_rng(seed)
    at = rng.standard_normal((dof, dof + extra))
    half = rng.uniform(0.0, 10.0, dof)
    spread, ok = pinv_spread(at, half)
    assert ok
    np.testing.assert_allclose(spread, np.abs(np.linalg.pinv(at)) @ half, rtol=1e-8, atol=1e-9)
    if dof > 1:
        at[1] = at[0]
        assert not pinv_spread(at, half)[1]
