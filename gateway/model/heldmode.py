"""How stiffly a platform's cable lengths hold it: the slowest mode of the held platform.

With every unstretched length fixed the cables act as springs k_i = EA_i/l_i along their
lengths, so a pose displacement δq stores ½·δqᵀ·JᵀKJ·δq (J = ∂l/∂q) and the platform's
modes solve JᵀKJ·v = ω²·M·v (M: mass and inertia about the platform origin, in the pose
coordinates at small angles). Near a singularity of the cable Jacobian (a pose where some
motion barely changes any length) the slowest mode drops towards 0 Hz: there the lengths
no longer hold the platform, a move's end sets it swaying and the tensions swing with it.
CoGiRo, home 4.8 Hz: of its 10 least stiff accepted targets, those at 0.53 and 0.61 Hz
ended a move in a snag (+82 N) and a slack verdict, every one from 0.75 Hz up held.

The same mode bounds the tension loop: the admittance integrates the tension error into
the lengths, dΔL0/dt = γ·(t − t_d), a first-order loop of rate γ·k (rad/s) on a cable of
stiffness k. An integrator as fast as the mode it pushes drives the sway instead of letting
it ring out (CoGiRo, γ·k/2π ~3.5 Hz at a pose held at 1.65 Hz: ±89 N swinging through zero
into a false snag during a calibration rest), so :func:`admittance_gain_cap` keeps
γ·max(k) at most ω_min.

The cycle evaluates the mode every 50 ms: compiled, one pass, no LAPACK — numpy's eigvalsh
on the 6×6 matrix took 9 µs hot but 76 µs median in the tick, its code cold in the cache
after the 49 ticks between (a cyclic Jacobi in numba: ~2 µs either way).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from gateway.model.kinematics import inverse_kinematics, jacobian_of
from gateway.model.restpose import equilibrium_jacobian
from gateway.robot import RobotModel

JACOBI_TOL = 1e-13
"""Cyclic Jacobi stops when the off-diagonal part is this small relative to the matrix
(Frobenius norms): the smallest eigenvalue then to ~JACOBI_TOL·‖H‖."""


def mass_matrix(model: RobotModel) -> np.ndarray:
    """(dof, dof) M: the platform's mass on the translations, its inertia on the angles."""
    dim = model.pattern.dim
    return np.block(
        [
            [np.eye(dim) * model.mass_kg, np.zeros((dim, model.inertia_kg_m2.shape[0]))],
            [np.zeros((model.inertia_kg_m2.shape[0], dim)), model.inertia_kg_m2],
        ]
    )


def mass_whitening(model: RobotModel) -> np.ndarray:
    """(dof, dof) W = L⁻¹ with M = L·Lᵀ (:func:`mass_matrix`): ω² are the eigenvalues of the
    symmetric W·JᵀKJ·Wᵀ. Once per robot: M does not change with the pose."""
    return np.linalg.inv(np.linalg.cholesky(mass_matrix(model)))


def slowest_mode_hz(
    model: RobotModel, pose: np.ndarray, active: np.ndarray, whitening: np.ndarray
) -> float:
    """The lowest natural frequency (Hz) of the platform at ``pose`` (dof,) held by the
    lengths of the ``active`` cables (N,): √λ_min(W·JᵀKJ·Wᵀ)/2π (0: they leave a motion
    free); ``whitening`` W from :func:`mass_whitening`."""
    state = inverse_kinematics(model.geometry, pose)
    stiffness = model.axial_stiffness_N / state.lengths_m
    return slowest_mode_at(state.structure_matrix, stiffness, pose, active, whitening)


def payout_sensitivity(
    model: RobotModel,
    pose: np.ndarray,
    tension_N: np.ndarray,
    active: np.ndarray,
    cable: int,
    payload_kg: float = 0.0,
) -> np.ndarray | None:
    """∂t/∂L0 (N,) (N/m): how every tension at ``pose`` (dof,), carrying ``tension_N``
    (N,), moves as the unstretched length of ``cable`` grows (paid out) with the others
    held, the platform settling where the ``active`` cables balance it and the payload
    again. The equilibrium r(q, L0) = Aᵀ(q)·t + w_ext(q) = 0 with t = K·(l(q) − L0):
    ∂r/∂q = Aᵀ·K·J + G (J = ∂l/∂q; G = ∂r/∂q at fixed tensions, the moment arms and
    gravity's moment turning with the platform, :func:`gateway.model.restpose.
    equilibrium_jacobian`), so δq = (Aᵀ·K·J + G)⁻¹·a_c·k_c·δ and δt = K·J·δq − k_c·e_c·δ.
    Without G, IPAnema's w5 and w7 were taken to stay put while w3 reeled in, where they
    move by 9 N/mm (on a platform whose cables meet near its origin the turning arms
    hold as much as the cables' stretch). None where the active cables leave a motion
    free."""
    state = inverse_kinematics(model.geometry, pose)
    at = np.where(active, state.structure_matrix, 0.0)
    k = np.where(active, model.axial_stiffness_N / state.lengths_m, 0.0)
    jac = jacobian_of(state.structure_matrix, pose)
    held = np.where(active, tension_N, 0.0)
    tangent = (at * k) @ jac + equilibrium_jacobian(model, pose, held, payload_kg)
    try:
        moved = np.linalg.solve(tangent, at[:, cable] * k[cable])
    except np.linalg.LinAlgError:
        return None
    out = k * (jac @ moved)
    out[cable] -= k[cable]
    return np.where(active, out, 0.0)


def slowest_mode_at(
    structure_matrix: np.ndarray,
    stiffness_N_m: np.ndarray,
    pose: np.ndarray,
    active: np.ndarray,
    whitening: np.ndarray,
) -> float:
    """:func:`slowest_mode_hz` from the cable state at ``pose`` (dof,) already known:
    Aᵀ (dof, N) and the axial stiffnesses EA/l (N,) (N/m)."""
    lowest = lowest_mode_sq(structure_matrix, stiffness_N_m, pose, active, whitening)
    return float(np.sqrt(max(lowest, 0.0)) / (2.0 * np.pi))


@njit(cache=True)
def lowest_mode_sq(
    structure_matrix: np.ndarray,
    stiffness_N_m: np.ndarray,
    pose: np.ndarray,
    active: np.ndarray,
    whitening: np.ndarray,
) -> float:
    """ω²_min (rad²/s²): the smallest eigenvalue of H = W·JᵀKJ·Wᵀ (dof, dof) over the
    ``active`` cables, J = ∂l/∂q from Aᵀ (dof, N) at ``pose``."""
    jac = jacobian_of(structure_matrix, pose)
    dof = jac.shape[1]
    whitened = jac @ whitening.T
    h = np.zeros((dof, dof))
    for i in range(jac.shape[0]):
        if active[i]:
            for r in range(dof):
                kr = stiffness_N_m[i] * whitened[i, r]
                for c in range(dof):
                    h[r, c] += kr * whitened[i, c]
    return smallest_eigenvalue(h)


@njit(cache=True)
def smallest_eigenvalue(h: np.ndarray) -> float:
    """The smallest eigenvalue of the symmetric ``h`` (n, n), by cyclic Jacobi rotations
    (Golub & Van Loan, Matrix Computations, §8.5): each rotation Jᵀ·H·J zeroes one
    off-diagonal pair, the sweeps until :data:`JACOBI_TOL`; ``h`` is left as it was."""
    a = h.copy()
    n = a.shape[0]
    scale = 0.0
    for p in range(n):
        for q in range(n):
            scale += a[p, q] * a[p, q]
    for _ in range(50):
        off = 0.0
        for p in range(n):
            for q in range(p + 1, n):
                off += 2.0 * a[p, q] * a[p, q]
        if off <= JACOBI_TOL * JACOBI_TOL * scale:
            break
        for p in range(n - 1):
            for q in range(p + 1, n):
                apq = a[p, q]
                if apq == 0.0:
                    continue
                theta = (a[q, q] - a[p, p]) / (2.0 * apq)
                t = 1.0 / (abs(theta) + np.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
                c = 1.0 / np.sqrt(t * t + 1.0)
                s = t * c
                for k in range(n):
                    akp, akq = a[k, p], a[k, q]
                    a[k, p] = c * akp - s * akq
                    a[k, q] = s * akp + c * akq
                for k in range(n):
                    apk, aqk = a[p, k], a[q, k]
                    a[p, k] = c * apk - s * aqk
                    a[q, k] = s * apk + c * aqk
    lowest = a[0, 0]
    for p in range(1, n):
        lowest = min(lowest, a[p, p])
    return lowest


def admittance_gain_cap(mode_hz: float, stiffness_N_m: np.ndarray) -> float:
    """The largest admittance gain γ (m/(N·s)) whose loop rate on the stiffest cable stays
    at the slowest held mode: γ = 2π·f_min / max(k), k = EA/l (N,) (N/m); 0 without a
    cable."""
    if stiffness_N_m.size == 0:
        return 0.0
    return 2.0 * np.pi * mode_hz / float(np.max(stiffness_N_m))
