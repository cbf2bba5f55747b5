"""External wrenches on the platform (DESIGN §2).

w_ext = [m·g ; (R c) × m·g] + w_applied for a 3R3T body (moment about r, world axes), the
z-component of that moment for 1R2T, and the force alone for point masses.
"""

from __future__ import annotations

import numpy as np

from gateway.model.pose import MotionPattern, pose_frame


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
    force = mass_kg * gravity_m_s2
    if not pattern.rotates:
        return force
    lever = rotation @ com_m
    if pattern is MotionPattern.P3R3T:
        l0, l1, l2 = lever.tolist()
        f0, f1, f2 = force.tolist()
        moment = [l1 * f2 - l2 * f1, l2 * f0 - l0 * f2, l0 * f1 - l1 * f0]
        return np.concatenate((force, moment))
    return np.array([force[0], force[1], lever[0] * force[1] - lever[1] * force[0]])
