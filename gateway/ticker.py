"""Fixed-rate ticks on absolute deadlines, for the control cycle.

Deadlines are start + k·period on the event loop's clock, so the rate never drifts. In real
time, asyncio timers are ~1 ms coarse (epoll waits in whole ms), so the ticker lets the
loop sleep until
``early_s`` before the deadline, then sleeps the thread (``time.sleep``: a high-resolution
timer, ~60 µs late) until ``spin_s`` before it, and spins on the monotonic clock for the
rest: spinning all of ``early_s`` would hold a core for most of every period, which on a
2-core machine delays whatever else must run (the emulator's answer). The thread sleep blocks
the loop for at most ``early_s``, between ticks only. On a
:class:`gateway.clock.LockstepLoop` it sleeps exactly
to the deadline (simulated time has no lateness). A tick's SYNC goes out on its slot: a tick
that would start more than :data:`SYNC_SLACK` of a period after its deadline (a long tick
before it, or the loop stalled while it slept) is an overrun: the missed deadlines are
skipped up to the next one still ahead (never queued, counted) and it waits for that one.
A CSP drive takes a late SYNC as its slot's, later: its SYNC lock follows a share of the
lateness and its interpolation starts that much later, an error r·δ in where the cycle's
model puts its target (:mod:`gateway.interpolation`) that every gap of m ≥ 3 periods
multiplies by m − 1 (the drive's line runs on from a target the model does not know).
Run at once up to a period late, two such SYNCs in 0.1 s of back-to-back 1.5–4-period
overruns rang IPAnema's cables mid-move to 2 kN (3 seeded patterns of 8).
"""

from __future__ import annotations

import asyncio
import math
import time
from dataclasses import dataclass

import numpy as np

from gateway.clock import LockstepLoop
from gateway.stats import summary_us

SYNC_SLACK = 0.05
"""Share of a period a tick may start after its deadline and still send its SYNC for it:
the wire's own jitter, which the drives' SYNC lock smooths (its lateness × the lock's gain,
~0.5 %: at most 0.03 % of a period of interpolation shift)."""


@dataclass(frozen=True, slots=True)
class Tick:
    index: int
    """Number of the deadline on the grid (skipped deadlines leave gaps)."""
    deadline_s: float
    lateness_s: float
    missed: int
    """Deadlines skipped just before this tick (an overrun when > 0)."""


class Ticker:
    """``await ticker.wait()`` returns at the next deadline of a fixed grid."""

    def __init__(
        self,
        period_s: float,
        early_s: float = 0.0015,
        spin_s: float = 0.0001,
        history: int = 100_000,
    ) -> None:
        if not period_s > 0:
            raise ValueError(f"period_s: must be > 0, got {period_s}")
        self.period_s = period_s
        self.early_s, self.spin_s = early_s, spin_s
        self.slack_s = SYNC_SLACK * period_s
        self._start: float | None = None
        self._index = 0
        self.overruns = 0
        self.missed_total = 0
        self._lateness = np.zeros(history)
        self._count = 0

    def resume(self, now: float) -> None:
        """Go on from the first deadline at or after ``now``, on the same grid: a pause
        (between start-up and the cycle), not an overrun. The SYNCs keep one phase, which
        the drives' SYNC lock follows."""
        if self._start is not None:
            behind = math.ceil((now - self._start) / self.period_s - 1e-9) - 1
            self._index = max(self._index, behind)

    async def wait(self) -> Tick:
        loop = asyncio.get_running_loop()
        now = loop.time()
        if self._start is None:
            self._start = now
        self._index += 1
        missed = 0
        while True:
            deadline = self._start + self._index * self.period_s
            behind = math.ceil((now - deadline - self.slack_s) / self.period_s)
            if behind > 0:  # past its slot: to the next deadline still ahead
                self._index += behind
                missed += behind
                deadline += behind * self.period_s
            await self._sleep_until(loop, deadline)
            now = loop.time()
            if now <= deadline + self.slack_s:  # else the loop stalled while it slept
                break
        if missed:
            self.overruns += 1
            self.missed_total += missed
        lateness = max(0.0, now - deadline)
        self._lateness[self._count % self._lateness.size] = lateness
        self._count += 1
        return Tick(self._index, deadline, lateness, missed)

    async def _sleep_until(self, loop: asyncio.AbstractEventLoop, deadline: float) -> None:
        now = loop.time()
        if isinstance(loop, LockstepLoop):
            await asyncio.sleep(max(0.0, deadline - now))
            return
        coarse = deadline - self.early_s - now
        if coarse > 0:
            await asyncio.sleep(coarse)
        fine = deadline - self.spin_s - time.monotonic()
        if fine > 0:
            time.sleep(fine)
        while time.monotonic() < deadline:
            pass

    @property
    def count(self) -> int:
        """Ticks so far."""
        return self._count

    def lateness_stats_us(self, since: int = 0) -> dict[str, float]:
        """median/p99/max lateness (µs) of the ticks from index ``since`` (within the last
        ``history``)."""
        first = max(since, self._count - self._lateness.size)
        index = np.arange(first, self._count) % self._lateness.size
        return summary_us(self._lateness[index])
