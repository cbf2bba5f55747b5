"""A measurement at rest: wait until the tensions have settled, then average (DESIGN §8)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from gateway.model.identify import Fit, RestSample, identify
from gateway.model.kinematics import Geometry
from gateway.procedures.base import Context
from gateway.robot import RobotModel

SETTLE_TIMEOUT_S = 15.0
"""A pose whose tensions do not settle within this (after arriving) fails the procedure."""
STEADY_FRACTION = 0.005
"""Share of a cable's tension it may still move by and count as steady (kN cables creep
along with the admittance by a few N per second)."""
SMOOTHING_S = 0.05
"""Time constant of the tension smoothing for the steadiness test (load-cell noise)."""
STILL_S = 0.05
"""Once settled, the lengths are held still (no tension loop, no admittance) for this long
before the average begins, and through it: a loop still paying out at ~0.5 mm/s is inside
the routing's friction band (±1 mm/s), which put the load cells up to 1.7 % off the
platform's tension (loadcells with a payload: offsets 2.3 N off); the drives stop within
their servo's bandwidth (30 Hz)."""
BATCHES = 8
"""The averaging window in this many batches: the spread of their means gives each mean's
variance with the noise's correlation in it (the platform's sway is not white)."""


class RestMeter:
    """Settled: for ``settle_s`` every active cable's tension has been within
    ``tolerance_N`` of its desired one, or (smoothed over :data:`SMOOTHING_S`) has not moved
    more than ``tolerance_N``/2 + :data:`STEADY_FRACTION` of itself (steady where the
    admittance leaves an offset);
    then, the lengths held still (:attr:`still`, :data:`STILL_S`), the drum lengths ρθ and
    the tensions are averaged over ``average_s`` (the load-cell noise σ falls as
    1/√(ticks))."""

    def __init__(self, settle_s: float, average_s: float, tolerance_N: float) -> None:
        self.settle_s, self.average_s, self.tolerance_N = settle_s, average_s, tolerance_N
        self._begun_s = self._within_s = 0.0
        self._settled = False
        self._sums: list[np.ndarray] = []
        self._tensions: list[np.ndarray] = []
        self._count = 0
        self._window: np.ndarray | None = None
        self._smooth: np.ndarray | None = None

    def begin(self, now_s: float) -> None:
        self._begun_s, self._within_s, self._settled = now_s, now_s, False
        self._sums, self._count, self._window, self._smooth = [], 0, None, None

    @property
    def still(self) -> bool:
        """Settled: the lengths are to be held still from now until the sample is taken
        (:data:`STILL_S`)."""
        return self._settled

    def timed_out(self, now_s: float) -> bool:
        return not self._settled and now_s - self._begun_s > SETTLE_TIMEOUT_S

    def update(self, ctx: Context, pose_cmd: np.ndarray) -> RestSample | None:
        """The averaged sample once it is complete, else None."""
        if not self._settled:
            t = ctx.tension_N
            if self._smooth is None:
                self._smooth = t.copy()
            smooth = self._smooth
            smooth += min(1.0, ctx.period_s / SMOOTHING_S) * (t - smooth)
            window, active = self._window, ctx.active
            near = np.all(np.abs(t - ctx.tension_desired_N)[active] < self.tolerance_N)
            steady = window is not None and np.all(
                (np.abs(smooth - window) < 0.5 * self.tolerance_N + STEADY_FRACTION * smooth)[
                    active
                ]
            )
            if not steady:
                self._window = smooth.copy()
            if not (near or steady):
                self._within_s = ctx.now_s
            elif ctx.now_s - self._within_s >= self.settle_s:
                self._settled, self._begun_s = True, ctx.now_s + STILL_S
                self._sums = [np.zeros_like(v) for v in self._values(ctx)]
                self._tensions = []
            return None
        if ctx.now_s < self._begun_s:  # held still, the drives coming to rest
            return None
        for total, value in zip(self._sums, self._values(ctx), strict=True):
            total += value
        self._tensions.append(ctx.tension_N.copy())
        self._count += 1
        if ctx.now_s - self._begun_s < self.average_s:
            return None
        drum, tension, estimate, cell = (s / self._count for s in self._sums)
        return RestSample(
            drum,
            tension,
            np.asarray(pose_cmd, dtype=float).copy(),
            estimate,
            cell,
            self._variance_of_mean(),
        )

    def _variance_of_mean(self) -> np.ndarray:
        """(N,) var of the mean tension: var(batch means) / batches (N²)."""
        batches = min(BATCHES, len(self._tensions))
        if batches < 2:
            return np.full(self._tensions[0].shape, np.inf)
        means = [b.mean(axis=0) for b in np.array_split(np.array(self._tensions), batches)]
        return np.var(means, axis=0, ddof=1) / batches

    @staticmethod
    def _values(ctx: Context) -> tuple[np.ndarray, ...]:
        return ctx.drum_length_m, ctx.tension_N, ctx.pose_estimate, ctx.tension_cell_N

    def worst(self, ctx: Context) -> tuple[int, float]:
        """The cable furthest from its desired tension and by how much (N)."""
        error = np.where(ctx.active, np.abs(ctx.tension_N - ctx.tension_desired_N), 0.0)
        worst = int(np.argmax(error))
        return worst, float(error[worst])


@dataclass(frozen=True)
class FitRequest:
    """A fit of rest samples (:func:`gateway.model.identify.identify`) to run off the tick:
    picklable, the path-check worker runs it (:func:`solve`)."""

    geometry: Geometry
    samples: list[RestSample]
    stiffness_N: np.ndarray
    names: tuple[str, ...]
    axes: tuple[str, ...]
    base: bool
    platform: bool = False

    @classmethod
    def of(
        cls, model: RobotModel, samples: list[RestSample], base: bool, platform: bool = False
    ) -> FitRequest:
        return cls(
            model.geometry,
            samples,
            model.axial_stiffness_N,
            model.cable_names,
            model.pattern.pose_names,
            base,
            platform,
        )


def solve(_checker: Any, request: FitRequest) -> Fit:
    return identify(
        request.geometry,
        request.samples,
        request.stiffness_N,
        request.names,
        request.axes,
        base=request.base,
        platform=request.platform,
    )
