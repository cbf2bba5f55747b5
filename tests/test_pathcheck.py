"""The path check of a move: every tick pose of its ruckig plan, with the plan's inertial
wrench; a move whose faster plan leaves the margin only through that wrench (near the edge
of the workspace) runs gentler instead of being refused."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gateway.pathcheck import (
    PATH_MARGIN_SHARE,
    SLOWER_SCALES,
    PathRequest,
    PathVerdict,
    PoseChecker,
)
from gateway.profile.loader import load_profile
from gateway.robot import RobotModel
from gateway.trajectory import Limits, Planner, Sample, sample_times
from tests.conftest import PROFILES, held_mode_oracle_hz


def _setup(profile: str) -> tuple[PoseChecker, Planner, Limits]:
    robot = load_profile(PROFILES / f"{profile}.yaml")
    model = RobotModel.from_profile(robot)
    limits = Limits.for_pose(model.pattern, robot.control.move_limits)
    return PoseChecker(model), Planner(model.pattern.dof), limits


def _request(start: list[float], target: list[float], limits: Limits) -> PathRequest:
    rest = np.zeros(len(start))
    active = np.ones(8, dtype=bool)
    return PathRequest(
        Sample(np.array(start), rest, rest), np.array(target), limits, 1 / 200, active
    )


# two room targets (both accepted at rest) from a user's tour: the move between them was
# refused at t = 0.065 s, 0.1 N short of the 2.9 N margin, for the platform's m·a alone
ROOM_START = [0.0801, -0.4898, 1.9842, -0.0112, -0.0086, -0.023]
ROOM_TARGET = [0.3471, -0.2236, 1.1946, -0.0049, -0.0047, 0.0451]


def test_a_move_whose_inertial_wrench_does_not_fit_runs_gentler() -> None:
    checker, planner, limits = _setup("room-4x4x3")
    request = _request(ROOM_START, ROOM_TARGET, limits)
    verdict = checker.path(request, planner)
    assert verdict.feasible and verdict.scale == 0.5
    gentle = limits.gentler(0.5)
    assert verdict.limits is not None
    np.testing.assert_allclose(verdict.limits.acceleration, 0.5 * limits.acceleration)
    np.testing.assert_allclose(verdict.limits.velocity, np.sqrt(0.5) * limits.velocity)
    # the oracle: sample both plans again; the fast one has a pose that fails only with its
    # acceleration, every pose of the gentle one holds with its own
    fast = planner.to_position(request.start, request.target, limits, 0.0)
    failing = [
        s
        for s in (fast.at(t) for t in sample_times(fast, request.period_s))
        if checker.why_not(checker(s.position, request.active, s.acceleration)) is not None
    ]
    assert failing
    for s in failing:
        assert checker.why_not(checker(s.position, request.active)) is None  # holds at rest
    slow = planner.to_position(request.start, request.target, gentle, 0.0)
    times = sample_times(slow, request.period_s)
    for t in times:
        s = slow.at(t)
        assert checker.why_not(checker(s.position, request.active, s.acceleration)) is None
    assert verdict.duration_s == pytest.approx(slow.duration_s)
    assert slow.duration_s > fast.duration_s


def test_a_move_that_fits_at_the_profile_limits_keeps_them() -> None:
    checker, planner, limits = _setup("room-4x4x3")
    verdict = checker.path(_request(ROOM_START, [0.0, -0.4, 1.8, 0.0, 0.0, 0.0], limits), planner)
    assert verdict.feasible and verdict.scale == 1.0 and verdict.limits is not None
    np.testing.assert_array_equal(verdict.limits.acceleration, limits.acceleration)


def test_a_path_keeps_three_quarters_of_the_margin_a_target_keeps() -> None:
    """ipanema1: a pose on the way holds at rest with 4.98 N against the 5 N margin: the
    move runs at its gentlest plan (a tenth of the inertial wrench), every pose of which
    keeps 3.75 N with its acceleration, some less than the 5 N a target keeps."""
    checker, planner, limits = _setup("ipanema1")
    start = [-1.3297, 0.0376, 0.5993, -0.0157, 0.0317, -0.0102]
    target = [0.5646, -0.8054, 0.7975, -0.0465, -0.043, -0.0342]
    request = _request(start, target, limits)
    verdict = checker.path(request, planner)
    assert verdict.feasible and verdict.scale == SLOWER_SCALES[-1]
    assert PATH_MARGIN_SHARE == 0.75 and checker.required_margin_N == 5.0
    assert verdict.limits is not None  # the plan that runs: the gentlest
    plan = planner.to_position(request.start, request.target, verdict.limits, 0.0)
    samples = [plan.at(t) for t in sample_times(plan, request.period_s)]
    results = [checker(s.position, request.active, s.acceleration) for s in samples]
    margins = np.array([r.margin_N for r in results])
    assert margins.min() >= 3.75 and (margins < 5.0).any()
    low = results[int(np.argmin(margins))]
    assert "below the required 5 N" in checker.why_not(low)
    assert checker.why_not(low, PATH_MARGIN_SHARE) is None


SKYCAM_LOW = [12.3094, -0.0986, 4.1827]
"""A SkyCam target 4 m above the pitch accepted with 5.016 N of its 5 N margin."""


def _skycam(target: list[float]) -> PathVerdict:
    checker, planner, limits = _setup("skycam-4")
    rest = np.zeros(3)
    request = PathRequest(
        Sample(np.array(SKYCAM_LOW), rest, rest),
        np.array(target),
        limits,
        1 / 200,
        np.ones(4, dtype=bool),
    )
    return checker.path(request, planner)


def test_a_target_on_the_margin_contour_can_be_left() -> None:
    """Every move from SKYCAM_LOW was refused 15 ms in (4.99 N, at rest too): the robot
    held where no move could leave. With the path's hysteresis it goes at full speed."""
    verdict = _skycam([13.2333, -7.6072, 24.6217])
    assert verdict.feasible and verdict.scale == 1.0


def test_a_path_through_less_margin_than_the_hysteresis_is_refused_with_the_pose() -> None:
    """SkyCam from SKYCAM_LOW to a high corner: 7.5 s in, over the pitch at 7.8 m, the
    margin is 3.7 N at rest already (no slower plan helps): refused, saying where and
    against what."""
    verdict = _skycam([-7.2349, -24.1584, 33.9065])
    assert not verdict.feasible and verdict.scale == 1.0
    text = verdict.refusal()
    assert "path leaves the accepted workspace at t = 7.5" in text
    assert "below the required 3.75 N (75 % of control.wfw_margin_warn_N)" in text


def test_a_refused_target_says_what_the_wrench_set_holds() -> None:
    """room-4x4x3 holds its 5 kg platform at [0.5, −0.4, 1.4] (kin td: feasible) but not
    with the 10 kg the profile's workspace.payload_kg adds (147.15 N = 15 kg · g): the
    reason says so, for a user who asked for the platform alone."""
    checker, _, _ = _setup("room-4x4x3")
    pose = np.array([0.5, -0.4, 1.4, 0.0, 0.0, 0.05])
    why = checker.why_not(checker(pose, np.ones(8, dtype=bool)))
    assert why is not None
    assert "[0.0, 0.0, -147.15, 0.0, 0.0, 0.0]" in why
    assert why.endswith(
        "(the wrench set: the 5 kg platform, up to 10 kg more (workspace.payload_kg))"
    )


def test_a_target_its_lengths_barely_hold_is_refused_with_its_slowest_mode() -> None:
    """CoGiRo high at the edge of its workspace and turned 0.13 rad: wrench-feasible with
    margin, yet near a singularity of its cable Jacobian — its slowest held mode is
    0.85 Hz (home 7.84 Hz; on the cable assignment before, moved to such a pose at 0.53
    Hz of its 4.77, it swayed into a snag, +82 N). The target is refused naming the mode
    and the limit; 1.17 Hz is accepted. Oracle: the modes of JᵀKJ·v = ω²·M·v from a
    finite-difference Jacobian of the lengths."""
    from gateway.model.heldmode import mass_whitening, slowest_mode_hz

    model = RobotModel.from_profile(load_profile(PROFILES / "cogiro.yaml"))
    checker = PoseChecker(model)
    every = np.ones(model.n_cables, dtype=bool)
    swaying = np.array([4.5745, -1.4403, 3.7312, -0.1211, 0.1301, 0.1381])
    holding = np.array([3.7905, -1.4953, 3.9034, 0.0015, 0.1508, 0.1521])
    assert checker.why_not(checker(swaying, every)) is None  # wrench-feasible
    why = checker.why_not_target(swaying, every)
    assert why is not None and "slowest mode at 0.85 Hz, below 1.11 Hz" in why, why
    assert "workspace.min_held_stiffness 0.02 of the home pose's 7.84 Hz" in why
    assert checker.why_not_target(holding, every) is None
    assert slowest_mode_hz(model, swaying, every, mass_whitening(model)) == pytest.approx(
        held_mode_oracle_hz(model, swaying), rel=1e-5
    )


def test_the_compiled_jacobi_finds_the_smallest_eigenvalue_as_lapack_does() -> None:
    """Seeded symmetric matrices of 2–6 rows, eigenvalues over 9 decades (a held platform's
    ω² from near-singular to stiff): cyclic Jacobi (heldmode.smallest_eigenvalue, what the
    tick uses) agrees with LAPACK's eigvalsh to 1e-13 of the largest eigenvalue."""
    from gateway.model.heldmode import smallest_eigenvalue

    rng = np.random.default_rng(3)
    for _ in range(300):
        n = int(rng.integers(2, 7))
        basis, _ = np.linalg.qr(rng.normal(size=(n, n)))
        values = 10.0 ** rng.uniform(-2.0, 7.0, n)
        h = (basis * values) @ basis.T
        h = 0.5 * (h + h.T)
        assert abs(smallest_eigenvalue(h) - np.linalg.eigvalsh(h)[0]) < 1e-13 * values.max()


# where room's yaw jog at 0.5 rad/s stopped, a tick's travel past the margin's contour
# (at 0.098 rad): 1.3 N of margin where a path keeps 2.2 N
ROOM_PAST_EDGE = [0.0, 0.0, 1.5, 0.0, 0.0, 0.0999]


def test_a_path_may_leave_from_below_the_margin_but_not_go_further_below() -> None:
    """From ROOM_PAST_EDGE every move was refused at t = 0 (the start itself below the
    margin): the robot held where nothing could move it. A move back home, whose margin
    rises from the start's, is accepted; one further out (yaw 0.12 rad) goes on from the
    start and is refused where its margin falls under the start's less LEAVING_SLACK of
    the required (0.29 N)."""
    checker, planner, limits = _setup("room-4x4x3")
    every = np.ones(8, dtype=bool)
    start = checker(np.array(ROOM_PAST_EDGE), every, None)
    required = PATH_MARGIN_SHARE * checker.required_margin_N
    assert start.feasible and start.margin_N < required  # the start is below the margin
    # as a target it is refused with its margin cut (not rounded up) to 0.01 N
    kept = math.floor(start.margin_N * 100) / 100
    said = f"tension margin {kept:.2f} N, below the required {checker.required_margin_N:g} N"
    assert said in (checker.why_not_target(np.array(ROOM_PAST_EDGE), every) or "")
    home = checker.path(_request(ROOM_PAST_EDGE, [0, 0, 1.5, 0, 0, 0], limits), planner)
    assert home.feasible, home.why
    out = checker.path(_request(ROOM_PAST_EDGE, [0, 0, 1.5, 0, 0, 0.12], limits), planner)
    assert not out.feasible and out.time_s > 0.0 and "tension margin" in out.why
    assert out.pose[5] > ROOM_PAST_EDGE[5]


def test_a_jog_from_a_rest_past_the_contour_goes_back_in_but_not_further_out() -> None:
    """A jog guard's stop that ran past the contour (IPAnema's yaw jog in real time after a
    stall) leaves the platform at a rest refused as a target, as room's ROOM_PAST_EDGE is.
    From there a jog whose rest pose falls no further short of the margin (yaw back
    towards home) goes on; one that falls further short (yaw further out) stops, naming
    the shortfall where it began."""
    checker, _, _ = _setup("room-4x4x3")
    every = np.ones(8, dtype=bool)
    here = np.array(ROOM_PAST_EDGE)
    start = checker.standing(here, every)
    assert start.why is not None and start.why == checker.why_not_target(here, every)
    margin = checker(here, every, None).margin_N
    assert start.margin_short_N == pytest.approx(checker.required_margin_N - margin)
    assert not start.touching and start.mode_short_hz == 0.0
    back, out = here.copy(), here.copy()
    back[5] -= 0.005
    out[5] += 0.005
    assert checker(back, every, None).margin_N > margin > checker(out, every, None).margin_N
    assert checker.standing(back, every).no_worse_than(start) is None
    why = checker.standing(out, every).no_worse_than(start)
    short = checker.required_margin_N - margin
    assert why is not None and f"more than the {short:.1f} N short where it began" in why, why
    assert start.no_worse_than(start) is None  # standing still is no worse
    home = checker.standing(np.array([0, 0, 1.5, 0, 0, 0.0]), every)
    assert home.why is None and home.margin_short_N == 0.0 and home.no_worse_than(start) is None
