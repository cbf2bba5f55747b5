"""Cable–cable clearance: the segment distance against a one-dimensional search with the
exact point–segment distance, the robots' pairs, and every place that refuses a pose where
two cables touch (target, path, jog, profile check)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.optimize import minimize_scalar
from typer.testing import CliRunner

from gateway.model.clearance import CableClearance, segment_distance
from gateway.pathcheck import PathRequest, PoseChecker
from gateway.profile.loader import load_profile
from gateway.profile.sanity import physical_issues
from gateway.profile.schema import Robot
from gateway.robot import RobotModel
from gateway.trajectory import Limits, Planner, Sample, sample_times
from tests.conftest import PROFILES
from tools.cli import app

COGIRO = load_profile(PROFILES / "cogiro.yaml")
runner = CliRunner()


def point_to_segment(x: np.ndarray, p: np.ndarray, q: np.ndarray) -> float:
    d = q - p
    t = np.clip((x - p) @ d / (d @ d), 0.0, 1.0)
    return float(np.linalg.norm(x - p - t * d))


def oracle(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> float:
    """min over s of the exact distance from p1 + s·(q1 − p1) to the other segment: a
    convex function of s, minimised on a grid and then by a bounded scalar search."""

    def f(s: float) -> float:
        return point_to_segment(p1 + s * (q1 - p1), p2, q2)

    grid = np.linspace(0.0, 1.0, 201)
    k = int(np.argmin([f(s) for s in grid]))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, 200)]
    best = minimize_scalar(f, bounds=(lo, hi), method="bounded", options={"xatol": 1e-12})
    return min(float(best.fun), f(lo), f(hi))


@pytest.mark.parametrize("dim", [2, 3])
def test_segment_distance_is_the_least_distance_of_the_two_segments(dim: int) -> None:
    rng = np.random.default_rng(20 + dim)
    for _ in range(300):
        p1, q1, p2, q2 = rng.uniform(-1.0, 1.0, (4, dim))
        if rng.random() < 0.2:  # parallel pairs: the denominator vanishes
            q2 = p2 + (q1 - p1) * rng.uniform(-2.0, 2.0)
        assert segment_distance(p1, q1, p2, q2) == pytest.approx(oracle(p1, q1, p2, q2), abs=1e-8)


def test_crossing_segments_are_zero_apart_and_skew_ones_their_offset() -> None:
    a = np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    b = np.array([[0.0, -1.0, 0.0], [0.0, 1.0, 0.0]])
    assert segment_distance(a[0], a[1], b[0], b[1]) == pytest.approx(0.0, abs=1e-15)
    lifted = b + np.array([0.0, 0.0, 0.02])  # one passes 20 mm over the other
    assert segment_distance(a[0], a[1], lifted[0], lifted[1]) == pytest.approx(0.02, abs=1e-15)


def reassigned(robot: Robot, corners: dict[int, int]) -> Robot:
    """``robot`` with cable i on the platform anchor cable ``corners[i]`` has in it."""
    cables = list(robot.cables)
    for i, j in corners.items():
        anchor = robot.cables[j].platform_anchor_m
        cables[i] = cables[i].model_copy(update={"platform_anchor_m": anchor})
    return robot.model_copy(update={"cables": cables})


OLD_COGIRO = reassigned(COGIRO, {i: (i - 2) % 8 for i in range(8)})
"""The assignment shipped before: c1 and c8, c3 and c6 cross in one plane."""


def test_the_former_cogiro_crossing_touches_at_home_and_the_shipped_one_clears() -> None:
    every = np.ones(8, dtype=bool)
    old = CableClearance(RobotModel.from_profile(OLD_COGIRO))
    model = RobotModel.from_profile(COGIRO)
    i, j, distance, needed = old.tightest(model.home_pose, every)
    assert (old.names[i], old.names[j]) == ("c1", "c8") and distance < 1e-4
    assert needed == pytest.approx(0.008 + 0.01)  # two 8 mm cables' radii + 10 mm
    why = old.why_not(model.home_pose, every)
    assert why is not None and "cables c1 and c8 would pass 0.1 mm apart" in why, why
    assert "workspace.cable_clearance_m 10 mm" in why
    new = CableClearance(model)
    assert new.why_not(model.home_pose, every) is None
    assert new.tightest(model.home_pose, every)[2] > 0.09
    dropped = old.why_not(model.home_pose, np.arange(8) != 0)  # c1 broke: c3 and c6 remain
    assert dropped is not None and dropped.startswith("cables c3 and c6 would pass 0.5 mm")
    issues = physical_issues(RobotModel.from_profile(OLD_COGIRO))
    (touching,) = [x for x in issues if x.path == "workspace.home_pose"]
    assert touching.severity == "error" and "c1 and c8" in touching.rule


@pytest.mark.parametrize("name", ["skycam-4.yaml", "planar-2.yaml"])
def test_cables_that_meet_at_a_point_mass_are_not_judged(name: str) -> None:
    clearance = CableClearance(RobotModel.from_profile(load_profile(PROFILES / name)))
    assert not clearance.judged.any()


def test_a_target_and_a_path_where_two_cables_touch_are_refused_naming_them() -> None:
    """CoGiRo's c7 and c8 pass 7.6 mm apart at 0.32 rad of roll about home, inside the
    angle bounds and wrench-feasible: that target is refused; at 0.46 rad they are 42 mm
    apart again — on the other side of each other — and the path there is refused at its
    first touching pose."""
    model = RobotModel.from_profile(COGIRO)
    checker = PoseChecker(model)
    every = np.ones(8, dtype=bool)
    target = model.home_pose.copy()
    target[3] = 0.32
    assert checker.why_not(checker(target, every)) is None  # wrench-feasible
    why = checker.why_not_target(target, every)
    assert why is not None and why.startswith("cables c7 and c8 would pass 7.6 mm"), why
    assert "closer than 18.0 mm" in why
    target[3] = 0.46
    assert checker.why_not_target(target, every) is None
    start = Sample(model.home_pose.copy(), np.zeros(6), np.zeros(6))
    limits = Limits.for_pose(model.pattern, COGIRO.control.move_limits)
    verdict = checker.path(PathRequest(start, target, limits, 0.005, every), Planner(6))
    assert not verdict.feasible and verdict.wrench is None
    assert verdict.pose is not None and 0.28 < verdict.pose[3] < 0.32
    assert 0.0 < verdict.time_s < verdict.duration_s
    assert verdict.why.startswith("cables c7 and c8")
    assert "path leaves the accepted workspace" in verdict.refusal()


def test_profile_check_prints_the_cables_nearest_to_touching_at_home() -> None:
    out = runner.invoke(app, ["profile", "check", str(PROFILES / "cogiro.yaml"), "--json"])
    assert out.exit_code == 0, out.output
    said = json.loads(out.output)["summary"]["home_clearance"]
    assert said == {"cables": ["c3", "c4"], "distance_mm": 91.4, "needed_mm": 18.0}
    text = runner.invoke(app, ["profile", "check", str(PROFILES / "skycam-4.yaml")]).output
    assert "cable clearance: not judged (the cables meet at the platform point)" in text


def test_run_refuses_a_profile_whose_cables_touch_at_home(tmp_path) -> None:
    """`run` with the former CoGiRo (c1 and c8 crossing at home) exits 1 before anything
    starts, with the error `profile check` reports on workspace.home_pose."""
    import yaml

    bad = tmp_path / "cogiro-crossed.yaml"
    bad.write_text(yaml.safe_dump(OLD_COGIRO.model_dump(mode="json", exclude_unset=True)))
    result = runner.invoke(app, ["run", "--profile", str(bad), "--no-rate-check"])
    assert result.exit_code == 1, result.output
    assert "1 error(s)" in result.stderr and "workspace.home_pose" in result.stderr
    assert "cables c1 and c8 would pass" in result.stderr


def test_a_path_checks_clearance_between_its_tick_poses_where_cables_move_far() -> None:
    """Between two samples Δt apart a cable point moves at most s·Δt (s = ‖v‖ + Σ|ė|·max|b|
    at the limits): CoGiRo (|b| = 0.87 m) at its 0.5 m/s and 0.5 rad/s limits, s = 2.17
    m/s, moves 10.8 mm in a 200 Hz tick, over half its 10 mm clearance, so each tick gets 3
    clearance samples; room (|b| = 0.21 m, 5.9 mm a tick) gets 2, and point masses 1. At
    2.5 Hz the roll path to 0.46 rad steps over the whole stretch where c7 and c8 touch
    (0.29–0.39 rad, 0.89–1.09 s into the plan) between its tick poses at 0.8 and 1.2 s;
    the sweep finds it."""
    model = RobotModel.from_profile(COGIRO)
    checker = PoseChecker(model)
    limits = Limits.for_pose(model.pattern, COGIRO.control.move_limits)
    reach = np.linalg.norm(model.geometry.platform_anchors_m, axis=1).max()
    speed = np.sqrt(3) * 0.5 + 3 * 0.5 * reach
    assert speed == pytest.approx(2.165, abs=1e-3)
    assert checker.sweep(limits, 0.005) == 3 == int(np.ceil(speed * 0.005 / 0.005))
    room = load_profile(PROFILES / "room-4x4x3.yaml")
    room_model = RobotModel.from_profile(room)
    room_limits = Limits.for_pose(room_model.pattern, room.control.move_limits)
    assert PoseChecker(room_model).sweep(room_limits, 0.005) == 2
    skycam = RobotModel.from_profile(load_profile(PROFILES / "skycam-4.yaml"))
    sky_limits = Limits.for_pose(skycam.pattern, skycam.profile.control.move_limits)
    assert PoseChecker(skycam).sweep(sky_limits, 0.005) == 1  # no pair judged
    every = np.ones(8, dtype=bool)
    target = model.home_pose.copy()
    target[3] = 0.46
    start = Sample(model.home_pose.copy(), np.zeros(6), np.zeros(6))
    coarse = PathRequest(start, target, limits, 0.4, every)
    plan = Planner(6).to_position(start, target, limits, 0.0)
    ticks = [plan.at(t).position for t in sample_times(plan, 0.4)]
    assert all(checker.clearance.why_not(pose, every) is None for pose in ticks)
    verdict = checker.path(coarse, Planner(6))
    assert not verdict.feasible and verdict.why.startswith("cables c7 and c8"), verdict
    assert 0.28 < verdict.pose[3] < 0.4 and 0.8 < verdict.time_s < 1.2
