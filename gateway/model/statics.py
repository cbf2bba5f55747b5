"""External wrenches on the platform (DESIGN §2).

w_ext = [m·g ; (R c) × m·g] + w_applied for a 3R3T body (moment about r, world axes), the
z-component of that moment for 1R2T, and the force alone for point masses.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from gateway.model.kinematics import CableState, Geometry, cable_arrays
from gateway.model.pose import MotionPattern, euler_rate_block, pose_arrays, pose_frame


def gravity_wrench(
    pattern: MotionPattern,
    pose: np.ndarray,
    mass_kg: float,
    com_m: np.ndarray,
    gravity_m_s2: np.ndarray,
) -> np.ndarray:
    """Gravity wrench (dof,) of mass m at the COM c (platform frame, (dim,)) about r."""
    rotation = pose_frame(pattern, pose).rotation
    return gravity_wrench_at(pattern, rotation, mass_kg, com_m, gravity_m_s2)


def gravity_wrench_at(
    pattern: MotionPattern,
    rotation: np.ndarray,
    mass_kg: float,
    com_m: np.ndarray,
    gravity_m_s2: np.ndarray,
) -> np.ndarray:
    """:func:`gravity_wrench` for a platform whose rotation matrix R (dim, dim) is known."""
    return gravity_arrays(
        np.asarray(rotation, dtype=float), float(mass_kg), com_m, gravity_m_s2, pattern.dof
    )


def inertial_wrench(
    pattern: MotionPattern,
    pose: np.ndarray,
    acceleration: np.ndarray,
    mass_kg: float,
    com_m: np.ndarray,
    inertia_kg_m2: np.ndarray,
) -> np.ndarray:
    """d'Alembert wrench (dof,) of the platform accelerating at q̈ (pose coordinates,
    (dof,)): the force −m·a at the COM with its moment (R c) × (−m·a) about r, and
    −R·I·Rᵀ·α (3R3T, I (3, 3) in the platform frame, α = E(a, b)·q̈_rot; the Ė·q̇ and
    ω × I·ω terms, ~|q̇|²·I, are left out) or −Izz·c̈ (1R2T, I (1, 1))."""
    return inertial_arrays(
        np.asarray(pose, dtype=float),
        np.asarray(acceleration, dtype=float),
        float(mass_kg),
        com_m,
        inertia_kg_m2,
        pattern.dim,
    )


@njit(cache=True)
def inertial_arrays(
    pose: np.ndarray,
    acceleration: np.ndarray,
    mass_kg: float,
    com_m: np.ndarray,
    inertia_kg_m2: np.ndarray,
    dim: int,
) -> np.ndarray:
    dof = pose.shape[0]
    _, rotation = pose_arrays(pose, dim)
    w = gravity_arrays(rotation, mass_kg, com_m, -acceleration[:dim], dof)
    if dof == 6:  # loops, not @: a BLAS call each on 3×3 costs more than the arithmetic
        rate = euler_rate_block(pose[3], pose[4])
        body = np.zeros(3)  # Rᵀ·α
        for j in range(3):
            alpha = rate[j, 0] * acceleration[3] + rate[j, 1] * acceleration[4]
            alpha += rate[j, 2] * acceleration[5]
            for k in range(3):
                body[k] += rotation[j, k] * alpha
        for j in range(3):
            moment = 0.0  # (R·I·Rᵀ·α)_j
            for k in range(3):
                spin = 0.0
                for i in range(3):
                    spin += inertia_kg_m2[k, i] * body[i]
                moment += rotation[j, k] * spin
            w[3 + j] -= moment
    elif dof == 3 and dim == 2:
        w[2] -= inertia_kg_m2[0, 0] * acceleration[2]
    return w


def pose_statics(
    geometry: Geometry,
    pose: np.ndarray,
    mass_kg: float,
    com_m: np.ndarray,
    gravity_m_s2: np.ndarray,
) -> tuple[CableState, np.ndarray]:
    """IK (:func:`inverse_kinematics`) and the gravity wrench (dof,) at ``pose`` (dof,) from
    one pose frame, in one compiled call (the cycle needs both every tick of a move)."""
    lengths, unit, lever, at, wrench = _pose_statics(
        geometry.base_anchors_m,
        geometry.platform_anchors_m,
        np.asarray(pose, dtype=float),
        float(mass_kg),
        com_m,
        gravity_m_s2,
    )
    return CableState(lengths, unit, lever, at), wrench


@njit(cache=True)
def gravity_arrays(
    rotation: np.ndarray, mass_kg: float, com_m: np.ndarray, gravity_m_s2: np.ndarray, dof: int
) -> np.ndarray:
    """w (dof,): m·g, then (R c) × m·g in space (3 rows) or its z component in the plane."""
    dim = gravity_m_s2.shape[0]
    w = np.zeros(dof)
    for j in range(dim):
        w[j] = mass_kg * gravity_m_s2[j]
    if dof == dim:
        return w
    lever = np.zeros(dim)
    for j in range(dim):
        for k in range(dim):
            lever[j] += rotation[j, k] * com_m[k]
    if dim == 3:
        w[3] = lever[1] * w[2] - lever[2] * w[1]
        w[4] = lever[2] * w[0] - lever[0] * w[2]
        w[5] = lever[0] * w[1] - lever[1] * w[0]
    else:
        w[2] = lever[0] * w[1] - lever[1] * w[0]
    return w


@njit(cache=True)
def external_arrays(
    pose: np.ndarray,
    acceleration: np.ndarray,
    gravity_wrench_N: np.ndarray,
    mass_kg: float,
    com_m: np.ndarray,
    gravity_m_s2: np.ndarray,
    inertia_kg_m2: np.ndarray,
    payload_kg: float,
) -> np.ndarray:
    """w_ext (dof,): the platform's gravity wrench (given, (dof,)) + its d'Alembert wrench
    at q̈ (:func:`inertial_arrays`) + a payload's m_p·(g − a) at the COM (0 kg: none)."""
    dim, dof = gravity_m_s2.shape[0], pose.shape[0]
    w = gravity_wrench_N + inertial_arrays(pose, acceleration, mass_kg, com_m, inertia_kg_m2, dim)
    if payload_kg > 0.0:
        _, rotation = pose_arrays(pose, dim)
        w += gravity_arrays(rotation, payload_kg, com_m, gravity_m_s2 - acceleration[:dim], dof)
    return w


@njit(cache=True)
def _pose_statics(
    base: np.ndarray,
    platform: np.ndarray,
    pose: np.ndarray,
    mass_kg: float,
    com_m: np.ndarray,
    gravity_m_s2: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    position, rotation = pose_arrays(pose, base.shape[1])
    dof = pose.shape[0]
    lengths, unit, lever, at = cable_arrays(base, platform, position, rotation, dof)
    return lengths, unit, lever, at, gravity_arrays(rotation, mass_kg, com_m, gravity_m_s2, dof)
