"""Geometric self-calibration and load-cell calibration: tours of rest poses (DESIGN §8).

Both run in pose mode from a known pose along a route chosen inside the WFW
(:mod:`gateway.procedures.poses`), measure at rest at every pose, and fit off the tick:

* ``calibrate``: the base anchors (3N, gauge-fixed), optionally the platform anchors, and
  the N length offsets, from the drum-encoder lengths and tensions
  (:func:`gateway.model.identify.identify`). The route is refused before any motion when the
  poses leave a parameter unidentifiable (named).
* ``loadcells``: each cell's offset (and with ``gains`` its gain) from static equilibrium
  Aᵀt = −w_g at the estimated poses (:func:`gateway.model.identify.identify_loadcells`); a
  cell whose gain is off 1 by more than ``loadcell_gain_tolerance`` is flagged bad.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from gateway.model.identify import (
    Fit,
    LoadCellFit,
    RestSample,
    UnidentifiableError,
    design_condition,
    identify_loadcells,
)
from gateway.model.kinematics import inverse_kinematics
from gateway.pathcheck import PoseChecker
from gateway.procedures.base import Context, Outcome, Progress, Step
from gateway.procedures.poses import PosePlan, PoseRequest, plan_poses
from gateway.procedures.rest import FitRequest, RestMeter, solve
from gateway.profile.schema import Commissioning, Control
from gateway.robot import RobotModel


@dataclass(frozen=True)
class CalibrationRequest:
    poses: PoseRequest
    platform: bool = False
    geometric: bool = True
    """True: check the design's identifiability (calibrate); False: load cells."""


def plan_calibration(checker: PoseChecker, request: CalibrationRequest) -> PosePlan:
    """The route (off the tick), refused when it leaves a parameter unidentifiable."""
    plan = plan_poses(checker, request.poses)
    if plan.refused or not request.geometric:
        return plan
    model = checker.model
    tension = model.t_min_N + 0.25 * (model.t_max_N - model.t_min_N)
    try:
        design_condition(
            model.geometry,
            plan.poses,
            model.axial_stiffness_N,
            tension,
            model.cable_names,
            model.pattern.pose_names,
            platform=request.platform,
        )
    except UnidentifiableError as error:
        return PosePlan(plan.poses, str(error))
    return plan


class RestTour:
    """Go to each pose of ``route`` (pose mode), settle, average; the samples in order. A
    pose whose tensions do not settle is skipped (named in ``skipped``): the fit decides
    whether the rest still identify everything."""

    def __init__(self, control: Control, commissioning: Commissioning, name: str) -> None:
        self.meter = RestMeter(
            commissioning.settle_s, commissioning.average_s, control.pretension_tolerance_N
        )
        self.name = name
        self.route = np.empty((0, 0))
        self.samples: list[RestSample] = []
        self.skipped: list[str] = []
        self._k = 0
        self._sent = self._measuring = False

    def begin(self, route: np.ndarray) -> None:
        self.route, self.samples, self.skipped, self._k = route, [], [], 0
        self._sent = self._measuring = False

    @property
    def done(self) -> bool:
        return self._k == len(self.route)

    def step(self, ctx: Context, names: tuple[str, ...]) -> Step:
        k = self._k
        target = self.route[k]
        what = "measuring at rest" if self._measuring else "moving"
        progress = Progress(k + 1, len(self.route), what)
        if not self._sent:
            self._sent = True
            return Step(goto=target, progress=progress)
        if not ctx.arrived:
            return Step(progress=progress)
        if not self._measuring:
            self._measuring = True
            self.meter.begin(ctx.now_s)
        sample = self.meter.update(ctx, target)
        if sample is not None:
            self.samples.append(sample)
        elif self.meter.timed_out(ctx.now_s):
            worst, by = self.meter.worst(ctx)
            self.skipped.append(
                f"rest pose {k + 1} {np.round(target, 4).tolist()}: cable {names[worst]} not "
                f"steady ({by:.1f} N from its desired)"
            )
        else:
            return Step(progress=progress, still=self.meter.still)
        self._k += 1
        self._sent = self._measuring = False
        return Step(progress=progress)


class Calibrate:
    """Pose mode: the rest-pose tour, then the geometric fit (off the tick)."""

    name = "calibrate"
    pose_mode = True

    def __init__(
        self,
        model: RobotModel,
        control: Control,
        commissioning: Commissioning,
        route: np.ndarray,
        platform: bool = False,
    ) -> None:
        self.model, self.route, self.platform = model, route, platform
        self.tour = RestTour(control, commissioning, self.name)
        self._future: Any = None

    def start(self, ctx: Context) -> str | None:
        if not np.all(ctx.active):
            return "every cable must be active (a dropped cable has no length to fit)"
        self.tour.begin(self.route)
        self._future = None
        return None

    def step(self, ctx: Context) -> Step:
        m = self.model
        if not self.tour.done:
            step = self.tour.step(ctx, m.cable_names)
            if not self.tour.done or step.outcome is not Outcome.RUNNING:
                return step
            request = FitRequest.of(m, self.tour.samples, True, self.platform)
            self._future = ctx.offload(solve, request)
        if not self._future.done():
            return Step(progress=Progress(len(self.route), len(self.route), "fitting"))
        try:
            fit: Fit = self._future.result()
        except UnidentifiableError as error:
            return Step(outcome=Outcome.FAILED, message=f"{self.name}: {error}")
        return Step(outcome=Outcome.DONE, message=self.summary(fit), report=self.report(fit))

    def summary(self, fit: Fit) -> str:
        shift = np.linalg.norm(
            fit.geometry.base_anchors_m - self.model.geometry.base_anchors_m, axis=1
        )
        return (
            f"calibrate: {len(self.tour.samples)} rest poses, rms residual "
            f"{np.sqrt(np.mean(fit.residual_before_m**2)) * 1e3:.3f} → "
            f"{fit.residual_rms_m * 1e3:.4f} mm, anchors moved {shift.max() * 1e3:.2f} mm at "
            f"most, condition {fit.condition:.3g}"
        )

    def report(self, fit: Fit) -> dict[str, Any]:
        names = self.model.cable_names
        nominal = self.model.geometry
        base_std = [
            [fit.std[f"{c}.base_anchor.{'xyz'[j]}"] for j in range(nominal.base_anchors_m.shape[1])]
            for c in names
        ]
        out: dict[str, Any] = {
            "procedure": self.name,
            "rest_poses": len(self.tour.samples),
            "poses": fit.poses.tolist(),
            "base_anchors_m": {
                c: a.tolist() for c, a in zip(names, fit.geometry.base_anchors_m, strict=True)
            },
            "nominal_base_anchors_m": {
                c: a.tolist() for c, a in zip(names, nominal.base_anchors_m, strict=True)
            },
            "base_anchor_std_m": dict(zip(names, base_std, strict=True)),
            "offsets_m": dict(zip(names, fit.offsets_m.tolist(), strict=True)),
            "residual_rms_m": fit.residual_rms_m,
            "residual_before_rms_m": float(np.sqrt(np.mean(fit.residual_before_m**2))),
            "residual_before_m": fit.residual_before_m.tolist(),
            "residual_after_m": fit.residual_after_m.tolist(),
            "condition": fit.condition,
            "iterations": fit.iterations,
            "skipped": self.tour.skipped,
        }
        if self.platform:
            out["platform_anchors_m"] = {
                c: a.tolist() for c, a in zip(names, fit.geometry.platform_anchors_m, strict=True)
            }
            dim = nominal.platform_anchors_m.shape[1]
            out["platform_anchor_std_m"] = {
                c: [fit.std[f"{c}.platform_anchor.{'xyz'[j]}"] for j in range(dim)] for c in names
            }
        return out


class LoadCells:
    """Pose mode: the rest-pose tour, then each cell's offset and gain from equilibrium
    Aᵀt = −w, w the platform's weight and the declared payload's."""

    name = "loadcells"
    pose_mode = True

    def __init__(
        self,
        model: RobotModel,
        control: Control,
        commissioning: Commissioning,
        route: np.ndarray,
        gains: bool = False,
        payload_kg: float = 0.0,
    ) -> None:
        """``payload_kg``: declared at the COM (the ``payload`` command): its weight is part
        of the wrench the cells balance."""
        self.model, self.route, self.commissioning = model, route, commissioning
        self.gains, self.payload_kg = gains, payload_kg
        self.tour = RestTour(control, commissioning, self.name)

    def start(self, ctx: Context) -> str | None:
        n, dof, k = self.model.n_cables, self.model.pattern.dof, len(self.route)
        unknowns = 2 * n if self.gains else n
        if k * dof < unknowns:
            return (
                f"{k} rest poses give {k * dof} equilibrium equations for {unknowns} "
                f"unknowns: give at least {-(-unknowns // dof)} poses"
            )
        if not np.all(ctx.active):
            return "every cable must be active"
        self.tour.begin(self.route)
        return None

    def step(self, ctx: Context) -> Step:
        step = self.tour.step(ctx, self.model.cable_names)
        if not self.tour.done or step.outcome is not Outcome.RUNNING:
            return step
        m = self.model
        samples = self.tour.samples
        poses = [s.pose_estimate if s.pose_estimate is not None else s.pose_cmd for s in samples]
        structure = [inverse_kinematics(m.geometry, q).structure_matrix for q in poses]
        wrench = [m.rest_wrench(q, self.payload_kg) for q in poses]
        try:
            fit = identify_loadcells(
                structure, wrench, [s.cell_N for s in samples], gains=self.gains
            )
        except UnidentifiableError as error:
            return Step(outcome=Outcome.FAILED, message=f"{self.name}: {error}")
        report = self.report(fit)
        bad = report["bad"]
        message = (
            f"loadcells: {len(samples)} rest poses, wrench residual "
            f"{fit.residual_before_N:.2f} → {fit.residual_rms_N:.2f} N rms"
            + (f"; bad: {', '.join(bad)}" if bad else "")
        )
        return Step(outcome=Outcome.DONE, message=message, report=report)

    def report(self, fit: LoadCellFit) -> dict[str, Any]:
        names = self.model.cable_names
        tolerance = self.commissioning.loadcell_gain_tolerance
        return {
            "procedure": self.name,
            "rest_poses": len(self.tour.samples),
            "payload_kg": self.payload_kg,
            "offset_N": dict(zip(names, fit.offset_N.tolist(), strict=True)),
            "gain": dict(zip(names, fit.gain.tolist(), strict=True)),
            "offset_std_N": dict(zip(names, fit.offset_std_N.tolist(), strict=True)),
            "gain_std": dict(zip(names, fit.gain_std.tolist(), strict=True)),
            "residual_rms_N": fit.residual_rms_N,
            "residual_before_rms_N": fit.residual_before_N,
            "skipped": self.tour.skipped,
            "bad": [
                f"{c}: gain {g:.3f} (tolerance ±{tolerance:g})"
                for c, g in zip(names, fit.gain, strict=True)
                if abs(g - 1.0) > tolerance
            ],
        }
