"""Causes and their consequences (DESIGN §4: a cascade is reported as consequences of its
cause, not as new faults).

After a fault the redistribution and the stop move every cable: slack on the unloaded
ones, tension above the (stopping) distribution, the WFW margin, the load cell against a
torque view that carries the transient. Verdicts of those rules within ``window_s`` of
the fault are consequences of it: reported with their cause (the cycle is in fault
already, so they stop nothing; a load cell the transient disputes is still set aside).
Rules that a consequence cannot produce — a break the torque view confirms, slip and
encoder faults, layering, comms, drive faults — stay faults of their own, so a second real
fault is never hidden.
"""

from __future__ import annotations

import dataclasses

from gateway.safety.verdict import Verdict

CONSEQUENCES = frozenset(
    {
        "slack",
        "over_tension",
        "snag",
        "wfw_exit",
        "wfw_margin",
        "loadcell_disagrees",
        "loadcell_saturated",
        "fk_residual",
    }
)
"""Rules whose verdicts a fault's own redistribution and stop can raise."""


class Causes:
    """The open cause (the first fault since the last reset) and its consequence window."""

    def __init__(self, window_s: float = 1.0) -> None:
        self.window_s = window_s
        self.cause: Verdict | None = None

    def open(self, verdict: Verdict) -> None:
        """``verdict`` is a fault the cycle reacts to: what follows may be its consequence
        (the first one stays the cause until :meth:`clear`)."""
        if self.cause is None:
            self.cause = verdict

    def clear(self) -> None:
        self.cause = None

    def label(self, verdict: Verdict) -> Verdict:
        """``verdict`` with its cause set when it is a consequence of the open cause."""
        cause = self.cause
        if (
            cause is None
            or verdict.rule not in CONSEQUENCES
            or verdict.time_s - cause.time_s > self.window_s
        ):
            return verdict
        return dataclasses.replace(verdict, cause=f"{cause.rule} {cause.cable or ''}".strip())
