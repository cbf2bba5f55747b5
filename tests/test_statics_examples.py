"""The seed's worked examples. A: planar 2-cable point mass, solved by hand (Cramer's rule).
B: the 4×4×3 m cuboid room, balance residual and box."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gateway.model.kinematics import inverse_kinematics
from gateway.model.tension import closed_form_distribution

G = 9.81


def hand_tensions(x: float, y: float) -> tuple[float, float]:
    """t1·u1 + t2·u2 = (0, m·g) for the 1 kg mass at (x, y), anchors (−1, 1) and (1, 1)."""
    u1 = np.array([-1.0 - x, 1.0 - y]) / math.hypot(-1.0 - x, 1.0 - y)
    u2 = np.array([1.0 - x, 1.0 - y]) / math.hypot(1.0 - x, 1.0 - y)
    det = u1[0] * u2[1] - u2[0] * u1[1]
    return (0.0 * u2[1] - u2[0] * G) / det, (u1[0] * G - 0.0 * u1[1]) / det


def test_example_a_symmetric(planar) -> None:
    # By symmetry t1 = t2 and 2·t·sin 45° = m g  →  t = 9.81/√2 = 6.9367 N.
    pose = np.array([0.0, 0.0])
    state = inverse_kinematics(planar.geometry, pose)
    result = planar.distributor.solve(state.structure_matrix, planar.external_wrench(pose))
    assert result.feasible
    np.testing.assert_allclose(result.tensions_N, [G / math.sqrt(2)] * 2, atol=1e-6)
    assert result.margin_N == pytest.approx(G / math.sqrt(2) - 5.0, abs=1e-6)


@pytest.mark.parametrize("x, y", [(0.3, 0.0), (-0.2, -0.3), (0.2, 0.6), (0.25, 0.3)])
def test_example_a_offset(planar, x: float, y: float) -> None:
    pose = np.array([x, y])
    state = inverse_kinematics(planar.geometry, pose)
    w = planar.external_wrench(pose)
    expected = hand_tensions(x, y)
    qp = planar.distributor.solve(state.structure_matrix, w)
    cf = closed_form_distribution(state.structure_matrix, w, planar.t_min_N, planar.t_max_N)
    assert qp.feasible and cf.feasible
    np.testing.assert_allclose(qp.tensions_N, expected, atol=1e-6)
    np.testing.assert_allclose(cf.tensions_N, expected, atol=1e-9)


def test_example_a_slack_is_detected(planar) -> None:
    # At (0.9, 0) the left cable would need t1 = 1.05 N, below the 5 N floor: outside the WFW.
    t1, _ = hand_tensions(0.9, 0.0)
    assert t1 == pytest.approx(1.053, abs=1e-3) and t1 < 5.0
    pose = np.array([0.9, 0.0])
    state = inverse_kinematics(planar.geometry, pose)
    w = planar.external_wrench(pose)
    qp = planar.distributor.solve(state.structure_matrix, w)
    cf = closed_form_distribution(state.structure_matrix, w, planar.t_min_N, planar.t_max_N)
    for result in (qp, cf):
        assert not result.feasible
        assert np.all(np.isnan(result.tensions_N))  # reported, never clipped to the floor
    assert not planar.pose_feasible(pose).feasible


@pytest.mark.parametrize(
    "pose",
    [
        [0.0, 0.0, 1.5, 0.0, 0.0, 0.0],
        [0.3, -0.2, 1.4, 0.0, 0.0, 0.0],
        [0.2, 0.2, 1.2, -0.02, 0.02, -0.01],
        [-0.3, 0.3, 1.6, 0.0, 0.0, 0.0],
    ],
)
def test_example_b_balance_and_box(room, pose: list[float]) -> None:
    """Balance to 1e-9 N and the 10–300 N box, without and with the 10 kg payload.

    The straight cuboid with a 0.3 × 0.2 m platform has a small wrench-feasible workspace at
    15 kg (about a tenth of the room at zero orientation), so the poses stay central.
    """
    q = np.array(pose)
    state = inverse_kinematics(room.geometry, q)
    for payload in (0.0, 10.0):
        w = room.external_wrench(q) + payload / room.mass_kg * room.external_wrench(q)
        result = room.distributor.solve(state.structure_matrix, w)
        assert result.feasible, (pose, payload, result.reason)
        residual = state.structure_matrix @ result.tensions_N + w
        assert np.max(np.abs(residual)) < 1e-9
        assert np.all(result.tensions_N >= 10.0 - 1e-9)
        assert np.all(result.tensions_N <= 300.0 + 1e-9)


def test_the_inertial_wrench_is_dalembert_with_scipy_rotations() -> None:
    """Oracle: scipy's XYZ rotation and ω = ȧ·x + ḃ·Rx(a)y + ċ·Rx(a)Ry(b)z written out; the
    wrench is −m·a at the COM (moment (R c) × (−m·a)) and −R I Rᵀ α about r."""
    from scipy.spatial.transform import Rotation

    from gateway.model.pose import MotionPattern
    from gateway.model.statics import inertial_wrench

    rng = np.random.default_rng(4)
    inertia = np.diag([0.25, 0.18, 0.3])
    com = np.array([0.01, -0.02, 0.03])
    for _ in range(20):
        pose = np.concatenate((rng.normal(size=3), rng.uniform(-0.5, 0.5, 3)))
        accel = rng.normal(size=6)
        a, b, _ = pose[3:]
        rot = Rotation.from_euler("XYZ", pose[3:]).as_matrix()
        rx = Rotation.from_euler("X", a).as_matrix()
        rxy = Rotation.from_euler("XY", [a, b]).as_matrix()
        e = np.column_stack((np.eye(3)[:, 0], rx @ np.eye(3)[:, 1], rxy @ np.eye(3)[:, 2]))
        force = -15.0 * accel[:3]
        moment = np.cross(rot @ com, force) - rot @ inertia @ rot.T @ (e @ accel[3:])
        got = inertial_wrench(MotionPattern.P3R3T, pose, accel, 15.0, com, inertia)
        np.testing.assert_allclose(got, np.concatenate((force, moment)), atol=1e-12)
    planar = inertial_wrench(
        MotionPattern.P1R2T, np.array([0.1, 0.2, 0.3]), np.array([1.0, 2.0, 3.0]), 2.0,
        np.zeros(2), np.array([[0.5]]),
    )  # fmt: skip
    np.testing.assert_allclose(planar, [-2.0, -4.0, -1.5])
