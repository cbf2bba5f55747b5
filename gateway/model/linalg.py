"""Small dense linear algebra, compiled (numba): the solvers of the FK (Cholesky on the
normal equations) and of the emulator's implicit step (Gaussian elimination), for the
n ≤ ~20 systems of a tick, where LAPACK's call overhead (copies, checks, allocation) is
most of the cost. Tested against numpy.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def cholesky(a: np.ndarray) -> tuple[np.ndarray, bool]:
    """L (n, n) with a = L·Lᵀ for a symmetric (n, n); False when a is not positive
    definite (LAPACK dpotrf's info ≠ 0)."""
    n = a.shape[0]
    low = np.zeros((n, n))
    for j in range(n):  # loops, not np.dot of slices: a BLAS call each at n ≤ 6
        d = a[j, j]
        for k in range(j):
            d -= low[j, k] * low[j, k]
        if not d > 0.0:
            return low, False
        low[j, j] = np.sqrt(d)
        for i in range(j + 1, n):
            acc = a[i, j]
            for k in range(j):
                acc -= low[i, k] * low[j, k]
            low[i, j] = acc / low[j, j]
    return low, True


@njit(cache=True)
def surely_conditioned(a: np.ndarray, max_condition: float) -> bool:
    """cond(a) ≤ max_condition, proven for a symmetric positive definite (n, n) without
    its eigenvalues: λ_max ≤ tr a and det a = Π λ ≤ λ_min·λ_max^(n−1), so
    cond = λ_max/λ_min ≤ (tr a)^n / det a, det a = Π L_ii² from Cholesky. False when the
    bound does not prove it (or a is not positive definite)."""
    n = a.shape[0]
    low, ok = cholesky(a)
    if not ok:
        return False
    log_det = 0.0
    trace = 0.0
    for i in range(n):
        log_det += 2.0 * np.log(low[i, i])
        trace += a[i, i]
    return n * np.log(trace) - log_det <= np.log(max_condition)


@njit(cache=True)
def cholesky_solve(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, bool]:
    """x of a·x = b for a symmetric (n, n), by Cholesky; False when a is not positive
    definite (LAPACK dposv's info ≠ 0)."""
    n = a.shape[0]
    low, ok = cholesky(a)
    if not ok:
        return b, False
    y = np.empty(n)
    for i in range(n):
        acc = b[i]
        for k in range(i):
            acc -= low[i, k] * y[k]
        y[i] = acc / low[i, i]
    x = np.empty(n)
    for i in range(n - 1, -1, -1):
        acc = y[i]
        for k in range(i + 1, n):
            acc -= low[k, i] * x[k]
        x[i] = acc / low[i, i]
    return x, True


@njit(cache=True)
def solve_in_place(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x with a·x = b (a (n, n), b (n,)), by Gaussian elimination with partial pivoting,
    overwriting both; b is returned as x. A zero pivot (a
    singular a) raises ZeroDivisionError, where LAPACK's solve raised LinAlgError."""
    n = b.shape[0]
    for col in range(n):
        pivot = col
        best = abs(a[col, col])
        for r in range(col + 1, n):
            if abs(a[r, col]) > best:
                pivot, best = r, abs(a[r, col])
        if pivot != col:
            for c in range(col, n):
                a[col, c], a[pivot, c] = a[pivot, c], a[col, c]
            b[col], b[pivot] = b[pivot], b[col]
        inverse = 1.0 / a[col, col]
        for r in range(col + 1, n):
            factor = a[r, col] * inverse
            if factor != 0.0:
                for c in range(col + 1, n):
                    a[r, c] -= factor * a[col, c]
                b[r] -= factor * b[col]
    for col in range(n - 1, -1, -1):
        total = b[col]
        for c in range(col + 1, n):
            total -= a[col, c] * b[c]
        b[col] = total / a[col, col]
    return b


@njit(cache=True)
def pinv_spread(at: np.ndarray, half_widths: np.ndarray) -> tuple[np.ndarray, bool]:
    """sᵢ = Σⱼ |(Aᵀ)⁺ᵢⱼ|·hⱼ (N,) for a structure matrix ``at`` = Aᵀ (dof, N) of full row
    rank and half-widths h (dof,): how far the minimum-norm tensions t = (Aᵀ)⁺Δw move per
    cable over the box |Δwⱼ| ≤ hⱼ. Row i of (Aᵀ)⁺ = A(AᵀA)⁻¹ is (M⁻¹aᵢ)ᵀ with aᵢ the
    column i of Aᵀ and M = AᵀA symmetric, solved by Cholesky; False when M is singular
    to rounding (a pivot below 1e-14 of M's largest diagonal entry: Aᵀ rank-deficient,
    where np.linalg.inv raised LinAlgError or gave rounding noise)."""
    dof, n = at.shape
    m = np.zeros((dof, dof))
    for r in range(dof):
        for c in range(r + 1):
            acc = 0.0
            for i in range(n):
                acc += at[r, i] * at[c, i]
            m[r, c] = m[c, r] = acc
    spread = np.zeros(n)
    low, ok = cholesky(m)
    floor = 1e-14 * np.max(np.diag(m))
    for r in range(dof):
        ok = ok and low[r, r] * low[r, r] > floor
    if not ok:
        return spread, False
    y = np.empty(dof)
    for i in range(n):
        for r in range(dof):  # L·y = aᵢ
            acc = at[r, i]
            for k in range(r):
                acc -= low[r, k] * y[k]
            y[r] = acc / low[r, r]
        total = 0.0
        for r in range(dof - 1, -1, -1):  # Lᵀ·x = y, x in y's place
            acc = y[r]
            for k in range(r + 1, dof):
                acc -= low[k, r] * y[k]
            y[r] = acc / low[r, r]
            total += abs(y[r]) * half_widths[r]
        spread[i] = total
    return spread, True
