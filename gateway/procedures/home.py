"""Homing (initial-pose self-calibration) and re-tension: find the pose and every cable's
length offset from small tensioned excursions (DESIGN §8).

At power-on the platform rests somewhere in the homing box and the drum encoders know
lengths only up to an offset each. From where it rests, the platform is moved in cable space
by ± ``excursion`` along each pose axis (the length changes that the profile's geometry
predicts at the first estimate), with the tension loop of pretension on top, so that every
cable stays at the distribution of the pose it is meant to be at; at each rest pose the
drum lengths ρθ and tensions are averaged (where the ± pairs leave the pose open on a
symmetric geometry, the corners of the position box follow them: :func:`excursions`).
K = 2·dof + 2 rest poses give K·N length
equations for N offsets and K·dof pose coordinates (:func:`gateway.model.identify.identify`
with the anchors fixed) — determined when K·(N − dof) ≥ N, so a robot with no more cables
than pose coordinates cannot home this way (refused). Re-tension is the same measurement:
the offsets found minus those in use are each cable's creep since the last reference.
"""

from __future__ import annotations

import itertools
from enum import Enum, auto
from typing import Any

import numpy as np

from gateway.model.identify import Fit, RestSample, UnidentifiableError, design_condition
from gateway.model.kinematics import inverse_kinematics
from gateway.procedures.base import Context, Found, Outcome, Progress, Step
from gateway.procedures.pretension import tension_loop
from gateway.procedures.rest import FitRequest, RestMeter, solve
from gateway.profile.schema import Commissioning, Control
from gateway.robot import RobotModel
from gateway.trajectory import Limits

SHORTEST_LEG_S = 0.5
SLOWEST_PACE = 0.1
"""A leg never runs slower than this share of its planned pace (see :meth:`Home.pace`)."""
PACE_RECOVERY_S = 0.5
"""The pace drops to its target at once but recovers with this time constant, slower than
the platform's bounce (CoGiRo's 6.7 Hz rang into a snag when the pace followed each tick
both ways; room's stiff cables went slack when it dropped with that lag)."""


class _Phase(Enum):
    MEASURE = auto()
    LEG = auto()
    SOLVE = auto()


def excursions(
    model: RobotModel, commissioning: Commissioning, corners: bool = False
) -> np.ndarray:
    """(K, dof) pose offsets from the start: 0, then ± along each axis, with ``corners``
    then the corners of the position box with an even number of minus signs (a
    tetrahedron in 3-D), then 0 again. The ± pairs about a symmetric geometry leave the
    offsets and a pose shift traded off exactly, at any excursion (SkyCam's four masts at
    one height: condition 1e16 at ±1 m and ±3 m); the corners break that symmetry
    (condition 4.5e3 at ±3 m)."""
    dof, dim = model.pattern.dof, model.pattern.dim
    rows = [np.zeros(dof)]
    for axis in range(dof):
        step = commissioning.excursion_m if axis < dim else commissioning.excursion_rad
        for sign in (1.0, -1.0):
            row = np.zeros(dof)
            row[axis] = sign * step
            rows.append(row)
    if corners:
        for signs in itertools.product((1.0, -1.0), repeat=dim):
            if np.prod(signs) > 0:
                row = np.zeros(dof)
                row[:dim] = commissioning.excursion_m * np.array(signs)
                rows.append(row)
    rows.append(np.zeros(dof))
    return np.array(rows)


class Home:
    """Cable mode: measure at rest, leg, measure … then fit (off the tick) and report where
    the platform is; the cycle references its lengths on what was found. The excursions are
    about the pose the tensions are distributed for (the homing pose when it starts right
    after enable: its first rest measurement is then the pretension)."""

    name = "home"
    pose_mode = False

    def __init__(self, model: RobotModel, control: Control, commissioning: Commissioning) -> None:
        self.model, self.control, self.commissioning = model, control, commissioning
        self.offsets = excursions(model, commissioning)
        self._pose_limits = Limits.for_pose(model.pattern, control.move_limits)
        self.meter = RestMeter(
            commissioning.settle_s, commissioning.average_s, control.pretension_tolerance_N
        )
        self._phase = _Phase.MEASURE
        self._origin = model.home_pose.copy()
        self._samples: list[RestSample] = []
        self._future: Any = None
        self._leg: tuple[float, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._s = 0.0
        """How far along the running leg (0 … 1)."""
        self._pace = 1.0

    @property
    def count(self) -> int:
        return len(self.offsets)

    def _target(self, j: int) -> np.ndarray:
        return self._origin + self.offsets[min(j, self.count - 1)]

    def start(self, ctx: Context) -> str | None:
        n, dof, k = self.model.n_cables, self.model.pattern.dof, self.count
        if k * n < n + k * dof:
            return (
                f"{n} cables cannot home {dof} pose coordinates from lengths: {k} rest "
                f"poses give {k * n} equations for {n + k * dof} unknowns (the robot needs "
                f"more cables than pose coordinates)"
            )
        if not np.all(ctx.active):
            return "every cable must be active (a dropped cable has no length to fit)"
        self._origin = ctx.held_pose.copy()
        for corners in (False, True):  # the corners only where the axes leave it open
            self.offsets = excursions(self.model, self.commissioning, corners)
            refusal = self._unidentifiable(ctx.tension_desired_N)
            if refusal is None:
                break
        else:
            return refusal
        self._samples, self._future, self._leg = [], None, None
        self._phase = _Phase.MEASURE
        self.meter.begin(ctx.now_s)
        return None

    def _unidentifiable(self, tension_N: np.ndarray) -> str | None:
        """Why the excursions cannot fix the pose on this geometry, before any motion: the
        offsets and a common pose shift trade off to first order, only the lengths'
        curvature (≈ Δ²/2L) tells them apart (SkyCam's 60 m cables at ±3 cm: condition
        1e15, and a fit 1.5 m off)."""
        m, c = self.model, self.commissioning
        try:
            design_condition(
                m.geometry,
                self._origin + self.offsets,
                m.axial_stiffness_N,
                tension_N,
                m.cable_names,
                m.pattern.pose_names,
                base=False,
            )
        except UnidentifiableError as error:
            return (
                f"{error}: the excursions (commissioning.excursion_m {c.excursion_m:g} m, "
                f"excursion_rad {c.excursion_rad:g} rad) are too small for this robot's "
                f"cable lengths to fix the pose"
            )
        return None

    def step(self, ctx: Context) -> Step:
        loop, error = tension_loop(ctx, self.control)
        j = len(self._samples)
        if self._phase is _Phase.LEG:
            return self._leg_step(ctx, loop, error)
        if self._phase is _Phase.SOLVE:
            return self._solve_step(ctx, loop)
        target = self._target(j)
        sample = self.meter.update(ctx, target)
        if self.meter.still:  # averaging: the tension loop would pay out in the band
            loop = np.zeros_like(loop)
        progress = Progress(j + 1, self.count, "measuring at rest")
        if sample is None:
            if self.meter.timed_out(ctx.now_s):
                worst, by = self.meter.worst(ctx)
                return self._hold(
                    ctx,
                    loop,
                    target,
                    Outcome.FAILED,
                    f"{self.name}: cable {self.model.cable_names[worst]} not steady "
                    f"({by:.1f} N from its desired) at rest pose {j + 1}",
                )
            return self._hold(ctx, loop, target, progress=progress)
        self._samples.append(sample)
        if len(self._samples) == self.count:
            self._phase = _Phase.SOLVE
            self._future = ctx.offload(solve, FitRequest.of(self.model, self._samples, False))
            return self._hold(
                ctx, loop, target, progress=Progress(self.count, self.count, "fitting")
            )
        self._begin_leg(ctx, target, self._target(j + 1))
        return self._hold(ctx, loop, target, progress=progress)

    def _begin_leg(self, ctx: Context, start: np.ndarray, end: np.ndarray) -> None:
        """A raised-cosine leg: Δl(s) = Δl·(1 − cos πs)/2, peak speed πΔl/2T within the
        commissioning share f of the cable limits, and in pose space peak speed πΔq/2T and
        acceleration π²Δq/2T² within f of the move limits: the platform's d'Alembert
        force m·q̈ stays a move's (SkyCam's ±1 m in 0.5 s was 20 m/s², 69 N on a 3.5 kg
        camera held at 42 N a cable: two cables slack)."""
        g = self.model.geometry
        delta = inverse_kinematics(g, end).lengths_m - inverse_kinematics(g, start).lengths_m
        share = self.commissioning.speed_fraction
        moved = np.abs(end - start)
        duration = max(
            SHORTEST_LEG_S,
            float(np.max(np.pi * np.abs(delta) / (2 * share * ctx.velocity_limit_m_s))),
            float(np.max(np.pi * moved / (2 * share * self._pose_limits.velocity))),
            float(np.max(np.pi * np.sqrt(moved / (2 * share * self._pose_limits.acceleration)))),
        )
        self._leg, self._s, self._pace = (duration, delta, start, end), 0.0, 1.0
        self._phase = _Phase.LEG

    def pace(self, error_N: np.ndarray, period_s: float) -> float:
        """Share of the planned pace for this tick: a target of 1 while every tension is
        within the pretension tolerance of its desired value, tolerance / |e|max beyond it
        (not below :data:`SLOWEST_PACE`), dropped to at once and recovered to slowly
        (:data:`PACE_RECOVERY_S`). The legs are planned in cable space on the profile's
        Jacobian at the assumed pose; anywhere else in the homing box they stretch or slacken
        the cables by (J(q) − J(q̂))·Δq, which the tension loop holds at e = δv/g, so the
        mismatch velocity δv is slowed until the loop keeps up (room: 127 kN/m cables, a
        0.5 s leg 0.1 m off home pulled every cable 15–35 N off its desired and one slack)."""
        worst = float(np.max(np.abs(error_N), initial=0.0))
        tolerance = self.control.pretension_tolerance_N
        target = 1.0 if worst <= tolerance else max(SLOWEST_PACE, tolerance / worst)
        if target < self._pace:
            self._pace = target
        else:
            self._pace += (target - self._pace) * min(1.0, period_s / PACE_RECOVERY_S)
        return self._pace

    def _leg_step(self, ctx: Context, loop: np.ndarray, error: np.ndarray) -> Step:
        assert self._leg is not None
        duration, delta, start, end = self._leg
        if self._s >= 1.0:
            self._phase = _Phase.MEASURE
            self.meter.begin(ctx.now_s)
            return self._hold(ctx, loop, end)
        pace = self.pace(error, ctx.period_s)
        s = self._s
        self._s = min(1.0, s + pace * ctx.period_s / duration)
        feed = pace * delta * (np.pi / (2 * duration)) * np.sin(np.pi * s)
        pose = start + 0.5 * (1.0 - np.cos(np.pi * s)) * (end - start)
        return self._hold(ctx, loop + feed, pose)

    def _solve_step(self, ctx: Context, loop: np.ndarray) -> Step:
        target = self._target(self.count)
        if not self._future.done():
            return self._hold(ctx, loop, target)
        try:
            fit: Fit = self._future.result()
        except UnidentifiableError as error:
            return self._hold(ctx, loop, target, Outcome.FAILED, f"{self.name}: {error}")
        vague = self._vague(fit)
        if vague is not None:
            return self._hold(ctx, loop, target, Outcome.FAILED, f"{self.name}: {vague}")
        found = Found(fit.poses[-1].copy(), fit.offsets_m.copy())
        report = self.report(fit)  # once: re-tension adds its creep to the running sum
        message = self.summary(fit, report)
        return self._hold(ctx, loop, target, Outcome.DONE, message, report=report, found=found)

    def _hold(
        self,
        ctx: Context,
        velocity: np.ndarray,
        pose: np.ndarray,
        outcome: Outcome = Outcome.RUNNING,
        message: str = "",
        progress: Progress | None = None,
        report: dict[str, Any] | None = None,
        found: Found | None = None,
    ) -> Step:
        limit = ctx.velocity_limit_m_s
        return Step(
            np.clip(velocity, -limit, limit),
            pose,
            outcome=outcome,
            message=message,
            progress=progress,
            report=report or {},
            found=found,
            taut=bool(self._samples),  # the first rest measurement took the slack up
        )

    def _vague(self, fit: Fit) -> str | None:
        """Why the fit's pose is no better known than the homing box it started from: a
        coordinate's 3σ (the fit's covariance from its residuals) wider than
        ``commissioning.homing_box_m`` / ``homing_box_rad``. SkyCam's 80 m cables homed
        with 1 m excursions fitted 5.5 µm rms and put z 0.74 m off, at σ_z = 0.21 m: the
        lengths trade a height change against the four offsets almost exactly."""
        c, dim = self.commissioning, self.model.pattern.dim
        last = self.count - 1
        for k, axis in enumerate(self.model.pattern.pose_names):
            spread = 3.0 * fit.std[f"pose{last}.{axis}"]
            box, field, unit = (
                (c.homing_box_m, "homing_box_m", "m")
                if k < dim
                else (c.homing_box_rad, "homing_box_rad", "rad")
            )
            if not spread <= box:
                return (
                    f"the fit leaves {axis} uncertain to ±{spread:.3g} {unit} (3σ), wider "
                    f"than commissioning.{field} ±{box:g} {unit}: these excursions "
                    f"(commissioning.excursion_m {c.excursion_m:g} m) do not fix the pose on "
                    f"this robot; nothing was referenced"
                )
        return None

    def summary(self, fit: Fit, report: dict[str, Any]) -> str:
        return (
            f"{self.name}: pose {np.round(fit.poses[-1], 4).tolist()} from {self.count} rest "
            f"poses (rms residual {fit.residual_rms_m * 1e6:.1f} µm)"
        )

    def report(self, fit: Fit) -> dict[str, Any]:
        names, axes = self.model.cable_names, self.model.pattern.pose_names
        last = self.count - 1
        return {
            "procedure": self.name,
            "pose": fit.poses[-1].tolist(),
            "pose_std": {a: fit.std[f"pose{last}.{a}"] for a in axes},
            "offsets_m": dict(zip(names, fit.offsets_m.tolist(), strict=True)),
            "rest_poses": self.count,
            "residual_rms_m": fit.residual_rms_m,
            "residual_before_rms_m": float(np.sqrt(np.mean(fit.residual_before_m**2))),
            "condition": fit.condition,
            "iterations": fit.iterations,
        }


class Retension(Home):
    """Homing again from where the platform holds: the offsets found minus those in use
    are each cable's creep (m, + longer) since the last reference; adding them to the
    cumulative creep since the calibration, a cable past ``creep_inspect_fraction`` of its
    length is named in ``inspect``."""

    name = "retension"

    def __init__(
        self,
        model: RobotModel,
        control: Control,
        commissioning: Commissioning,
        cumulative_m: np.ndarray | None = None,
    ) -> None:
        super().__init__(model, control, commissioning)
        n = model.n_cables
        self.cumulative_m = np.zeros(n) if cumulative_m is None else cumulative_m
        """(N,) creep since the geometric calibration, updated in place on each report."""
        self._in_use = np.zeros(n)

    def start(self, ctx: Context) -> str | None:
        if not ctx.homed:
            return (
                "the lengths were referenced at the assumed home pose, never found: home "
                "first (creep is measured against a found reference)"
            )
        self._in_use = ctx.unstretched_m - ctx.drum_length_m
        return super().start(ctx)

    def summary(self, fit: Fit, report: dict[str, Any]) -> str:
        creep = max(report["creep_m"].values(), key=abs)
        text = f"{super().summary(fit, report)}; creep up to {creep * 1e3:.2f} mm"
        return text + "".join(f"; {line}" for line in report["inspect"])

    def report(self, fit: Fit) -> dict[str, Any]:
        out = super().report(fit)
        names = self.model.cable_names
        creep = fit.offsets_m - self._in_use
        total = self.cumulative_m + creep
        length = inverse_kinematics(self.model.geometry, fit.poses[-1]).lengths_m
        limit = self.commissioning.creep_inspect_fraction * length
        self.cumulative_m[:] = total  # the cycle's running sum, for the next re-tension
        out["creep_m"] = dict(zip(names, creep.tolist(), strict=True))
        out["cumulative_creep_m"] = dict(zip(names, total.tolist(), strict=True))
        out["inspect"] = [
            f"{name}: creep {t * 1e3:.1f} mm is {100 * t / lv:.2f} % of its {lv:.2f} m "
            f"(limit {100 * self.commissioning.creep_inspect_fraction:g} %): inspect or "
            f"replace the cable"
            for name, t, lv, lim in zip(names, total, length, limit, strict=True)
            if abs(t) > lim
        ]
        return out
