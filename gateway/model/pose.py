"""Motion patterns and the pose convention of DESIGN §2.

Pose vectors: ``3R3T`` ``[x, y, z, a, b, c]``, ``3T`` ``[x, y, z]``, ``1R2T`` ``[x, y, c]``,
``2T`` ``[x, y]``. Orientation is XYZ Euler, R = Rx(a)·Ry(b)·Rz(c) (intrinsic, scipy
``from_euler('XYZ')``), radians. Planar patterns live in the x–y plane.
"""

from __future__ import annotations

import math
from enum import StrEnum
from typing import NamedTuple

import numpy as np
from numba import njit

_DOF = {"2T": 2, "3T": 3, "1R2T": 3, "3R3T": 6}


class MotionPattern(StrEnum):
    """Degrees of freedom of the platform (names as in WireX / CASPR)."""

    P2T = "2T"
    P3T = "3T"
    P1R2T = "1R2T"
    P3R3T = "3R3T"

    @property
    def dim(self) -> int:
        """Dimension of the space the anchors live in (2 planar, 3 spatial)."""
        return 2 if self in (MotionPattern.P2T, MotionPattern.P1R2T) else 3

    @property
    def dof(self) -> int:
        """Number of pose coordinates = rows of the structure matrix A^T."""
        return _DOF[self]  # a StrEnum hashes as its value (Enum.value is a slow descriptor)

    @property
    def rotates(self) -> bool:
        """True for rigid bodies (1R2T, 3R3T), False for point masses."""
        return self in (MotionPattern.P1R2T, MotionPattern.P3R3T)

    @property
    def pose_names(self) -> tuple[str, ...]:
        return {
            "2T": ("x", "y"),
            "3T": ("x", "y", "z"),
            "1R2T": ("x", "y", "c"),
            "3R3T": ("x", "y", "z", "a", "b", "c"),
        }[self.value]

    @property
    def wrench_names(self) -> tuple[str, ...]:
        return {
            "2T": ("fx", "fy"),
            "3T": ("fx", "fy", "fz"),
            "1R2T": ("fx", "fy", "mz"),
            "3R3T": ("fx", "fy", "fz", "mx", "my", "mz"),
        }[self.value]


@njit(cache=True)
def rotation_xyz(a: float, b: float, c: float) -> np.ndarray:
    """R = Rx(a)·Ry(b)·Rz(c), shape (3, 3)."""
    ca, sa = math.cos(a), math.sin(a)
    cb, sb = math.cos(b), math.sin(b)
    cc, sc = math.cos(c), math.sin(c)
    r = np.empty((3, 3))  # filled, not np.array of nested lists: 3× faster compiled
    r[0, 0], r[0, 1], r[0, 2] = cb * cc, -cb * sc, sb
    r[1, 0], r[1, 1], r[1, 2] = ca * sc + sa * sb * cc, ca * cc - sa * sb * sc, -sa * cb
    r[2, 0], r[2, 1], r[2, 2] = sa * sc - ca * sb * cc, sa * cc + ca * sb * sc, ca * cb
    return r


@njit(cache=True)
def rotation_z(c: float) -> np.ndarray:
    """Planar rotation by c about z, shape (2, 2)."""
    cc, sc = math.cos(c), math.sin(c)
    r = np.empty((2, 2))
    r[0, 0], r[0, 1], r[1, 0], r[1, 1] = cc, -sc, sc, cc
    return r


def rotation_angle_rad(rotation: np.ndarray) -> float:
    """The angle θ (rad, 0…π) of a rotation matrix (dim, dim; dim 2 or 3):
    ‖I − R‖_F² = 8·sin²(θ/2) in both, so θ = 2·asin(‖I − R‖_F / 2√2), exact near 0 (the
    trace's arccos loses half the digits there)."""
    chord = float(np.linalg.norm(np.eye(rotation.shape[0]) - rotation)) / (2.0 * math.sqrt(2.0))
    return 2.0 * math.asin(min(1.0, chord))


def pose_angle_error_rad(pattern: MotionPattern, pose: np.ndarray, reference: np.ndarray) -> float:
    """The rotation (rad) between two poses' orientations (dof,): the angle of R_refᵀ·R,
    not the Euler angles' difference (at CoGiRo's pitch of 0.35 rad one target's 26.5 mrad
    read as 18 mrad in the largest Euler angle); 0 for a point mass."""
    if not pattern.rotates:
        return 0.0
    a, b = pose_frame(pattern, pose).rotation, pose_frame(pattern, reference).rotation
    return rotation_angle_rad(b.T @ a)


class Frame(NamedTuple):
    """Platform position r (dim,) and orientation R (dim, dim) in world axes."""

    position: np.ndarray
    rotation: np.ndarray


def pose_frame(pattern: MotionPattern, pose: np.ndarray) -> Frame:
    """Split a pose vector (dof,) into position and rotation matrix."""
    return Frame(*pose_arrays(np.asarray(pose, dtype=float), pattern.dim))


@njit(cache=True)
def pose_arrays(pose: np.ndarray, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """Position r (dim,) and rotation R (dim, dim) of a pose vector (dof,): XYZ Euler
    angles in space (dof 6), an angle about z in the plane (dim 2, dof 3), none for a
    point mass."""
    dof = pose.shape[0]
    position = pose[:dim].copy()
    if dof == 6:
        return position, rotation_xyz(pose[3], pose[4], pose[5])
    if dof == 3 and dim == 2:
        return position, rotation_z(pose[2])
    return position, np.eye(dim)


def euler_rate_matrix(pattern: MotionPattern, pose: np.ndarray) -> np.ndarray:
    """Map E from pose-coordinate rates to the twist [v; ω]: twist = E·q̇, shape (dof, dof).

    For XYZ Euler angles ω = ȧ·e_x + ḃ·Rx(a)e_y + ċ·Rx(a)Ry(b)e_z; translations map to
    themselves, and a planar angle is its own rate.
    """
    if pattern is not MotionPattern.P3R3T:
        return np.eye(pattern.dof)
    E = np.eye(6)
    E[3:, 3:] = euler_rate_block(float(pose[3]), float(pose[4]))
    return E


@njit(cache=True)
def euler_rate_block(a: float, b: float) -> np.ndarray:
    """The rotational block (3, 3) of :func:`euler_rate_matrix`: ω = E_r·[ȧ, ḃ, ċ]."""
    ca, sa, cb, sb = math.cos(a), math.sin(a), math.cos(b), math.sin(b)
    e = np.zeros((3, 3))
    e[0, 0], e[0, 2] = 1.0, sb
    e[1, 1], e[1, 2] = ca, -sa * cb
    e[2, 1], e[2, 2] = sa, ca * cb
    return e
