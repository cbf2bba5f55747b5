"""Before enable, against real or served buses: does the link carry the cycle's rate?

The rate fit (`tools/rate_fit.py`) rehearses the tick on the embedded emulator, which
knows nothing of the transport between the gateway and the drives: a served bus
(python-can-remote over a websocket) or a loaded interface may deliver the answers too
late for the rate even where the tick's own cost fits (ipanema1 at 1 kHz on served buses:
the tick p99 at 30 % of the period, yet the first move ended in snag faults). So once the
drives are configured (not enabled: the setpoints are held lengths) the daemon ticks for
``LINK_CHECK_S`` and counts the ticks whose feedback was incomplete and the missed
deadlines; a rate fits the link when both stay within their shares.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gateway.cycle import Cycle

FREE_SHARE = 0.4
"""Share of the period that must stay free at the tick's p99 (the rate fit's rule; here with
the link's round trip added)."""
LINK_CHECK_S = 1.0
"""Seconds of configured ticks per rate checked."""
LINK_CHECK_TICKS = 500
"""At least this many ticks per rate: a p99 that is the fifth worst, not the third (at
400 Hz a second's p99 round trip was 1.7 ms where 1 kHz's was 0.7 ms, one hiccup's)."""
MISSING_SHARE = 0.005
"""At most this share of the ticks may lack a frame (a slow link is not yet a dead drive:
``can.feedback_timeout_s`` says that)."""
OVERRUN_SHARE = 0.005
"""At most this share of the ticks may miss their deadline. The check ticks held drives at
rest, a lighter load than a move's: ipanema1 across processes on 2 cores passed 1 kHz at
1.8 % (a 2 % limit), then overran 2.3 % of a 0.5 m/s move's ticks and faulted on a slack
cable; at 500 Hz it missed none at rest and 0.1 % in eight moves."""


@dataclass(frozen=True, slots=True)
class LinkCheck:
    rate_hz: float
    ticks: int
    incomplete: int
    """Ticks whose feedback lacked a frame."""
    overruns: int
    exchange_p99_s: float = 0.0
    """p99 of the wait for the answers (the link's round trip and the drives' reply)."""
    tick_p99_s: float | None = None
    """The tick's own p99 as the rate fit rehearsed it (None: not rehearsed)."""

    @property
    def budget_s(self) -> float:
        return (1.0 - FREE_SHARE) / self.rate_hz

    @property
    def fits(self) -> bool:
        """Few ticks lacked a frame or a deadline, and — the check's held drives load the
        tick less than a move does — the tick's rehearsed p99 plus the round trip leaves
        ``FREE_SHARE`` of the period free (ipanema1 across processes on 2 cores passed 1 kHz
        at rest, 0.2 % late, then overran 20 % of a move's ticks: 450 µs of its own and a
        round trip of 0.4–1.2 ms at p99)."""
        timed = self.tick_p99_s is None or self.exchange_p99_s + self.tick_p99_s <= self.budget_s
        return (
            self.incomplete <= MISSING_SHARE * self.ticks
            and self.overruns <= OVERRUN_SHARE * self.ticks
            and timed
        )

    def summary(self) -> str:
        ticks = max(1, self.ticks)
        text = (
            f"{self.rate_hz:g} Hz over the link: {self.incomplete} of {self.ticks} ticks "
            f"lacked a frame ({100 * self.incomplete / ticks:.1f} %, limit "
            f"{100 * MISSING_SHARE:g} %), {self.overruns} missed their deadline "
            f"({100 * self.overruns / ticks:.1f} %, limit {100 * OVERRUN_SHARE:g} %)"
        )
        if self.tick_p99_s is None:
            return text
        total = self.exchange_p99_s + self.tick_p99_s
        return (
            f"{text}, round trip p99 {self.exchange_p99_s * 1e6:.0f} µs + tick p99 "
            f"{self.tick_p99_s * 1e6:.0f} µs = {100 * total * self.rate_hz:.0f} % of the period "
            f"(limit {100 * (1 - FREE_SHARE):.0f} %)"
        )


async def check_link(
    cycle: Cycle, seconds: float = LINK_CHECK_S, tick_p99_s: float | None = None
) -> LinkCheck:
    """Tick a configured ``cycle`` for ``seconds`` (at least :data:`LINK_CHECK_TICKS`
    ticks) and count what the link lost and how long its answers took; ``tick_p99_s``: the
    rate fit's rehearsed tick p99."""
    comms, timing = cycle.comms, cycle.timing
    incomplete, overruns, ticks = comms.ticks_with_missing, cycle.overruns, cycle.ticks
    first = timing.count
    await cycle.run(ticks=max(LINK_CHECK_TICKS, round(seconds * cycle.rate_hz)))
    waits = timing.since("exchange", first)
    return LinkCheck(
        cycle.rate_hz,
        cycle.ticks - ticks,
        comms.ticks_with_missing - incomplete,
        cycle.overruns - overruns,
        float(np.percentile(waits, 99)) if waits.size else 0.0,
        tick_p99_s,
    )
