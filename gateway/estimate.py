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
  at the last estimate; residuals l_measured − l(pose) per cable. The length commands and
  every take-over start from it (a pose the lengths agree with);
* platform pose: that FK along the directions the lengths hold, the tensions' equilibrium
  along those they hold tighter (:mod:`gateway.model.fusion`), while the cables hold the
  platform: what is published and recorded as the pose estimate.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit

from drivers.driver import Feedback
from gateway.model.cable import (
    capstan_exponent,
    capstan_gain,
    capstan_gains,
    unstretched_length_m,
)
from gateway.model.forward import (
    CONVERGED,
    MAX_CONDITION,
    MAX_ITERATIONS,
    RESIDUAL_TOL_M,
    STEP_TOL,
    ForwardResult,
    forward_kinematics,
    forward_result,
    levenberg_marquardt,
)
from gateway.model.fusion import PoseFusion, fuse_into
from gateway.model.holding import HeldPoseSpread, home_spread
from gateway.model.kinematics import Geometry, inverse_kinematics
from gateway.robot import RobotModel
from gateway.safety.views import CableViews

FEED_FORWARD_RATED = 2.0
"""Largest rotor-inertia feed-forward, in rated torques (see :attr:`WinchConstants.
accel_limit_m_s2`)."""
LINEAR_TOL = 1e-4
"""FK's last-step length (m, rad) per tick: what it leaves (~|δ|²/l, ≤ 1e-8 m) is far
below the length noise of the views (µm), and the warm start is then one iteration."""


@njit(cache=True)
def view_arrays(
    cell_N: np.ndarray,
    torque_Nm: np.ndarray,
    drum_rad: np.ndarray,
    motor_rad: np.ndarray,
    payout_rate_m_s: np.ndarray,
    payout_accel_m_s2: np.ndarray,
    use_torque: np.ndarray,
    constants: np.ndarray,
    reference: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The module docstring's per-cable equations in one pass over (N,) feedback:
    platform-side load-cell and torque tensions, unstretched lengths from the drum and
    the motor encoder, and the drum length stretched by the trusted tension (the torque
    view where ``use_torque`` or the cell is not finite; unstretched where neither is).
    ``constants`` (6, N): :attr:`WinchConstants.packed`;
    ``reference`` (3, N): L0, θ_drum, θ_motor at homing."""
    n = cell_N.shape[0]
    cell, torque = np.empty(n), np.empty(n)
    drum, motor, measured = np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        gain = capstan_gain(payout_rate_m_s[i], constants[0, i])
        cell[i] = cell_N[i] * gain
        rotor = constants[1, i] * payout_accel_m_s2[i]
        torque[i] = (rotor - torque_Nm[i]) / constants[2, i] * gain
        drum[i] = reference[0, i] + constants[3, i] * (drum_rad[i] - reference[1, i])
        motor[i] = reference[0, i] + constants[3, i] * (motor_rad[i] - reference[2, i])
        best = torque[i] if use_torque[i] or not np.isfinite(cell[i]) else cell[i]
        if not np.isfinite(best):
            best = 0.0
        measured[i] = drum[i] * (1.0 + best / constants[4, i])
    return cell, torque, drum, motor, measured


@njit(cache=True)
def payout_rate(
    motor_rad: np.ndarray, last_rad: np.ndarray, length_per_rad_m: np.ndarray, dt: float
) -> np.ndarray:
    """(N,) ρ·(θ − θ_last)/Δt (m/s), 0 where unknown (no Δt > 0, a non-finite angle); the
    angles (N,) become ``last_rad``, in place."""
    n = motor_rad.shape[0]
    rate = np.zeros(n)
    for i in range(n):
        if dt > 0.0:
            r = (motor_rad[i] - last_rad[i]) * length_per_rad_m[i] / dt
            if np.isfinite(r):
                rate[i] = r
        last_rad[i] = motor_rad[i]
    return rate


@njit(cache=True)
def track_kernel(
    cell_N: np.ndarray,
    torque_Nm: np.ndarray,
    drum_rad: np.ndarray,
    motor_rad: np.ndarray,
    fresh: np.ndarray,
    fresh_aux: np.ndarray,
    last_motor_rad: np.ndarray,
    dt: float,
    payout_accel_m_s2: np.ndarray,
    use_torque: np.ndarray,
    constants: np.ndarray,
    reference: np.ndarray,
    base: np.ndarray,
    platform: np.ndarray,
    pose: np.ndarray,
    previous_pose: np.ndarray,
    fuse: bool,
    out: np.ndarray,
    correction: np.ndarray,
    directions: np.ndarray,
    bound: np.ndarray,
    weight: np.ndarray,
    mass_kg: float,
    com_m: np.ndarray,
    gravity_m_s2: np.ndarray,
    acceleration: np.ndarray,
    inertia_kg_m2: np.ndarray,
    jac: np.ndarray,
    column: int,
) -> tuple:
    """A tick of :class:`Estimator` with every cable active, compiled in one call: the
    pay-out rates (:func:`payout_rate`, ``last_motor_rad`` in place), the views
    (:func:`view_arrays`), FK warm-started at the constant-velocity prediction 2q − q_prev
    (:func:`~gateway.model.forward.levenberg_marquardt`), the trusted tension (the torque
    view where ``use_torque``) and, where ``fuse`` and the FK converged, the fused pose
    into ``out`` (:func:`~gateway.model.fusion.fuse_into`). Returns the load cell, torque,
    drum and motor views and fresh (N,), the FK's pose, residuals, iterations, status and
    figure, and whether it fused."""
    rate = payout_rate(motor_rad, last_motor_rad, constants[3], dt)
    cell, torque, drum, motor, measured = view_arrays(
        cell_N,
        torque_Nm,
        drum_rad,
        motor_rad,
        rate,
        payout_accel_m_s2,
        use_torque,
        constants,
        reference,
    )
    start = 2.0 * pose - previous_pose
    fk_pose, f, iterations, status, value = levenberg_marquardt(
        base,
        platform,
        measured,
        start,
        RESIDUAL_TOL_M,
        STEP_TOL,
        LINEAR_TOL,
        MAX_ITERATIONS,
        MAX_CONDITION,
    )
    n = cell.shape[0]
    trusted, both = np.empty(n), np.empty(n, dtype=np.bool_)
    for i in range(n):
        trusted[i] = torque[i] if use_torque[i] else cell[i]
        both[i] = fresh[i] and fresh_aux[i]
    fused = fuse and status == CONVERGED
    if fused:  # made or not, its Jacobian's column is made: the next is made next
        fuse_into(
            out,
            correction,
            base,
            platform,
            fk_pose,
            directions,
            bound,
            weight,
            trusted,
            mass_kg,
            com_m,
            gravity_m_s2,
            acceleration,
            inertia_kg_m2,
            jac,
            column,
        )
    return (
        cell,
        torque,
        drum,
        motor,
        both,
        fk_pose,
        f,
        iterations,
        status,
        value,
        fused,
    )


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
    packed: np.ndarray = field(init=False)
    """(6, N) μθ, J·g/ρ, ρ/g, ρ, EA, p/2π: the constants of the compiled views
    (:func:`view_arrays`) and setpoints (:func:`gateway.setpoints.drive_setpoints`)."""

    def __post_init__(self) -> None:
        rho, g = self.length_per_rad_m, self.gear_ratio
        object.__setattr__(self, "torque_per_tension_m", rho / g)
        object.__setattr__(self, "rotor_per_accel_kg_m", self.inertia_kg_m2 * g / rho)
        object.__setattr__(self, "level_wind_per_rad_m", self.level_wind_pitch_m / (2 * np.pi))
        limit = FEED_FORWARD_RATED * self.rated_torque_Nm / self.rotor_per_accel_kg_m
        object.__setattr__(self, "accel_limit_m_s2", limit)
        packed = np.vstack(
            (
                self.capstan_exponent,
                self.rotor_per_accel_kg_m,
                self.torque_per_tension_m,
                rho,
                self.axial_stiffness_N,
                self.level_wind_per_rad_m,
            )
        ).astype(float)
        object.__setattr__(self, "packed", packed)
        # numba loads the compiled code on its first call: now, not in a tick
        self.capstan_gain(np.zeros_like(rho))
        zeros, mask = np.zeros(rho.size), np.zeros(rho.size, dtype=bool)
        view_arrays(zeros, zeros, zeros, zeros, zeros, zeros, mask, packed, packed[:3])
        payout_rate(zeros, zeros.copy(), np.ascontiguousarray(rho, dtype=float), 0.0)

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
    packed: np.ndarray = field(init=False)
    """(3, N) L0, θ_drum, θ_motor: the reference of :func:`view_arrays`."""

    def __post_init__(self) -> None:
        packed = np.vstack((self.unstretched_m, self.drum_rad, self.motor_rad)).astype(float)
        object.__setattr__(self, "packed", packed)


class Estimator:
    """Per-tick views of every cable, the FK pose and the platform pose estimate."""

    def __init__(self, model: RobotModel, spread: HeldPoseSpread | None = None) -> None:
        """``spread``: the holding spread at home that splits the pose between lengths
        and tensions (:func:`gateway.model.holding.home_spread` if not at hand)."""
        self.model = model
        self.winch = WinchConstants.from_model(model)
        self.n = model.n_cables
        self.ref: Reference | None = None
        self.pose = model.home_pose.copy()
        self._previous_pose = self.pose
        """The estimate one tick earlier (the warm start extrapolates from the two)."""
        self.fk: ForwardResult | None = None
        self.fusion = PoseFusion.at_home(
            model, spread if spread is not None else home_spread(model)
        )
        self.platform_pose = self.pose.copy()
        """(dof,) the FK pose moved to the tensions' equilibrium along the fused directions
        (:attr:`PoseFusion.directions`; the FK pose where the cables do not hold the
        platform, or where no direction is fused)."""
        m = self.fusion.directions.shape[1]
        self._correction = np.zeros(m)
        """(m,) c of the last fused tick: the next tick's warm start."""
        self._jacobian = np.empty((model.pattern.dof, m))
        self._column = -1
        """∂r/∂c (dof, m) of the last fused ticks and the column made next (−1: all)."""
        self._mass_kg, self._com_m = model.mass_kg, np.asarray(model.com_m, dtype=float)
        self._subsets: dict[bytes, Geometry] = {}
        winches = [c.winch for c in model.profile.cables]
        offset = np.array([w.load_cell_offset_N for w in winches])
        gain = np.array([w.load_cell_gain for w in winches])
        calibrated = np.any(offset != 0.0) or np.any(gain != 1.0)
        self._cells = (offset, gain) if calibrated else None
        """The load cells' offsets and gains (None: all 0 and 1, nothing to do)."""
        self._dof = model.pattern.dof
        self._fuses = self.fusion.fuses
        self._motor_rad = np.full(self.n, np.nan)
        self._motor_s = -np.inf
        """The motor encoders' drum angles (N,) and their time at the last payout rate."""
        # numba loads the compiled code on its first call: now, not in a tick
        zeros, mask, g = np.zeros(self.n), np.zeros(self.n, dtype=bool), model.geometry
        track_kernel(
            *([zeros] * 4),
            mask,
            mask,
            zeros.copy(),
            0.0,
            zeros,
            mask,
            self.winch.packed,
            np.zeros((3, self.n)),
            g.base_anchors_m,
            g.platform_anchors_m,
            self.pose,
            self.pose,
            False,
            self.pose.copy(),
            self._correction,
            self.fusion.directions,
            self.fusion.bound,
            self.fusion.weight,
            1.0,
            self._com_m,
            model.gravity_m_s2,
            np.zeros(self._dof),
            model.inertia_kg_m2,
            self._jacobian,
            -1,
        )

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
        self._take(self.ref.pose)
        return self.ref

    def found(self, feedback: Feedback, pose: np.ndarray, offsets_m: np.ndarray) -> Reference:
        """Take the platform to be at ``pose`` now with each cable's unstretched length at
        drum angle 0 ``offsets_m`` (N,) (homing found both): L0 = c + ρ·θ_drum."""
        n = self.n
        drum = feedback.drum_angle_rad[:n].copy()
        self.ref = Reference(
            np.asarray(pose, float).copy(),
            drum,
            feedback.position[:n].copy(),
            feedback.position[n:].copy(),
            np.asarray(offsets_m, dtype=float) + self.winch.length_per_rad_m * drum,
        )
        self._take(self.ref.pose)
        return self.ref

    def _take(self, pose: np.ndarray) -> None:
        """The estimates start at ``pose`` (dof,), nothing fused yet."""
        self.pose = self._previous_pose = pose.copy()
        self.platform_pose = pose.copy()
        self._correction[:] = 0.0
        self._column = -1

    def tare(self, feedback: Feedback) -> None:
        """The load cells' calibration, in place on this tick's copy: t = (m − o)/g (N,)."""
        if self._cells is not None:
            offset, gain = self._cells
            cells = feedback.tension_N[: self.n]
            cells -= offset
            cells /= gain

    def payout_rate_m_s(self, feedback: Feedback) -> np.ndarray:
        """(N,) cable paid out per second since the last feedback, ρ·Δθ/Δt from the motor
        encoders (0 where unknown): the routing's friction acts along the cable's own
        motion, not the command's (Euler–Eytelwein). Near rest a drive wanders about its
        target: at 840 N on CoGiRo the cell behind μθ = 0.047 swung ±40 N with the drum's
        direction while the command's crept one way, and a snag was called on it."""
        dt = feedback.time_s - self._motor_s
        self._motor_s = feedback.time_s
        return payout_rate(
            feedback.position[: self.n], self._motor_rad, self.winch.length_per_rad_m, dt
        )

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
        n, ref = self.n, self.ref
        assert ref is not None, "reference() first"
        cell, torque, drum, motor, measured = view_arrays(
            feedback.tension_N[:n],
            feedback.torque_Nm[:n],
            feedback.drum_angle_rad[:n],
            feedback.position[:n],
            payout_rate_m_s,
            payout_accel_m_s2,
            use_torque,
            self.winch.packed,
            ref.packed,
        )
        start = 2.0 * self.pose - self._previous_pose  # constant-velocity prediction
        count, dof = np.count_nonzero(active), self._dof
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
        self._took(fk)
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

    def track(
        self,
        feedback: Feedback,
        payout_accel_m_s2: np.ndarray,
        tension_desired_N: np.ndarray,
        active: np.ndarray,
        use_torque: np.ndarray,
        hanging: bool,
        payload_kg: float,
        acceleration: np.ndarray,
    ) -> CableViews:
        """One tick: :meth:`views` with the pay-out rates of :meth:`payout_rate_m_s`, then
        :meth:`fuse` of the trusted tension — in one compiled call (:func:`track_kernel`)
        when every cable is active."""
        n, ref = self.n, self.ref
        assert ref is not None, "reference() first"
        if np.count_nonzero(active) < n:
            rate = self.payout_rate_m_s(feedback)
            views = self.views(
                feedback, rate, payout_accel_m_s2, tension_desired_N, active, use_torque
            )
            self.fuse(views.tension_N(use_torque), active, hanging, payload_kg, acceleration)
            return views
        dt = feedback.time_s - self._motor_s
        self._motor_s = feedback.time_s
        g, model, fusion = self.model.geometry, self.model, self.fusion
        cells = feedback.tension_N[:n]
        (cell, torque, drum, motor, fresh, pose, f, iterations, status, value, fused) = (
            track_kernel(
                cells,
                feedback.torque_Nm[:n],
                feedback.drum_angle_rad[:n],
                feedback.position[:n],
                feedback.fresh[:n],
                feedback.fresh_aux[:n],
                self._motor_rad,
                dt,
                payout_accel_m_s2,
                use_torque,
                self.winch.packed,
                ref.packed,
                g.base_anchors_m,
                g.platform_anchors_m,
                self.pose,
                self._previous_pose,
                hanging and self._fuses,
                self.platform_pose,
                self._correction,
                fusion.directions,
                fusion.bound,
                fusion.weight,
                self._mass_kg + payload_kg,
                self._com_m,
                model.gravity_m_s2,
                acceleration,
                model.inertia_kg_m2,
                self._jacobian,
                self._column,
            )
        )
        self._took(forward_result(pose, f, iterations, status, value))
        if fused:
            self._column = (self._column + 1) % self._correction.size
        else:
            self._unfused()
        return CableViews(
            feedback.time_s, cell, torque, tension_desired_N, drum, motor, f, fresh, active, cells
        )

    def _took(self, fk: ForwardResult) -> None:
        """This tick's FK: a converged pose is the estimate (the last one the previous)."""
        if fk.converged:  # a converged pose is finite (NaN fails every LM acceptance test)
            self._previous_pose, self.pose = self.pose, fk.pose
        elif np.isfinite(fk.pose).all():
            self._previous_pose = self.pose = fk.pose
        self.fk = fk

    def _unfused(self) -> None:
        """The platform pose is the FK pose; the next fusion starts afresh."""
        self._correction[:] = 0.0
        self._column = -1
        self.platform_pose[:] = self.pose

    def fuse(
        self,
        tension_N: np.ndarray,
        active: np.ndarray,
        hanging: bool,
        payload_kg: float,
        acceleration: np.ndarray,
    ) -> np.ndarray:
        """:attr:`platform_pose` (dof,) of this tick from its FK and platform-side
        tensions (N,), with the platform and the payload at the COM accelerating at q̈
        (dof,: the command's); ``hanging``: the cables hold the platform (no support, no
        stop). Fused only with every cable active and a converged FK; an equilibrium
        beyond what the lengths allow (a load the wrench lacks) leaves the FK pose."""
        fusion, fk, out = self.fusion, self.fk, self.platform_pose
        every = np.count_nonzero(active) == active.size  # ndarray.all costs 1 µs
        if not (hanging and fusion.fuses and fk is not None and fk.converged and every):
            self._unfused()
            return out
        g, model = self.model.geometry, self.model
        fuse_into(
            out,
            self._correction,
            g.base_anchors_m,
            g.platform_anchors_m,
            self.pose,
            fusion.directions,
            fusion.bound,
            fusion.weight,
            tension_N,
            self._mass_kg + payload_kg,
            self._com_m,
            model.gravity_m_s2,
            acceleration,
            model.inertia_kg_m2,
            self._jacobian,
            self._column,
        )
        self._column = (self._column + 1) % self._correction.size
        return out
