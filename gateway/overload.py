"""Sustained overruns: the machine no longer holds the cycle's rate.

A missed deadline now and then is absorbed (the drives extrapolate, the plan resumes where
they are, :meth:`gateway.cycle.Cycle._catch_up`). When the share of deadlines missed over
the last ``window_s`` passes ``limit`` (``control.overload_share``), the machine is too
slow for the rate now — another process took the core, the clock dropped — and a move
going on through it would make the drives run on stale commands for a large part of the
time: the cycle comes to rest and holds, and says so (a warning with the share, the rate
and what to do).
"""

from __future__ import annotations

from collections import deque


class OverloadWatch:
    """The share of the deadlines of the last ``window_s`` (s) that were missed, at
    ``period_s`` (s) per deadline."""

    def __init__(self, period_s: float, limit: float, window_s: float = 1.0) -> None:
        if not 0.0 < limit < 1.0:
            raise ValueError(f"overload_share: must be in (0, 1), got {limit}")
        self.period_s, self.limit, self.window_s = period_s, limit, window_s
        self._missed: deque[tuple[float, int]] = deque()
        self._count = 0

    def missed(self, now_s: float, deadlines: int) -> float:
        """``deadlines`` were skipped at ``now_s``: the share missed over the window."""
        self._missed.append((now_s, deadlines))
        self._count += deadlines
        return self.share(now_s)

    def share(self, now_s: float) -> float:
        """The share of the deadlines of the window up to ``now_s`` that were missed."""
        while self._missed and self._missed[0][0] < now_s - self.window_s:
            self._count -= self._missed.popleft()[1]
        return self._count * self.period_s / self.window_s

    def over(self, share: float) -> bool:
        return share > self.limit

    def why(self, share: float) -> str:
        return (
            f"{100 * share:.1f} % of the deadlines of the last {self.window_s:g} s missed "
            f"(control.overload_share {100 * self.limit:g} %): this machine does not hold "
            f"{1.0 / self.period_s:g} Hz now"
        )
