"""Where a calibration measures: rest poses chosen inside the WFW and a route through them.

Candidates are drawn (seeded) uniformly in the profile's workspace bounds and within
± ``angle_rad`` of the home orientation; the accepted workspace decides (the cycle's own
:class:`gateway.pathcheck.PoseChecker`). From them a greedy D-optimal design takes, one at a
time, the pose that most increases log det Σ F_k, F_k the information the pose gives on the
anchors and offsets once its own pose is fitted (:func:`gateway.model.identify.information`).
The route visits them nearest first; every straight leg is checked at ≤ 1 cm / 0.01 rad
steps, then (given the procedure's move limits) as the move the cycle will make, with its
inertial wrench (:meth:`PoseChecker.path`); a leg that fails goes through the start pose
instead (or the pose is dropped). Runs off the tick (the path-check worker).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gateway.model.identify import information
from gateway.pathcheck import PathRequest, PoseChecker
from gateway.robot import RobotModel
from gateway.trajectory import Limits, Planner, Sample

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
    moves: Moves | None = None
    """How the procedure moves between the poses; None: the legs are checked at rest only."""


@dataclass(frozen=True)
class Moves:
    """The procedure's moves: ``limits`` (its share of the move limits), sampled at the
    cycle's ``period_s``. A leg is the plan of those limits (CoGiRo at ±0.15 rad: a leg
    clear at rest came to 0.6 N of the box with its inertial wrench, a false WFW warning)."""

    limits: Limits
    period_s: float


@dataclass(frozen=True)
class PosePlan:
    poses: np.ndarray
    """(K, dof) the route, start pose excluded."""
    refused: str = ""
    """Why no plan could be made (empty: a plan)."""


class Legs:
    """Whether the platform may go from one rest pose to another on the ``active`` cables."""

    def __init__(self, checker: PoseChecker, active: np.ndarray, moves: Moves | None) -> None:
        self.checker, self.active, self.moves = checker, active, moves
        self._planner = None if moves is None else Planner(checker.model.pattern.dof)

    def clear(self, a: np.ndarray, b: np.ndarray) -> bool:
        """The straight leg a → b at rest (:func:`leg_clear`), then the move from rest at
        a to b with its inertial wrench at the procedure's own limits (a slower plan would
        need other limits than the procedure moves with)."""
        if not leg_clear(self.checker, a, b, self.active):
            return False
        if self.moves is None or self._planner is None:
            return True
        still = np.zeros_like(a)
        request = PathRequest(
            Sample(a, still, still), b, self.moves.limits, self.moves.period_s, self.active
        )
        verdict = self.checker.path(request, self._planner)
        return verdict.feasible and verdict.scale == 1.0


def leg_clear(checker: PoseChecker, a: np.ndarray, b: np.ndarray, active: np.ndarray) -> bool:
    """Every pose on the straight leg a → b accepted: no two cables touching, the static
    wrench set feasible."""
    dim = checker.model.pattern.dim
    span = np.abs(b - a)
    steps = max(
        1,
        int(np.ceil(np.max(span[:dim]) / LEG_STEP_M)),
        int(np.ceil(np.max(span[dim:], initial=0.0) / LEG_STEP_RAD)),
    )
    for s in np.linspace(0.0, 1.0, steps + 1)[1:]:
        pose = a + s * (b - a)
        if checker.clearance.why_not(pose, active) is not None:
            return False
        if checker.why_not(checker(pose, active)) is not None:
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
    return PosePlan(_route(Legs(checker, active, request.moves), request.start, chosen))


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


def _route(legs: Legs, start: np.ndarray, poses: list[np.ndarray]) -> np.ndarray:
    """Nearest-first through ``poses``; a leg out of the WFW goes through ``start``; a pose
    that cannot be reached from the start either is left out. Ends back at ``start``."""
    left = list(poses)
    route: list[np.ndarray] = []
    here = start
    while left:
        j = int(np.argmin([np.linalg.norm(p - here) for p in left]))
        target = left.pop(j)
        if legs.clear(here, target):
            route.append(target)
            here = target
        elif legs.clear(start, target) and legs.clear(here, start):
            route += [start.copy(), target]
            here = target
    back = len(route) - 1
    while not legs.clear(here, start):  # retrace checked legs
        back -= 1
        here = route[back] if back >= 0 else start
        route.append(here.copy())
    if not route or not np.array_equal(route[-1], start):
        route.append(start.copy())
    return np.array(route)
