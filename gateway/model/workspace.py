"""Wrench-feasible workspace (WFW): poses where every wrench of a set can be balanced.

The wrench set is a box (payload present or not × ± external force/moment half-widths)
around gravity. The set of wrenches the cables can balance at a pose, {−A^T t : t in box},
is convex, so a box of wrenches is feasible iff all its vertices are (Gouttefarde &
Gosselin 2006). Each vertex is tested with the tension distribution aimed at the box middle,
whose margin then says how close the cables come to a limit.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from gateway.model.kinematics import Geometry, inverse_kinematics
from gateway.model.linalg import pinv_spread
from gateway.model.tension import QPDistributor


@dataclass(frozen=True, slots=True)
class WrenchSet:
    """nominal: (dof,) wrench without payload; payload: (dof,) extra wrench of the payload;
    half_widths: (dof,) ± box of external wrench."""

    nominal: np.ndarray
    payload: np.ndarray
    half_widths: np.ndarray

    def vertices(self) -> np.ndarray:
        """Distinct vertices of the set, shape (K, dof)."""
        axes = np.flatnonzero(self.half_widths > 0)
        payloads = (
            [self.nominal]
            if not np.any(self.payload)
            else [self.nominal, self.nominal + self.payload]
        )
        out = []
        for base in payloads:
            for signs in itertools.product((-1.0, 1.0), repeat=axes.size):
                w = base.copy()
                w[axes] += np.asarray(signs) * self.half_widths[axes]
                out.append(w)
        return np.array(out)


@dataclass(frozen=True, slots=True)
class FeasibilityResult:
    feasible: bool
    margin_N: float
    """Smallest margin over the vertices; NaN when some vertex is infeasible."""
    worst_vertex: np.ndarray
    """(dof,) the infeasible (or smallest-margin) wrench."""


def wrench_feasible(
    distributor: QPDistributor,
    structure_matrix: np.ndarray,
    vertices: np.ndarray,
    active: np.ndarray | None = None,
) -> FeasibilityResult:
    """Test every wrench vertex (K, dof) at the pose with structure matrix (dof, N)."""
    mid = distributor.mid_N
    worst_margin, worst = np.inf, vertices[0]
    for wrench in vertices:
        result = distributor.solve(structure_matrix, wrench, t_ref_N=mid, active=active)
        if not result.feasible:
            return FeasibilityResult(False, float("nan"), wrench)
        if result.margin_N < worst_margin:
            worst_margin, worst = result.margin_N, wrench
    return FeasibilityResult(True, float(worst_margin), worst)


def box_feasible(
    distributor: QPDistributor,
    structure_matrix: np.ndarray,
    wrench_set: WrenchSet,
    active: np.ndarray | None = None,
) -> FeasibilityResult:
    """The same answer as :func:`wrench_feasible` over the set's vertices, usually with one
    QP per payload case instead of one per vertex.

    Sufficient test first: with t₀ the distribution for the box centre, every wrench
    w₀ + Δw of the box is balanced by t₀ − (A^T)⁺Δw (A^T full row rank), whose worst case
    per cable is Σⱼ|(A^T)⁺ᵢⱼ|·hⱼ; if that fits in t₀'s margin the whole box is feasible.
    Otherwise the vertices are tested exactly."""
    at = structure_matrix
    if active is not None and not np.all(active):
        at = np.where(np.asarray(active, bool), at, 0.0)
    mid = distributor.mid_N
    spread, full_rank = pinv_spread(at, wrench_set.half_widths)
    if not full_rank:
        return FeasibilityResult(False, float("nan"), wrench_set.nominal)
    bases = [wrench_set.nominal]
    if np.any(wrench_set.payload):
        bases.append(wrench_set.nominal + wrench_set.payload)
    act = np.ones(at.shape[1], bool) if active is None else np.asarray(active, bool)
    worst_margin, worst = np.inf, bases[0]
    for base in bases:
        centre = distributor.solve(structure_matrix, base, t_ref_N=mid, active=active)
        if not centre.feasible:
            return FeasibilityResult(False, float("nan"), base)
        t = centre.tensions_N
        slack = np.minimum(t - distributor.t_min_N, distributor.t_max_N - t) - spread
        if slack[act].min() >= 0:
            margin = float(slack[act].min())
        else:
            one = WrenchSet(base, np.zeros_like(base), wrench_set.half_widths)
            exact = wrench_feasible(distributor, structure_matrix, one.vertices(), active)
            if not exact.feasible:
                return exact
            margin = exact.margin_N
        if margin < worst_margin:
            worst_margin, worst = margin, base
    return FeasibilityResult(True, worst_margin, worst)


def nearest_feasible_position(
    distributor: QPDistributor,
    geometry: Geometry,
    pose: np.ndarray,
    wrench_at: Callable[[np.ndarray], np.ndarray],
    active: np.ndarray,
    toward: np.ndarray,
    radii_m: tuple[float, ...] = (0.01, 0.02, 0.05, 0.1, 0.2, 0.4),
    min_margin_fraction: float = 0.1,
) -> np.ndarray | None:
    """A pose near ``pose`` (same orientation) where the active cables balance the wrench
    ``wrench_at(pose)`` within their box with room to spare: on growing spheres, along
    ± each position axis and toward ``toward`` (dim,), the candidate of the smallest radius
    whose middle-aimed distribution keeps ``min_margin_fraction`` of the box width from
    every limit (a retreat ends at rest, but its motion adds dynamic tension: a pose on the
    edge of the WFW is overshot), the largest margin among them. Failing that anywhere, the
    feasible candidate of largest margin; None when nothing within the last radius is
    feasible."""
    dim = geometry.pattern.dim
    pose = np.asarray(pose, dtype=float)
    directions = [s * np.eye(dim)[k] for k in range(dim) for s in (1.0, -1.0)]
    home = np.asarray(toward, dtype=float) - pose[:dim]
    if np.linalg.norm(home) > 1e-9:
        directions.append(home / np.linalg.norm(home))
    act = np.asarray(active, dtype=bool)
    if not act.any():
        return None
    width = distributor.t_max_N - distributor.t_min_N
    wanted = min_margin_fraction * float(width[act].min())
    fallback, fallback_margin = None, -np.inf
    for radius in radii_m:
        best, best_margin = None, -np.inf
        for d in directions:
            candidate = pose.copy()
            candidate[:dim] += radius * d
            at = inverse_kinematics(geometry, candidate).structure_matrix
            result = distributor.solve(
                at, wrench_at(candidate), t_ref_N=distributor.mid_N, active=active
            )
            if not result.feasible:
                continue
            if result.margin_N > fallback_margin:
                fallback, fallback_margin = candidate, result.margin_N
            if result.margin_N >= wanted and result.margin_N > best_margin:
                best, best_margin = candidate, result.margin_N
        if best is not None:
            return best
    return fallback
