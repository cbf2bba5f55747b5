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
damping of the cables and servos. It is unconditionally stable for the linear part, so
MN/m cables need no tiny steps, and it has no numerical damping: without physical damping
the energy stays constant to O(h²) (tests/test_plant.py measures it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg.lapack import dgesv

from gateway.model.cable import cross_section_m2, length_per_radian_m, winding_radius_m
from gateway.model.kinematics import cable_state, inverse_kinematics
from gateway.model.pose import MotionPattern, pose_frame
from gateway.model.statics import gravity_wrench_at
from gateway.robot import RobotModel
from simhw.physics.truth import Truth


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


@dataclass
class PlantState:
    position: np.ndarray
    rotation: np.ndarray
    twist: np.ndarray
    motor_rad: np.ndarray
    motor_rate: np.ndarray
    drum_rad: np.ndarray
    unstretched_m: np.ndarray
    level_wind_m: np.ndarray
    temperature_C: np.ndarray
    time_s: float = 0.0


@dataclass
class Faults:
    """Physical faults currently acting (set by :mod:`simhw.faults` or tests)."""

    broken: np.ndarray
    creep_m_per_s: np.ndarray
    """Growth of the unstretched length while the cable is taut."""
    level_wind_drift_m_s: np.ndarray
    level_wind_stalled: np.ndarray
    riding: np.ndarray
    """The cable rides over its neighbour turn: the winding radius grows by d·√3/2."""
    pending_slip_rad: np.ndarray = field(default_factory=lambda: np.zeros(0))
    level_wind_offset_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """Carriage displacement its encoder does not see (accumulated drift)."""
    external_force_N: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """(dim,) force on the platform at its COM (a snag), world axes."""


class Plant:
    """The true robot: state, parameters, faults, and :meth:`step`."""

    def __init__(
        self, model: RobotModel, truth: Truth | None = None, params: PlantParams | None = None
    ) -> None:
        self.model = model
        self.truth = truth or Truth.exact(model)
        self.params = p = params or PlantParams()
        robot = model.profile
        n = model.n_cables
        self.pattern = model.pattern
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
        self.servo_integral = np.zeros(n)
        self.slip_capacity = p.slip_capacity_factor * model.t_max_N
        self.cable_temperature_C = np.full(n, p.ambient_C)
        self.enabled = np.zeros(n, dtype=bool)
        self.target_motor_rad = np.zeros(n)
        self.target_rate = np.zeros(n)
        self._target_end = np.zeros(n)
        self.torque_ff_Nm = np.zeros(n)
        self.motor_torque_Nm = np.zeros(n)
        self.level_wind_target_m = np.zeros(n)
        self.level_wind_enabled = np.zeros(n, dtype=bool)
        self.faults = Faults(
            broken=np.zeros(n, bool),
            creep_m_per_s=np.zeros(n),
            level_wind_drift_m_s=np.zeros(n),
            level_wind_stalled=np.zeros(n, bool),
            riding=np.zeros(n, bool),
            pending_slip_rad=np.zeros(n),
            level_wind_offset_m=np.zeros(n),
            external_force_N=np.zeros(self.pattern.dim),
        )
        self._mass = self._mass_matrix_platform()
        dof = self.pattern.dof
        self._full_mass = np.zeros((dof + n, dof + n))
        self._full_mass[:dof, :dof] = self._mass
        self._full_mass[dof + np.arange(n), dof + np.arange(n)] = self.j_eff
        self._damping = np.full(self.pattern.dof, p.platform_damping_N_s_m)
        self._damping[self.pattern.dim :] = p.platform_angular_damping_N_m_s
        self.tension_N = np.zeros(n)
        self.winch_tension_N = np.zeros(n)
        self.slip_total_rad = np.zeros(n)
        self.motor_rate_mid = np.zeros(n)
        self.state = self._initial_state()
        self._initial_unstretched = self.state.unstretched_m.copy()
        self._drum_at_lay_start = self.state.drum_rad.copy()

    # ---- set-up ---------------------------------------------------------------------------

    def _mass_matrix_platform(self) -> np.ndarray:
        robot = self.model.profile
        m = self.model.mass_kg
        inertia = robot.platform.inertia_kg_m2
        if self.pattern is MotionPattern.P3R3T:
            body = np.diag(inertia) if np.ndim(inertia) == 1 else np.array(inertia or np.eye(3))
            if inertia is None:
                body = np.eye(3) * 0.1 * m
            self._inertia_body = np.asarray(body, dtype=float)
            return np.diag([m, m, m, 1.0, 1.0, 1.0])
        if self.pattern is MotionPattern.P1R2T:
            izz = float(inertia) if inertia is not None else 0.01 * m
            return np.diag([m, m, izz])
        return np.eye(self.pattern.dim) * m

    def length_per_rad(self) -> np.ndarray:
        """ρ (N,): cable wound per drum radian, riding cables on a second layer."""
        r_w = winding_radius_m(self.drum_radius, self.diameter, self.faults.riding.astype(float))
        return length_per_radian_m(r_w, self.pitch)

    def _initial_state(self) -> PlantState:
        """At the home pose, cables pretensioned near the low end of their box (the model's
        distribution aimed at t_min + 10 % of the range), on the true geometry."""
        model = self.model
        home = model.home_pose + self.truth.initial_pose_error
        frame = pose_frame(self.pattern, home)
        geometry = self.truth.geometry
        state = cable_state(geometry, frame.position, frame.rotation)
        w = model.external_wrench(home)
        pretension = model.t_min_N + 0.1 * (model.t_max_N - model.t_min_N)
        td = model.distributor.solve(state.structure_matrix, w, t_ref_N=pretension)
        tension = td.tensions_N if td.feasible else model.t_min_N.copy()
        ea = self.modulus_ref * self.area
        unstretched = state.lengths_m / (1.0 + tension / ea)
        n = model.n_cables
        return PlantState(
            position=np.array(frame.position, dtype=float),
            rotation=np.array(frame.rotation, dtype=float),
            twist=np.zeros(self.pattern.dof),
            motor_rad=np.zeros(n),
            motor_rate=np.zeros(n),
            drum_rad=np.full(n, self.params.backlash_rad / 2),
            unstretched_m=unstretched,
            level_wind_m=np.zeros(n),
            temperature_C=np.full(n, self.params.ambient_C),
        )

    # ---- forces -----------------------------------------------------------------------

    def _platform_mass(self) -> np.ndarray:
        if self.pattern is not MotionPattern.P3R3T:
            return self._mass
        M = self._mass.copy()
        R = self.state.rotation
        M[3:, 3:] = R @ self._inertia_body @ R.T
        return M

    def stiffness(self) -> np.ndarray:
        """k (N,) = E(T°)·A / L0 of each cable (N/m)."""
        modulus = self.modulus_ref + self.modulus_slope * (
            self.cable_temperature_C - self.modulus_T_ref
        )
        return modulus * self.area / self.state.unstretched_m

    def _forces(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Generalised force F (dof+N,), tangent stiffness K and damping C, and A^T."""
        s, p, model = self.state, self.params, self.model
        dof, n = self.pattern.dof, model.n_cables
        cs = cable_state(self.truth.geometry, s.position, s.rotation)
        at = cs.structure_matrix
        rho = self.length_per_rad()
        drum_rate = s.motor_rate / self.gear
        length_rate = -(at.T @ s.twist)
        k = self.stiffness()
        c = 2.0 * p.cable_damping_ratio * np.sqrt(k * model.mass_kg / n)
        stretch = cs.lengths_m - s.unstretched_m
        stretch_rate = length_rate - rho * drum_rate
        taut = (stretch > 0.0) & ~self.faults.broken
        tension = np.where(taut, np.maximum(k * stretch + c * stretch_rate, 0.0), 0.0)
        # capstan: kinetic friction once the cable slides (smoothed over ±1 mm/s so that a
        # cable at rest does not chatter between the two friction bands)
        slide = np.tanh(rho * self.motor_rate_mid / self.gear / 1e-3)
        winch_tension = tension * np.exp(-slide * self.mu_theta)
        self.tension_N, self.winch_tension_N = tension, winch_tension
        # platform
        F = np.zeros(dof + n)
        F[:dof] = at @ tension + gravity_wrench_at(
            self.pattern, s.rotation, model.mass_kg, model.com_m, model.gravity_m_s2
        )
        F[:dof] -= self._damping * s.twist
        F[: self.pattern.dim] += self.faults.external_force_N
        if self.pattern is MotionPattern.P3R3T:
            R = s.rotation
            omega = s.twist[3:]
            F[3:6] -= _cross(omega, (R @ self._inertia_body @ R.T) @ omega)
        # winches
        servo = (
            self.kp * (self.target_motor_rad - s.motor_rad)
            + self.kd * (self.target_rate - s.motor_rate)
            + self.ki * self.servo_integral
            + self.torque_ff_Nm
        )
        saturated = np.abs(servo) > self.torque_limit
        self._saturated = saturated
        servo = np.clip(servo, -self.torque_limit, self.torque_limit)
        self.motor_torque_Nm = np.where(self.enabled, servo, 0.0)
        friction = -p.motor_friction_Nm * np.tanh(s.motor_rate / 0.01)
        F[dof:] = self.motor_torque_Nm + winch_tension * rho / self.gear + friction
        # tangent stiffness and damping: cables couple platform and motors
        J = np.zeros((n, dof + n))
        J[:, :dof] = -at.T
        J[np.arange(n), dof + np.arange(n)] = -rho / self.gear
        ka, ca = np.where(taut, k, 0.0), np.where(taut, c, 0.0)
        K = -(J.T * ka) @ J
        C = -(J.T * ca) @ J
        servo_on = self.enabled & ~saturated
        idx = dof + np.arange(n)
        K[idx, idx] -= np.where(servo_on, self.kp, 0.0)
        C[idx, idx] -= np.where(servo_on, self.kd, 0.0)
        C[np.arange(dof), np.arange(dof)] -= self._damping
        return F, K, C, at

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
        period_s: float,
    ) -> None:
        """CSP for every winch axis at once: :meth:`command_axis` per axis."""
        for i in range(self.model.n_cables):
            self.command_axis(
                i, float(target_motor_rad[i]), float(torque_ff_Nm[i]), bool(enabled[i]), period_s
            )

    def command_axis(
        self,
        i: int,
        target_motor_rad: float,
        torque_ff_Nm: float,
        enabled: bool,
        period_s: float,
        since_s: float = 0.0,
    ) -> None:
        """A new CSP target for winch axis i: like a drive's interpolator, the servo's target
        moves there linearly over ``period_s`` (its rate is the velocity feed-forward) and
        stays, the interpolation having begun ``since_s`` ago (at the SYNC, which falls
        between physics steps); a newly enabled axis starts at the target, a disabled one
        holds where it is, without feed-forward."""
        if enabled and self.enabled[i]:
            self.target_rate[i] = (target_motor_rad - self.target_motor_rad[i]) / period_s
            self._target_end[i] = target_motor_rad
            ahead = self.target_motor_rad[i] + self.target_rate[i] * min(since_s, period_s)
            self.target_motor_rad[i] = ahead
        elif enabled:
            self.target_rate[i] = 0.0
            self.target_motor_rad[i] = self._target_end[i] = target_motor_rad
        else:
            self.target_rate[i] = 0.0
            self.target_motor_rad[i] = self._target_end[i] = self.state.motor_rad[i]
        self.torque_ff_Nm[i] = torque_ff_Nm if enabled else 0.0
        self.enabled[i] = enabled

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

    def _interpolate(self, h: float) -> None:
        """Advance the servo targets towards their ends at the interpolation rate."""
        moved = self.target_motor_rad + self.target_rate * h
        past = (moved - self._target_end) * np.sign(self.target_rate) >= 0
        self.target_motor_rad = np.where(past, self._target_end, moved)
        self.target_rate = np.where(past, 0.0, self.target_rate)

    def _substep(self, h: float) -> None:
        self._interpolate(h)
        s = self.state
        dof = self.pattern.dof
        F, K, C, _ = self._forces()
        M = self._full_mass
        if self.pattern is MotionPattern.P3R3T:
            M[:dof, :dof] = self._platform_mass()
        u = np.concatenate((s.twist, s.motor_rate))
        lhs = M - (h * h / 4.0) * K - (h / 2.0) * C
        rhs = h * F + (h * h / 2.0) * (K @ u)
        if not self.enabled.all():
            braked = dof + np.flatnonzero(~self.enabled)
            lhs[braked, :] = 0.0
            lhs[braked, braked] = 1.0
            rhs[braked] = -u[braked]
        _, _, du, info = dgesv(lhs, rhs)
        if info != 0:
            raise FloatingPointError(f"plant step: singular system matrix (LAPACK info {info})")
        mid = u + 0.5 * du
        s.twist = u[:dof] + du[:dof]
        s.motor_rate = u[dof:] + du[dof:]
        # the trapezoidal rule leaves stiff modes ringing at the Nyquist rate in the end-of-
        # step velocities; positions move with the step-mid velocity, which is smooth
        self.motor_rate_mid = mid[dof:]
        dim = self.pattern.dim
        s.position = s.position + h * mid[:dim]
        if self.pattern is MotionPattern.P3R3T:
            s.rotation = _rotate(s.rotation, mid[3:] * h)
        elif self.pattern is MotionPattern.P1R2T:
            angle = mid[2] * h
            ca, sa = math.cos(angle), math.sin(angle)
            s.rotation = np.array([[ca, -sa], [sa, ca]]) @ s.rotation
        old_drum = s.drum_rad
        s.motor_rad = s.motor_rad + h * mid[dof:]
        integrate = self.enabled & ~self._saturated
        self.servo_integral = np.where(
            integrate,
            self.servo_integral + h * (self.target_motor_rad - s.motor_rad),
            np.where(self.enabled, self.servo_integral, 0.0),
        )
        half = self.params.backlash_rad / 2
        follow = s.motor_rad / self.gear + self.slip_total_rad  # a slip turns the drum alone
        # a taut cable pulls the (massless) drum to the pay-out side of the play; a slack
        # one leaves it where it is inside the play
        s.drum_rad = np.where(
            self.tension_N > 0.0, follow + half, np.clip(old_drum, follow - half, follow + half)
        )
        self._cable_lengths(h, s.drum_rad - old_drum)
        self._level_wind(h)
        self._thermal(h)
        s.time_s += h

    def _cable_lengths(self, h: float, drum_step: np.ndarray) -> None:
        s, f = self.state, self.faults
        rho = self.length_per_rad()
        s.unstretched_m = s.unstretched_m + rho * drum_step
        s.unstretched_m = s.unstretched_m + np.where(self.tension_N > 0, f.creep_m_per_s, 0.0) * h
        over = self.winch_tension_N > self.slip_capacity
        if over.any():  # the drum lets go until the tension is back at its capacity
            k = self.stiffness()
            excess = (self.winch_tension_N - self.slip_capacity) / k
            f.pending_slip_rad = f.pending_slip_rad + np.where(over, excess / rho, 0.0)
        if np.any(f.pending_slip_rad):
            s.drum_rad = s.drum_rad + f.pending_slip_rad
            s.unstretched_m = s.unstretched_m + rho * f.pending_slip_rad
            self.slip_total_rad += f.pending_slip_rad
            f.pending_slip_rad = np.zeros_like(f.pending_slip_rad)

    def length_offset_m(self) -> np.ndarray:
        """True unstretched length at drum angle 0 minus the profile's geometric length at
        the home pose (N,): what length calibration has to find."""
        nominal = inverse_kinematics(self.model.geometry, self.model.home_pose).lengths_m
        return self._initial_unstretched - nominal

    def level_wind_ideal_m(self) -> np.ndarray:
        """Where the carriage must be for the cable to lay in its groove: drum turns × pitch
        from the initial lay (carriage 0 at drum angle 0)."""
        return (
            (self.state.drum_rad - self._drum_at_lay_start) / (2 * math.pi) * self.level_wind_pitch
        )

    def _level_wind(self, h: float) -> None:
        """First-order carriage following its commanded target (time constant from the
        params); a stall freezes it; a drift (a slipping belt) moves the carriage away from
        where its encoder says it is. Off the groove by more than half a pitch, the cable
        climbs onto the previous turn (riding)."""
        s, f = self.state, self.faults
        lag = self.params.level_wind_time_constant_s
        move = (self.level_wind_target_m - s.level_wind_m) * (h / lag)
        move = np.where(f.level_wind_stalled, 0.0, move)
        s.level_wind_m = s.level_wind_m + move
        f.level_wind_offset_m = f.level_wind_offset_m + f.level_wind_drift_m_s * h
        carriage = s.level_wind_m + f.level_wind_offset_m
        f.riding |= np.abs(carriage - self.level_wind_ideal_m()) > self.pitch / 2

    def _thermal(self, h: float) -> None:
        p, s = self.params, self.state
        power = p.copper_loss_W_at_rated * (self.motor_torque_Nm / self.rated_torque) ** 2
        steady = p.ambient_C + power * p.thermal_resistance_K_per_W
        s.temperature_C = s.temperature_C + (steady - s.temperature_C) * (
            h / p.thermal_time_constant_s
        )


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b for two 3-vectors (np.cross costs ~20× more on such small arrays)."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _rotate(R: np.ndarray, rotation_vector: np.ndarray) -> np.ndarray:
    """exp([φ]×)·R (Rodrigues), with a first-order correction that keeps R orthonormal."""
    angle = float(np.linalg.norm(rotation_vector))
    if angle < 1e-15:
        return R
    k = rotation_vector / angle
    Kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    E = np.eye(3) + math.sin(angle) * Kx + (1.0 - math.cos(angle)) * (Kx @ Kx)
    out = E @ R
    return out @ (1.5 * np.eye(3) - 0.5 * (out.T @ out))  # first-order re-orthonormalisation
