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

from typing import NamedTuple

import numpy as np
from numba import njit

from gateway.model.kinematics import Geometry, jacobian_of, pose_lengths_at
from gateway.model.linalg import cholesky_solve, surely_conditioned

_LAMBDA_START = 1e-6
_LAMBDA_MIN = 1e-12
_LAMBDA_MAX = 1e12


class ForwardResult(NamedTuple):
    """pose: (dof,); residuals_m: (N,) l(pose) − l_meas; reason is '' when converged."""

    pose: np.ndarray
    residuals_m: np.ndarray
    iterations: int
    converged: bool
    reason: str

    @property
    def rms_residual_m(self) -> float:
        return float(np.sqrt(np.mean(self.residuals_m**2)))


RESIDUAL_TOL_M = 1e-3
STEP_TOL = 1e-6
MAX_ITERATIONS = 50
MAX_CONDITION = 1e12
"""The defaults of :func:`forward_kinematics` (m, m or rad, iterations, cond(JᵀJ))."""


def forward_kinematics(
    geometry: Geometry,
    lengths_m: np.ndarray,
    initial_pose: np.ndarray,
    *,
    residual_tol_m: float = RESIDUAL_TOL_M,
    step_tol: float = STEP_TOL,
    linear_tol: float = 1e-5,
    max_iterations: int = MAX_ITERATIONS,
    max_condition: float = MAX_CONDITION,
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
    pose, f, iteration, status, value = levenberg_marquardt(
        geometry.base_anchors_m,
        geometry.platform_anchors_m,
        np.asarray(lengths_m, dtype=float),
        np.array(initial_pose, dtype=float),
        residual_tol_m,
        step_tol,
        linear_tol,
        max_iterations,
        max_condition,
    )
    return forward_result(pose, f, iteration, status, value, residual_tol_m, max_iterations)


def forward_result(
    pose: np.ndarray,
    residuals_m: np.ndarray,
    iterations: int,
    status: int,
    value: float,
    residual_tol_m: float = RESIDUAL_TOL_M,
    max_iterations: int = MAX_ITERATIONS,
) -> ForwardResult:
    """What :func:`levenberg_marquardt` returned, as a result with its reason."""
    if status == CONVERGED:
        return ForwardResult(pose, residuals_m, iterations, True, "")
    reason = {
        NO_CONVERGENCE: f"no convergence in {max_iterations} iterations",
        STALLED: "stalled: no descent step (local minimum or singular pose)",
        RESIDUAL: f"rms residual {value:.3e} m above {residual_tol_m:.1e} m "
        "(wrong branch or bad data)",
        SINGULAR: f"singular pose: cond(JᵀJ) = {value:.2e}",
    }[status]
    return ForwardResult(pose, residuals_m, iterations, False, reason)


CONVERGED, NO_CONVERGENCE, STALLED, RESIDUAL, SINGULAR = range(5)


@njit(cache=True)
def _squared(f: np.ndarray) -> float:
    """fᵀf, a loop (np.dot is a BLAS call: more than the arithmetic at N ≤ 16)."""
    total = 0.0
    for x in f:
        total += x * x
    return total


@njit(cache=True)
def _normal_equations(jac: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """JᵀJ (dof, dof) and −Jᵀf (dof,) for J (N, dof), f (N,), in loops (see
    :func:`_squared`)."""
    n, dof = jac.shape
    jtj, neg_grad = np.zeros((dof, dof)), np.zeros(dof)
    for i in range(n):
        for a in range(dof):
            ja = jac[i, a]
            neg_grad[a] -= ja * f[i]
            for b in range(a + 1):
                jtj[a, b] += ja * jac[i, b]
    for a in range(dof):
        for b in range(a):
            jtj[b, a] = jtj[a, b]
    return jtj, neg_grad


@njit(cache=True)
def levenberg_marquardt(
    base: np.ndarray,
    platform: np.ndarray,
    lengths_m: np.ndarray,
    pose: np.ndarray,
    residual_tol_m: float,
    step_tol: float,
    linear_tol: float,
    max_iterations: int,
    max_condition: float,
) -> tuple[np.ndarray, np.ndarray, int, int, float]:
    """The iteration of :func:`forward_kinematics`, compiled. Returns the pose, the
    residuals, the iterations, a status code and its figure (rms or condition)."""
    n = lengths_m.shape[0]
    lengths, at = pose_lengths_at(base, platform, pose)
    f = lengths - lengths_m
    cost = _squared(f)
    lam = _LAMBDA_START
    status = NO_CONVERGENCE
    iteration = 0
    jtj = np.eye(pose.shape[0])
    for iteration in range(1, max_iterations + 1):  # noqa: B007 - reported below
        jac = jacobian_of(at, pose)
        jtj, neg_grad = _normal_equations(jac, f)
        damping = np.diag(jtj).copy() + 1e-15
        accepted = False
        trial, trial_f, trial_at, trial_cost = pose, f, at, cost
        step = np.zeros_like(pose)
        while lam <= _LAMBDA_MAX:
            step, ok = cholesky_solve(jtj + np.diag(lam * damping), neg_grad)
            if ok:
                if lam <= _LAMBDA_START and np.abs(step).max() < linear_tol:
                    # A Gauss–Newton step this short lands within O(|δ|²/l) of the
                    # solution: take it, with the residual to first order, f + Jδ.
                    pose = pose + step
                    for i in range(n):
                        for a in range(step.shape[0]):
                            f[i] += jac[i, a] * step[a]
                    cost = _squared(f)
                    status = CONVERGED
                    break
                trial = pose + step
                trial_lengths, trial_at = pose_lengths_at(base, platform, trial)
                trial_f = trial_lengths - lengths_m
                trial_cost = _squared(trial_f)
                if trial_cost <= cost:
                    accepted = True
                    lam = max(lam * 0.1, _LAMBDA_MIN)
                    break
            lam *= 10.0
        if status == CONVERGED:
            break
        if not accepted:
            status = STALLED
            break
        decrease = cost - trial_cost
        cost_before = cost
        pose, at, f, cost = trial, trial_at, trial_f, trial_cost
        if np.abs(step).max() < step_tol or decrease <= 1e-12 * cost_before or cost < 1e-28:
            status = CONVERGED
            break
    rms = np.sqrt(cost / n)
    if status == CONVERGED and rms > residual_tol_m:
        return pose, f, iteration, RESIDUAL, rms
    if status == CONVERGED and not surely_conditioned(jtj, max_condition):
        eig = np.linalg.eigvalsh(jtj)
        if eig[0] <= eig[-1] / max_condition:
            return pose, f, iteration, SINGULAR, eig[-1] / max(eig[0], 1e-300)
    return pose, f, iteration, status, rms
