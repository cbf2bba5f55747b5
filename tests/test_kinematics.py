"""IK, structure matrix and FK against independent oracles (scipy rotations, finite
differences, hand-computed distances)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from gateway.model.forward import forward_kinematics
from gateway.model.kinematics import Geometry, inverse_kinematics, length_jacobian
from gateway.model.pose import (
    MotionPattern,
    euler_rate_matrix,
    pose_angle_error_rad,
    rotation_angle_rad,
    rotation_xyz,
)
from gateway.model.statics import gravity_wrench_at, pose_statics
from tests.conftest import model_of

angles = st.floats(-1.2, 1.2)


@given(angles, angles, angles)
def test_rotation_is_intrinsic_xyz_as_scipy(a: float, b: float, c: float) -> None:
    expected = Rotation.from_euler("XYZ", [a, b, c]).as_matrix()
    np.testing.assert_allclose(rotation_xyz(a, b, c), expected, atol=1e-14)


@given(angles, angles, angles, angles, angles, angles)
def test_the_angle_between_two_orientations_is_scipys_rotation_magnitude(
    a: float, b: float, c: float, a2: float, b2: float, c2: float
) -> None:
    """The rotation between two 6-DoF poses' orientations is the magnitude of R₂ᵀR₁
    (scipy, an independent quaternion route), not the largest Euler angle's difference."""
    pose, reference = np.array([0, 0, 0, a, b, c]), np.array([1, 2, 3, a2, b2, c2])
    oracle = (
        Rotation.from_euler("XYZ", [a2, b2, c2]).inv() * Rotation.from_euler("XYZ", [a, b, c])
    ).magnitude()
    got = pose_angle_error_rad(MotionPattern.P3R3T, pose, reference)
    assert got == pytest.approx(oracle, abs=1e-9)


def test_the_angle_of_a_small_rotation_keeps_its_digits() -> None:
    """1 µrad about a tilted axis reads as 1 µrad to 1e-8 of it (the trace's arccos is
    ~1e-4 off there, all of it at 10 nrad); planar poses differ by their angle, point
    masses by none."""
    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    rotation = Rotation.from_rotvec(1e-6 * axis).as_matrix()
    assert rotation_angle_rad(rotation) == pytest.approx(1e-6, rel=1e-8)
    planar = MotionPattern.P1R2T
    assert pose_angle_error_rad(planar, np.array([0, 0, 0.3]), np.array([1, 1, -0.2])) == (
        pytest.approx(0.5, abs=1e-12)
    )
    assert pose_angle_error_rad(MotionPattern.P3T, np.zeros(3), np.ones(3)) == 0.0


def test_room_home_lengths_by_hand(room) -> None:
    # c1: base (-2, -2, 3), platform corner (-0.15, -0.1, 0.1) at home (0, 0, 1.5).
    state = inverse_kinematics(room.geometry, room.home_pose)
    assert state.lengths_m[0] == pytest.approx(math.sqrt(1.85**2 + 1.9**2 + 1.4**2), abs=1e-12)
    np.testing.assert_allclose(
        state.unit_vectors[0],
        np.array([-1.85, -1.9, 1.4]) / math.sqrt(1.85**2 + 1.9**2 + 1.4**2),
        atol=1e-12,
    )
    # moment column = (R b) x u with R = I
    np.testing.assert_allclose(
        state.structure_matrix[3:, 0],
        np.cross([-0.15, -0.1, 0.1], state.unit_vectors[0]),
        atol=1e-12,
    )


def _random_geometry(pattern: MotionPattern, seed: int, n: int = 8) -> Geometry:
    rng = np.random.default_rng(seed)
    dim = pattern.dim
    base = rng.uniform(-3, 3, size=(n, dim))
    platform = rng.uniform(-0.3, 0.3, size=(n, dim)) if pattern.rotates else np.zeros((n, dim))
    return Geometry(pattern, base, platform)


def _random_pose(pattern: MotionPattern, rng: np.random.Generator) -> np.ndarray:
    pose = np.zeros(pattern.dof)
    pose[: pattern.dim] = rng.uniform(-0.5, 0.5, size=pattern.dim)
    pose[pattern.dim :] = rng.uniform(-0.6, 0.6, size=pattern.dof - pattern.dim)
    return pose


@pytest.mark.parametrize("pattern", list(MotionPattern))
@given(seed=st.integers(0, 10_000))
def test_structure_matrix_is_the_length_derivative(pattern: MotionPattern, seed: int) -> None:
    """l̇ = −A·E·q̇: central differences of l(q) match −A^T.T·E to O(h²)."""
    geometry = _random_geometry(pattern, seed)
    pose = _random_pose(pattern, np.random.default_rng(seed + 1))
    state = inverse_kinematics(geometry, pose)
    h = 1e-6
    fd = np.empty((geometry.n_cables, pattern.dof))
    for k in range(pattern.dof):
        dq = np.zeros(pattern.dof)
        dq[k] = h
        fd[:, k] = (
            inverse_kinematics(geometry, pose + dq).lengths_m
            - inverse_kinematics(geometry, pose - dq).lengths_m
        ) / (2 * h)
    expected = -state.structure_matrix.T @ euler_rate_matrix(pattern, pose)
    np.testing.assert_allclose(fd, expected, atol=1e-7)
    np.testing.assert_allclose(length_jacobian(geometry, pose, state), expected, atol=1e-12)


@pytest.mark.parametrize("name", ["ipanema1", "room-4x4x3", "cogiro", "skycam-4", "planar-2"])
@given(seed=st.integers(0, 10_000))
def test_fk_inverts_ik(name: str, seed: int) -> None:
    model = model_of(name)
    rng = np.random.default_rng(seed)
    pose = model.home_pose.copy()
    dim = model.pattern.dim
    pose[:dim] += rng.uniform(-0.3, 0.3, size=dim)
    pose[dim:] += rng.uniform(-0.1, 0.1, size=model.pattern.dof - dim)
    lengths = inverse_kinematics(model.geometry, pose).lengths_m
    start = pose + rng.normal(scale=1e-3, size=pose.shape)
    result = forward_kinematics(model.geometry, lengths, start)
    assert result.converged, result.reason
    np.testing.assert_allclose(result.pose, pose, atol=1e-9)
    assert np.max(np.abs(result.residuals_m)) < 1e-9


@pytest.mark.parametrize("name", ["ipanema1", "room-4x4x3", "cogiro"])
def test_fk_converges_from_5cm_5deg_off(name: str) -> None:
    model = model_of(name)
    rng = np.random.default_rng(7)
    worst_iterations = 0
    for _ in range(200):
        pose = model.home_pose.copy()
        pose[:3] += rng.uniform(-0.2, 0.2, size=3)
        pose[3:] += rng.uniform(-0.05, 0.05, size=3)
        lengths = inverse_kinematics(model.geometry, pose).lengths_m
        offset = np.concatenate(
            (rng.choice([-1, 1], 3) * 0.05, rng.choice([-1, 1], 3) * math.radians(5))
        )
        result = forward_kinematics(model.geometry, lengths, pose + offset)
        assert result.converged, result.reason
        np.testing.assert_allclose(result.pose, pose, atol=1e-9)
        worst_iterations = max(worst_iterations, result.iterations)
    assert worst_iterations <= 15


def test_fk_flags_inconsistent_lengths(ipanema) -> None:
    lengths = inverse_kinematics(ipanema.geometry, ipanema.home_pose).lengths_m.copy()
    lengths[2] += 0.05  # a 5 cm slip on one cable: no pose fits all eight lengths
    result = forward_kinematics(ipanema.geometry, lengths, ipanema.home_pose)
    assert not result.converged
    assert "rms residual" in result.reason
    # least squares smears one cable's error over all eight: isolation is the monitors' job
    assert result.rms_residual_m > 1e-3


def test_fk_small_noise_converges_with_residuals(ipanema) -> None:
    rng = np.random.default_rng(3)
    lengths = inverse_kinematics(ipanema.geometry, ipanema.home_pose).lengths_m
    noisy = lengths + rng.normal(scale=1e-5, size=lengths.shape)
    result = forward_kinematics(ipanema.geometry, noisy, ipanema.home_pose)
    assert result.converged
    assert np.max(np.abs(result.pose[:3] - ipanema.home_pose[:3])) < 1e-4
    assert 0 < result.rms_residual_m < 3e-5  # of the order of the 10 µm noise


def test_fk_flags_singular_geometry() -> None:
    # Three cables from one line cannot fix a point in 3-D: JᵀJ is rank-deficient.
    base = np.array([[0.0, 0.0, 2.0], [1.0, 0.0, 2.0], [2.0, 0.0, 2.0]])
    geometry = Geometry(MotionPattern.P3T, base, np.zeros((3, 3)))
    pose = np.array([1.0, 0.0, 0.0])
    lengths = inverse_kinematics(geometry, pose).lengths_m
    result = forward_kinematics(geometry, lengths, pose + 0.01)
    assert not result.converged


def test_fk_rejects_wrong_number_of_lengths(ipanema) -> None:
    with pytest.raises(ValueError, match="expected 8 values, got 7"):
        forward_kinematics(ipanema.geometry, np.ones(7), ipanema.home_pose)


@pytest.mark.parametrize("pattern", list(MotionPattern))
@given(seed=st.integers(0, 10_000))
def test_pose_statics_is_ik_and_the_gravity_moment_about_r(
    pattern: MotionPattern, seed: int
) -> None:
    """One compiled call gives the IK of :func:`inverse_kinematics` and w = [m·g; (R c) × m·g]
    (its z row in the plane, m·g alone for a point mass), R from scipy."""
    geometry = _random_geometry(pattern, seed)
    rng = np.random.default_rng(seed + 2)
    pose = _random_pose(pattern, rng)
    com = rng.uniform(-0.2, 0.2, size=pattern.dim)
    g = np.zeros(pattern.dim)
    g[-1] = -9.81
    state, wrench = pose_statics(geometry, pose, 12.5, com, g)
    reference = inverse_kinematics(geometry, pose)
    for got, want in zip(state, reference, strict=True):
        np.testing.assert_array_equal(got, want)
    force = 12.5 * g
    if pattern is MotionPattern.P3R3T:
        rotation = Rotation.from_euler("XYZ", pose[3:]).as_matrix()
        expected = np.concatenate((force, np.cross(rotation @ com, force)))
    elif pattern is MotionPattern.P1R2T:
        rotation = Rotation.from_euler("z", pose[2]).as_matrix()[:2, :2]
        lever = rotation @ com
        expected = np.append(force, lever[0] * force[1] - lever[1] * force[0])
    else:
        expected = force
    np.testing.assert_allclose(wrench, expected, atol=1e-12)
    rot = np.eye(pattern.dim) if not pattern.rotates else rotation
    np.testing.assert_allclose(gravity_wrench_at(pattern, rot, 12.5, com, g), expected, atol=1e-12)
