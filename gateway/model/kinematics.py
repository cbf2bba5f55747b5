"""Inverse kinematics and the structure matrix of a CDPR (DESIGN §2).

Cable i runs from platform anchor b_i (platform frame) to base anchor a_i (world):
    l_i = |a_i − (r + R b_i)|,  u_i = (a_i − r − R b_i) / l_i  (platform → base).
Structure matrix A^T, shape (dof, N), column i = [u_i ; (R b_i) × u_i] (3R3T),
[u_i ; ((R b_i) × u_i)_z] (1R2T), [u_i] (point masses); moments about r in world axes.
Wrench balance A^T t + w_ext = 0 (Pott, *Cable-Driven Parallel Robots*, Springer 2018, §3).
Length rates: l̇ = −A·twist, twist = [v; ω] (first-order variation of |a − r − R b|).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from gateway.model.pose import MotionPattern, euler_rate_block, pose_arrays, pose_frame


@dataclass(frozen=True, slots=True)
class Geometry:
    """Anchor geometry of one robot.

    base_anchors_m: (N, dim) world coordinates a_i.
    platform_anchors_m: (N, dim) platform-frame coordinates b_i.
    """

    pattern: MotionPattern
    base_anchors_m: np.ndarray
    platform_anchors_m: np.ndarray

    @property
    def n_cables(self) -> int:
        return self.base_anchors_m.shape[0]

    @property
    def dof(self) -> int:
        return self.pattern.dof


class CableState(NamedTuple):
    """IK result at one pose.

    lengths_m: (N,) straight-line cable lengths l_i.
    unit_vectors: (N, dim) u_i from platform anchor toward base anchor.
    lever_arms_m: (N, dim) R b_i in world axes.
    structure_matrix: (dof, N) A^T.
    """

    lengths_m: np.ndarray
    unit_vectors: np.ndarray
    lever_arms_m: np.ndarray
    structure_matrix: np.ndarray


def inverse_kinematics(geometry: Geometry, pose: np.ndarray) -> CableState:
    """Lengths, unit vectors and A^T of all cables at ``pose`` (dof,), vectorised."""
    frame = pose_frame(geometry.pattern, pose)
    return cable_state(geometry, frame.position, frame.rotation)


def cable_state(geometry: Geometry, position: np.ndarray, rotation: np.ndarray) -> CableState:
    """:func:`inverse_kinematics` for a platform at position r (dim,) with rotation R."""
    lengths, unit, lever, at = cable_arrays(
        geometry.base_anchors_m,
        geometry.platform_anchors_m,
        np.asarray(position, dtype=float),
        np.asarray(rotation, dtype=float),
        geometry.pattern.dof,
    )
    return CableState(lengths, unit, lever, at)


@njit(cache=True)
def cable_into(
    base: np.ndarray,
    platform: np.ndarray,
    position: np.ndarray,
    rotation: np.ndarray,
    i: int,
    lever: np.ndarray,
    column: np.ndarray,
) -> float:
    """Cable i at a platform at r (dim,) with rotation R: R·b_i into ``lever`` (dim,), its
    column of A^T, [u_i; (R b_i) × u_i] (all three in space, z in the plane), into
    ``column`` (dof,); returns l_i. Compiled, allocation-free: the one per-cable geometry
    of :func:`cable_arrays` and of the equilibrium residuals."""
    dim, dof = base.shape[1], column.shape[0]
    squared = 0.0
    for j in range(dim):
        arm = 0.0
        for k in range(dim):
            arm += rotation[j, k] * platform[i, k]
        lever[j] = arm
        v = base[i, j] - position[j] - arm
        column[j] = v
        squared += v * v
    length = np.sqrt(squared)
    for j in range(dim):
        column[j] /= length
    if dof == 6:
        column[3] = lever[1] * column[2] - lever[2] * column[1]
        column[4] = lever[2] * column[0] - lever[0] * column[2]
        column[5] = lever[0] * column[1] - lever[1] * column[0]
    elif dof == 3 and dim == 2:
        column[2] = lever[0] * column[1] - lever[1] * column[0]
    return length


@njit(cache=True)
def cable_arrays(
    base: np.ndarray, platform: np.ndarray, position: np.ndarray, rotation: np.ndarray, dof: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """l (N,), u (N, dim), R·b (N, dim) and A^T (dof, N) (:func:`cable_into` per cable).
    Compiled (small-array numpy calls cost more than the arithmetic)."""
    n, dim = base.shape
    lengths = np.empty(n)
    unit = np.empty((n, dim))
    lever = np.empty((n, dim))
    at = np.empty((dof, n))
    column = np.empty(dof)
    for i in range(n):
        lengths[i] = cable_into(base, platform, position, rotation, i, lever[i], column)
        for j in range(dof):
            at[j, i] = column[j]
        for j in range(dim):
            unit[i, j] = column[j]
    return lengths, unit, lever, at


def length_jacobian(geometry: Geometry, pose: np.ndarray, state: CableState) -> np.ndarray:
    """∂l/∂q, shape (N, dof): −A·E(q), with E the Euler-rate map of the pose coordinates."""
    return jacobian_of(state.structure_matrix, np.asarray(pose, dtype=float))


@njit(cache=True)
def jacobian_of(at: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """:func:`length_jacobian` from A^T (dof, N) at a pose vector (dof,), compiled."""
    jac = -at.T.copy()
    if at.shape[0] == 6:
        E = euler_rate_block(pose[3], pose[4])
        for i in range(jac.shape[0]):
            r0, r1, r2 = jac[i, 3], jac[i, 4], jac[i, 5]
            for k in range(3):
                jac[i, 3 + k] = r0 * E[0, k] + r1 * E[1, k] + r2 * E[2, k]
    return jac


@njit(cache=True)
def pose_lengths_at(
    base: np.ndarray, platform: np.ndarray, pose: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Lengths (N,) and A^T (dof, N) at a pose vector, compiled."""
    position, rotation = pose_arrays(pose, base.shape[1])
    lengths, _, _, at = cable_arrays(base, platform, position, rotation, pose.shape[0])
    return lengths, at
