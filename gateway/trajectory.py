"""Jerk-limited trajectories (ruckig): pose space for moves and jogs, cable space for
pretension and cable jog.

A plan is a ruckig ``Trajectory`` computed once from the current state (position, velocity,
acceleration) to a target, then sampled at the tick: time-optimal under the velocity,
acceleration and jerk limits, all axes synchronised to arrive together. Velocity plans
(jogs, stops) reach a target velocity and then keep it (ruckig extrapolates past the end
with the final state, so a stop plan rests at its end).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from ruckig import ControlInterface, InputParameter, Result, Ruckig, RuckigError, Trajectory

from gateway.model.pose import MotionPattern
from gateway.profile.schema import PoseLimits


class PlanError(ValueError):
    """ruckig could not plan: the message names the input that it rejected."""


LIMIT_SHAVES = (1e-9, 1e-7)
"""Relative amounts every limit is lowered by, in turn, when ruckig fails. A distance a
rounding below 2·a³/j² (the boundary between its profiles with and without a
constant-acceleration phase) is solved by neither: ruckig 0.19 fails in its step 1 on 13 %
of moves of 0.02 ± 2e-16 from rest at a, j = 1, 10, the default of every shipped profile
(room refused a user's move of exactly 0.02 rad in roll). Lowering v, a and j by ε moves
the boundary by ε of itself, far from the rounding; the plan stays within the limits."""


@dataclass(frozen=True, slots=True)
class Limits:
    """Per-axis (n,) velocity, acceleration and jerk limits (SI per axis)."""

    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray

    @classmethod
    def for_pose(cls, pattern: MotionPattern, limits: PoseLimits) -> Limits:
        """Translation axes get the linear limits, rotation axes the angular ones."""
        dim, dof = pattern.dim, pattern.dof

        def axes(linear: float, angular: float) -> np.ndarray:
            return np.array([linear] * dim + [angular] * (dof - dim))

        return cls(
            axes(limits.linear_velocity_m_s, limits.angular_velocity_rad_s),
            axes(limits.linear_acceleration_m_s2, limits.angular_acceleration_rad_s2),
            axes(limits.linear_jerk_m_s3, limits.angular_jerk_rad_s3),
        )

    def gentler(self, fraction: float) -> Limits:
        """Acceleration and jerk times ``fraction``, velocity times its square root: every
        term of the platform's inertial wrench (m·a, I·α, ω×Iω) scales by ``fraction``."""
        return Limits(
            self.velocity * math.sqrt(fraction), self.acceleration * fraction, self.jerk * fraction
        )

    def scaled(self, fraction: float) -> Limits:
        """Every limit times ``fraction`` (a slower, gentler move)."""
        return Limits(self.velocity * fraction, self.acceleration * fraction, self.jerk * fraction)


class Sample(NamedTuple):
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray


@dataclass(frozen=True, slots=True)
class Goal:
    """What a plan is for: rest at ``target``, or reach ``velocity``, under ``limits``."""

    limits: Limits
    target: np.ndarray | None = None
    velocity: np.ndarray | None = None


class Plan:
    """One ruckig trajectory with its start time on the cycle clock, and its goal (to plan
    it again from another state, :meth:`Planner.resume`)."""

    def __init__(self, trajectory: Trajectory, start_s: float, goal: Goal) -> None:
        self.trajectory = trajectory
        self.start_s = start_s
        self.duration_s = float(trajectory.duration)
        self.goal = goal

    def at(self, time_s: float) -> Sample:
        p, v, a = self.trajectory.at_time(max(0.0, time_s - self.start_s))
        return Sample(np.array(p), np.array(v), np.array(a))

    def done(self, time_s: float) -> bool:
        return time_s - self.start_s >= self.duration_s

    def progress(self, time_s: float) -> float:
        """Fraction of the plan's duration elapsed, in [0, 1]."""
        if self.duration_s <= 0:
            return 1.0
        return min(1.0, max(0.0, (time_s - self.start_s) / self.duration_s))


class Planner:
    """A ruckig instance for n axes, set up once and reused for every plan."""

    def __init__(self, n: int) -> None:
        self.n = n
        self._otg = Ruckig(n)
        self._input = InputParameter(n)

    def _calculate(self, start: Sample, start_s: float, goal: Goal) -> Plan:
        inp = self._input
        inp.current_position = start.position.tolist()
        inp.current_velocity = start.velocity.tolist()
        inp.current_acceleration = start.acceleration.tolist()
        trajectory = Trajectory(self.n)
        failure = ""
        for shave in (0.0, *LIMIT_SHAVES):
            limits = goal.limits.scaled(1.0 - shave)
            inp.max_velocity = limits.velocity.tolist()
            inp.max_acceleration = limits.acceleration.tolist()
            inp.max_jerk = limits.jerk.tolist()
            try:
                result = self._otg.calculate(inp, trajectory)
            except RuckigError as error:
                failure = str(error).strip()
                continue
            if result in (Result.Working, Result.Finished):
                return Plan(trajectory, start_s, goal)
            failure = result.name
        raise PlanError(f"ruckig could not plan ({failure})")

    def to_position(
        self, start: Sample, target: np.ndarray, limits: Limits, start_s: float
    ) -> Plan:
        """Time-optimal, synchronised, to rest at ``target``."""
        inp = self._input
        inp.control_interface = ControlInterface.Position
        goal = np.asarray(target, dtype=float)
        inp.target_position = goal.tolist()
        inp.target_velocity = [0.0] * self.n
        inp.target_acceleration = [0.0] * self.n
        return self._calculate(start, start_s, Goal(limits, target=goal))

    def to_velocity(
        self, start: Sample, velocity: np.ndarray, limits: Limits, start_s: float
    ) -> Plan:
        """Reach ``velocity`` (a stop: zeros) as fast as the limits allow, then keep it."""
        inp = self._input
        inp.control_interface = ControlInterface.Velocity
        goal = np.asarray(velocity, dtype=float)
        inp.target_velocity = goal.tolist()
        inp.target_acceleration = [0.0] * self.n
        return self._calculate(start, start_s, Goal(limits, velocity=goal))

    def resume(self, plan: Plan, start: Sample, start_s: float) -> Plan:
        """``plan``'s goal under its limits, planned again from ``start`` at ``start_s``."""
        goal = plan.goal
        if goal.target is not None:
            return self.to_position(start, goal.target, goal.limits, start_s)
        assert goal.velocity is not None
        return self.to_velocity(start, goal.velocity, goal.limits, start_s)


def hold_plan(planner: Planner, position: np.ndarray, start_s: float) -> Plan:
    """A plan that stays at ``position`` (zero duration)."""
    rest = Sample(np.asarray(position, float), np.zeros(planner.n), np.zeros(planner.n))
    ones = np.ones(planner.n)
    return planner.to_velocity(rest, np.zeros(planner.n), Limits(ones, ones, ones), start_s)


def sample_times(plan: Plan, period_s: float) -> np.ndarray:
    """Tick times over the whole plan (both ends included), for the path check."""
    count = max(1, math.ceil(plan.duration_s / period_s))
    return plan.start_s + np.minimum(np.arange(count + 1) * period_s, plan.duration_s)
