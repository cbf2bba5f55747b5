"""Comms monitor (DESIGN §4, last row): what the drives and the buses report, and frames
that do not arrive.

Severity by what is lost: a drive that faulted, went silent (heartbeat), left
OPERATIONAL, or a bus that went bus-off cannot follow setpoints → fault; a feedback frame
missing for ``fault_ticks`` ticks in a row (the profile's ``can.feedback_timeout_s`` in
ticks, :func:`missing_fault_ticks`) → fault (the cycle is blind on that axis);
single missing frames, error frames, send failures and clamped setpoints → warn.
"""

from __future__ import annotations

import math

import numpy as np

from drivers.bus import BusEvent
from drivers.driver import DriveEvent, Feedback
from drivers.protocol.cia402 import PowerState
from gateway.safety.kernels import comms_counts
from gateway.safety.verdict import Severity, Verdict

_FAULT_KINDS = {"heartbeat_lost", "emcy", "state_timeout"}
_WARN_KINDS = {"bad_statusword", "setpoint_saturated", "setpoint_invalid"}
_FAULT, _FAULT_REACTION = int(PowerState.FAULT), int(PowerState.FAULT_REACTION_ACTIVE)


def missing_fault_ticks(timeout_s: float, rate_hz: float) -> int:
    """Ticks in a row without an axis' feedback that fault it: ``timeout_s`` of blindness
    in whole ticks, at least 2 (one late frame is a warning, never a fault)."""
    return max(2, math.ceil(timeout_s * rate_hz - 1e-9))


class CommsMonitor:
    def __init__(self, axis_names: list[str], fault_ticks: int = 3) -> None:
        self.axis_names = axis_names
        self.fault_ticks = fault_ticks
        self._missing = np.zeros(len(axis_names), dtype=int)
        self._faulted = np.zeros(len(axis_names), dtype=bool)
        self._counting = False
        """Some axis' count of ticks without feedback is running (else all are 0)."""
        self.missed_frames = 0
        self.ticks_with_missing = 0

    def update(
        self, feedback: Feedback, drive_events: list[DriveEvent], bus_events: list[BusEvent]
    ) -> list[Verdict]:
        now = feedback.time_s
        out: list[Verdict] = []
        for e in drive_events:
            if e.kind in _FAULT_KINDS or (
                e.kind == "nmt_state" and not e.detail.endswith("OPERATIONAL")
            ):
                out.append(Verdict(e.kind, Severity.FAULT, e.axis, e.detail, now))
            elif e.kind in _WARN_KINDS:
                out.append(Verdict(e.kind, Severity.WARN, e.axis, e.detail, now))
        for e in bus_events:
            severity = Severity.FAULT if e.kind == "bus_off" else Severity.WARN
            out.append(Verdict(e.kind, severity, None, f"bus {e.bus}: {e.detail}", now))
        missing, faulty = comms_counts(feedback.fresh, feedback.state, _FAULT, _FAULT_REACTION)
        if missing or self._counting:
            self._missing = np.where(feedback.fresh, 0, self._missing + 1)
            self._counting = missing > 0
            self.missed_frames += missing
            self.ticks_with_missing += missing > 0
            due = (self._missing >= self.fault_ticks) & ~self._faulted
            out += self._missing_verdicts(feedback, due.nonzero()[0])
        if faulty:
            fault_state = (feedback.state == _FAULT) | (feedback.state == _FAULT_REACTION)
            out += self._drive_fault_verdicts(feedback, (fault_state & ~self._faulted).nonzero()[0])
        return out

    def _missing_verdicts(self, feedback: Feedback, axes: np.ndarray) -> list[Verdict]:
        out = []
        for k in axes:
            self._faulted[k] = True
            out.append(
                Verdict(
                    "feedback_missing",
                    Severity.FAULT,
                    self.axis_names[k],
                    f"no feedback frame for {self._missing[k]} ticks "
                    f"(last {feedback.age_s[k] * 1e3:.1f} ms ago)",
                    feedback.time_s,
                    {"ticks": float(self._missing[k]), "age_s": float(feedback.age_s[k])},
                )
            )
        return out

    def _drive_fault_verdicts(self, feedback: Feedback, axes: np.ndarray) -> list[Verdict]:
        out = []
        for k in axes:
            self._faulted[k] = True
            out.append(
                Verdict(
                    "drive_fault",
                    Severity.FAULT,
                    self.axis_names[k],
                    f"drive in {PowerState(int(feedback.state[k])).name}, error code "
                    f"0x{int(feedback.error_code[k]):04X}",
                    feedback.time_s,
                    {"error_code": float(feedback.error_code[k])},
                )
            )
        return out

    def clear(self) -> None:
        """After a reset: report again what still goes wrong."""
        self._faulted[:] = False
        self._missing[:] = 0
        self._counting = False
