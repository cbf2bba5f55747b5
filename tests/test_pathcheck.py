"""The path check of a move: every tick pose of its ruckig plan, with the plan's inertial
wrench; a move whose faster plan leaves the margin only through that wrench (near the edge
of the workspace) runs gentler instead of being refused."""

from __future__ import annotations

import numpy as np
import pytest

from gateway.pathcheck import SLOWER_SCALES, PathRequest, PoseChecker
from gateway.profile.loader import load_profile
from gateway.robot import RobotModel
from gateway.trajectory import Limits, Planner, Sample, sample_times
from tests.conftest import PROFILES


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


def test_a_move_that_no_gentler_plan_fits_is_refused_with_the_pose_and_margin() -> None:
    """ipanema1: a pose on the way holds at rest with 4.98 N against the 5 N margin asked
    for; even a tenth of the inertial wrench tips it, so the refusal says so."""
    checker, planner, limits = _setup("ipanema1")
    start = [-1.3297, 0.0376, 0.5993, -0.0157, 0.0317, -0.0102]
    target = [0.5646, -0.8054, 0.7975, -0.0465, -0.043, -0.0342]
    verdict = checker.path(_request(start, target, limits), planner)
    assert not verdict.feasible and verdict.scale == SLOWER_SCALES[-1]
    text = verdict.refusal()
    assert "path leaves the wrench-feasible workspace" in text
    assert "below the required 5 N" in text and "inertial wrench at 10 %" in text
