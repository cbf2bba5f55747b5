"""Tension distribution: find t (N,) with A^T t + w = 0 and t_min ≤ t ≤ t_max.

Two methods over the same contract (a :class:`TensionResult`):

* :func:`dual_newton` — min ‖t − t_ref‖² subject to the balance and the box, solved exactly
  by a semismooth Newton method on its dual (compiled): with A = (A^T)ᵀ,
  t(λ) = clip(t_ref + A λ, t_min, t_max) minimises the Lagrangian over the box, and the dual
  gradient is −(A^T t(λ) + w); Newton steps with the generalised Hessian A^T D A (D = free
  cables) and an Armijo line search on the concave dual find the λ where the balance holds,
  and t(λ) is then the exact optimum (Qi & Sun 1993; the projection onto box ∩ affine set).
  t_ref = 0 gives the min-2-norm distribution.
* :class:`QPDistributor` — that QP for one robot: the dual Newton warm-started from the last
  call's multipliers, and OSQP (Stellato et al. 2020), set up once per robot and updated in
  place, when it gives no certified answer (infeasible wrenches), and as its oracle.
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

from gateway.model.linalg import cholesky_solve

#: Tolerance on the balance residual ‖A^T t + w‖∞ (N) and on box violation (N).
FEASIBILITY_TOL_N = 1e-6
WARM_ITERATIONS = 50
"""Dual Newton steps before OSQP decides: a feasible QP converges in finitely many (the
free set is found in a handful, ≤ 10 seen cold on the shipped robots)."""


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
    """The tension-distribution QP of one robot, set up once, solved per call: exactly by
    the warm-started dual Newton, with OSQP as its fallback and oracle.

    Problem: min ½‖t‖² − t_refᵀt  s.t.  −w ≤ A^T t ≤ −w,  t_min ≤ t ≤ t_max (excluded
    cables: 0 ≤ t ≤ 0). OSQP's constraint matrix [A^T; I], shape (dof + N, N), keeps a
    dense sparsity pattern so that only its values change between calls.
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
        """The last t_ref (N,) asked for; None forces the masked reference and q anew."""
        self._ref_masked = self._zeros
        self._q_stale = True
        """OSQP's q = −t_ref (masked) is behind the last reference."""
        self._multipliers: dict[bytes, np.ndarray] = {}
        """The dual Newton's λ (dof,) of the last certified answer, per masked t_ref."""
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
        # numba loads the compiled code on its first call (~ms): not in a real-time tick
        box_margin(self.mid_N, self.t_min_N, self.t_max_N, self._all_active)
        balance_error(np.zeros((dof, n)), self.mid_N, np.zeros(dof))
        dual_newton_distribution(np.zeros((dof, n)), np.zeros(dof), self.t_min_N, self.t_max_N)
        self._ax_flat = self._ax.ravel()  # a view: writes to _ax reach it

    def _masked(self, t_ref_N: np.ndarray | None, active: np.ndarray | None) -> np.ndarray:
        """Bring the boxes and the reference to ``active`` (excluded cables: 0 ≤ t ≤ 0,
        t_ref 0); returns the masked t_ref (N,), the same object while neither changes."""
        dof = self.dof
        act = self._all_active if active is None else active
        if act is not self._active and act.tobytes() != self._active.tobytes():
            self._active = self._all_active if act.all() else np.array(act, dtype=bool)
            self._lower[dof:] = np.where(self._active, self.t_min_N, 0.0)
            self._upper[dof:] = np.where(self._active, self.t_max_N, 0.0)
            self._t_ref = None  # q depends on the active set
        ref = self._zeros if t_ref_N is None else t_ref_N
        if self._t_ref is None or ref.tobytes() != self._t_ref.tobytes():
            self._t_ref = np.array(ref, dtype=float)
            self._ref_masked = np.where(self._active, self._t_ref, 0.0)
            self._q_stale = True
        return self._ref_masked

    def solve(
        self,
        structure_matrix: np.ndarray,
        wrench: np.ndarray,
        t_ref_N: np.ndarray | None = None,
        active: np.ndarray | None = None,
    ) -> TensionResult:
        """Distribute for A^T (dof, N) and w_ext (dof,); t_ref (N,) default 0 (min norm).

        The exact dual Newton (:func:`dual_newton`) from the multipliers of the last call
        with this t_ref answers in one or two steps along a trajectory; when it gives no
        certified answer (an infeasible wrench, a jump), OSQP decides (:meth:`osqp`)."""
        ref, lam, warm = self.warm_start(t_ref_N, active)
        if not warm:
            lam[:] = unconstrained_multipliers(structure_matrix, wrench, ref)
        dof = self.dof
        t, iterations, status = dual_newton(
            structure_matrix,
            wrench,
            self._lower[dof:],
            self._upper[dof:],
            ref,
            lam,
            WARM_ITERATIONS,
        )
        margin = box_margin(t, self.t_min_N, self.t_max_N, self._active) if status != 2 else 0.0
        return self.settle(ref, lam, t, iterations, status, margin, structure_matrix, wrench)

    def warm_start(
        self, t_ref_N: np.ndarray | None, active: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray, bool]:
        """The masked t_ref (N,) of a call (:meth:`_masked`), the dual Newton's λ (dof,)
        to start from, and whether it is the last certified answer's for this t_ref (else
        it is to be filled with :func:`unconstrained_multipliers`)."""
        ref = self._masked(t_ref_N, active)
        lam = self._multipliers.get(ref.tobytes())
        if lam is None:
            return ref, np.empty(self.dof), False
        return ref, lam, True

    def settle(
        self,
        ref: np.ndarray,
        lam: np.ndarray,
        t: np.ndarray,
        iterations: int,
        status: int,
        margin_N: float,
        structure_matrix: np.ndarray,
        wrench: np.ndarray,
    ) -> TensionResult:
        """What the dual Newton from :meth:`warm_start` gave (``t``, its steps, ``status``
        and :func:`box_margin`): certified (status 0 or 1: balanced, t = clip(...) in the
        box), λ is kept for the next call; else OSQP decides."""
        key = ref.tobytes()
        if status != 2:
            self._multipliers[key] = lam
            return TensionResult(t, True, margin_N, "dual_newton", iterations, "")
        self._multipliers.pop(key, None)
        result = self.osqp(structure_matrix, wrench, self._t_ref, self._active)
        return result._replace(iterations=result.iterations + iterations)

    @property
    def active(self) -> np.ndarray:
        """(N,) the cables the last call distributed over."""
        return self._active

    @property
    def boxes(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) (N,) of the tensions as the last call masked them (0 ≤ t ≤ 0 where
        excluded)."""
        dof = self.dof
        return self._lower[dof:], self._upper[dof:]

    def osqp(
        self,
        structure_matrix: np.ndarray,
        wrench: np.ndarray,
        t_ref_N: np.ndarray | None = None,
        active: np.ndarray | None = None,
    ) -> TensionResult:
        """The same QP by OSQP alone, certified (balance and box within FEASIBILITY_TOL_N)
        or not taken: the fallback of :meth:`solve`, and its oracle.

        The OSQP extension object is updated and solved directly (the Python wrapper's
        update/solve add ~15 µs of copies and result objects per call)."""
        dof = self.dof
        self._masked(t_ref_N, active)
        act = self._active
        self._ax[:, :dof] = structure_matrix.T
        np.negative(wrench, out=self._lower[:dof])
        self._upper[:dof] = self._lower[:dof]
        q = None
        if self._q_stale:
            self._q_stale = False
            q = -self._ref_masked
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
        return _infeasible(
            self.n,
            "osqp",
            iters,
            f"no certified distribution (osqp {osqp.SolverStatus(status).name})",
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


@njit(cache=True)
def _dual_value(
    structure_matrix: np.ndarray,
    wrench: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    ref: np.ndarray,
    lam: np.ndarray,
    t: np.ndarray,
    residual: np.ndarray,
) -> float:
    """g(λ) = ½‖t(λ) − t_ref‖² − λ·(A^T t(λ) + w) with t(λ) = clip(t_ref + A λ, lo, hi);
    writes t(λ) (N,) and the balance residual (dof,)."""
    dof, n = structure_matrix.shape
    value = 0.0
    for j in range(n):
        z = ref[j]
        for i in range(dof):
            z += structure_matrix[i, j] * lam[i]
        tj = min(max(z, lo[j]), hi[j])
        t[j] = tj
        value += 0.5 * (tj - ref[j]) ** 2
    for i in range(dof):
        r = wrench[i]
        for j in range(n):
            r += structure_matrix[i, j] * t[j]
        residual[i] = r
        value -= lam[i] * r
    return value


@njit(cache=True)
def unconstrained_multipliers(
    structure_matrix: np.ndarray, wrench: np.ndarray, ref: np.ndarray
) -> np.ndarray:
    """λ (dof,) of the optimum without the box, A^T (t_ref + A λ) = −w; zeros when A^T A
    is singular (the Newton steps then start from the reference)."""
    dof, n = structure_matrix.shape
    gram = np.zeros((dof, dof))
    rhs = np.empty(dof)
    for a in range(dof):
        r = wrench[a]
        for j in range(n):
            r += structure_matrix[a, j] * ref[j]
            for b in range(dof):
                gram[a, b] += structure_matrix[a, j] * structure_matrix[b, j]
        rhs[a] = -r
    lam, ok = cholesky_solve(gram, rhs)
    return lam if ok else np.zeros(dof)


@njit(cache=True)
def dual_newton(
    structure_matrix: np.ndarray,
    wrench: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    ref: np.ndarray,
    lam: np.ndarray,
    max_iterations: int,
) -> tuple[np.ndarray, int, int]:
    """Semismooth Newton on the dual of min ½‖t − t_ref‖² s.t. A^T t + w = 0, lo ≤ t ≤ hi
    (A^T (dof, N), boxes and t_ref (N,)), from the multipliers λ (dof,), updated in place:
    a warm start from the last tick's λ is one or two steps (the dual is piecewise
    quadratic, and exact once the free set is right). Returns t (N,), the Newton steps, and
    0 (balanced to 1e-12 relative: t is the optimum, its KKT conditions hold by
    construction), 1 (the dual is flat to rounding with the balance within
    FEASIBILITY_TOL_N relative) or 2 (no answer: infeasible, or not converged)."""
    dof, n = structure_matrix.shape
    scale = 1.0
    for i in range(dof):
        scale = max(scale, abs(wrench[i]))
    t = np.empty(n)
    residual = np.empty(dof)
    trial_t = np.empty(n)
    trial_residual = np.empty(dof)
    trial_lam = np.empty(dof)
    hessian = np.empty((dof, dof))
    value = _dual_value(structure_matrix, wrench, lo, hi, ref, lam, t, residual)
    for iteration in range(1, max_iterations + 1):
        worst = 0.0
        for i in range(dof):
            worst = max(worst, abs(residual[i]))
        if worst <= 1e-12 * scale:
            return t, iteration - 1, 0
        # generalised Hessian A^T D A over the free cables (D = 1 inside the box)
        hessian[:, :] = 0.0
        for j in range(n):
            z = ref[j]
            for i in range(dof):
                z += structure_matrix[i, j] * lam[i]
            if lo[j] < z < hi[j]:
                for a in range(dof):
                    for b in range(dof):
                        hessian[a, b] += structure_matrix[a, j] * structure_matrix[b, j]
        trace = 0.0
        for a in range(dof):
            trace += hessian[a, a]
        for a in range(dof):
            hessian[a, a] += 1e-12 * max(1.0, trace)
        step_dir, ok = cholesky_solve(hessian, residual)
        slope = 0.0
        if ok:
            for i in range(dof):
                step_dir[i] = -step_dir[i]
                slope -= residual[i] * step_dir[i]
        if not ok or slope <= 0.0:  # steepest ascent of the dual, ∇g = −residual
            step_dir = -residual.copy()
            slope = 0.0
            for i in range(dof):
                slope += residual[i] * residual[i]
        step = 1.0
        accepted = False
        trial_value = value
        while step > 1e-14:
            for i in range(dof):
                trial_lam[i] = lam[i] + step * step_dir[i]
            trial_value = _dual_value(
                structure_matrix, wrench, lo, hi, ref, trial_lam, trial_t, trial_residual
            )
            # Armijo on the concave dual, with slack for rounding where the dual is flat
            if trial_value >= value + 1e-4 * step * slope - 1e-13 * abs(value):
                accepted = True
                break
            step *= 0.5
        if not accepted:
            return t, iteration, 1 if worst <= FEASIBILITY_TOL_N * scale else 2
        biggest = 0.0
        for i in range(dof):
            lam[i] = trial_lam[i]
            biggest = max(biggest, abs(lam[i]))
        value = trial_value
        t[:] = trial_t
        residual[:] = trial_residual
        if biggest > 1e12:
            break
    return t, max_iterations, 2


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
    """Exact min ½‖t − t_ref‖² s.t. A^T t + w = 0, box; A^T (dof, N), w (dof,), boxes (N,),
    cold: from the unconstrained optimum A^T (t_ref + A λ) = −w."""
    n = structure_matrix.shape[1]
    act = _as_active(active, n)
    lo = np.where(act, t_min_N, 0.0)
    hi = np.where(act, t_max_N, 0.0)
    ref = np.zeros(n) if t_ref_N is None else np.where(act, t_ref_N, 0.0)
    lam = unconstrained_multipliers(structure_matrix, np.asarray(wrench, dtype=float), ref)
    t, iterations, status = dual_newton(
        structure_matrix, np.asarray(wrench, dtype=float), lo, hi, ref, lam, max_iterations
    )
    if status == 2:
        residual = np.abs(structure_matrix @ t + wrench).max()
        return _infeasible(
            n,
            "dual_newton",
            iterations,
            f"no balancing tensions in the box (balance residual {residual:.2e})",
        )
    return TensionResult(t, True, box_margin(t, lo, hi, act), "dual_newton", iterations, "")
