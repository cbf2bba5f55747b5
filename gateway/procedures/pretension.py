"""Pretension: take up the slack until every cable carries its distributed tension; then,
on lengths referenced at the assumed parking pose, locate the platform from the tensions'
equilibrium (:mod:`gateway.model.restpose`) and reference them there."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum, auto
from typing import Any

import numpy as np

from gateway.model.kinematics import inverse_kinematics
from gateway.model.restpose import StaticPose, static_pose, survey_covariance
from gateway.procedures.base import Context, Found, Outcome, Step
from gateway.procedures.rest import RestMeter
from gateway.profile.schema import Commissioning, Control
from gateway.robot import RobotModel

LOOP_GAIN = 0.05
"""Largest tension-loop gain per tick k·g·T (see :func:`tension_loop`)."""
SETTLED_S = 0.2
"""How long every cable must stay within tolerance."""
STANDARD_GRAVITY_M_S2 = 9.80665
UNIFORM_SIGMA = 1.0 / np.sqrt(3.0)
"""σ of a uniform distribution on ± 1."""
PLAUSIBLE_SIGMAS = 3.0
"""A located pose further than this many prior σ from the assumed pose (the parking pose,
or where the lengths place a platform stopped away from it) is not taken (a load the model
lacks, a wrong mass): the assumed pose is kept and the reason said."""


def tension_loop(ctx: Context, control: Control) -> tuple[np.ndarray, np.ndarray]:
    """Per-cable velocity v = g·(t − t_des) (N,), and the error t − t_des (N,; 0 on dropped
    cables). The tension changes by k·g·T·e per tick (k = EA/l): g is the profile's gain,
    capped so that k·g·T stays at :data:`LOOP_GAIN`, which converges without ringing at
    every rate (ipanema1 at 250 Hz rang ±15 N and never settled at k·g·T = 0.18)."""
    error = np.where(ctx.active, ctx.tension_N - ctx.tension_desired_N, 0.0)
    gain = np.minimum(
        control.pretension_gain_m_per_N_s, LOOP_GAIN / (ctx.stiffness_N_m * ctx.period_s)
    )
    return gain * error, error


@dataclass(frozen=True)
class LocateRequest:
    """A located pose to fit off the tick (:func:`locate`): picklable."""

    tension_N: np.ndarray
    tension_var_N2: np.ndarray
    drum_length_m: np.ndarray
    prior: np.ndarray
    prior_sigma: np.ndarray
    base_sigma_m: float
    platform_sigma_m: float
    payload_kg: float


@dataclass(frozen=True)
class Located:
    fit: StaticPose
    offsets_m: np.ndarray
    """(N,) c = l(q)/(1 + t/EA) − ρθ: the unstretched length at drum angle 0."""


def locate(checker: Any, request: LocateRequest) -> Located:
    """The pose at rest from the equilibrium fused with the parking prior, and the length
    offsets that reference the drums on it (in the path-check worker: its model)."""
    model: RobotModel = checker.model
    r = request
    survey = survey_covariance(
        model, r.prior, r.tension_N, r.base_sigma_m, r.platform_sigma_m, r.payload_kg
    )
    fit = static_pose(
        model, r.tension_N, r.tension_var_N2, r.prior, r.prior_sigma, survey, r.payload_kg
    )
    lengths = inverse_kinematics(model.geometry, fit.pose).lengths_m
    offsets = lengths / (1.0 + r.tension_N / model.axial_stiffness_N) - r.drum_length_m
    return Located(fit, offsets)


class _Phase(Enum):
    TENSION = auto()
    MEASURE = auto()
    LOCATE = auto()


@dataclass(frozen=True)
class Locating:
    """What pretension needs to locate the platform: the parking tolerance and the anchor
    survey (the profile's ``commissioning``), the model's rotation split and the payload
    declared now. The routing's friction is kinetic (smoothed over ±1 mm/s, as
    :mod:`gateway.estimate` models it): at rest the load cell reads the platform's tension,
    so the rest average carries only its noise; a routing with stiction would hold up to
    ±(e^{μθ} − 1) of it and make the equilibrium worth less than this assumes."""

    commissioning: Commissioning
    dim: int
    dof: int
    payload_kg: Callable[[], float]

    def prior_sigma(self) -> np.ndarray:
        c = self.commissioning
        box = np.r_[np.full(self.dim, c.parking_m), np.full(self.dof - self.dim, c.parking_rad)]
        return box * UNIFORM_SIGMA


class Pretension:
    """The tension loop (:func:`tension_loop`) within the cable limits; settled when every
    active cable is within ``pretension_tolerance_N`` for :data:`SETTLED_S`, failed after
    ``pretension_timeout_s``. Settled on lengths referenced at the assumed pose (not homed)
    and with ``locating``, it holds the drums still (a tension loop would pay out at ~1 mm/s,
    inside the routing's friction band), lets them settle (``commissioning.settle_s``),
    averages the tensions at rest (``commissioning.average_s``) and takes the platform to be
    where their equilibrium and the parking prior put it (the assumed pose was up to ±5 mm,
    ±4 mrad off: every move by as much)."""

    name = "pretension"
    pose_mode = False

    def __init__(
        self,
        control: Control,
        names: tuple[str, ...],
        unexplained: Callable[[np.ndarray, np.ndarray], float] | None = None,
        locating: Locating | None = None,
    ) -> None:
        """``unexplained(pose, tensions)``: the upward force (N) the tensions (N,) at the
        pose (dof,) hold beyond the platform's weight and the declared payload, for the
        reason of a timeout (and to not locate on a load nobody declared)."""
        self.control, self.names, self.unexplained = control, names, unexplained
        self.locating = locating
        average_s = locating.commissioning.average_s if locating else 0.0
        settle_s = locating.commissioning.settle_s if locating else 0.0
        self.meter = RestMeter(settle_s, average_s, control.pretension_tolerance_N)
        self._started_s = 0.0
        self._within_since: float | None = None
        self._phase = _Phase.TENSION
        self._future: Any = None
        self._prior = np.zeros(0)

    def start(self, ctx: Context) -> str | None:
        self._started_s, self._within_since = ctx.now_s, None
        self._phase, self._future = _Phase.TENSION, None
        return None

    def step(self, ctx: Context) -> Step:
        if self._phase is not _Phase.TENSION:  # held still: no pay-out, no capstan band
            still = np.zeros(len(self.names))
            if self._phase is _Phase.MEASURE:
                return self._measure(ctx, still)
            return self._located(ctx, still)
        c = self.control
        velocity, error = tension_loop(ctx, c)
        limit = ctx.velocity_limit_m_s
        velocity = np.clip(velocity, -limit, limit)
        if not np.all(np.abs(error) < c.pretension_tolerance_N):
            self._within_since = None
        elif self._within_since is None:
            self._within_since = ctx.now_s
        if self._within_since is not None and ctx.now_s - self._within_since >= SETTLED_S:
            why_not = self._why_not_locate(ctx)
            if why_not is None:
                self._phase, self._prior = _Phase.MEASURE, ctx.held_pose.copy()
                self.meter.begin(ctx.now_s)
                return Step(velocity)
            return Step(
                velocity,
                outcome=Outcome.DONE,
                message="every cable at its distributed tension" + why_not,
            )
        if ctx.now_s - self._started_s > c.pretension_timeout_s:
            worst = int(np.argmax(np.abs(error)))
            return Step(
                velocity,
                outcome=Outcome.FAILED,
                message=f"pretension timed out after {c.pretension_timeout_s:g} s: cable "
                f"{self.names[worst]} at {ctx.tension_N[worst]:.1f} N, wants "
                f"{ctx.tension_desired_N[worst]:.1f} N" + self._load_hint(ctx),
            )
        return Step(velocity)

    def _why_not_locate(self, ctx: Context) -> str | None:
        """None to locate; else what the done message adds ("" when there is nothing to
        locate: homed, or no locating)."""
        if self.locating is None or ctx.homed:
            return ""
        if not np.all(ctx.active):
            return "; not located (a dropped cable)"
        hint = self._load_hint(ctx)
        return f"; not located at rest{hint}" if hint else None

    def _measure(self, ctx: Context, velocity: np.ndarray) -> Step:
        assert self.locating is not None
        sample = self.meter.update(ctx, self._prior)
        if sample is None:
            return Step(velocity)
        assert sample.tension_var_N2 is not None
        c = self.locating.commissioning
        request = LocateRequest(
            sample.tension_N,
            sample.tension_var_N2,
            sample.drum_length_m,
            self._prior,
            self.locating.prior_sigma(),
            c.anchor_survey_m * UNIFORM_SIGMA,
            c.platform_anchor_survey_m * UNIFORM_SIGMA,
            self.locating.payload_kg(),
        )
        self._future = ctx.offload(locate, request)
        self._phase = _Phase.LOCATE
        return Step(velocity)

    def _located(self, ctx: Context, velocity: np.ndarray) -> Step:
        assert self.locating is not None
        if not self._future.done():
            return Step(velocity)
        done = "every cable at its distributed tension"
        try:
            located: Located = self._future.result()
        except (np.linalg.LinAlgError, ValueError) as error:
            return Step(velocity, outcome=Outcome.DONE, message=f"{done}; not located: {error}")
        fit = located.fit
        shift = fit.pose - self._prior
        dim = self.locating.dim
        moved = f"{np.linalg.norm(shift[:dim]) * 1e3:.1f} mm" + (
            f", {np.max(np.abs(shift[dim:])) * 1e3:.1f} mrad" if shift.size > dim else ""
        )
        sigma = f"σ {np.max(fit.sigma[:dim]) * 1e3:.1f} mm" + (
            f", {np.max(fit.sigma[dim:]) * 1e3:.1f} mrad" if shift.size > dim else ""
        )
        if np.any(np.abs(shift) > PLAUSIBLE_SIGMAS * fit.prior_sigma):
            return Step(
                velocity,
                outcome=Outcome.DONE,
                message=f"{done}; not located: the tensions' equilibrium is {moved} from the "
                f"assumed pose, beyond {PLAUSIBLE_SIGMAS:g} σ of the parking tolerance "
                "(commissioning.parking_m/_rad): a load or mass the profile lacks?",
            )
        return Step(
            velocity,
            outcome=Outcome.DONE,
            message=f"{done}; located from the tensions' equilibrium {moved} from the "
            f"assumed pose ({sigma})",
            found=Found(fit.pose, located.offsets_m, homed=False),
        )

    def _load_hint(self, ctx: Context) -> str:
        """What the tensions say of a load nobody declared: Aᵀt + w_ext ≠ 0 at the pose."""
        if self.unexplained is None:
            return ""
        extra = self.unexplained(ctx.pose_estimate, np.where(ctx.active, ctx.tension_N, 0.0))
        if abs(extra) <= len(self.names) * self.control.pretension_tolerance_N:
            return ""
        kg = extra / STANDARD_GRAVITY_M_S2
        return (
            f"; the cables hold {extra:+.0f} N upward beyond the platform's weight and the "
            f"declared payload: a payload of about {kg:.1f} kg not declared (`payload`), or "
            "a load on the platform?"
        )
