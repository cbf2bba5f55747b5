"""Cable–cable interference: two straight cables whose centre lines come closer than their
radii plus a clearance touch — they rub, wrap round each other or cut through. The
wrench-feasible workspace does not see it: CoGiRo's yaw jogged to 3 rad with every pose
feasible and its cables crossing on the way.

Cable i is the segment from its platform anchor p_i = r + R·b_i to its base anchor a_i
(the straight-cable model of :mod:`gateway.model.kinematics`). The distance of two
segments is that of their closest points, the minimum of |p_i + s·d_i − p_j − t·d_j| over
s, t ∈ [0, 1] (Ericson, *Real-Time Collision Detection*, 2005, §5.1.9). Two cables whose
anchors meet at one end (a point-mass platform's cables all meet at it; two cables from
one pulley) are not judged: they diverge from that point, and the WFW keeps them apart.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from gateway.model.kinematics import cable_arrays
from gateway.model.pose import pose_arrays
from gateway.robot import RobotModel


@njit(cache=True)
def segment_distance(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> float:
    """Least distance (m) between the segments p1–q1 and p2–q2 (dim,), each of non-zero
    length (Ericson §5.1.9: the unconstrained closest points, clamped to the segments)."""
    dim = p1.shape[0]
    a = e = f = c = b = 0.0
    for k in range(dim):
        d1, d2, r = q1[k] - p1[k], q2[k] - p2[k], p1[k] - p2[k]
        a += d1 * d1
        e += d2 * d2
        f += d2 * r
        c += d1 * r
        b += d1 * d2
    denominator = a * e - b * b
    s = min(max((b * f - c * e) / denominator, 0.0), 1.0) if denominator > 1e-15 * a * e else 0.0
    t = (b * s + f) / e
    if t < 0.0:
        t, s = 0.0, min(max(-c / a, 0.0), 1.0)
    elif t > 1.0:
        t, s = 1.0, min(max((b - c) / a, 0.0), 1.0)
    squared = 0.0
    for k in range(dim):
        gap = p1[k] + s * (q1[k] - p1[k]) - p2[k] - t * (q2[k] - p2[k])
        squared += gap * gap
    return np.sqrt(squared)


@njit(cache=True)
def tightest_pair(
    base: np.ndarray,
    platform: np.ndarray,
    pose: np.ndarray,
    needed: np.ndarray,
    judged: np.ndarray,
    active: np.ndarray,
) -> tuple[int, int, float]:
    """Of the judged pairs (i < j, ``judged`` (N, N)) of ``active`` (N,) cables at ``pose``
    (dof,), the one whose distance (m) exceeds its ``needed`` (N, N) by the least (or
    falls shortest of it), and that distance; (−1, −1, inf) when no pair is judged."""
    n, dim = base.shape
    position, rotation = pose_arrays(pose, dim)
    lever = cable_arrays(base, platform, position, rotation, pose.shape[0])[2]
    attach = lever + position  # p_i = r + R·b_i (N, dim)
    best_i, best_j, best_gap, best_distance = -1, -1, np.inf, np.inf
    for i in range(n):
        if not active[i]:
            continue
        for j in range(i + 1, n):
            if not (active[j] and judged[i, j]):
                continue
            distance = segment_distance(attach[i], base[i], attach[j], base[j])
            gap = distance - needed[i, j]
            if gap < best_gap:
                best_i, best_j, best_gap, best_distance = i, j, gap, distance
    return best_i, best_j, best_distance


class CableClearance:
    """Keeps every two cables' centre lines at least their radii plus
    ``workspace.cable_clearance_m`` apart."""

    def __init__(self, model: RobotModel) -> None:
        cables = model.profile.cables
        self.names = [c.name for c in cables]
        self.clearance_m = model.profile.workspace.cable_clearance_m
        diameter = np.array([c.winch.material.diameter_m for c in cables])
        self.needed_m = (diameter[:, None] + diameter[None, :]) / 2 + self.clearance_m
        """(N, N) the least centre-line distance of each pair (m)."""
        g = model.geometry
        self._base, self._platform = g.base_anchors_m, g.platform_anchors_m

        def apart(points: np.ndarray) -> np.ndarray:
            return np.linalg.norm(points[:, None] - points[None, :], axis=-1) > self.needed_m

        self.judged = np.triu(apart(self._base) & apart(self._platform), 1)
        """(N, N) the pairs judged (i < j): neither end shared."""
        # numba loads the compiled code on its first call: now, not in a tick
        self.tightest(model.home_pose, np.ones(len(cables), dtype=bool))

    def tightest(self, pose: np.ndarray, active: np.ndarray) -> tuple[int, int, float, float]:
        """(i, j, distance, needed) (m) of the pair nearest to touching at ``pose`` (dof,)
        among the ``active`` (N,) cables; i = j = −1 when no pair is judged."""
        i, j, distance = tightest_pair(
            self._base,
            self._platform,
            np.asarray(pose, dtype=float),
            self.needed_m,
            self.judged,
            active,
        )
        return i, j, distance, float(self.needed_m[i, j]) if i >= 0 else 0.0

    def why_not(self, pose: np.ndarray, active: np.ndarray) -> str | None:
        """None when every two ``active`` cables clear each other at ``pose`` (dof,), else
        which two, how close and the bound."""
        i, j, distance, needed = self.tightest(pose, active)
        if i < 0 or distance >= needed:
            return None
        return (
            f"cables {self.names[i]} and {self.names[j]} would pass {distance * 1e3:.1f} mm "
            f"apart (centre lines), closer than {needed * 1e3:.1f} mm: their radii and "
            f"workspace.cable_clearance_m {self.clearance_m * 1e3:g} mm"
        )
