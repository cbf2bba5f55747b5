"""One integration step of the emulated robot, compiled with numba (no Python per step).

The physics is the one :mod:`simhw.physics.plant` documents: unilateral Kelvin–Voigt
cables, CSP servos with backlash, capstan friction, level-wind, slip, creep and motor
heating, integrated by the linearised trapezoidal rule
(M − h²/4·K − h/2·C) Δu = h·F + h²/2·K·u. The cable geometry (lengths, A^T) and the gravity
wrench are the model's own compiled functions, called here on the true anchors; the whole
step runs here, writing the new state into the arrays it is given (``cdpr-gateway bench
sim`` measures it).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from gateway.model.kinematics import cable_arrays
from gateway.model.linalg import solve_in_place
from gateway.model.statics import gravity_arrays

#: Motion-pattern codes of :func:`advance` (how the platform rotates).
POINT, PLANAR, SPATIAL = 0, 1, 2

# Rows of the per-cable constant table ``const`` (shape (len(CONST_ROWS), N)).
CONST_ROWS = (
    "gear",
    "pitch",
    "mu_theta",
    "kp",
    "kd",
    "ki",
    "torque_limit",
    "slip_capacity",
    "rated_torque",
    "level_wind_pitch",
)
(
    GEAR,
    PITCH,
    MU_THETA,
    KP,
    KD,
    KI,
    TORQUE_LIMIT,
    SLIP_CAPACITY,
    RATED_TORQUE,
    LEVEL_WIND_PITCH,
) = range(len(CONST_ROWS))

# Entries of the scalar parameter vector ``scalars``.
SCALAR_ROWS = (
    "mass_kg",
    "cable_damping_ratio",
    "motor_friction_Nm",
    "backlash_rad",
    "level_wind_time_constant_s",
    "ambient_C",
    "thermal_resistance_K_per_W",
    "thermal_time_constant_s",
    "copper_loss_W_at_rated",
)
(
    MASS,
    CABLE_DAMPING,
    MOTOR_FRICTION,
    BACKLASH,
    LW_LAG,
    AMBIENT,
    THERMAL_R,
    THERMAL_TAU,
    COPPER_LOSS,
) = range(len(SCALAR_ROWS))

# Rows of the per-cable state table ``axes`` (shape (len(AXIS_ROWS), N)), written in place.
AXIS_ROWS = (
    "motor_rad",
    "motor_rate",
    "motor_rate_mid",
    "drum_rad",
    "unstretched_m",
    "servo_integral",
    "target_motor_rad",
    "target_rate",
    "segment_from",
    "segment_to",
    "segment_start_s",
    "segment_period_s",
    "previous_from",
    "previous_to",
    "previous_start_s",
    "previous_period_s",
    "torque_ff_Nm",
    "level_wind_m",
    "level_wind_target_m",
    "temperature_C",
    "tension_N",
    "winch_tension_N",
    "motor_torque_Nm",
    "slip_total_rad",
    "pending_slip_rad",
    "level_wind_offset_m",
    "creep_m_per_s",
    "level_wind_drift_m_s",
    "drum_at_lay_start",
    "extrapolation_s",
)
(
    MOTOR,
    MOTOR_RATE,
    MOTOR_RATE_MID,
    DRUM,
    UNSTRETCHED,
    INTEGRAL,
    TARGET,
    TARGET_RATE,
    SEGMENT,  # a CSP segment: from, to, start, period (four rows)
    _,
    SEGMENT_START,
    _,
    PREVIOUS,
    _,
    _,
    _,
    TORQUE_FF,
    LEVEL_WIND,
    LEVEL_WIND_TARGET,
    TEMPERATURE,
    TENSION,
    WINCH_TENSION,
    MOTOR_TORQUE,
    SLIP_TOTAL,
    PENDING_SLIP,
    LEVEL_WIND_OFFSET,
    CREEP,
    LEVEL_WIND_DRIFT,
    DRUM_AT_LAY_START,
    EXTRAPOLATION,
) = range(len(AXIS_ROWS))

# Per-cable flags ``flags`` (shape (len(FLAG_ROWS), N), bool).
FLAG_ROWS = ("enabled", "level_wind_enabled", "broken", "level_wind_stalled", "riding", "saturated")
ENABLED, LEVEL_WIND_ENABLED, BROKEN, STALLED, RIDING, SATURATED = range(len(FLAG_ROWS))


@njit(cache=True)
def segment_at(axes: np.ndarray, row: int, i: int, t: float) -> tuple[float, float]:
    """Target (rad) and its rate (rad/s) at plant time t on the linear CSP segment stored
    from ``row`` (from, to, start, period) of axis i: from → to over the period, then on at
    the same rate for up to ``EXTRAPOLATION`` more seconds while the next SYNC is late (the
    drive extrapolates, as CSP drives may when a target does not come in time; 0: it holds
    the target), then held there."""
    start, period = axes[row + 2, i], axes[row + 3, i]
    a, b = axes[row, i], axes[row + 1, i]
    if period <= 0.0:
        return b, 0.0
    if t <= start:
        return a, 0.0
    run_on = axes[EXTRAPOLATION, i]
    rate = (b - a) / period
    if t >= start + period + run_on:  # held where the extrapolation got
        return b + rate * run_on, 0.0
    return a + rate * (t - start), rate


@njit(cache=True)
def csp_target(axes: np.ndarray, i: int, t: float) -> tuple[float, float]:
    """Axis i's CSP target and rate at plant time t: the newest segment once it has begun,
    the one before it until then (a SYNC's segment may begin inside a physics step)."""
    if t >= axes[SEGMENT_START, i]:
        return segment_at(axes, SEGMENT, i, t)
    return segment_at(axes, PREVIOUS, i, t)


@njit(cache=True)
def command_axis(
    axes: np.ndarray,
    flags: np.ndarray,
    i: int,
    target: float,
    torque_ff: float,
    enabled: bool,
    period: float,
    start: float,
) -> None:
    """A new CSP target for axis i from plant time ``start`` (see
    :meth:`simhw.physics.plant.Plant.command_axis`): an enabled axis gets the segment from
    where its target is then; a newly enabled one starts at the target, a disabled one
    holds at its motor angle; both without a segment."""
    if enabled and flags[ENABLED, i]:
        origin, _ = csp_target(axes, i, start)
        for k in range(4):
            axes[PREVIOUS + k, i] = axes[SEGMENT + k, i]
        axes[SEGMENT, i], axes[SEGMENT + 1, i] = origin, target
        axes[SEGMENT + 2, i], axes[SEGMENT + 3, i] = start, period
    else:
        hold = target if enabled else axes[MOTOR, i]
        for row in (SEGMENT, PREVIOUS):
            axes[row, i] = axes[row + 1, i] = hold
            axes[row + 2, i], axes[row + 3, i] = -np.inf, 0.0
        axes[TARGET, i], axes[TARGET_RATE, i] = hold, 0.0
    axes[TORQUE_FF, i] = torque_ff if enabled else 0.0
    flags[ENABLED, i] = enabled


@njit(cache=True)
def command_axes(
    axes: np.ndarray,
    flags: np.ndarray,
    new: np.ndarray,
    target: np.ndarray,
    torque_ff: np.ndarray,
    enabled: np.ndarray,
    period: np.ndarray,
    start: np.ndarray,
) -> None:
    """:func:`command_axis` for every axis i with ``new[i]``, all arrays (N,)."""
    for i in range(new.size):
        if new[i]:
            command_axis(axes, flags, i, target[i], torque_ff[i], enabled[i], period[i], start[i])


@njit(cache=True)
def advance(
    h: float,
    time_s: float,
    pattern: int,
    position: np.ndarray,
    rotation: np.ndarray,
    twist: np.ndarray,
    base: np.ndarray,
    platform: np.ndarray,
    com: np.ndarray,
    gravity_m_s2: np.ndarray,
    rho: np.ndarray,
    ea: np.ndarray,
    mass: np.ndarray,
    inertia_body: np.ndarray,
    damping: np.ndarray,
    external_force: np.ndarray,
    axes: np.ndarray,
    flags: np.ndarray,
    const: np.ndarray,
    scalars: np.ndarray,
) -> None:
    """One step of h seconds from plant time ``time_s``, all state written in place.
    position (dim,), rotation (dim, dim), twist (dof,) = [v; ω]; the true anchors a_i
    (N, dim) and b_i (N, dim), the COM (dim,) and g (dim,), at the step's start ρ (N,)
    cable per drum radian and E·A (N,) (N); mass (dof+N, dof+N) with the motor inertias on
    its diagonal (the platform block is refreshed here for a rotating body)."""
    dof, n = twist.shape[0], base.shape[0]
    lengths, _, _, at = cable_arrays(base, platform, position, rotation, dof)
    gravity = gravity_arrays(rotation, scalars[MASS], com, gravity_m_s2, dof)
    # the drive's interpolator: each servo target where its CSP segment is at the step's end
    for i in range(n):
        axes[TARGET, i], axes[TARGET_RATE, i] = csp_target(axes, i, time_s + h)
    F, ka, ca = _cable_forces(lengths, at, twist, rho, ea, axes, flags, const, scalars)
    _platform_forces(
        pattern, F, gravity, damping, external_force, rotation, inertia_body, twist, mass
    )
    K, C = _winch_forces(F, at, rho, ka, ca, damping, axes, flags, const, scalars)
    u, du = _step_with_friction(h, mass, K, C, F, twist, rho, axes, flags, const, scalars)
    _move(h, pattern, u, du, twist, position, rotation)
    _drums_after_step(h, u, du, rho, ea, axes, flags, const, scalars)


@njit(cache=True)
def _cable_forces(
    lengths: np.ndarray,
    at: np.ndarray,
    twist: np.ndarray,
    rho: np.ndarray,
    ea: np.ndarray,
    axes: np.ndarray,
    flags: np.ndarray,
    const: np.ndarray,
    scalars: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Generalised forces F (dof + N,) of the cable tensions on the platform, and the
    stiffness k and damping c (N,) of each taut cable; tensions and winch-side tensions
    written to ``axes``."""
    # cable tensions T = max(0, k·e + c·ė), k = EA/L0, c = 2ζ√(k·m/N)
    n, dof = lengths.shape[0], at.shape[0]
    F = np.zeros(dof + n)
    ka = np.zeros(n)
    ca = np.zeros(n)
    for i in range(n):
        gear = const[GEAR, i]
        k = ea[i] / axes[UNSTRETCHED, i]
        c = 2.0 * scalars[CABLE_DAMPING] * math.sqrt(k * scalars[MASS] / n)
        length_rate = 0.0
        for j in range(dof):
            length_rate -= at[j, i] * twist[j]
        stretch = lengths[i] - axes[UNSTRETCHED, i]
        stretch_rate = length_rate - rho[i] * axes[MOTOR_RATE, i] / gear
        tension = 0.0
        if stretch > 0.0 and not flags[BROKEN, i]:
            tension = max(k * stretch + c * stretch_rate, 0.0)
            ka[i], ca[i] = k, c
        axes[TENSION, i] = tension
        for j in range(dof):
            F[j] += at[j, i] * tension
    return F, ka, ca


@njit(cache=True)
def _friction(
    i: int, rate: float, rho: np.ndarray, axes: np.ndarray, const: np.ndarray, scalars: np.ndarray
) -> tuple[float, float, float]:
    """At motor rate ``rate`` (rad/s): the winch-side tension T·e^{−tanh(v/1 mm/s)·μθ}
    (capstan: kinetic friction once the cable slides at v = ρ·rate/g, smoothed over
    ±1 mm/s), the motor torque of it and of the Coulomb friction −f·tanh(rate/0.01 rad/s)
    (N·m), and that torque's slope (N·m·s/rad)."""
    lever = rho[i] / const[GEAR, i]
    slide = math.tanh(lever * rate / 1e-3)
    winch = axes[TENSION, i] * math.exp(-slide * const[MU_THETA, i])
    spin = math.tanh(rate / 0.01)
    coulomb = scalars[MOTOR_FRICTION]
    torque = winch * lever - coulomb * spin
    slope = -winch * lever * const[MU_THETA, i] * (1.0 - slide * slide) * lever / 1e-3
    slope -= coulomb * (1.0 - spin * spin) / 0.01
    return winch, torque, slope


@njit(cache=True)
def _platform_forces(
    pattern: int,
    F: np.ndarray,
    gravity: np.ndarray,
    damping: np.ndarray,
    external_force: np.ndarray,
    rotation: np.ndarray,
    inertia_body: np.ndarray,
    twist: np.ndarray,
    mass: np.ndarray,
) -> None:
    """Add gravity, damping, the external force and (spatial) the gyroscopic moment to F;
    refresh the rotational block of ``mass`` (R·I_body·Rᵀ)."""
    dof, dim = twist.shape[0], external_force.shape[0]
    for j in range(dof):
        F[j] += gravity[j] - damping[j] * twist[j]
    for j in range(dim):
        F[j] += external_force[j]
    if pattern == SPATIAL:
        inertia = np.zeros((3, 3))  # R·I_body·Rᵀ
        for a in range(3):
            for b in range(3):
                total = 0.0
                for c in range(3):
                    for d in range(3):
                        total += rotation[a, c] * inertia_body[c, d] * rotation[b, d]
                inertia[a, b] = total
        mass[3:6, 3:6] = inertia
        omega = twist[3:6]
        spin = np.zeros(3)
        for a in range(3):
            for b in range(3):
                spin[a] += inertia[a, b] * omega[b]
        F[3] -= omega[1] * spin[2] - omega[2] * spin[1]
        F[4] -= omega[2] * spin[0] - omega[0] * spin[2]
        F[5] -= omega[0] * spin[1] - omega[1] * spin[0]


@njit(cache=True)
def _winch_forces(
    F: np.ndarray,
    at: np.ndarray,
    rho: np.ndarray,
    ka: np.ndarray,
    ca: np.ndarray,
    damping: np.ndarray,
    axes: np.ndarray,
    flags: np.ndarray,
    const: np.ndarray,
    scalars: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The motor rows of F (the servo's torque) and the tangent stiffness K and damping C
    (dof + N, dof + N)."""
    dof, n = at.shape
    size = dof + n
    # winches: saturating CSP servo
    K = np.zeros((size, size))
    C = np.zeros((size, size))
    for i in range(n):
        gear = const[GEAR, i]
        servo = (
            const[KP, i] * (axes[TARGET, i] - axes[MOTOR, i])
            + const[KD, i] * (axes[TARGET_RATE, i] - axes[MOTOR_RATE, i])
            + const[KI, i] * axes[INTEGRAL, i]
            + axes[TORQUE_FF, i]
        )
        limit = const[TORQUE_LIMIT, i]
        saturated = abs(servo) > limit
        flags[SATURATED, i] = saturated
        enabled = flags[ENABLED, i]
        axes[MOTOR_TORQUE, i] = min(max(servo, -limit), limit) if enabled else 0.0
        F[dof + i] = axes[MOTOR_TORQUE, i]  # the friction bands: :func:`_step_with_friction`
        if enabled and not saturated:
            K[dof + i, dof + i] -= const[KP, i]
            C[dof + i, dof + i] -= const[KD, i]
        # tangent stiffness and damping of a taut cable: −k·JᵢᵀJᵢ with the length-rate row
        # Jᵢ = [−A^T[:, i]ᵀ, −ρᵢ/gᵢ at its motor]
        if ka[i] > 0.0:
            row = np.zeros(dof + 1)
            for j in range(dof):
                row[j] = -at[j, i]
            row[dof] = -rho[i] / gear
            for a in range(dof + 1):
                ia = a if a < dof else dof + i
                for b in range(dof + 1):
                    ib = b if b < dof else dof + i
                    K[ia, ib] -= ka[i] * row[a] * row[b]
                    C[ia, ib] -= ca[i] * row[a] * row[b]
    for j in range(dof):
        C[j, j] -= damping[j]
    return K, C


FRICTION_NEWTON = 6
"""Most Newton iterations on the step-mid motor rates (one at rest, 2–4 at a break)."""
FRICTION_TOL_RAD_S = 1e-5
"""Newton stops once the step-mid motor rates move less than this (rad/s at the motor,
~50 nm/s of cable: 1e-4 of the capstan's band)."""


@njit(cache=True)
def _step_with_friction(
    h: float,
    mass: np.ndarray,
    K: np.ndarray,
    C: np.ndarray,
    F: np.ndarray,
    twist: np.ndarray,
    rho: np.ndarray,
    axes: np.ndarray,
    flags: np.ndarray,
    const: np.ndarray,
    scalars: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The trapezoidal step with each motor's friction torque f (capstan load and Coulomb,
    :func:`_friction`) taken at the step-mid rate ω = u + Δu/2, where the positions move.
    Near rest f is a damper far stiffer than the servo (CoGiRo at 200 Hz: h·f'/J ≈ 20):
    taken at the last rate it chattered at a quarter of the rate (±1 mm/s of cable, the
    load cells ±2 %); linearised once at rest, it held a breaking cable's motor (f' over
    a Δω 1000× the band). So Newton: f(ω_k) + f'(ω_k)·(u + Δu/2 − ω_k) enters the step,
    ω_k from the last step's mid rate until it stops moving. The winch-side tensions are
    written at the final ω."""
    dof, n = twist.shape[0], rho.shape[0]
    guess = axes[MOTOR_RATE_MID].copy()
    start = axes[MOTOR_RATE]
    for _ in range(FRICTION_NEWTON):
        Fk, Ck = F.copy(), C.copy()
        for i in range(n):
            _, torque, slope = _friction(i, guess[i], rho, axes, const, scalars)
            Fk[dof + i] += torque + slope * (start[i] - guess[i])
            Ck[dof + i, dof + i] += slope
        u, du = _trapezoidal_step(h, mass, K, Ck, Fk, twist, axes, flags)
        moved = 0.0
        for i in range(n):
            mid = u[dof + i] + 0.5 * du[dof + i]
            moved = max(moved, abs(mid - guess[i]))
            guess[i] = mid
        if moved < FRICTION_TOL_RAD_S:
            break
    for i in range(n):
        axes[WINCH_TENSION, i] = _friction(i, guess[i], rho, axes, const, scalars)[0]
    return u, du


@njit(cache=True)
def _trapezoidal_step(
    h: float,
    mass: np.ndarray,
    K: np.ndarray,
    C: np.ndarray,
    F: np.ndarray,
    twist: np.ndarray,
    axes: np.ndarray,
    flags: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The velocities u (dof + N,) at the step's start and their change du over it:
    (M − h²/4·K − h/2·C)·du = h·F + h²/2·K·u, a braked motor's row held at rest."""
    dof, size = twist.shape[0], F.shape[0]
    n = size - dof
    u = np.empty(size)
    u[:dof] = twist
    u[dof:] = axes[MOTOR_RATE]
    lhs = mass - (h * h / 4.0) * K - (h / 2.0) * C
    rhs = h * F
    for a in range(size):
        ku = 0.0
        for b in range(size):
            ku += K[a, b] * u[b]
        rhs[a] += (h * h / 2.0) * ku
    for i in range(n):
        if not flags[ENABLED, i]:  # the brake holds a disabled drive's motor
            row_i = dof + i
            lhs[row_i, :] = 0.0
            lhs[row_i, row_i] = 1.0
            rhs[row_i] = -u[row_i]
    du = solve_in_place(lhs, rhs)
    return u, du


@njit(cache=True)
def _move(
    h: float,
    pattern: int,
    u: np.ndarray,
    du: np.ndarray,
    twist: np.ndarray,
    position: np.ndarray,
    rotation: np.ndarray,
) -> None:
    """The platform's twist at the step's end and its pose moved by the step-mid twist."""
    dof, dim = twist.shape[0], position.shape[0]
    # stiff modes ring at the Nyquist rate in the end-of-step velocities; positions move
    # with the step-mid velocity, which is smooth
    mid = u + 0.5 * du
    for j in range(dof):
        twist[j] = u[j] + du[j]
    for j in range(dim):
        position[j] += h * mid[j]
    if pattern == SPATIAL:
        _rotate(rotation, mid[3:6] * h)
    elif pattern == PLANAR:
        angle = mid[2] * h
        cos, sin = math.cos(angle), math.sin(angle)
        r00, r01, r10, r11 = rotation[0, 0], rotation[0, 1], rotation[1, 0], rotation[1, 1]
        rotation[0, 0] = cos * r00 - sin * r10
        rotation[0, 1] = cos * r01 - sin * r11
        rotation[1, 0] = sin * r00 + cos * r10
        rotation[1, 1] = sin * r01 + cos * r11


@njit(cache=True)
def _drums_after_step(
    h: float,
    u: np.ndarray,
    du: np.ndarray,
    rho: np.ndarray,
    ea: np.ndarray,
    axes: np.ndarray,
    flags: np.ndarray,
    const: np.ndarray,
    scalars: np.ndarray,
) -> None:
    """Motors, servo integrators, drums (backlash, creep, slip), level winds and motor
    temperatures at the step's end."""
    n = rho.shape[0]
    dof = u.shape[0] - n
    mid = u + 0.5 * du
    half = scalars[BACKLASH] / 2.0
    for i in range(n):
        axes[MOTOR_RATE, i] = u[dof + i] + du[dof + i]
        axes[MOTOR_RATE_MID, i] = mid[dof + i]
        axes[MOTOR, i] += h * mid[dof + i]
        if not flags[ENABLED, i]:
            axes[INTEGRAL, i] = 0.0
        elif not flags[SATURATED, i]:  # no integration while saturated
            axes[INTEGRAL, i] += h * (axes[TARGET, i] - axes[MOTOR, i])
        # a taut cable pulls the (massless) drum to the pay-out side of the play, a slack
        # one leaves it inside the play; a slip turns the drum alone
        old_drum = axes[DRUM, i]
        follow = axes[MOTOR, i] / const[GEAR, i] + axes[SLIP_TOTAL, i]
        if axes[TENSION, i] > 0.0:
            axes[DRUM, i] = follow + half
            axes[UNSTRETCHED, i] += axes[CREEP, i] * h
        else:
            axes[DRUM, i] = min(max(old_drum, follow - half), follow + half)
        axes[UNSTRETCHED, i] += rho[i] * (axes[DRUM, i] - old_drum)
        # over its friction capacity the drum lets go until the tension is back at it
        excess = axes[WINCH_TENSION, i] - const[SLIP_CAPACITY, i]
        if excess > 0.0:
            axes[PENDING_SLIP, i] += excess / (ea[i] / axes[UNSTRETCHED, i]) / rho[i]
        slip = axes[PENDING_SLIP, i]
        if slip != 0.0:
            axes[DRUM, i] += slip
            axes[UNSTRETCHED, i] += rho[i] * slip
            axes[SLIP_TOTAL, i] += slip
            axes[PENDING_SLIP, i] = 0.0
        # level-wind carriage: first-order lag; a stall freezes it, a drift (a slipping belt
        # between its servo and the carriage) moves it away from where its servo puts it —
        # the carriage's own scale, which the TPDO carries, sees it; off the groove by half
        # a pitch the cable rides
        if not flags[STALLED, i]:
            lag = scalars[LW_LAG]
            axes[LEVEL_WIND, i] += (axes[LEVEL_WIND_TARGET, i] - axes[LEVEL_WIND, i]) * (h / lag)
        axes[LEVEL_WIND_OFFSET, i] += axes[LEVEL_WIND_DRIFT, i] * h
        carriage = axes[LEVEL_WIND, i] + axes[LEVEL_WIND_OFFSET, i]
        turns = (axes[DRUM, i] - axes[DRUM_AT_LAY_START, i]) / (2.0 * math.pi)
        if abs(carriage - turns * const[LEVEL_WIND_PITCH, i]) > const[PITCH, i] / 2.0:
            flags[RIDING, i] = True
        # motor heating: copper loss ∝ (τ/τ_rated)², first order towards R·P above ambient
        load = axes[MOTOR_TORQUE, i] / const[RATED_TORQUE, i]
        steady = scalars[AMBIENT] + scalars[COPPER_LOSS] * load * load * scalars[THERMAL_R]
        axes[TEMPERATURE, i] += (steady - axes[TEMPERATURE, i]) * (h / scalars[THERMAL_TAU])


@njit(cache=True)
def _rotate(R: np.ndarray, phi: np.ndarray) -> None:
    """R ← exp([φ]×)·R (Rodrigues: E = cos θ·I + sin θ·[k]× + (1 − cos θ)·k·kᵀ, k = φ/θ),
    then a first-order re-orthonormalisation R ← E·R·(3I − (E·R)ᵀ(E·R))/2; in loops (a
    BLAS call per 3×3 product costs more than its arithmetic)."""
    angle = math.sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2])
    if angle < 1e-15:
        return
    k0, k1, k2 = phi[0] / angle, phi[1] / angle, phi[2] / angle
    c, s = math.cos(angle), math.sin(angle)
    v = 1.0 - c
    E = np.empty((3, 3))
    E[0, 0], E[0, 1], E[0, 2] = c + v * k0 * k0, v * k0 * k1 - s * k2, v * k0 * k2 + s * k1
    E[1, 0], E[1, 1], E[1, 2] = v * k1 * k0 + s * k2, c + v * k1 * k1, v * k1 * k2 - s * k0
    E[2, 0], E[2, 1], E[2, 2] = v * k2 * k0 - s * k1, v * k2 * k1 + s * k0, c + v * k2 * k2
    out = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            for m in range(3):
                out[i, j] += E[i, m] * R[m, j]
    gram = np.zeros((3, 3))  # outᵀ·out
    for i in range(3):
        for j in range(3):
            for m in range(3):
                gram[i, j] += out[m, i] * out[m, j]
    for i in range(3):
        for j in range(3):
            total = 0.0
            for m in range(3):
                total += out[i, m] * ((1.5 if m == j else 0.0) - 0.5 * gram[m, j])
            R[i, j] = total
