"""Platform, cables and winches of the emulated robot, integrated in time.

Generalised coordinates: the platform pose (position r and rotation R, velocity the twist
[v; ω] in world axes) and the N winch motor angles θ_m (positive pays cable out). Forces:

* cable i: stretch e = L(r, R) − L0, unilateral Kelvin–Voigt T = max(0, k·e + c·ė) with
  k = E(T°)·A / L0 (DESIGN §6), c = 2ζ√(k·m); zero once broken;
* platform: Σ A^T T + gravity at the COM − linear damping − ω × Iω (the COM offset's
  inertial coupling is neglected: gravity acts at the COM, inertia about r);
* winch: CSP servo τ = clip(J(ω_s²(θ_t − θ) + 2ζω_s(θ̇_t − θ̇)) + K_i∫(θ_t − θ) + τ_ff,
  ±τ_max) with K_i = J·ω_s³/40 (the drive's integral action removes the static error; a
  larger gain destabilises the weakly constrained roll mode of a cuboid robot; it stops
  integrating while saturated), cable load
  T_winch·ρ/g with T_winch = T·e^{−tanh(v/1 mm/s)Σμθ} (capstan along the routing, its
  friction band entered smoothly around rest), Coulomb
  friction; a disabled drive holds its brake (θ̇_m = 0). The drum follows θ_m/g through a
  backlash play of ``backlash_rad``, held on its pay-out side while the cable is taut;
  ρ = √(r_w² + (p/2π)²) is the helix length per drum radian.

Integrator: the linearised trapezoidal rule (Newmark average acceleration) on the coupled
system, (M − h²/4·K − h/2·C) Δu = h·F + h²/2·K·u, with K and C the tangent stiffness and
damping of the cables and servos; the motors' friction bands (capstan and Coulomb, near
rest dampers far stiffer than the servo) enter at the step-mid rate by Newton
(:func:`simhw.physics.kernel._step_with_friction`). It is unconditionally stable for the
linear part, so MN/m cables need no tiny steps, and it has no numerical damping: without
physical damping the energy stays constant to O(h²) (tests/test_plant.py measures it). The
step itself is compiled (:mod:`simhw.physics.kernel`); the per-cable state lives in two
tables, ``axes`` (floats) and ``flags`` (bools), whose rows the attributes below are.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gateway.model.cable import cross_section_m2, length_per_radian_m, winding_radius_m
from gateway.model.kinematics import cable_state, inverse_kinematics
from gateway.model.pose import MotionPattern, pose_frame
from gateway.robot import RobotModel
from simhw.physics import kernel as kn
from simhw.physics.truth import Truth


class _Row:
    """One per-cable row (N,) of a state table (``axes`` or ``flags`` of its owner): read as
    a view, assigned in place, so the compiled step and every reader share one array."""

    def __init__(self, table: str, index: int) -> None:
        self.table, self.index = table, index

    def __get__(self, owner: object, kind: type | None = None) -> np.ndarray:
        return getattr(owner, self.table)[self.index]

    def __set__(self, owner: object, value: object) -> None:
        getattr(owner, self.table)[self.index] = value


@dataclass(frozen=True)
class PlantParams:
    """Emulator constants the profile does not carry (typical lab winch values)."""

    servo_bandwidth_hz: float = 30.0
    servo_damping: float = 0.9
    torque_limit_factor: float = 3.0
    """Peak torque = factor × rated torque."""
    motor_inertia_kg_m2: float = 2e-4
    drum_inertia_kg_m2: float = 2e-3
    backlash_rad: float = 2e-4
    """Play of the gearbox at the drum."""
    motor_friction_Nm: float = 0.01
    cable_damping_ratio: float = 0.02
    platform_damping_N_s_m: float = 2.0
    platform_angular_damping_N_m_s: float = 1.0
    level_wind_time_constant_s: float = 0.02
    slip_capacity_factor: float = 4.0
    """The drum slips when the winch-side tension exceeds factor × t_max."""
    ambient_C: float = 20.0
    thermal_resistance_K_per_W: float = 0.8
    thermal_time_constant_s: float = 600.0
    copper_loss_W_at_rated: float = 40.0
    substeps: int = 1


class _Owned:
    """A state array the plant owns: assigning copies the values into it, so the compiled
    step, which writes in place, never writes into the caller's array."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = "_" + name

    def __get__(self, state: object, kind: type | None = None) -> np.ndarray:
        return state.__dict__[self.name]

    def __set__(self, state: object, value: object) -> None:
        if self.name in state.__dict__:
            state.__dict__[self.name][...] = value
        else:
            state.__dict__[self.name] = np.array(value, dtype=float)


class PlantState:
    """Platform position r (dim,), rotation R (dim, dim) and twist [v; ω] (dof,), and per
    cable (N,) rows of the plant's ``axes`` table."""

    position = _Owned()
    rotation = _Owned()
    twist = _Owned()
    motor_rad = _Row("axes", kn.MOTOR)
    motor_rate = _Row("axes", kn.MOTOR_RATE)
    drum_rad = _Row("axes", kn.DRUM)
    unstretched_m = _Row("axes", kn.UNSTRETCHED)
    level_wind_m = _Row("axes", kn.LEVEL_WIND)
    temperature_C = _Row("axes", kn.TEMPERATURE)

    def __init__(
        self, position: np.ndarray, rotation: np.ndarray, twist: np.ndarray, axes: np.ndarray
    ) -> None:
        self.position, self.rotation, self.twist = position, rotation, twist
        self.axes = axes
        self.time_s = 0.0


@dataclass
class Faults:
    """Physical faults currently acting (set by :mod:`simhw.faults` or tests)."""

    axes: np.ndarray
    flags: np.ndarray
    external_force_N: np.ndarray
    """(dim,) force on the platform at its COM (a snag), world axes."""
    broken = _Row("flags", kn.BROKEN)
    creep_m_per_s = _Row("axes", kn.CREEP)
    """Growth of the unstretched length while the cable is taut."""
    level_wind_drift_m_s = _Row("axes", kn.LEVEL_WIND_DRIFT)
    level_wind_stalled = _Row("flags", kn.STALLED)
    riding = _Row("flags", kn.RIDING)
    """The cable rides over its neighbour turn: the winding radius grows by d·√3/2."""
    pending_slip_rad = _Row("axes", kn.PENDING_SLIP)
    level_wind_offset_m = _Row("axes", kn.LEVEL_WIND_OFFSET)
    """Carriage displacement its encoder does not see (accumulated drift)."""


class Plant:
    """The true robot: state, parameters, faults, and :meth:`step`."""

    target_motor_rad = _Row("axes", kn.TARGET)
    target_rate = _Row("axes", kn.TARGET_RATE)
    torque_ff_Nm = _Row("axes", kn.TORQUE_FF)
    motor_torque_Nm = _Row("axes", kn.MOTOR_TORQUE)
    motor_rate_mid = _Row("axes", kn.MOTOR_RATE_MID)
    servo_integral = _Row("axes", kn.INTEGRAL)
    level_wind_target_m = _Row("axes", kn.LEVEL_WIND_TARGET)
    tension_N = _Row("axes", kn.TENSION)
    winch_tension_N = _Row("axes", kn.WINCH_TENSION)
    slip_total_rad = _Row("axes", kn.SLIP_TOTAL)
    enabled = _Row("flags", kn.ENABLED)
    level_wind_enabled = _Row("flags", kn.LEVEL_WIND_ENABLED)

    def __init__(
        self, model: RobotModel, truth: Truth | None = None, params: PlantParams | None = None
    ) -> None:
        self.model = model
        self.truth = truth or Truth.exact(model)
        self.params = p = params or PlantParams()
        robot = model.profile
        n = model.n_cables
        self.pattern = model.pattern
        self.axes = np.zeros((len(kn.AXIS_ROWS), n))
        self.axes[kn.EXTRAPOLATION] = robot.can.extrapolation_s
        self.flags = np.zeros((len(kn.FLAG_ROWS), n), dtype=bool)
        winches = [c.winch for c in robot.cables]
        self.gear = np.array([w.gear_ratio for w in winches])
        self.drum_radius = np.array([w.drum_radius_m for w in winches])
        self.pitch = np.array([w.groove_pitch_m for w in winches])
        self.diameter = np.array([w.material.diameter_m for w in winches])
        self.level_wind_pitch = np.array([w.level_wind_pitch_m for w in winches])
        self.rated_torque = np.array([w.rated_torque_Nm for w in winches])
        self.torque_limit = p.torque_limit_factor * self.rated_torque
        self.area = cross_section_m2(self.diameter)
        self.modulus_ref = np.array([w.material.youngs_modulus_Pa for w in winches])
        self.modulus_slope = np.array([w.material.dE_dT_Pa_per_K for w in winches])
        self.modulus_T_ref = np.array([w.material.reference_temperature_C for w in winches])
        self.mu_theta = np.array(
            [sum(g.wrap_angle_rad * g.friction_coefficient for g in w.routing) for w in winches]
        )
        self.j_eff = p.motor_inertia_kg_m2 + p.drum_inertia_kg_m2 / self.gear**2
        ws = 2 * math.pi * p.servo_bandwidth_hz
        self.kp = self.j_eff * ws**2
        self.kd = self.j_eff * 2 * p.servo_damping * ws
        self.ki = self.j_eff * ws**3 / 40
        self.slip_capacity = p.slip_capacity_factor * model.t_max_N
        self.cable_temperature_C = np.full(n, p.ambient_C)
        self._const = np.array(
            [
                self.gear,
                self.pitch,
                self.mu_theta,
                self.kp,
                self.kd,
                self.ki,
                self.torque_limit,
                self.slip_capacity,
                self.rated_torque,
                self.level_wind_pitch,
            ]
        )
        assert self._const.shape[0] == len(kn.CONST_ROWS)
        self._scalars = np.array(
            [
                model.mass_kg,
                p.cable_damping_ratio,
                p.motor_friction_Nm,
                p.backlash_rad,
                p.level_wind_time_constant_s,
                p.ambient_C,
                p.thermal_resistance_K_per_W,
                p.thermal_time_constant_s,
                p.copper_loss_W_at_rated,
            ]
        )
        self._pattern_code = {
            MotionPattern.P3R3T: kn.SPATIAL,
            MotionPattern.P1R2T: kn.PLANAR,
        }.get(self.pattern, kn.POINT)
        self.faults = Faults(self.axes, self.flags, np.zeros(self.pattern.dim))
        self._rho: tuple[bytes, np.ndarray] | None = None
        self._ea: tuple[bytes, np.ndarray] | None = None
        self._mass = self._mass_matrix_platform()
        if self.pattern is not MotionPattern.P3R3T:
            self._inertia_body = np.zeros((3, 3))
        dof = self.pattern.dof
        self._full_mass = np.zeros((dof + n, dof + n))
        self._full_mass[:dof, :dof] = self._mass
        self._full_mass[dof + np.arange(n), dof + np.arange(n)] = self.j_eff
        self._damping = np.full(self.pattern.dof, p.platform_damping_N_s_m)
        self._damping[self.pattern.dim :] = p.platform_angular_damping_N_m_s
        self.state = self._initial_state()
        self._initial_unstretched = self.state.unstretched_m.copy()
        self.axes[kn.DRUM_AT_LAY_START] = self.state.drum_rad
        # a zero step: the compiled code is loaded now (from numba's cache, or compiled),
        # not in the first tick of a real-time run, which it would stall for 0.1–10 s;
        # it also evaluates the initial tensions
        self.step(0.0)
        off = np.zeros(model.n_cables)
        self.command(off, off, off.astype(bool), 0.0, new=off.astype(bool))

    # ---- set-up ---------------------------------------------------------------------------

    def _mass_matrix_platform(self) -> np.ndarray:
        m = self.model.mass_kg
        inertia = self.model.inertia_kg_m2
        if self.pattern is MotionPattern.P3R3T:
            self._inertia_body = inertia.astype(float)
            return np.diag([m, m, m, 1.0, 1.0, 1.0])
        if self.pattern is MotionPattern.P1R2T:
            return np.diag([m, m, inertia[0, 0]])
        return np.eye(self.pattern.dim) * m

    def length_per_rad(self) -> np.ndarray:
        """ρ (N,): cable wound per drum radian, riding cables on a second layer."""
        riding = self.faults.riding
        cached = self._rho
        if cached is None or cached[0] != riding.tobytes():
            r_w = winding_radius_m(self.drum_radius, self.diameter, riding.astype(float))
            rho = length_per_radian_m(r_w, self.pitch)
            rho.flags.writeable = False
            cached = self._rho = (riding.tobytes(), rho)
        return cached[1]

    def _initial_state(self) -> PlantState:
        """At the home pose, cables pretensioned near the low end of their box (the model's
        distribution aimed at t_min + 10 % of the range), on the true geometry."""
        model = self.model
        home = model.home_pose + self.truth.initial_pose_error
        frame = pose_frame(self.pattern, home)
        geometry = self.truth.geometry
        state = cable_state(geometry, frame.position, frame.rotation)
        w = model.external_wrench(home)
        td = model.distributor.solve(state.structure_matrix, w, t_ref_N=model.reference_tensions_N)
        tension = td.tensions_N if td.feasible else model.t_min_N.copy()
        ea = self.modulus_ref * self.area
        unstretched = state.lengths_m / (1.0 + tension / ea)
        state = PlantState(
            position=frame.position,
            rotation=frame.rotation,
            twist=np.zeros(self.pattern.dof),
            axes=self.axes,
        )
        state.drum_rad = self.params.backlash_rad / 2
        state.unstretched_m = unstretched
        state.temperature_C = self.params.ambient_C
        return state

    def carry(self, mass_kg: float) -> None:
        """Add ``mass_kg`` (negative: take it off) at the platform's COM: its weight and
        translational inertia (a point mass adds no inertia about the COM)."""
        self._scalars[kn.MASS] += mass_kg
        dim = self.pattern.dim
        self._mass[np.arange(dim), np.arange(dim)] += mass_kg
        self._full_mass[np.arange(dim), np.arange(dim)] += mass_kg

    def _platform_mass(self) -> np.ndarray:
        if self.pattern is not MotionPattern.P3R3T:
            return self._mass
        M = self._mass.copy()
        R = self.state.rotation
        M[3:, 3:] = R @ self._inertia_body @ R.T
        return M

    def _axial_stiffness(self) -> np.ndarray:
        """E(T°)·A (N,) of each cable (N), E linear in the cable temperature."""
        temperature = self.cable_temperature_C
        cached = self._ea
        if cached is None or cached[0] != temperature.tobytes():
            modulus = self.modulus_ref + self.modulus_slope * (temperature - self.modulus_T_ref)
            ea = modulus * self.area
            ea.flags.writeable = False
            cached = self._ea = (temperature.tobytes(), ea)
        return cached[1]

    def stiffness(self) -> np.ndarray:
        """k (N,) = E(T°)·A / L0 of each cable (N/m)."""
        return self._axial_stiffness() / self.state.unstretched_m

    def _pose_vector(self) -> np.ndarray:
        s = self.state
        if self.pattern is MotionPattern.P3R3T:
            R = s.rotation
            b = math.asin(max(-1.0, min(1.0, R[0, 2])))
            a = math.atan2(-R[1, 2], R[2, 2])
            c = math.atan2(-R[0, 1], R[0, 0])
            return np.array([*s.position, a, b, c])
        if self.pattern is MotionPattern.P1R2T:
            return np.array([*s.position, math.atan2(s.rotation[1, 0], s.rotation[0, 0])])
        return s.position.copy()

    @property
    def pose(self) -> np.ndarray:
        """True platform pose (dof,), DESIGN §2 convention."""
        return self._pose_vector()

    # ---- commands -----------------------------------------------------------------------

    def command(
        self,
        target_motor_rad: np.ndarray,
        torque_ff_Nm: np.ndarray,
        enabled: np.ndarray,
        period_s: float | np.ndarray,
        start_s: np.ndarray | None = None,
        new: np.ndarray | None = None,
    ) -> None:
        """New CSP targets for the winch axes with ``new`` (default all), arrays (N,): like a
        drive's interpolator, an axis' servo target moves to its target linearly over
        ``period_s`` from where it is at plant time ``start_s`` (default now; the SYNC,
        which may fall inside the next physics step or before it), its rate the velocity
        feed-forward, and stays; a newly enabled axis starts at the target, a disabled one
        holds where it is, without feed-forward."""
        n = self.model.n_cables
        period = np.asarray(period_s, dtype=float)
        kn.command_axes(
            self.axes,
            self.flags,
            np.ones(n, dtype=np.bool_) if new is None else np.asarray(new, dtype=np.bool_),
            np.asarray(target_motor_rad, dtype=float),
            np.asarray(torque_ff_Nm, dtype=float),
            np.asarray(enabled, dtype=np.bool_),
            period if period.ndim else np.full(n, float(period)),
            np.full(n, self.state.time_s) if start_s is None else np.asarray(start_s, float),
        )

    def command_level_wind(self, target_m: np.ndarray, enabled: np.ndarray) -> None:
        """Carriage targets (N,) in metres; a disabled axis holds where it is."""
        self.level_wind_enabled = np.asarray(enabled, dtype=bool)
        self.level_wind_target_m = np.where(
            self.level_wind_enabled, target_m, self.state.level_wind_m
        )

    # ---- integration --------------------------------------------------------------------

    def step(self, dt: float) -> None:
        """Advance by dt seconds (``params.substeps`` linearised trapezoidal steps)."""
        h = dt / self.params.substeps
        for _ in range(self.params.substeps):
            self._substep(h)

    def _substep(self, h: float) -> None:
        s = self.state
        geometry, model = self.truth.geometry, self.model
        kn.advance(
            h,
            s.time_s,
            self._pattern_code,
            s.position,
            s.rotation,
            s.twist,
            geometry.base_anchors_m,
            geometry.platform_anchors_m,
            model.com_m,
            model.gravity_m_s2,
            self.length_per_rad(),
            self._axial_stiffness(),
            self._full_mass,
            self._inertia_body,
            self._damping,
            self.faults.external_force_N,
            self.axes,
            self.flags,
            self._const,
            self._scalars,
        )
        s.time_s += h

    def length_offset_m(self) -> np.ndarray:
        """True unstretched length at drum angle 0 minus the profile's geometric length at
        the home pose (N,): what length calibration has to find."""
        nominal = inverse_kinematics(self.model.geometry, self.model.home_pose).lengths_m
        return self._initial_unstretched - nominal
