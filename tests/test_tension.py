"""Tension distribution: OSQP and the closed form against a second solver (quadprog's exact
dual active set), an LP feasibility oracle (HiGHS via scipy) and the KKT conditions."""

from __future__ import annotations

import numpy as np
import pytest
import quadprog
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from gateway.model.kinematics import inverse_kinematics
from gateway.model.tension import (
    QPDistributor,
    balance_error,
    box_margin,
    closed_form_distribution,
    dual_newton_distribution,
)
from tests.conftest import model_of


def quadprog_tensions(
    at: np.ndarray, w: np.ndarray, lo: np.ndarray, hi: np.ndarray, t_ref: np.ndarray
) -> np.ndarray | None:
    """min ½‖t − t_ref‖² s.t. A^T t = −w, lo ≤ t ≤ hi (Goldfarb–Idnani)."""
    n = at.shape[1]
    C = np.hstack((at.T, np.eye(n), -np.eye(n)))
    b = np.concatenate((-w, lo, -hi))
    try:
        return quadprog.solve_qp(np.eye(n), t_ref, C, b, meq=at.shape[0])[0]
    except ValueError:  # "constraints are inconsistent, no solution"
        return None


def lp_feasible(at: np.ndarray, w: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    res = linprog(
        np.zeros(at.shape[1]),
        A_eq=at,
        b_eq=-w,
        bounds=list(zip(lo, hi, strict=True)),
        method="highs",
    )
    return res.status == 0


def _sample(name: str, seed: int, spread: float) -> tuple:
    model = model_of(name)
    rng = np.random.default_rng(seed)
    pose = model.home_pose.copy()
    dim = model.pattern.dim
    pose[:dim] += rng.uniform(-spread, spread, size=dim)
    pose[dim:] += rng.uniform(-0.1, 0.1, size=model.pattern.dof - dim)
    state = inverse_kinematics(model.geometry, pose)
    w = model.external_wrench(pose, rng.normal(scale=5.0, size=model.pattern.dof))
    return model, state.structure_matrix, w


@pytest.mark.parametrize("name", ["ipanema1", "cogiro", "room-4x4x3", "skycam-4"])
@given(seed=st.integers(0, 100_000))
def test_osqp_agrees_with_quadprog_and_lp(name: str, seed: int) -> None:
    model, at, w = _sample(name, seed, spread=0.6 if name != "skycam-4" else 20.0)
    lo, hi = model.t_min_N, model.t_max_N
    result = model.distributor.solve(at, w)
    oracle = quadprog_tensions(at, w, lo, hi, np.zeros(model.n_cables))
    assert result.feasible == lp_feasible(at, w, lo, hi)
    assert result.method in ("osqp", "dual_newton")
    if result.feasible:
        assert oracle is not None
        np.testing.assert_allclose(result.tensions_N, oracle, atol=1e-6)
        assert np.max(np.abs(at @ result.tensions_N + w)) < 1e-6
        assert np.all(result.tensions_N >= lo - 1e-6) and np.all(result.tensions_N <= hi + 1e-6)
        assert result.margin_N == pytest.approx(
            np.min(np.minimum(result.tensions_N - lo, hi - result.tensions_N)), abs=1e-9
        )
    else:
        assert np.all(np.isnan(result.tensions_N))


@pytest.mark.parametrize("name", ["ipanema1", "cogiro", "room-4x4x3"])
@given(seed=st.integers(0, 100_000))
def test_closed_form_is_balanced_and_boxed(name: str, seed: int) -> None:
    model, at, w = _sample(name, seed, spread=0.6)
    result = closed_form_distribution(at, w, model.t_min_N, model.t_max_N)
    if result.feasible:
        assert np.max(np.abs(at @ result.tensions_N + w)) < 1e-6
        assert np.all(result.tensions_N >= model.t_min_N - 1e-6)
        assert np.all(result.tensions_N <= model.t_max_N + 1e-6)
    else:
        assert np.all(np.isnan(result.tensions_N))


@pytest.mark.parametrize("name", ["ipanema1", "cogiro"])
@given(seed=st.integers(0, 100_000))
def test_closed_form_equals_qp_on_the_middle_objective_when_no_bound_is_active(
    name: str, seed: int
) -> None:
    """Pott's closed form minimises ‖t − t_m‖; so does the QP with t_ref = t_m when inside."""
    model, at, w = _sample(name, seed, spread=0.6)
    mid = 0.5 * (model.t_min_N + model.t_max_N)
    cf = closed_form_distribution(at, w, model.t_min_N, model.t_max_N)
    qp = model.distributor.solve(at, w, t_ref_N=mid)
    if cf.feasible and cf.iterations == 1 and cf.margin_N > 1e-3:
        assert qp.feasible
        np.testing.assert_allclose(qp.tensions_N, cf.tensions_N, atol=1e-6)


def test_closed_form_is_not_the_min_norm_optimum(ipanema) -> None:
    state = inverse_kinematics(ipanema.geometry, ipanema.home_pose)
    w = ipanema.external_wrench(ipanema.home_pose)
    cf = closed_form_distribution(state.structure_matrix, w, ipanema.t_min_N, ipanema.t_max_N)
    qp = ipanema.distributor.solve(state.structure_matrix, w)
    assert cf.feasible and qp.feasible
    assert np.linalg.norm(qp.tensions_N) < 0.5 * np.linalg.norm(cf.tensions_N)


def test_kkt_conditions_of_the_min_norm_solution(ipanema) -> None:
    """t* is optimal iff t* − t_ref = A λ + μ with μ_i ≥ 0 at t_min, ≤ 0 at t_max, 0 inside."""
    pose = ipanema.home_pose + np.array([0.4, -0.3, 0.2, 0.05, 0.02, -0.04])
    at = inverse_kinematics(ipanema.geometry, pose).structure_matrix
    w = ipanema.external_wrench(pose)
    t = ipanema.distributor.solve(at, w).tensions_N
    at_lower = np.isclose(t, ipanema.t_min_N, atol=1e-6)
    at_upper = np.isclose(t, ipanema.t_max_N, atol=1e-6)
    free = ~(at_lower | at_upper)
    lam, *_ = np.linalg.lstsq(at[:, free].T, t[free], rcond=None)
    np.testing.assert_allclose(at[:, free].T @ lam, t[free], atol=1e-6)
    mu = t - at.T @ lam
    assert np.all(mu[at_lower] >= -1e-6) and np.all(mu[at_upper] <= 1e-6)


@pytest.mark.parametrize(
    "name, pose, broken",
    [
        ("ipanema1", [1.5, 0.9, 1.3, 0.0, 0.0, 0.0], 4),
        ("cogiro", [1.5, -1.2, 2.7, 0.0, 0.0, 0.0], 2),
    ],
)
def test_excluding_a_broken_cable(name: str, pose: list[float], broken: int) -> None:
    """8 → 7 where the LP oracle says the seven can hold the platform: the broken cable
    carries nothing and the rest balance it; at home the seven cannot, and both say so."""
    model = model_of(name)
    active = np.ones(8, dtype=bool)
    active[broken] = False
    lo, hi = np.where(active, model.t_min_N, 0.0), np.where(active, model.t_max_N, 0.0)
    q = np.array(pose)
    state = inverse_kinematics(model.geometry, q)
    w = model.external_wrench(q)
    assert lp_feasible(state.structure_matrix, w, lo, hi)
    for result in (
        model.distributor.solve(state.structure_matrix, w, active=active),
        closed_form_distribution(state.structure_matrix, w, model.t_min_N, model.t_max_N, active),
    ):
        assert result.feasible, result.reason
        assert result.tensions_N[broken] == 0.0
        assert np.max(np.abs(state.structure_matrix @ result.tensions_N + w)) < 1e-6
        assert np.all(result.tensions_N[active] >= model.t_min_N[active] - 1e-6)
    home = inverse_kinematics(model.geometry, model.home_pose)
    w_home = model.external_wrench(model.home_pose)
    assert not lp_feasible(home.structure_matrix, w_home, lo, hi)
    assert not model.distributor.solve(home.structure_matrix, w_home, active=active).feasible
    # back to eight cables: the distributor restores the box of the excluded cable
    full = model.distributor.solve(state.structure_matrix, w)
    assert full.feasible and full.tensions_N[broken] >= model.t_min_N[broken] - 1e-6


def test_excluding_too_many_cables_is_infeasible(ipanema) -> None:
    state = inverse_kinematics(ipanema.geometry, ipanema.home_pose)
    w = ipanema.external_wrench(ipanema.home_pose)
    active = np.array([True, True, True, True, False, False, False, True])
    qp = ipanema.distributor.solve(state.structure_matrix, w, active=active)
    cf = closed_form_distribution(
        state.structure_matrix, w, ipanema.t_min_N, ipanema.t_max_N, active
    )
    assert not qp.feasible and not cf.feasible
    assert "fewer than 6" in cf.reason


def test_an_osqp_that_stops_early_is_not_trusted(ipanema) -> None:
    """OSQP stopped after one iteration gives no distribution (it says why); the exact dual
    Newton, which the distributor asks first, finds quadprog's optimum."""
    starved = QPDistributor(6, ipanema.t_min_N, ipanema.t_max_N, max_iter=1)
    state = inverse_kinematics(ipanema.geometry, ipanema.home_pose)
    w = ipanema.external_wrench(ipanema.home_pose)
    alone = starved.osqp(state.structure_matrix, w)
    assert not alone.feasible and "OSQP_MAX_ITER_REACHED" in alone.reason
    result = starved.solve(state.structure_matrix, w)
    assert result.method == "dual_newton" and result.feasible
    oracle = quadprog_tensions(
        state.structure_matrix, w, ipanema.t_min_N, ipanema.t_max_N, np.zeros(8)
    )
    np.testing.assert_allclose(result.tensions_N, oracle, atol=1e-6)


@pytest.mark.parametrize("name", ["ipanema1", "cogiro", "room-4x4x3", "skycam-4"])
@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 100_000))
def test_warm_started_along_a_path_it_is_exact_in_a_few_steps(name: str, seed: int) -> None:
    """Along a path (120 poses, the distribution's t_ref, a cable excluded half way, out of
    the WFW and back) the warm-started dual Newton answers every feasible pose, equal to
    quadprog to 1e-6 N, in a median of ≤ 2 Newton steps (≤ 25 at the WFW's border, where
    λ reaches 1e7); OSQP, its oracle, agrees where it certifies an answer."""
    model = model_of(name)
    rng = np.random.default_rng(seed)
    dim, dof = model.pattern.dim, model.pattern.dof
    spread = 20.0 if name == "skycam-4" else 0.4
    start, end = model.home_pose.copy(), model.home_pose.copy()
    start[:dim] += rng.uniform(-spread, spread, dim)
    end[:dim] += rng.uniform(-spread, spread, dim)
    end[dim:] += rng.uniform(-0.05, 0.05, dof - dim)
    lo, hi = model.t_min_N, model.t_max_N
    t_ref = lo + 0.1 * (hi - lo)
    distributor = QPDistributor(dof, lo, hi)
    steps = 120
    active = np.ones(model.n_cables, dtype=bool)
    warm, warm_steps = 0, []
    for k, s in enumerate(np.linspace(0.0, 1.0, steps)):
        if k == steps // 2:
            active = active.copy()
            active[int(rng.integers(model.n_cables))] = False
        pose = start + s * (end - start)
        at = inverse_kinematics(model.geometry, pose).structure_matrix
        w = model.external_wrench(pose)
        result = distributor.solve(at, w, t_ref_N=t_ref, active=active)
        # the oracles see the active cables only (a 0 ≤ t ≤ 0 box is degenerate for them)
        box = at[:, active], w, lo[active], hi[active]
        assert result.feasible == lp_feasible(*box)
        if not result.feasible:
            warm = 0
            continue
        oracle = quadprog_tensions(*box, t_ref[active])
        assert oracle is not None
        np.testing.assert_allclose(result.tensions_N[active], oracle, atol=1e-6)
        assert np.all(result.tensions_N[~active] == 0.0)
        osqp_answer = distributor.osqp(at, w, t_ref_N=t_ref, active=active)
        if osqp_answer.feasible:
            np.testing.assert_allclose(osqp_answer.tensions_N[active], oracle, atol=1e-5)
        assert result.method == "dual_newton"
        if warm and k != steps // 2:
            warm_steps.append(result.iterations)
        warm += 1
    assert not warm_steps or (np.median(warm_steps) <= 2 and max(warm_steps) <= 25)


@pytest.mark.parametrize("name", ["ipanema1", "cogiro", "room-4x4x3"])
@given(seed=st.integers(0, 100_000))
def test_dual_newton_agrees_with_quadprog_and_lp(name: str, seed: int) -> None:
    model, at, w = _sample(name, seed, spread=0.6)
    lo, hi = model.t_min_N, model.t_max_N
    mid = 0.5 * (lo + hi)
    for t_ref in (np.zeros(model.n_cables), mid):
        result = dual_newton_distribution(at, w, lo, hi, t_ref)
        assert result.feasible == lp_feasible(at, w, lo, hi)
        if result.feasible:
            np.testing.assert_allclose(
                result.tensions_N, quadprog_tensions(at, w, lo, hi, t_ref), atol=1e-6
            )


def test_warm_start_survives_an_infeasible_call(planar) -> None:
    """The dual Newton answers the feasible poses, OSQP says which are not; neither's warm
    state spoils the next answer."""
    good, bad = np.array([0.0, 0.0]), np.array([0.95, 0.0])
    for pose, feasible in [(good, True), (bad, False), (good, True), (bad, False), (good, True)]:
        at = inverse_kinematics(planar.geometry, pose).structure_matrix
        result = planar.distributor.solve(at, planar.external_wrench(pose))
        assert result.feasible is feasible
        assert result.method == ("dual_newton" if feasible else "osqp")
        if not feasible:
            assert result.reason == "wrench not feasible within the box"


@given(seed=st.integers(0, 10_000))
def test_certificate_checks_match_their_numpy_definitions(seed: int) -> None:
    """The compiled margin and balance checks that certify an OSQP answer, against the
    one-line numpy forms of their definitions."""
    rng = np.random.default_rng(seed)
    n, dof = 8, 6
    t, lo = rng.uniform(0, 100, n), rng.uniform(0, 20, n)
    hi = lo + rng.uniform(50, 100, n)
    active = rng.random(n) < 0.8
    active[0] = True
    at, w = rng.normal(size=(dof, n)), rng.normal(scale=50, size=dof)
    expected = np.minimum(t - lo, hi - t)[active].min()
    assert box_margin(t, lo, hi, active) == pytest.approx(expected, abs=1e-12)
    t_nan = t.copy()
    t_nan[0] = np.nan
    assert np.isnan(box_margin(t_nan, lo, hi, active))
    residual = np.abs(at @ t + w).max() / max(1.0, np.abs(w).max())
    assert balance_error(at, t, w) == pytest.approx(residual, rel=1e-12)
