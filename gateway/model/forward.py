"""Forward kinematics: pose from measured cable lengths.

Levenberg–Marquardt on the (over-determined) length equations f(q) = l(q) − l_meas,
step (JᵀJ + λ·diag(JᵀJ)) δ = −Jᵀf with J = ∂l/∂q (Marquardt 1963; Pott 2018, §5.3).
Warm-started from the last pose. Convergence is declared only when the last step is below
``step_tol`` (Gauss–Newton converges quadratically on consistent data, so the error left is
of order step²) *and* the rms residual is below ``residual_tol_m`` *and* JᵀJ is well
conditioned, so a local minimum, a singular pose or a wrong branch is never returned as a
good pose without the flag saying so. A Gauss–Newton step shorter than ``linear_tol`` (m or
rad) is the last one: it is taken without a trial evaluation (what it leaves is ~|δ|²/l,
~1e-10 m for 10 µm), which makes a warm-started tracking call one iteration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dposv, dsyevd

from gateway.model.kinematics import Geometry, inverse_kinematics, length_jacobian

_LAMBDA_START = 1e-6
_LAMBDA_MIN = 1e-12
_LAMBDA_MAX = 1e12


@dataclass(frozen=True, slots=True)
class ForwardResult:
    """pose: (dof,); residuals_m: (N,) l(pose) − l_meas; reason is '' when converged."""

    pose: np.ndarray
    residuals_m: np.ndarray
    iterations: int
    converged: bool
    reason: str

    @property
    def rms_residual_m(self) -> float:
        return float(np.sqrt(np.mean(self.residuals_m**2)))


def forward_kinematics(
    geometry: Geometry,
    lengths_m: np.ndarray,
    initial_pose: np.ndarray,
    *,
    residual_tol_m: float = 1e-3,
    step_tol: float = 1e-6,
    linear_tol: float = 1e-5,
    max_iterations: int = 50,
    max_condition: float = 1e12,
) -> ForwardResult:
    """Solve l(q) = lengths_m (N,) for q (dof,), starting at ``initial_pose`` (dof,)."""
    if lengths_m.shape != (geometry.n_cables,):
        raise ValueError(
            f"lengths_m: expected {geometry.n_cables} values, got {lengths_m.shape[0]}"
        )
    if geometry.n_cables < geometry.dof:
        raise ValueError(
            f"forward kinematics needs at least {geometry.dof} cables, have {geometry.n_cables}"
        )
    pose = np.array(initial_pose, dtype=float)
    state = inverse_kinematics(geometry, pose)
    f = state.lengths_m - lengths_m
    cost = float(f @ f)
    lam = _LAMBDA_START
    reason = f"no convergence in {max_iterations} iterations"
    iteration = 0
    jtj = np.eye(geometry.dof)
    for iteration in range(1, max_iterations + 1):  # noqa: B007 - reported below
        jac = length_jacobian(geometry, pose, state)
        jtj = jac.T @ jac
        neg_grad = -(jac.T @ f)
        damping = jtj.diagonal() + 1e-15
        accepted = False
        while lam <= _LAMBDA_MAX:
            _, step, info = dposv(jtj + np.diag(lam * damping), neg_grad)
            if info == 0:
                if lam <= _LAMBDA_START and np.abs(step).max() < linear_tol:
                    # A Gauss–Newton step this short lands within O(|δ|²/l) of the
                    # solution: take it, with the residual to first order, f + Jδ.
                    pose = pose + step
                    f = f + jac @ step
                    cost = float(f @ f)
                    reason = ""
                    break
                trial = pose + step
                trial_state = inverse_kinematics(geometry, trial)
                trial_f = trial_state.lengths_m - lengths_m
                trial_cost = float(trial_f @ trial_f)
                if trial_cost <= cost:
                    accepted = True
                    lam = max(lam * 0.1, _LAMBDA_MIN)
                    break
            lam *= 10.0
        if reason == "":
            break
        if not accepted:
            reason = "stalled: no descent step (local minimum or singular pose)"
            break
        decrease = cost - trial_cost
        pose, state, f, cost_before, cost = trial, trial_state, trial_f, cost, trial_cost
        if np.abs(step).max() < step_tol or decrease <= 1e-12 * cost_before or cost < 1e-28:
            reason = ""
            break
    rms = float(np.sqrt(cost / geometry.n_cables))
    if reason == "" and rms > residual_tol_m:
        reason = f"rms residual {rms:.3e} m above {residual_tol_m:.1e} m (wrong branch or bad data)"
    if reason == "":
        eig = dsyevd(jtj, compute_v=0)[0]
        if eig[0] <= eig[-1] / max_condition:
            reason = f"singular pose: cond(JᵀJ) = {eig[-1] / max(eig[0], 1e-300):.2e}"
    return ForwardResult(pose, f, iteration, reason == "", reason)
