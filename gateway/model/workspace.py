"""Wrench-feasible workspace (WFW): poses where every wrench of a set can be balanced.

The wrench set is a box (payload present or not × ± external force/moment half-widths)
around gravity. The set of wrenches the cables can balance at a pose, {−A^T t : t in box},
is convex, so a box of wrenches is feasible iff all its vertices are (Gouttefarde &
Gosselin 2006). Each vertex is tested with the tension distribution aimed at the box middle,
whose margin then says how close the cables come to a limit.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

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
    mid = 0.5 * (distributor.t_min_N + distributor.t_max_N)
    worst_margin, worst = np.inf, vertices[0]
    for wrench in vertices:
        result = distributor.solve(structure_matrix, wrench, t_ref_N=mid, active=active)
        if not result.feasible:
            return FeasibilityResult(False, float("nan"), wrench)
        if result.margin_N < worst_margin:
            worst_margin, worst = result.margin_N, wrench
    return FeasibilityResult(True, float(worst_margin), worst)
