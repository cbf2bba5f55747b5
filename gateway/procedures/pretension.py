"""Pretension: take up the slack until every cable carries its distributed tension."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from gateway.procedures.base import Context, Outcome, Step
from gateway.profile.schema import Control

LOOP_GAIN = 0.05
"""Largest tension-loop gain per tick k·g·T (see :func:`tension_loop`)."""
SETTLED_S = 0.2
"""How long every cable must stay within tolerance."""
STANDARD_GRAVITY_M_S2 = 9.80665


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


class Pretension:
    """The tension loop (:func:`tension_loop`) within the cable limits; done when every
    active cable is within ``pretension_tolerance_N`` for :data:`SETTLED_S`, failed after
    ``pretension_timeout_s``."""

    name = "pretension"
    pose_mode = False

    def __init__(
        self,
        control: Control,
        names: tuple[str, ...],
        unexplained: Callable[[np.ndarray, np.ndarray], float] | None = None,
    ) -> None:
        """``unexplained(pose, tensions)``: the upward force (N) the tensions (N,) at the
        pose (dof,) hold beyond the platform's weight and the declared payload, for the
        reason of a timeout."""
        self.control, self.names, self.unexplained = control, names, unexplained
        self._started_s = 0.0
        self._within_since: float | None = None

    def start(self, ctx: Context) -> str | None:
        self._started_s, self._within_since = ctx.now_s, None
        return None

    def step(self, ctx: Context) -> Step:
        c = self.control
        velocity, error = tension_loop(ctx, c)
        limit = ctx.velocity_limit_m_s
        velocity = np.clip(velocity, -limit, limit)
        if not np.all(np.abs(error) < c.pretension_tolerance_N):
            self._within_since = None
        elif self._within_since is None:
            self._within_since = ctx.now_s
        if self._within_since is not None and ctx.now_s - self._within_since >= SETTLED_S:
            return Step(
                velocity, outcome=Outcome.DONE, message="every cable at its distributed tension"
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
