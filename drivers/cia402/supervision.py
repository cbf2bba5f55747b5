"""The master's view of each drive (CiA 402 power state machine, NMT heartbeats): the
controlword that moves a drive toward its target state, a drive stuck on the way, a
heartbeat that stopped.
"""

from __future__ import annotations

import math

from drivers.bus import FrameHandler
from drivers.cia402.power import REACHED, next_controlword
from drivers.driver import DriveSpec, PowerTarget
from drivers.feedback import EventLog, LoopClock
from drivers.protocol import cia402 as proto
from drivers.protocol.cia402 import PowerState

_FAULT = PowerState.FAULT
#: Seconds a drive may stay in one power state on the way to its target.
STATE_TIMEOUT_S = 0.5
_FAULTED = (PowerState.FAULT, PowerState.FAULT_REACTION_ACTIVE)


class _Axis:
    """Mutable per-axis state (the hot path writes here)."""

    __slots__ = (
        "last_hb",
        "nmt",
        "reset_faults",
        "since",
        "spec",
        "state",
        "target",
        "timed_out",
    )

    def __init__(self, spec: DriveSpec) -> None:
        self.spec = spec
        self.target = PowerTarget.DISABLED
        self.reset_faults = False
        self.state = PowerState.NOT_READY_TO_SWITCH_ON
        self.since: float | None = None
        """When the state or the target last changed; None until the first tick."""
        self.timed_out = False
        self.last_hb = -math.inf
        self.nmt = "UNKNOWN"


class DriveStates:
    """Power state, target and NMT state of every axis."""

    def __init__(
        self, specs: list[DriveSpec], events: EventLog, clock: LoopClock, heartbeat_s: float
    ) -> None:
        self.axes = [_Axis(s) for s in specs]
        self.events = events
        self.clock = clock
        self.heartbeat_s = heartbeat_s
        self._decoded_words = b""
        self._words: list[int] | None = None
        """The controlwords of the last tick, while they hold (:meth:`controlwords`)."""
        self._settled = False
        """Every axis is at its target or reported stuck (as of the last decode)."""
        self._next_heartbeat_deadline = -math.inf

    # ---- power state machine ----------------------------------------------------------

    def request(
        self, target: PowerTarget, axes: list[int] | None, reset_faults: bool, now: float
    ) -> None:
        for k in range(len(self.axes)) if axes is None else axes:
            axis = self.axes[k]
            axis.target, axis.reset_faults = target, reset_faults
            axis.since, axis.timed_out = now, False
        self._settled = False
        self._words = None

    def reached(self, target: PowerTarget, axes: list[int] | None = None) -> bool:
        want = REACHED[target]
        ks = range(len(self.axes)) if axes is None else axes
        return all(self.axes[k].state is want for k in ks)

    def update(self, statusword: bytes, words: list[int], states: list, now: float) -> None:
        """Decode every statusword (``words``; ``statusword`` their bytes) into ``states``;
        report a drive stuck on the way to its target. Skipped on a tick whose statuswords
        are those of the last while every axis is at its target (or already reported
        stuck): nothing could change then."""
        if statusword == self._decoded_words and self._settled:
            return
        self._decoded_words = statusword
        self._words = None
        settled = True
        for k, (axis, status) in enumerate(zip(self.axes, words, strict=True)):
            state = proto.power_state(status)
            if axis.since is None:
                axis.since = now
            if state is not axis.state:
                if state is PowerState.UNKNOWN:
                    self.events.add(k, "bad_statusword", f"0x{status:04X} matches no CiA 402 state")
                # a drive that falls from its target into fault is reported by its fault
                # (the comms monitor's drive_fault), not as stuck on a way it never began
                was = axis.state
                fell = state in _FAULTED and (
                    was is REACHED[axis.target] or (was in _FAULTED and axis.timed_out)
                )
                axis.state, axis.since, axis.timed_out = state, now, fell
            states[k] = state
            if state is not REACHED[axis.target] and not axis.timed_out:
                if now - axis.since > STATE_TIMEOUT_S:
                    axis.timed_out = True
                    self.events.add(
                        k,
                        "state_timeout",
                        f"stuck in {state.name} for "
                        f"{now - axis.since:.2f} s on the way to {REACHED[axis.target].name}",
                    )
                else:
                    settled = False
        self._settled = settled

    def controlwords(self, odd_tick: bool) -> list[int]:
        """Each axis' controlword this tick: the last ones while no state or target
        changed, except while a fault reset alternates its bit 7."""
        words = self._words
        if words is None:
            axes = self.axes
            words = [next_controlword(a.state, a.target, a.reset_faults, odd_tick) for a in axes]
            resetting = any(a.reset_faults and a.state is _FAULT for a in axes)
            self._words = None if resetting else words
        return words

    # ---- heartbeats -------------------------------------------------------------------

    def on_heartbeat(self, k: int) -> FrameHandler:
        axis = self.axes[k]

        def handle(data: bytes) -> None:
            axis.last_hb = self.clock()
            state = proto.HEARTBEAT_STATES.get(data[0] & 0x7F, f"0x{data[0]:02X}")
            if state != axis.nmt:
                if axis.nmt not in ("UNKNOWN", "LOST"):
                    self.events.add(k, "nmt_state", f"{axis.nmt} → {state}")
                axis.nmt = state
                self._next_heartbeat_deadline = -math.inf  # watched again from the next tick

        return handle

    def watch_heartbeats(self, now: float) -> None:
        """Report each drive whose heartbeat is older than 1.5 periods. A heartbeat only
        moves a deadline later, so nothing is looked at before the earliest one."""
        if now <= self._next_heartbeat_deadline:
            return
        limit = 1.5 * self.heartbeat_s
        earliest = math.inf
        for k, axis in enumerate(self.axes):
            if axis.nmt in ("UNKNOWN", "LOST"):
                continue
            if now - axis.last_hb > limit:
                self.events.add(
                    k,
                    "heartbeat_lost",
                    f"no heartbeat for {now - axis.last_hb:.3f} s (limit {limit:.3f} s)",
                )
                axis.nmt = "LOST"
            else:
                earliest = min(earliest, axis.last_hb + limit)
        self._next_heartbeat_deadline = earliest

    def not_operational(self) -> list[str]:
        """Each axis whose last heartbeat did not say OPERATIONAL, with what it said."""
        return [
            f"node {a.spec.node_id} ({a.spec.name}): {a.nmt}"
            for a in self.axes
            if a.nmt != "OPERATIONAL"
        ]
