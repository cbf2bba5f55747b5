"""Creep estimate per cable (DESIGN §4): slow growth of the unstretched length at steady
tension.

A cable that creeps by e while the servos hold its drum loses tension, and an admittance
loop (if on) pays in to restore it; the length error seen is therefore
e ≈ ΔL_admittance + (t_desired − t_measured)/k (k = EA/L0). Samples are taken at rest only
(a move changes the distribution faster than any creep), one per ``sample_s``, and the
rate is the least-squares slope over the last ``window_s``. The estimate under-reads the
true creep by the share of the lost tension the other cables take up by moving the
platform (tests/test_cycle.py measures it).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from gateway.safety.limits import MonitorLimits
from gateway.safety.verdict import Severity, Verdict


class CreepEstimator:
    def __init__(
        self,
        limits: MonitorLimits,
        window_s: float,
        sample_s: float = 0.1,
        min_span_s: float = 10.0,
    ) -> None:
        self.limits, self.window_s, self.sample_s = limits, window_s, sample_s
        self.min_span_s = min(min_span_s, window_s)
        self._samples: deque[tuple[float, np.ndarray]] = deque()
        self._next_s = -np.inf
        n = len(limits.names)
        self.rate_m_per_s = np.zeros(n)
        self.since_reference_m = np.zeros(n)
        self._origin: np.ndarray | None = None
        self._warned = np.zeros(n, dtype=bool)

    def restart(self) -> None:
        """Motion or a new reference: the trend starts again (the total is kept)."""
        self._samples.clear()
        self._next_s = -np.inf

    def update(self, time_s: float, length_error_m: np.ndarray) -> list[Verdict]:
        if time_s < self._next_s or not np.all(np.isfinite(length_error_m)):
            return []
        self._next_s = time_s + self.sample_s
        if self._origin is None:
            self._origin = length_error_m.copy()
        self.since_reference_m = length_error_m - self._origin
        self._samples.append((time_s, length_error_m.copy()))
        while self._samples and self._samples[0][0] < time_s - self.window_s:
            self._samples.popleft()
        span = self._samples[-1][0] - self._samples[0][0]
        if span < self.min_span_s:
            return []
        t = np.array([s[0] for s in self._samples])
        e = np.array([s[1] for s in self._samples])
        tc = t - t.mean()
        self.rate_m_per_s = tc @ (e - e.mean(axis=0)) / (tc @ tc)
        over = self.rate_m_per_s > self.limits.creep_warn_m_per_s
        out = []
        for i in np.flatnonzero(over & ~self._warned):
            self._warned[i] = True
            out.append(
                Verdict(
                    "creep",
                    Severity.WARN,
                    self.limits.names[i],
                    f"creeping {self.rate_m_per_s[i] * 3.6e6:.1f} mm/h (limit "
                    f"{self.limits.creep_warn_m_per_s[i] * 3.6e6:g} mm/h), "
                    f"{self.since_reference_m[i] * 1e3:.2f} mm so far: re-tension",
                    time_s,
                    {
                        "rate_mm_per_h": float(self.rate_m_per_s[i] * 3.6e6),
                        "creep_mm": float(self.since_reference_m[i] * 1e3),
                    },
                )
            )
        return out
