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
"""

from __future__ import annotations

import numpy as np

from gateway.model.kinematics import inverse_kinematics, jacobian_of
from gateway.robot import RobotModel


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


def slowest_mode_at(
    structure_matrix: np.ndarray,
    stiffness_N_m: np.ndarray,
    pose: np.ndarray,
    active: np.ndarray,
    whitening: np.ndarray,
) -> float:
    """:func:`slowest_mode_hz` from the cable state at ``pose`` (dof,) already known:
    Aᵀ (dof, N) and the axial stiffnesses EA/l (N,) (N/m)."""
    jac = jacobian_of(structure_matrix, pose)[active] @ whitening.T
    k = stiffness_N_m[active]
    lowest = np.linalg.eigvalsh(jac.T @ (k[:, None] * jac))[0]
    return float(np.sqrt(max(lowest, 0.0)) / (2.0 * np.pi))


def admittance_gain_cap(mode_hz: float, stiffness_N_m: np.ndarray) -> float:
    """The largest admittance gain γ (m/(N·s)) whose loop rate on the stiffest cable stays
    at the slowest held mode: γ = 2π·f_min / max(k), k = EA/l (N,) (N/m)."""
    return 2.0 * np.pi * mode_hz / float(np.max(stiffness_N_m))
