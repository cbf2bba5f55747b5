"""Tension distribution: find t (N,) with A^T t + w = 0 and t_min ≤ t ≤ t_max.

Two methods over the same contract (a :class:`TensionResult`):

* :class:`QPDistributor` — min ‖t − t_ref‖² subject to the balance and the box, solved by
  OSQP (Stellato et al. 2020) set up once per robot and updated in place each call (warm start,
  solution polishing). t_ref = 0 gives the min-2-norm distribution.
* :func:`dual_newton_distribution` — the same QP solved exactly by a semismooth Newton method
  on its dual: with A = (A^T)ᵀ, t(λ) = clip(t_ref + A λ, t_min, t_max) minimises the
  Lagrangian over the box, and the dual gradient is −(A^T t(λ) + w); Newton steps with the
  generalised Hessian A^T D A (D = free cables) and an Armijo line search on the concave dual
  find the λ where the balance holds, and t(λ) is then the exact optimum (Qi & Sun 1993;
  the projection onto box ∩ affine set). The distributor falls back on it when OSQP stops
  without a certified answer.
* :func:`closed_form_distribution` — Pott's improved closed form (Pott, "An improved force
  distribution algorithm for over-constrained cable-driven parallel robots", 2014): the
  minimum-norm correction around the box middle t_m, t = t_m − A^{T+}(w + A^T t_m); a cable
  outside its box is fixed at the violated bound and the rest re-solved, until all fit or
  fewer than dof cables remain. It minimises ‖t − t_m‖ only while no bound is active, so it is
  not the QP optimum in general and may miss feasible poses; it needs no iterative solver.

Infeasible means the wrench is outside the wrench-feasible set at this pose: the result says
so with the tensions as NaN, it never clips.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import osqp
import scipy.sparse as sp
from numba import njit

#: Tolerance on the balance residual ‖A^T t + w‖∞ (N) and on box violation (N).
FEASIBILITY_TOL_N = 1e-6


class TensionResult(NamedTuple):
    """tensions_N: (N,), NaN when infeasible; excluded cables carry 0.

    margin_N: min over active cables of min(t − t_min, t_max − t); NaN when infeasible.
    """

    tensions_N: np.ndarray
    feasible: bool
    margin_N: float
    method: str
    iterations: int
    reason: str


@njit(cache=True)
def box_margin(
    tensions_N: np.ndarray, t_min_N: np.ndarray, t_max_N: np.ndarray, active: np.ndarray
) -> float:
    """Distance (N) of the active tensions to the nearest bound of their box (< 0 outside;
    NaN if one of them is NaN, inf if no cable is active)."""
    margin = np.inf
    for i in range(tensions_N.shape[0]):
        if active[i]:
            gap = min(tensions_N[i] - t_min_N[i], t_max_N[i] - tensions_N[i])
            if np.isnan(gap):
                return np.nan
            margin = min(margin, gap)
    return margin


@njit(cache=True)
def balance_error(
    structure_matrix: np.ndarray, tensions_N: np.ndarray, wrench: np.ndarray
) -> float:
    """‖A^T t + w‖∞ / max(1 N, ‖w‖∞): the wrench the tensions leave unbalanced, relative."""
    dof, n = structure_matrix.shape
    worst, scale = 0.0, 1.0
    for i in range(dof):
        r = wrench[i]
        for j in range(n):
            r += structure_matrix[i, j] * tensions_N[j]
        worst = max(worst, abs(r))
        scale = max(scale, abs(wrench[i]))
    return worst / scale


def _infeasible(n: int, method: str, iterations: int, reason: str) -> TensionResult:
    return TensionResult(np.full(n, np.nan), False, float("nan"), method, iterations, reason)


def _as_active(active: np.ndarray | None, n: int) -> np.ndarray:
    return np.ones(n, dtype=bool) if active is None else np.asarray(active, dtype=bool)


class QPDistributor:
    """OSQP tension distribution for one robot, set up once, updated and solved per call.

    Problem: min ½‖t‖² − t_refᵀt  s.t.  −w ≤ A^T t ≤ −w,  t_min ≤ t ≤ t_max (excluded
    cables: 0 ≤ t ≤ 0). The constraint matrix [A^T; I], shape (dof + N, N), keeps a dense
    sparsity pattern so that only its values change between calls.
    """

    def __init__(
        self,
        dof: int,
        t_min_N: np.ndarray,
        t_max_N: np.ndarray,
        *,
        eps: float = 1e-7,
        max_iter: int = 4000,
    ) -> None:
        n = t_min_N.shape[0]
        self.dof, self.n = dof, n
        self.t_min_N = np.asarray(t_min_N, dtype=float)
        self.t_max_N = np.asarray(t_max_N, dtype=float)
        self.mid_N = 0.5 * (self.t_min_N + self.t_max_N)
        """(N,) the middle of each box (the t_ref of margin-seeking distributions)."""
        rows = dof + 1
        indices = np.empty((n, rows), dtype=np.int64)
        indices[:, :dof] = np.arange(dof)
        indices[:, dof] = dof + np.arange(n)
        self._ax = np.ones((n, rows))
        A = sp.csc_matrix(
            (self._ax.ravel().copy(), indices.ravel(), np.arange(0, n * rows + 1, rows)),
            shape=(dof + n, n),
        )
        self._lower = np.concatenate((np.zeros(dof), self.t_min_N))
        self._upper = np.concatenate((np.zeros(dof), self.t_max_N))
        self._zeros = np.zeros(n)
        self._t_ref: np.ndarray | None = None
        """t_ref of the q in the solver; None forces an update."""
        self._all_active = np.ones(n, dtype=bool)
        self._active = self._all_active
        self._solver = osqp.OSQP()
        self._solver.setup(
            sp.identity(n, format="csc"),
            self._zeros,
            A,
            self._lower,
            self._upper,
            eps_abs=eps,
            eps_rel=eps,
            max_iter=max_iter,
            polishing=True,
            polish_refine_iter=5,
            warm_starting=True,
            verbose=False,
        )
        self._ext = self._solver._solver
        # numba loads the compiled checks on their first call (~ms): not in a real-time tick
        box_margin(self.mid_N, self.t_min_N, self.t_max_N, self._all_active)
        balance_error(np.zeros((dof, n)), self.mid_N, np.zeros(dof))
        self._ax_flat = self._ax.ravel()  # a view: writes to _ax reach it

    def solve(
        self,
        structure_matrix: np.ndarray,
        wrench: np.ndarray,
        t_ref_N: np.ndarray | None = None,
        active: np.ndarray | None = None,
    ) -> TensionResult:
        """Distribute for A^T (dof, N) and w_ext (dof,); t_ref (N,) default 0 (min norm).

        Hot path: the OSQP extension object is updated and solved directly (the Python
        wrapper's update/solve add ~15 µs of copies and result objects per call)."""
        dof = self.dof
        act = self._all_active if active is None else active
        if act is not self._active and act.tobytes() != self._active.tobytes():
            self._active = self._all_active if act.all() else np.array(act, dtype=bool)
            self._lower[dof:] = np.where(self._active, self.t_min_N, 0.0)
            self._upper[dof:] = np.where(self._active, self.t_max_N, 0.0)
            self._t_ref = None  # q depends on the active set
        act = self._active
        self._ax[:, :dof] = structure_matrix.T
        np.negative(wrench, out=self._lower[:dof])
        self._upper[:dof] = self._lower[:dof]
        q = None
        ref = self._zeros if t_ref_N is None else np.asarray(t_ref_N, dtype=float)
        if self._t_ref is None or ref.tobytes() != self._t_ref.tobytes():
            self._t_ref = ref.copy()
            q = -np.where(act, self._t_ref, 0.0)
        ext = self._ext
        ext.update_data_vec(q=q, l=self._lower, u=self._upper)
        ext.update_data_mat(P_x=None, P_i=None, A_x=self._ax_flat, A_i=None)
        ext.solve()
        info = ext.info
        status, iters = info.status_val, info.iter
        if status == osqp.SolverStatus.OSQP_SOLVED:
            t = np.array(ext.solution.x)
            if act is not self._all_active:
                t[~act] = 0.0
            margin = box_margin(t, self.t_min_N, self.t_max_N, act)
            balance = balance_error(structure_matrix, t, wrench)
            if balance <= FEASIBILITY_TOL_N and margin >= -FEASIBILITY_TOL_N:
                return TensionResult(t, True, margin, "osqp", iters, "")
        ext.warm_start(np.where(act, self.mid_N, 0.0), np.zeros(dof + self.n))
        if status in (
            osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE,
            osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE,
        ):
            return _infeasible(self.n, "osqp", iters, "wrench not feasible within the box")
        fallback = dual_newton_distribution(
            structure_matrix, wrench, self.t_min_N, self.t_max_N, t_ref_N, act
        )
        reason = (
            f"osqp {osqp.SolverStatus(status).name}; dual Newton: {fallback.reason or 'solved'}"
        )
        return TensionResult(
            fallback.tensions_N,
            fallback.feasible,
            fallback.margin_N,
            fallback.method,
            iters + fallback.iterations,
            reason,
        )


def closed_form_distribution(
    structure_matrix: np.ndarray,
    wrench: np.ndarray,
    t_min_N: np.ndarray,
    t_max_N: np.ndarray,
    active: np.ndarray | None = None,
) -> TensionResult:
    """Pott's improved closed form for A^T (dof, N), w (dof,), boxes (N,)."""
    dof, n = structure_matrix.shape
    act = _as_active(active, n)
    free = act.copy()
    t = np.zeros(n)
    lo, hi = np.asarray(t_min_N, dtype=float), np.asarray(t_max_N, dtype=float)
    fixed_wrench = np.asarray(wrench, dtype=float).copy()
    iterations = 0
    while True:
        iterations += 1
        if np.count_nonzero(free) < dof:
            return _infeasible(
                n, "closed_form", iterations, f"fewer than {dof} cables left unsaturated"
            )
        M = structure_matrix[:, free]
        mid = 0.5 * (lo[free] + hi[free])
        gram = M @ M.T
        try:
            correction = M.T @ np.linalg.solve(gram, -(fixed_wrench + M @ mid))
        except np.linalg.LinAlgError:
            return _infeasible(n, "closed_form", iterations, "structure matrix rank-deficient")
        t_free = mid + correction
        violation = np.maximum(lo[free] - t_free, t_free - hi[free])
        worst = int(np.argmax(violation))
        if violation[worst] <= FEASIBILITY_TOL_N:
            t[free] = t_free
            margin = box_margin(t, lo, hi, act)
            return TensionResult(t, True, margin, "closed_form", iterations, "")
        cable = int(np.flatnonzero(free)[worst])
        t[cable] = lo[cable] if t_free[worst] < lo[cable] else hi[cable]
        fixed_wrench += structure_matrix[:, cable] * t[cable]
        free[cable] = False


def dual_newton_distribution(
    structure_matrix: np.ndarray,
    wrench: np.ndarray,
    t_min_N: np.ndarray,
    t_max_N: np.ndarray,
    t_ref_N: np.ndarray | None = None,
    active: np.ndarray | None = None,
    *,
    max_iterations: int = 100,
) -> TensionResult:
    """Exact min ½‖t − t_ref‖² s.t. A^T t + w = 0, box; A^T (dof, N), w (dof,), boxes (N,)."""
    dof, n = structure_matrix.shape
    act = _as_active(active, n)
    lo = np.where(act, t_min_N, 0.0)
    hi = np.where(act, t_max_N, 0.0)
    ref = np.zeros(n) if t_ref_N is None else np.where(act, t_ref_N, 0.0)
    A = structure_matrix.T
    scale = max(1.0, float(np.abs(wrench).max()))
    width = max(float((hi - lo).max()), 1.0)
    # start at the unconstrained optimum: A^T (t_ref + A λ) = −w
    try:
        lam = np.linalg.solve(structure_matrix @ A, -(wrench + structure_matrix @ ref))
    except np.linalg.LinAlgError:
        lam = np.zeros(dof)

    def dual(lam_: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        z = ref + A @ lam_
        t_ = np.clip(z, lo, hi)
        residual_ = structure_matrix @ t_ + wrench
        value = 0.5 * float((t_ - ref) @ (t_ - ref)) - float(lam_ @ residual_)
        return value, t_, residual_

    value, t, residual = dual(lam)
    for iteration in range(1, max_iterations + 1):
        if np.abs(residual).max() <= 1e-12 * scale:
            margin = box_margin(t, lo, hi, act)
            return TensionResult(t, True, margin, "dual_newton", iteration, "")
        z = ref + A @ lam
        free = (z > lo) & (z < hi)
        hessian = structure_matrix[:, free] @ A[free]
        hessian += (1e-12 * max(1.0, float(np.trace(hessian)))) * np.eye(dof)
        direction = -np.linalg.solve(hessian, residual)
        slope = float(residual @ -direction)  # ∇g·δ with ∇g = −residual
        if slope <= 0.0:
            direction, slope = -residual, float(residual @ residual)
        # no cable's unclipped tension needs to move by more than the widest box in one step
        step = min(1.0, width / max(float(np.abs(A @ direction).max()), 1e-300))
        while step > 1e-14:
            trial_value, trial_t, trial_residual = dual(lam + step * direction)
            # Armijo on the concave dual, with slack for rounding where the dual is flat
            if trial_value >= value + 1e-4 * step * slope - 1e-13 * abs(value):
                break
            step *= 0.5
        else:
            # the dual is flat to rounding: accept a balance good to the verification tolerance
            if np.abs(residual).max() <= FEASIBILITY_TOL_N * scale:
                return TensionResult(
                    t, True, box_margin(t, lo, hi, act), "dual_newton", iteration, ""
                )
            break
        lam = lam + step * direction
        value, t, residual = trial_value, trial_t, trial_residual
        if np.abs(lam).max() > 1e12:
            break
    return _infeasible(
        n,
        "dual_newton",
        max_iterations,
        f"no balancing tensions in the box (balance residual {np.abs(residual).max():.2e})",
    )
