"""From drive feedback to per-cable views and a pose estimate (DESIGN §3, second step).

Lengths are referenced once (:meth:`Estimator.reference`): at that moment the platform is
taken to be at a known pose (homing) and each cable's unstretched length is its geometric
length there minus the stretch of its measured tension. Afterwards, per cable i:

* unstretched length from an encoder: L0 = L0_ref + ρ·(θ − θ_ref), ρ the helix length per
  drum radian, θ the drum angle seen by the drum encoder or by the motor encoder / gear;
* platform-side tension from the load cell at the winch: t = t_cell·e^{s·μθ}, the capstan
  loss of the routing (s = tanh(v / 1 mm/s) of the pay-out speed: the friction band is
  entered smoothly around rest);
* tension from the motor torque: t_winch = −(τ − J·α)·g/ρ (the drive holds the cable's
  pull on the drum; J·α the rotor's inertial torque of the commanded acceleration);
* geometric length from the unstretched one: l = L0·(1 + t/EA);
* pose: Levenberg–Marquardt forward kinematics on the drum-encoder lengths, warm-started
  at the last estimate; residuals l_measured − l(pose) per cable.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from drivers.driver import Feedback
from gateway.model.cable import (
    capstan_exponent,
    capstan_gains,
    stretched_length_m,
    unstretched_length_m,
)
from gateway.model.forward import ForwardResult, forward_kinematics
from gateway.model.kinematics import Geometry, inverse_kinematics
from gateway.robot import RobotModel
from gateway.safety.views import CableViews

FEED_FORWARD_RATED = 2.0
"""Largest rotor-inertia feed-forward, in rated torques (see :attr:`WinchConstants.
accel_limit_m_s2`)."""
LINEAR_TOL = 1e-4
"""FK's last-step length (m, rad) per tick: what it leaves (~|δ|²/l, ≤ 1e-8 m) is far
below the length noise of the views (µm), and the warm start is then one iteration."""


@dataclass(frozen=True, slots=True)
class WinchConstants:
    """(N,) per-cable constants of the winches, from the profile."""

    length_per_rad_m: np.ndarray
    gear_ratio: np.ndarray
    capstan_exponent: np.ndarray
    """Σ μ·θ over the routing."""
    inertia_kg_m2: np.ndarray
    level_wind_pitch_m: np.ndarray
    axial_stiffness_N: np.ndarray
    rated_torque_Nm: np.ndarray
    torque_per_tension_m: np.ndarray = field(init=False)
    """ρ/g: motor torque (N·m) per newton of cable pull on the drum."""
    rotor_per_accel_kg_m: np.ndarray = field(init=False)
    """J·g/ρ: motor torque (N·m) per m/s² of pay-out acceleration (the rotor's inertia)."""
    level_wind_per_rad_m: np.ndarray = field(init=False)
    """p/2π: carriage travel per drum radian (one groove pitch p per turn)."""
    accel_limit_m_s2: np.ndarray = field(init=False)
    """The pay-out acceleration whose rotor torque J·α is FEED_FORWARD_RATED × rated: the
    most a feed-forward asks (a servo's peak is 2–3× rated)."""

    def __post_init__(self) -> None:
        rho, g = self.length_per_rad_m, self.gear_ratio
        object.__setattr__(self, "torque_per_tension_m", rho / g)
        object.__setattr__(self, "rotor_per_accel_kg_m", self.inertia_kg_m2 * g / rho)
        object.__setattr__(self, "level_wind_per_rad_m", self.level_wind_pitch_m / (2 * np.pi))
        limit = FEED_FORWARD_RATED * self.rated_torque_Nm / self.rotor_per_accel_kg_m
        object.__setattr__(self, "accel_limit_m_s2", limit)
        self.capstan_gain(np.zeros_like(rho))  # loads the compiled gains now, not in a tick

    def level_wind_m(self, drum_rad: np.ndarray, ref_drum_rad: np.ndarray) -> np.ndarray:
        """Carriage travel (N,) from the reference: (θ − θ_ref)·p/2π, one pitch per turn."""
        return (drum_rad - ref_drum_rad) * self.level_wind_per_rad_m

    @classmethod
    def from_model(cls, model: RobotModel) -> WinchConstants:
        winches = [c.winch for c in model.profile.cables]
        return cls(
            model.drum_length_per_rad_m,
            np.array([w.gear_ratio for w in winches]),
            np.array(
                [
                    capstan_exponent(
                        np.array([g.wrap_angle_rad for g in w.routing]),
                        np.array([g.friction_coefficient for g in w.routing]),
                    )
                    for w in winches
                ]
            ),
            np.array([w.inertia_kg_m2 for w in winches]),
            np.array([w.level_wind_pitch_m for w in winches]),
            model.axial_stiffness_N,
            np.array([w.rated_torque_Nm for w in winches]),
        )

    def capstan_gain(self, payout_rate_m_s: np.ndarray) -> np.ndarray:
        """Platform-side over winch-side tension, e^{tanh(v/1 mm/s)·μθ} (N,)."""
        return capstan_gains(np.asarray(payout_rate_m_s, dtype=float), self.capstan_exponent)

    def rotor_torque_Nm(self, payout_accel_m_s2: np.ndarray) -> np.ndarray:
        """J·α of the rotor for a pay-out acceleration a: α = a·g/ρ (N,)."""
        return self.rotor_per_accel_kg_m * payout_accel_m_s2

    def winch_torque_Nm(
        self, tension_winch_N: np.ndarray, payout_accel_m_s2: np.ndarray
    ) -> np.ndarray:
        """Motor torque that holds t_winch and accelerates the rotor: −t·ρ/g + J·α."""
        return self.rotor_torque_Nm(payout_accel_m_s2) - tension_winch_N * self.torque_per_tension_m

    def winch_tension_N(self, torque_Nm: np.ndarray, payout_accel_m_s2: np.ndarray) -> np.ndarray:
        """The inverse of :meth:`winch_torque_Nm`: t_winch = −(τ − J·α)·g/ρ."""
        return (self.rotor_torque_Nm(payout_accel_m_s2) - torque_Nm) / self.torque_per_tension_m


@dataclass(frozen=True, slots=True)
class Reference:
    """Encoder readings (N,) and unstretched lengths (N,) at the homing pose."""

    pose: np.ndarray
    drum_rad: np.ndarray
    motor_rad: np.ndarray
    level_wind_m: np.ndarray
    unstretched_m: np.ndarray


class Estimator:
    """Per-tick views of every cable and the FK pose estimate."""

    def __init__(self, model: RobotModel) -> None:
        self.model = model
        self.winch = WinchConstants.from_model(model)
        self.n = model.n_cables
        self.ref: Reference | None = None
        self.pose = model.home_pose.copy()
        self._previous_pose = self.pose
        """The estimate one tick earlier (the warm start extrapolates from the two)."""
        self.fk: ForwardResult | None = None
        self._subsets: dict[bytes, Geometry] = {}

    def _geometry_of(self, active: np.ndarray) -> Geometry:
        """The geometry of the active cables (a dropped cable has no length to fit)."""
        key = active.tobytes()
        if key not in self._subsets:
            g = self.model.geometry
            self._subsets[key] = Geometry(
                g.pattern, g.base_anchors_m[active], g.platform_anchors_m[active]
            )
        return self._subsets[key]

    def reference(self, feedback: Feedback, pose: np.ndarray) -> Reference:
        """Take the platform to be at ``pose`` now (homing): fix every cable's length."""
        n = self.n
        tension = np.nan_to_num(feedback.tension_N[:n]) * self.winch.capstan_gain(np.zeros(n))
        lengths = inverse_kinematics(self.model.geometry, pose).lengths_m
        self.ref = Reference(
            np.asarray(pose, float).copy(),
            feedback.drum_angle_rad[:n].copy(),
            feedback.position[:n].copy(),
            feedback.position[n:].copy(),
            unstretched_length_m(lengths, tension, self.winch.axial_stiffness_N),
        )
        self.pose = self._previous_pose = self.ref.pose.copy()
        return self.ref

    def unstretched_m(self, drum_rad: np.ndarray) -> np.ndarray:
        """L0 (N,) for drum angles (N,) on the reference."""
        ref = self.ref
        assert ref is not None, "reference() first"
        return ref.unstretched_m + self.winch.length_per_rad_m * (drum_rad - ref.drum_rad)

    def motor_unstretched_m(self, motor_drum_rad: np.ndarray) -> np.ndarray:
        """L0 (N,) for the drum angles the motor encoders give (N,), on the same reference
        lengths, so that the two encoders agree at homing."""
        ref = self.ref
        assert ref is not None, "reference() first"
        return ref.unstretched_m + self.winch.length_per_rad_m * (motor_drum_rad - ref.motor_rad)

    def motor_angle_for(self, unstretched_m: np.ndarray) -> np.ndarray:
        """The inverse of :meth:`motor_unstretched_m`: the motor-side drum angle (N,) that
        gives the unstretched lengths (N,) — what a position setpoint commands."""
        ref = self.ref
        assert ref is not None, "reference() first"
        return ref.motor_rad + (unstretched_m - ref.unstretched_m) / self.winch.length_per_rad_m

    def views(
        self,
        feedback: Feedback,
        payout_rate_m_s: np.ndarray,
        payout_accel_m_s2: np.ndarray,
        tension_desired_N: np.ndarray,
        active: np.ndarray,
        use_torque: np.ndarray,
    ) -> CableViews:
        """Views of this tick; ``payout_*`` (N,) from the setpoints (the drives follow them
        within their bandwidth), ``use_torque`` (N,) where the load cell is degraded.

        The two encoder lengths differ, after homing, by slip, backlash or an encoder
        fault."""
        n, w = self.n, self.winch
        gain = w.capstan_gain(payout_rate_m_s)
        cell = feedback.tension_N[:n] * gain
        torque = w.winch_tension_N(feedback.torque_Nm[:n], payout_accel_m_s2) * gain
        drum = self.unstretched_m(feedback.drum_angle_rad[:n])
        motor = self.motor_unstretched_m(feedback.position[:n])
        best = np.where(use_torque | ~np.isfinite(cell), torque, cell)
        measured = stretched_length_m(
            drum, np.where(np.isfinite(best), best, 0.0), w.axial_stiffness_N
        )
        start = 2.0 * self.pose - self._previous_pose  # constant-velocity prediction
        count, dof = np.count_nonzero(active), self.model.pattern.dof
        every = count == n
        if count < dof:  # the pose is not determined: keep the last, say why
            fk = ForwardResult(
                self.pose.copy(),
                np.full(count, np.nan),
                0,
                False,
                f"{count} active cables cannot fix {dof} pose coordinates",
            )
        else:
            fk = forward_kinematics(
                self.model.geometry if every else self._geometry_of(active),
                measured if every else measured[active],
                start,
                linear_tol=LINEAR_TOL,
            )
        if fk.converged:  # a converged pose is finite (NaN fails every LM acceptance test)
            self._previous_pose, self.pose = self.pose, fk.pose
        elif np.isfinite(fk.pose).all():
            self._previous_pose = self.pose = fk.pose
        self.fk = fk
        if every:
            residuals = fk.residuals_m
        else:
            residuals = np.full(n, np.nan)
            residuals[active] = fk.residuals_m
        return CableViews(
            feedback.time_s,
            cell,
            torque,
            tension_desired_N,
            drum,
            motor,
            residuals,
            feedback.fresh[:n] & feedback.fresh_aux[:n],
            active,
            feedback.tension_N[:n],
        )
