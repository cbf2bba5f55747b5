"""Sustained overruns: the machine no longer holds the cycle's rate.

A missed deadline now and then is absorbed (the drives extrapolate, the plan resumes where
they are, :meth:`gateway.cycle.Cycle._catch_up`). When the share of the ticks of the last
``window_s`` that overran (missed one deadline or more) passes ``limit``
(``control.overload_share``), the machine is too slow for the rate now — another process
took the core, the clock dropped: a running move or jog comes to rest and holds, new ones
are refused while it lasts, and a warning says so (the share, the rate, what to do).
"""

from __future__ import annotations

from collections import deque


class OverloadWatch:
    """The share of the ticks of the last ``window_s`` (s) that overran, at ``period_s``
    (s) per tick (5 % of the ticks 1–3 periods late is 5 %, not the 10 % of deadlines they
    skip: the share a move must ride through)."""

    def __init__(self, period_s: float, limit: float, window_s: float = 0.5) -> None:
        if not 0.0 < limit < 1.0:
            raise ValueError(f"overload_share: must be in (0, 1), got {limit}")
        self.period_s, self.limit, self.window_s = period_s, limit, window_s
        self._overruns: deque[tuple[float, int]] = deque()
        self._skipped = 0

    def overran(self, now_s: float, skipped: int) -> float:
        """A tick at ``now_s`` overran, ``skipped`` deadlines: the share of the window's
        ticks that overran."""
        self._overruns.append((now_s, skipped))
        self._skipped += skipped
        return self.share(now_s)

    def share(self, now_s: float) -> float:
        """The share of the ticks of the window up to ``now_s`` that overran: those
        ticks over the window's deadlines less the ones skipped."""
        while self._overruns and self._overruns[0][0] < now_s - self.window_s:
            self._skipped -= self._overruns.popleft()[1]
        ticks = self.window_s / self.period_s - self._skipped
        return len(self._overruns) / max(1.0, ticks)

    def over(self, share: float) -> bool:
        return share > self.limit

    def why(self, share: float) -> str:
        return (
            f"{100 * share:.1f} % of the ticks of the last {self.window_s:g} s overran "
            f"(control.overload_share {100 * self.limit:g} %): this machine does not hold "
            f"{1.0 / self.period_s:g} Hz now"
        )
