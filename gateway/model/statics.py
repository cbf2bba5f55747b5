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
    force = mass_kg * gravity_m_s2
    if not pattern.rotates:
        return force
    lever = pose_frame(pattern, pose).rotation @ com_m
    if pattern is MotionPattern.P3R3T:
        return np.concatenate((force, np.cross(lever, force)))
    return np.array([force[0], force[1], lever[0] * force[1] - lever[1] * force[0]])
