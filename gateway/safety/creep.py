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

from gateway.safety.limits import MonitorLimits
from gateway.safety.verdict import Severity, Verdict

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
        self._next_s: float | None = -np.inf
        n = len(limits.names)
        self.rate_m_per_s = np.zeros(n)
        self.since_reference_m = np.zeros(n)
        self._origin: np.ndarray | None = None
        self._warned = np.zeros(n, dtype=bool)

    def restart(self) -> None:
        """Motion or a new reference: the trend starts again (the total is kept), once
        the rest after it has lasted ``settle_s`` (the servos' integrators and the tension
        loop settle for seconds after a move: a decaying tail, not a creep)."""
        self._samples.clear()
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
        while self._samples and self._samples[0][0] < time_s - self.window_s:
            self._samples.popleft()
        span = self._samples[-1][0] - self._samples[0][0]
        if span < self.min_span_s:
            return []
        t = np.array([s[0] for s in self._samples])
        r = np.array([s[1] for s in self._samples])
        slope = _trend(t, r)
        diag = np.diagonal(parity)
        observable = diag > 1e-6
        safe = np.where(observable, diag, 1.0)
        projection = parity.T @ slope
        rates = np.where(observable, projection / safe, 0.0)
        energy = max(float(slope @ slope), 1e-30)
        explained = np.where(observable, projection**2 / (safe * energy), 0.0)
        best = int(np.argmax(explained))
        self.rate_m_per_s = np.zeros_like(rates)
        if explained[best] < self.explained_min:
            return []
        self.rate_m_per_s[best] = rates[best]
        total = residual - self._origin
        self.since_reference_m = np.zeros_like(rates)
        self.since_reference_m[best] = float(parity[:, best] @ total) / diag[best]
        if rates[best] <= self.limits.creep_warn_m_per_s[best] or self._warned[best]:
            return []
        # a creep is steady: both halves of the window show it (a settling tail decays)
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


def _trend(t: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Least-squares slope (N,) of samples r (K, N) at times t (K,)."""
    tc = t - t.mean()
    return tc @ (r - r.mean(axis=0)) / (tc @ tc)
