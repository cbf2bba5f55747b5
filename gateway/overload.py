"""Sustained overruns: the machine no longer holds the cycle's rate.

A missed deadline now and then is absorbed (the drives extrapolate, the plan resumes where
they are, :meth:`gateway.cycle.Cycle._catch_up`). When the share of the ticks of the last
``window_s`` that overran (missed one deadline or more) passes ``limit``
(``control.overload_share``), the machine is too slow for the rate now — another process
took the core, the clock dropped: a running move or jog comes to rest and holds, new ones
are refused while it lasts, and a warning says so (the share, the rate, what to do).

Back-to-back missed deadlines are worse than their share says. Through a gap of m periods
a CSP drive runs its line on from where its target was at the SYNC, which the cycle knows
only to its model (:mod:`gateway.interpolation`; the drive's SYNC lock, rounding): that
error comes out of the gap multiplied by m − 1, and only a tick on time (m = 1) ends it.
So :meth:`OverloadWatch.gap` keeps the product of max(1, m − 1) over the gaps since the
last tick on time; from :data:`RUN_ON_LIMIT` on, where the drives' targets are is no
longer known, and a tension verdict until :data:`RUN_ON_SETTLE_S` after is that overload's
consequence (:func:`gateway.handlers.react`): 0.4 s of every tick 1.5–4 periods long
mid-move rang IPAnema's cables to 3 kN, reported as "snag w7: an external load".
"""

from __future__ import annotations

from collections import deque

RUN_ON_LIMIT = 8.0
"""Product of max(1, m − 1) over back-to-back gaps of m periods from which the drives'
targets are taken as unknown: three gaps of 3 periods; isolated overruns (5 % of the
ticks, each followed by ticks on time) stay at m − 1 ≤ 3."""
RUN_ON_SETTLE_S = 0.5
"""Time after the last such gap during which the tensions' excursions are its consequence
(the platform rings, and the admittance takes the run-on back over tens of ms)."""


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
        self._run_on = 1.0
        self._gaps = 0
        self._since_s = 0.0
        self._longest = 1
        self._unknown: tuple[float, str] | None = None
        """(until when, why) the drives' targets are unknown."""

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

    def gap(self, now_s: float, missed: int) -> None:
        """A tick at ``now_s`` after ``missed`` skipped deadlines (a gap of missed + 1
        periods since the last SYNC)."""
        if missed == 0:
            self._run_on, self._gaps, self._longest = 1.0, 0, 1
            return
        if self._gaps == 0:
            self._since_s = now_s - (missed + 1) * self.period_s
        self._gaps += 1
        self._longest = max(self._longest, missed + 1)
        self._run_on *= max(1, missed)
        if self._run_on >= RUN_ON_LIMIT:
            why = (
                f"{self._gaps} back-to-back missed deadlines since {self._since_s:.3f} s (gaps "
                f"of up to {self._longest} periods): the drives ran their targets on through "
                f"each, and each gap of m periods multiplies how far the cycle's model of "
                f"them may be off by m − 1 (×{self._run_on:.3g} here); this machine does not "
                f"hold {1.0 / self.period_s:g} Hz now (restart `run` without --rate to fit it)"
            )
            self._unknown = (now_s + RUN_ON_SETTLE_S, why)

    def targets_unknown(self, now_s: float) -> str | None:
        """Why the drives' targets are not known at ``now_s`` (:meth:`gap`), else None."""
        if self._unknown is None or now_s > self._unknown[0]:
            return None
        return self._unknown[1]
