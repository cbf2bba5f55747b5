"""Identification from rest measurements (gateway.model.identify), against synthetic robots
whose truth is known: anchors, offsets and poses recovered; the rigid gauge fixed; the
analytic Jacobian equal to finite differences; unidentifiable designs refused by name."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from gateway.model.identify import (
    Fit,
    RestSample,
    UnidentifiableError,
    _complement,
    _Layout,
    _Problem,
    design_condition,
    gauge_basis,
    identify,
    identify_loadcells,
)
from gateway.model.kinematics import Geometry, inverse_kinematics
from gateway.pathcheck import PoseChecker
from gateway.procedures.home import excursions
from gateway.procedures.poses import Legs, Moves, PoseRequest, leg_clear, plan_poses
from gateway.profile.loader import load_profile
from gateway.robot import RobotModel


def model_of(name: str) -> RobotModel:
    return RobotModel.from_profile(load_profile(f"profiles/{name}.yaml"))


def perturbed(model: RobotModel, rng: np.random.Generator, error_m: float = 3e-3) -> Geometry:
    g = model.geometry
    return Geometry(
        g.pattern,
        g.base_anchors_m + rng.uniform(-error_m, error_m, g.base_anchors_m.shape),
        g.platform_anchors_m,
    )


def measure(
    true: Geometry,
    model: RobotModel,
    poses: list[np.ndarray],
    offsets: np.ndarray,
    rng: np.random.Generator,
    noise_m: float = 0.0,
) -> list[RestSample]:
    """What the drum encoders read at rest: ρθ = l/(1 + t/EA) − c (+ noise)."""
    ea, n = model.axial_stiffness_N, model.n_cables
    out = []
    for q in poses:
        t = rng.uniform(100.0, 400.0, n)
        lengths = inverse_kinematics(true, q).lengths_m
        drum = lengths / (1.0 + t / ea) - offsets + rng.normal(0.0, noise_m, n)
        out.append(RestSample(drum, t, q + rng.normal(0.0, 2e-3, q.size)))
    return out


def workspace_poses(model: RobotModel, count: int, seed: int) -> list[np.ndarray]:
    checker = PoseChecker(model)
    request = PoseRequest(model.home_pose, count, 0.05, seed)
    plan = plan_poses(checker, request)
    assert plan.refused == ""
    return list(plan.poses)


def gauge_free(error: np.ndarray, nominal: np.ndarray) -> np.ndarray:
    basis = gauge_basis(nominal)
    e = error.ravel()
    return e - basis @ (basis.T @ e)


@pytest.mark.parametrize("name", ["ipanema1", "cogiro"])
def test_calibration_recovers_the_anchors_up_to_the_rigid_gauge(name: str) -> None:
    model = model_of(name)
    rng = np.random.default_rng(7)
    true = perturbed(model, rng)
    offsets = rng.uniform(-2.0, 2.0, model.n_cables)
    samples = measure(true, model, workspace_poses(model, 24, 3), offsets, rng)
    fit = identify(
        model.geometry,
        samples,
        model.axial_stiffness_N,
        model.cable_names,
        model.pattern.pose_names,
        base=True,
    )
    nominal = model.geometry.base_anchors_m
    error = fit.geometry.base_anchors_m - true.base_anchors_m
    assert np.sqrt(np.mean(gauge_free(error, nominal) ** 2)) < 1e-6
    # the correction has no rigid part: the calibrated frame fits the profile's best
    basis = gauge_basis(nominal)
    assert np.abs(basis.T @ (fit.geometry.base_anchors_m - nominal).ravel()).max() < 1e-9
    assert fit.residual_rms_m < 1e-8
    assert np.sqrt(np.mean(fit.residual_before_m**2)) > 1e-4


def test_noise_gives_standard_deviations_that_cover_the_error() -> None:
    model = model_of("ipanema1")
    rng = np.random.default_rng(11)
    true = perturbed(model, rng)
    offsets = rng.uniform(-2.0, 2.0, model.n_cables)
    samples = measure(true, model, workspace_poses(model, 30, 5), offsets, rng, noise_m=5e-6)
    fit = identify(
        model.geometry,
        samples,
        model.axial_stiffness_N,
        model.cable_names,
        model.pattern.pose_names,
        base=True,
    )
    error = gauge_free(
        fit.geometry.base_anchors_m - true.base_anchors_m, model.geometry.base_anchors_m
    )
    std = np.array([fit.std[f"{c}.base_anchor.{a}"] for c in model.cable_names for a in "xyz"])
    assert np.sqrt(np.mean(error**2)) < 5e-4
    assert np.mean(np.abs(error) < 4 * std) > 0.95
    assert 1e-6 < fit.residual_rms_m < 1e-5
    assert np.isfinite(fit.condition) and fit.condition > 1


def home_fit(
    model: RobotModel, start: np.ndarray, design: np.ndarray, rng: np.random.Generator
) -> tuple[Fit, np.ndarray]:
    """Homing's fit of ``design`` (K, dof) excursions from ``start`` on drum lengths with
    random offsets (±2 m), each pose taken to be the home pose + its excursion; the fit
    and the true offsets (N,)."""
    offsets = rng.uniform(-2.0, 2.0, model.n_cables)
    samples = measure(model.geometry, model, [start + d for d in design], offsets, rng)
    guessed = [
        RestSample(s.drum_length_m, s.tension_N, model.home_pose + d)
        for s, d in zip(samples, design, strict=True)
    ]
    fit = identify(
        model.geometry,
        guessed,
        model.axial_stiffness_N,
        model.cable_names,
        model.pattern.pose_names,
        base=False,
    )
    return fit, offsets


def test_homing_finds_pose_and_offsets_from_excursions() -> None:
    model = model_of("ipanema1")
    start = model.home_pose + np.array([0.08, -0.06, 0.05, 0.03, -0.04, 0.02])
    design = excursions(model, model.profile.commissioning)
    fit, offsets = home_fit(model, start, design, np.random.default_rng(2))
    assert np.abs(fit.poses[-1] - start).max() < 1e-9
    assert np.abs(fit.offsets_m - offsets).max() < 1e-9


def test_homing_on_a_symmetric_geometry_adds_the_box_corners() -> None:
    """SkyCam's four masts at one height, the camera under their centre: the ± pairs along
    the axes leave the offsets and a pose shift traded off at any excursion (the design is
    refused, naming an offset), the tetrahedron of box corners after them fixes both."""
    model = model_of("skycam-4")
    c = model.profile.commissioning.model_copy(update={"excursion_m": 3.0})
    axes, corners = excursions(model, c), excursions(model, c, corners=True)
    assert len(axes) == 8 and len(corners) == 12
    assert {tuple(np.sign(d)) for d in corners[7:11]} == {
        (1, 1, 1),
        (1, -1, -1),
        (-1, 1, -1),
        (-1, -1, 1),
    }
    tension = np.full(model.n_cables, 100.0)

    def condition(design: np.ndarray) -> float:
        return design_condition(
            model.geometry,
            model.home_pose + design,
            model.axial_stiffness_N,
            tension,
            model.cable_names,
            model.pattern.pose_names,
            base=False,
        )

    with pytest.raises(UnidentifiableError, match=r"\.offset is not identifiable"):
        condition(axes)
    assert condition(corners) < 1e4
    start = model.home_pose + np.array([0.07, -0.05, 0.04])
    fit, offsets = home_fit(model, start, corners, np.random.default_rng(5))
    assert np.abs(fit.poses[-1] - start).max() < 1e-6
    assert np.abs(fit.offsets_m - offsets).max() < 1e-6


def test_analytic_jacobian_equals_finite_differences() -> None:
    model = model_of("ipanema1")
    rng = np.random.default_rng(4)
    g = model.geometry
    n, dim = g.base_anchors_m.shape
    poses = [model.home_pose + rng.uniform(-0.2, 0.2, 6) for _ in range(3)]
    samples = [RestSample(rng.uniform(1, 2, n), rng.uniform(100, 300, n), q) for q in poses]
    lay = _Layout(
        n,
        dim,
        6,
        3,
        _complement(gauge_basis(g.base_anchors_m)),
        _complement(gauge_basis(g.platform_anchors_m)),
    )
    problem = _Problem(g, samples, model.axial_stiffness_N, lay)
    p = rng.normal(0.0, 1e-3, lay.size)
    for k, q in enumerate(poses):
        p[lay.pose(k)] = q
    analytic = problem.jacobian(p)
    numeric = np.empty_like(analytic)
    h = 1e-7
    for j in range(lay.size):
        step = np.zeros(lay.size)
        step[j] = h
        numeric[:, j] = (problem.residuals(p + step) - problem.residuals(p - step)) / (2 * h)
    assert np.abs(analytic - numeric).max() < 1e-6


def test_too_few_poses_are_refused_with_the_count_needed() -> None:
    model = model_of("ipanema1")
    poses = workspace_poses(model, 5, 1)
    with pytest.raises(UnidentifiableError, match=r"need at least 13 poses"):
        design_condition(
            model.geometry,
            np.array(poses),
            model.axial_stiffness_N,
            model.t_min_N,
            model.cable_names,
            model.pattern.pose_names,
        )


def test_coplanar_point_mass_anchors_are_unidentifiable_by_name() -> None:
    """skycam-4: four anchors in one plane, one point: lengths leave anchor directions
    beyond the rigid gauge unseen."""
    model = model_of("skycam-4")
    poses = workspace_poses(model, 24, 1)
    with pytest.raises(UnidentifiableError, match=r"\.base_anchor\.[xyz] is not identifiable"):
        design_condition(
            model.geometry,
            np.array(poses),
            model.axial_stiffness_N,
            model.t_min_N,
            model.cable_names,
            model.pattern.pose_names,
        )


def test_load_cells_offset_and_gain_from_equilibrium() -> None:
    model = model_of("ipanema1")
    rng = np.random.default_rng(9)
    offset = rng.uniform(-15.0, 15.0, model.n_cables)
    gain = rng.uniform(0.97, 1.03, model.n_cables)
    structure, wrench, measured = [], [], []
    for q in workspace_poses(model, 8, 2):
        at = inverse_kinematics(model.geometry, q).structure_matrix
        w = model.external_wrench(q)
        t = model.distributor.solve(at, w).tensions_N
        structure.append(at)
        wrench.append(w)
        measured.append(gain * t + offset)
    fit = identify_loadcells(structure, wrench, measured, gains=True)
    assert np.abs(fit.offset_N - offset).max() < 1e-6
    assert np.abs(fit.gain - gain).max() < 1e-9
    assert fit.residual_rms_N < 1e-6 < fit.residual_before_N
    with pytest.raises(UnidentifiableError, match="need at least 3 poses"):
        identify_loadcells(structure[:2], wrench[:2], measured[:2], gains=True)
    cells = [(m - offset) / gain + offset for m in measured]  # the same cells at gain 1
    alone = identify_loadcells(structure, wrench, cells)
    assert np.abs(alone.offset_N - offset).max() < 1e-6
    assert np.all(alone.gain == 1.0) and np.all(alone.gain_std == 0.0)
    with pytest.raises(UnidentifiableError, match="need at least 2 poses"):
        identify_loadcells(structure[:1], wrench[:1], cells[:1])


def test_the_route_stays_inside_the_wfw_and_returns_to_the_start() -> None:
    model = model_of("cogiro")
    checker = PoseChecker(model)
    start = model.home_pose
    plan = plan_poses(checker, PoseRequest(start, 12, 0.05, 4))
    everyone = np.ones(model.n_cables, dtype=bool)
    route = [start, *plan.poses]
    assert np.array_equal(plan.poses[-1], start)
    assert all(leg_clear(checker, a, b, everyone) for a, b in itertools.pairwise(route))


def test_a_leg_is_checked_as_the_move_the_procedure_makes() -> None:
    """CoGiRo between two accepted rest poses turned up to 0.12 rad: every pose of the
    straight leg holds at rest with the whole margin, yet the commissioning move between
    them (0.25 m/s, 0.5 m/s², 0.5 rad/s²: the move limits × speed_fraction) needs an
    inertial wrench its cables cannot balance with 75 % of the margin — such a leg came to
    0.6 N of the box in a calibration (a false WFW warning). Given the moves, the leg is
    refused; at a tenth of those accelerations it is clear (the inertial wrench, not the
    poses)."""
    from gateway.trajectory import Limits

    model = model_of("cogiro")
    checker = PoseChecker(model)
    every = np.ones(model.n_cables, dtype=bool)
    a = np.array([2.18, -2.322, 0.946, 0.11, 0.115, -0.059])
    b = np.array([2.283, -2.707, 0.861, 0.053, -0.036, 0.08])
    moves = Limits.for_pose(model.pattern, model.profile.control.move_limits).scaled(
        model.profile.commissioning.speed_fraction
    )
    assert moves.acceleration.tolist() == [0.5] * 6
    assert leg_clear(checker, a, b, every)
    assert Legs(checker, every, None).clear(a, b)
    assert not Legs(checker, every, Moves(moves, 0.005)).clear(a, b)
    assert Legs(checker, every, Moves(moves.gentler(0.1), 0.005)).clear(a, b)
