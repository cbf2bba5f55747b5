"""Where a calibration measures: rest poses chosen inside the WFW and a route through them.

Candidates are drawn (seeded) uniformly in the profile's workspace bounds and within
± ``angle_rad`` of the home orientation; the accepted workspace decides (the cycle's own
:class:`gateway.pathcheck.PoseChecker`). From them a greedy D-optimal design takes, one at a
time, the pose that most increases log det Σ F_k, F_k the information the pose gives on the
anchors and offsets once its own pose is fitted (:func:`gateway.model.identify.information`).
The route visits them nearest first; every straight leg is checked at ≤ 1 cm / 0.01 rad
steps, and a leg that leaves the WFW goes through the start pose instead (or the pose is
dropped). Runs off the tick (the path-check worker).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gateway.model.identify import information
from gateway.pathcheck import PoseChecker
from gateway.robot import RobotModel

LEG_STEP_M = 0.01
LEG_STEP_RAD = 0.01
CANDIDATES_PER_POSE = 6


@dataclass(frozen=True)
class PoseRequest:
    start: np.ndarray
    """(dof,) where the platform rests now (the route starts and ends here)."""
    count: int
    angle_rad: float
    seed: int
    design: bool = True
    """Choose D-optimally for the geometry; False: the first feasible draws (load cells)."""
    platform: bool = False
    """The design is for the platform anchors too."""


@dataclass(frozen=True)
class PosePlan:
    poses: np.ndarray
    """(K, dof) the route, start pose excluded."""
    refused: str = ""
    """Why no plan could be made (empty: a plan)."""


def leg_clear(checker: PoseChecker, a: np.ndarray, b: np.ndarray, active: np.ndarray) -> bool:
    """Every pose on the straight leg a → b accepted (static wrench set)."""
    dim = checker.model.pattern.dim
    span = np.abs(b - a)
    steps = max(
        1,
        int(np.ceil(np.max(span[:dim]) / LEG_STEP_M)),
        int(np.ceil(np.max(span[dim:], initial=0.0) / LEG_STEP_RAD)),
    )
    for s in np.linspace(0.0, 1.0, steps + 1)[1:]:
        if checker.why_not(checker(a + s * (b - a), active)) is not None:
            return False
    return True


def plan_poses(checker: PoseChecker, request: PoseRequest) -> PosePlan:
    """The measurement route for ``request`` (see the module docstring)."""
    model = checker.model
    rng = np.random.default_rng(request.seed)
    active = np.ones(model.n_cables, dtype=bool)
    home, dim = model.home_pose, model.pattern.dim
    bounds = np.array(model.profile.workspace.bounds_m, dtype=float)
    wanted = request.count * (CANDIDATES_PER_POSE if request.design else 1)
    candidates: list[np.ndarray] = []
    for _ in range(200 * wanted):
        pose = home.copy()
        pose[:dim] = rng.uniform(bounds[:, 0], bounds[:, 1])
        pose[dim:] += rng.uniform(-request.angle_rad, request.angle_rad, home.size - dim)
        if checker.why_not_target(pose, active) is None:
            candidates.append(pose)
            if len(candidates) == wanted:
                break
    if len(candidates) < request.count:
        return PosePlan(
            np.empty((0, home.size)),
            f"only {len(candidates)} of {request.count} poses found inside the WFW in "
            f"{200 * wanted} draws within workspace.bounds_m",
        )
    chosen = (
        _d_optimal(model, candidates, request.count, request.platform)
        if request.design
        else candidates
    )
    return PosePlan(_route(checker, request.start, chosen, active))


def _d_optimal(
    model: RobotModel, candidates: list[np.ndarray], count: int, platform: bool
) -> list[np.ndarray]:
    """Greedy: each step adds the candidate that maximises log det(Σ F + εI)."""
    tension = model.t_min_N + 0.25 * (model.t_max_N - model.t_min_N)
    infos = [
        information(model.geometry, q, model.axial_stiffness_N, tension, platform)
        for q in candidates
    ]
    size = infos[0].shape[0]
    eps = 1e-9 * max(float(np.trace(f)) for f in infos) / size
    total = eps * np.eye(size)
    chosen: list[int] = []
    for _ in range(count):
        best, best_value = -1, -np.inf
        for j, f in enumerate(infos):
            if j in chosen:
                continue
            value = np.linalg.slogdet(total + f)[1]
            if value > best_value:
                best, best_value = j, value
        chosen.append(best)
        total = total + infos[best]
    return [candidates[j] for j in chosen]


def _route(
    checker: PoseChecker, start: np.ndarray, poses: list[np.ndarray], active: np.ndarray
) -> np.ndarray:
    """Nearest-first through ``poses``; a leg out of the WFW goes through ``start``; a pose
    that cannot be reached from the start either is left out. Ends back at ``start``."""
    left = list(poses)
    route: list[np.ndarray] = []
    here = start
    while left:
        j = int(np.argmin([np.linalg.norm(p - here) for p in left]))
        target = left.pop(j)
        if leg_clear(checker, here, target, active):
            route.append(target)
            here = target
        elif leg_clear(checker, start, target, active) and leg_clear(checker, here, start, active):
            route += [start.copy(), target]
            here = target
    back = len(route) - 1
    while not leg_clear(checker, here, start, active):  # retrace checked legs
        back -= 1
        here = route[back] if back >= 0 else start
        route.append(here.copy())
    if not route or not np.array_equal(route[-1], start):
        route.append(start.copy())
    return np.array(route)
