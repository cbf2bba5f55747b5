"""Creep estimate per cable (DESIGN §4): slow growth of the unstretched length at steady
tension.

A cable that creeps by e while the servos hold its drum loses tension, and an admittance
loop (if on) reels in to restore it; the length error seen is therefore
ε ≈ (t_desired − t_measured)/k − ΔL_admittance (k = EA/L0). A length error in the range of
the length Jacobian J (N, dof) is indistinguishable from a pose offset — the platform
settles where the other cables take the creep up — so only its parity part r = P ε,
P = I − J(JᵀJ)⁻¹Jᵀ, is observable (N − dof dimensions). Samples are taken at rest only (a
move changes the distribution faster than any creep), from ``settle_s`` after a motion on,
one per ``sample_s``; the slope ṙ is the least-squares trend over the last ``window_s``,
and a creep is warned only when both halves of the window show it alike (a settling tail
decays). A creep rate c on cable i alone makes
ṙ = c·P[:, i]; the cable whose column explains ṙ best (parity-space isolation) is the
creeping one, at c = P[:, i]·ṙ / P_ii, when that explains ≥ ``explained_min`` of |ṙ|².
With N − dof small and a symmetric frame several columns are parallel (room at home: c1,
c3, c6 and c8 alike, cos = 1): the warning then names them all, once, instead of the one a
tie-break picked.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from numba import njit

from gateway.safety.limits import MonitorLimits
from gateway.safety.verdict import Severity, Verdict

SIGNIFICANCE = 5.0
"""A creep is warned only where its rate is this many standard errors of the trend's
slope (least squares, from the window's scatter about its line). On skycam-4 at rest one
cable's creep estimate P[:, i]·r/P_ii scatters by 46 µm (load-cell noise over EA/L ≈
13 kN/m, through the one parity dimension of 4 cables on 3 DoF): after 10 s of samples
the slope's standard error is 5.8 mm/h, and a 5 mm/h trend of noise passed the 2 mm/h
limit. One-sided at 5σ a window errs with p ≈ 3e-7: ~2e-5 per hour of rest (one
independent 60 s window a minute)."""

ALIKE = 0.98
"""A cable whose column explains at least this share of what the best one does is alike:
the lengths cannot tell their creeps apart at this pose."""


class CreepEstimator:
    def __init__(
        self,
        limits: MonitorLimits,
        window_s: float,
        sample_s: float = 0.1,
        min_span_s: float = 10.0,
        explained_min: float = 0.8,
        settle_s: float = 10.0,
    ) -> None:
        self.limits, self.window_s, self.sample_s = limits, window_s, sample_s
        self.settle_s = settle_s
        self.explained_min = explained_min
        self.min_span_s = min(min_span_s, window_s)
        self._samples: deque[tuple[float, np.ndarray]] = deque()
        self._sums = _TrendSums(len(limits.names))
        """The window's least-squares sums (one sample in or out is O(N), not O(window))."""
        self._next_s: float | None = -np.inf
        n = len(limits.names)
        self.rate_m_per_s = np.zeros(n)
        self.since_reference_m = np.zeros(n)
        self._origin: np.ndarray | None = None
        self._warned = np.zeros(n, dtype=bool)
        isolate(np.eye(n), np.zeros(n))  # numba loads it now, not in a tick

    def restart(self) -> None:
        """Motion or a new reference: the trend starts again (the total is kept), once
        the rest after it has lasted ``settle_s`` (the servos' integrators and the tension
        loop settle for seconds after a move: a decaying tail, not a creep). Called on
        every tick of a motion: a no-op once restarted."""
        if self._next_s is None:
            return
        self._samples.clear()
        self._sums.clear()
        self._next_s = None

    def due(self, time_s: float) -> bool:
        """A sample is due (the caller then builds ε and P for :meth:`update`)."""
        if self._next_s is None:  # the first tick at rest after a motion
            self._next_s = time_s + self.settle_s
        return time_s >= self._next_s

    def update(
        self, time_s: float, length_error_m: np.ndarray, parity: np.ndarray
    ) -> list[Verdict]:
        """``length_error_m`` (N,) ε this tick; ``parity`` (N, N) P at the pose."""
        if not self.due(time_s) or not np.all(np.isfinite(length_error_m)):
            return []
        self._next_s = time_s + self.sample_s
        residual = parity @ length_error_m
        if self._origin is None:
            self._origin = residual.copy()
        self._samples.append((time_s, residual))
        self._sums.add(time_s, residual, 1.0)
        while self._samples and self._samples[0][0] < time_s - self.window_s:
            self._sums.add(*self._samples.popleft(), -1.0)
        span = self._samples[-1][0] - self._samples[0][0]
        if span < self.min_span_s:
            return []
        rates, explained = isolate(parity, self._sums.slope())
        best = int(np.argmax(explained))
        self.rate_m_per_s = np.zeros_like(rates)
        if explained[best] < self.explained_min:
            return []
        self.rate_m_per_s[best] = rates[best]
        total = residual - self._origin
        self.since_reference_m = np.zeros_like(rates)
        self.since_reference_m[best] = float(parity[:, best] @ total) / parity[best, best]
        if rates[best] <= self.limits.creep_warn_m_per_s[best] or self._warned[best]:
            return []
        if rates[best] < SIGNIFICANCE * self._sums.slope_error(
            parity[:, best] / parity[best, best]
        ):
            return []
        # a creep is steady: both halves of the window show it (a settling tail decays)
        t = np.array([s[0] for s in self._samples])
        r = np.array([s[1] for s in self._samples])
        half = t.size // 2
        early, late = (
            parity[:, best] @ _trend(t[k], r[k]) for k in (slice(0, half), slice(half, None))
        )
        if not 0.5 <= late / early <= 2.0:
            return []
        alike = np.flatnonzero((explained >= ALIKE * explained[best]) & (rates > 0.0))
        self._warned[alike] = True
        others = [self.limits.names[j] for j in alike if j != best]
        which = (
            f"; {', '.join(others)} alike at this pose: the lengths cannot tell them apart"
            if others
            else ""
        )
        return [
            Verdict(
                "creep",
                Severity.WARN,
                self.limits.names[best],
                f"creeping {rates[best] * 3.6e6:.1f} mm/h (limit "
                f"{self.limits.creep_warn_m_per_s[best] * 3.6e6:g} mm/h), "
                f"{self.since_reference_m[best] * 1e3:.2f} mm so far "
                f"({explained[best]:.0%} of the trend{which}): re-tension",
                time_s,
                {
                    "rate_mm_per_h": float(rates[best] * 3.6e6),
                    "creep_mm": float(self.since_reference_m[best] * 1e3),
                    "explained": float(explained[best]),
                    "alike": others,
                },
            )
        ]


class _TrendSums:
    """Σ1, Στ, Στ², Σρ, Στ·ρ, Σρρᵀ of the samples in a window, τ = t − t₀ and ρ = r − r₀
    (t₀, r₀ the first sample since the last :meth:`clear`; the slope does not see the
    shift, the scatter keeps its digits): the least-squares slope of r (N,) over t and its
    standard error in O(N²) per sample in or out, where building the window's arrays took
    ~80 µs of a tick. A week at rest (τ ~ 6e5 s, 600 samples) rounds Σ(τ − τ̄)² to ~1e-7
    of itself."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.clear()

    def clear(self) -> None:
        self.origin_s: float | None = None
        self.origin_r = np.zeros(self.n)
        self.count = 0.0
        self.tau = self.tau2 = 0.0
        self.r = np.zeros(self.n)
        self.tau_r = np.zeros(self.n)
        self.rr = np.zeros((self.n, self.n))

    def add(self, time_s: float, residual: np.ndarray, sign: float) -> None:
        """One sample in (``sign`` +1) or out (−1)."""
        if self.origin_s is None:
            self.origin_s, self.origin_r = time_s, residual.copy()
        tau = time_s - self.origin_s
        rho = residual - self.origin_r
        self.count += sign
        self.tau += sign * tau
        self.tau2 += sign * tau * tau
        self.r += sign * rho
        self.tau_r += (sign * tau) * rho
        self.rr += sign * np.outer(rho, rho)

    def slope(self) -> np.ndarray:
        """(N,) Σ(τ − τ̄)(r − r̄) / Σ(τ − τ̄)², the same as :func:`_trend` of the samples."""
        spread = self.tau2 - self.tau * self.tau / self.count
        return (self.tau_r - self.tau * self.r / self.count) / spread

    def slope_error(self, weights: np.ndarray) -> float:
        """Standard error (m/s) of the slope of s = w·r (``weights`` w (N,)): √(σ²/Sττ),
        σ² = (Sss − b²·Sττ)/(n − 2) the scatter about the line (b its slope), as
        scipy's ``linregress`` gives it; +inf below three samples."""
        n = self.count
        if n < 3:
            return float("inf")
        spread = self.tau2 - self.tau * self.tau / n
        mean_w = float(weights @ self.r)
        s_ss = float(weights @ self.rr @ weights) - mean_w * mean_w / n
        b = float(weights @ (self.tau_r - self.tau * self.r / n)) / spread
        scatter = max(s_ss - b * b * spread, 0.0) / (n - 2)
        return float(np.sqrt(scatter / spread))


@njit(cache=True)
def isolate(parity: np.ndarray, slope: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per cable i (N,): the creep rate c_i = P[:, i]·ṙ / P_ii that alone would make the
    trend ṙ (N,), and the share (P[:, i]·ṙ)² / (P_ii·|ṙ|²) of |ṙ|² it explains; 0 where
    P_ii ≤ 1e-6 (a creep the lengths cannot see)."""
    n = slope.shape[0]
    energy = max(float(slope @ slope), 1e-30)
    rates, explained = np.zeros(n), np.zeros(n)
    for i in range(n):
        d = parity[i, i]
        if d > 1e-6:
            projection = 0.0
            for k in range(n):
                projection += parity[k, i] * slope[k]
            rates[i] = projection / d
            explained[i] = projection * projection / (d * energy)
    return rates, explained


def _trend(t: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Least-squares slope (N,) of samples r (K, N) at times t (K,)."""
    tc = t - t.mean()
    return tc @ (r - r.mean(axis=0)) / (tc @ tc)
