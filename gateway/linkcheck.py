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

from gateway.cycle import Cycle

LINK_CHECK_S = 1.0
"""Seconds of configured ticks per rate checked."""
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

    @property
    def fits(self) -> bool:
        return (
            self.incomplete <= MISSING_SHARE * self.ticks
            and self.overruns <= OVERRUN_SHARE * self.ticks
        )

    def summary(self) -> str:
        ticks = max(1, self.ticks)
        return (
            f"{self.rate_hz:g} Hz over the link: {self.incomplete} of {self.ticks} ticks "
            f"lacked a frame ({100 * self.incomplete / ticks:.1f} %, limit "
            f"{100 * MISSING_SHARE:g} %), {self.overruns} missed their deadline "
            f"({100 * self.overruns / ticks:.1f} %, limit {100 * OVERRUN_SHARE:g} %)"
        )


async def check_link(cycle: Cycle, seconds: float = LINK_CHECK_S) -> LinkCheck:
    """Tick a configured ``cycle`` for ``seconds`` and count what the link lost."""
    comms = cycle.comms
    incomplete, overruns, ticks = comms.ticks_with_missing, cycle.overruns, cycle.ticks
    await cycle.run(ticks=max(1, round(seconds * cycle.rate_hz)))
    return LinkCheck(
        cycle.rate_hz,
        cycle.ticks - ticks,
        comms.ticks_with_missing - incomplete,
        cycle.overruns - overruns,
    )
