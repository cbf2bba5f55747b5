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

import numpy as np

from gateway.model.pose import MotionPattern, euler_rate_matrix, pose_frame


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


@dataclass(frozen=True, slots=True)
class CableState:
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
    lever = geometry.platform_anchors_m @ rotation.T
    vec = geometry.base_anchors_m - position - lever
    lengths = np.sqrt((vec * vec).sum(axis=1))
    unit = vec / lengths[:, None]
    pattern = geometry.pattern
    ut, lt = unit.T, lever.T
    if pattern is MotionPattern.P3R3T:
        at = np.empty((6, lengths.shape[0]))
        at[:3] = ut
        at[3] = lt[1] * ut[2] - lt[2] * ut[1]
        at[4] = lt[2] * ut[0] - lt[0] * ut[2]
        at[5] = lt[0] * ut[1] - lt[1] * ut[0]
    elif pattern is MotionPattern.P1R2T:
        at = np.empty((3, lengths.shape[0]))
        at[:2] = ut
        at[2] = lt[0] * ut[1] - lt[1] * ut[0]
    else:
        at = ut.copy()
    return CableState(lengths, unit, lever, at)


def length_jacobian(geometry: Geometry, pose: np.ndarray, state: CableState) -> np.ndarray:
    """∂l/∂q, shape (N, dof): −A·E(q), with E the Euler-rate map of the pose coordinates."""
    jac = -state.structure_matrix.T
    if geometry.pattern is MotionPattern.P3R3T:
        jac[:, 3:] = jac[:, 3:] @ euler_rate_matrix(geometry.pattern, pose)[3:, 3:]
    return jac
