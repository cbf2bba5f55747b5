"""CiA 402 master: SDO start-up of every drive (:mod:`drivers.cia402.startup`), then one
cyclic exchange per tick.

Cyclic exchange (``await exchange(setpoints, deadline)``): every RPDO and then SYNC on every
bus (:mod:`drivers.cia402.pdo`), then TPDOs are decoded into preallocated arrays as they
arrive (handlers indexed by COB-ID, precompiled struct codecs) until all expected frames of
the tick are in or the deadline passes. What did not arrive is counted and flagged stale,
never waited for. Power states and heartbeats: :mod:`drivers.cia402.supervision`.
"""

from __future__ import annotations

import asyncio
import math
from pathlib import Path

import can
import canopen
import numpy as np

from drivers.bus import BusPort, FrameHandler
from drivers.cia402.pdo import CyclicFrames, tpdo_handlers
from drivers.cia402.startup import (
    SYNC_OVERFLOW,
    MasterSettings,
    configure_drive,
    interpolation_period,
    nmt,
)
from drivers.cia402.supervision import DriveStates
from drivers.driver import DriveEvent, DriveSpec, Feedback, PowerTarget, Setpoints, StartupError
from drivers.feedback import EventLog, FeedbackBuffers, LoopClock
from drivers.protocol import cia402 as proto
from drivers.protocol.cia402 import PowerState
from drivers.setpoint_fields import SetpointFields

__all__ = ["Cia402Master", "MasterSettings", "interpolation_period"]


class Cia402Master:
    """The gateway side of CiA 402 over any number of buses."""

    def __init__(
        self,
        ports: dict[str, BusPort],
        specs: list[DriveSpec],
        eds: str | Path,
        settings: MasterSettings | None = None,
    ) -> None:
        self.ports = ports
        self.specs = specs
        self.eds = str(eds)
        self.settings = settings or MasterSettings()
        for spec in specs:
            if spec.bus not in ports:
                raise ValueError(f"axis {spec.name}: no bus {spec.bus!r} (have {list(ports)})")
        self.clock = LoopClock()
        self.events = EventLog(specs, self.clock)
        self.drives = DriveStates(specs, self.events, self.clock, self.settings.heartbeat_period_s)
        self.missing_total = 0
        self._sync_counter = 0
        self._slot = -1
        """The grid slot of the last SYNC: (its time − the first SYNC's) / period."""
        self._first_sync: float | None = None
        self._period_s: float | None = None
        self._tick = 0
        self._last_master_hb = -math.inf
        self._sync_time = -math.inf
        self._fb = FeedbackBuffers(len(specs), expected=sum(2 if s.winch else 1 for s in specs))
        self._fields = SetpointFields(
            np.array([s.counts_per_unit for s in specs]),
            np.array([1000.0 / s.rated_torque_Nm for s in specs]),
            self.events,
            ("counts", "‰"),
        )
        self.position_counts = self._fields.position_counts
        self._frames = CyclicFrames(ports, specs)
        for k, spec in enumerate(specs):
            port = ports[spec.bus]
            for cob_id, handler in tpdo_handlers(k, spec, self._fb):
                port.subscribe(cob_id, handler)
            port.subscribe(0x700 + spec.node_id, self.drives.on_heartbeat(k))
            port.subscribe(0x080 + spec.node_id, self._on_emcy(k))

    def _on_emcy(self, k: int) -> FrameHandler:
        node_id = self.specs[k].node_id

        def handle(data: bytes) -> None:
            self.events.add(k, "emcy", str(proto.decode_emcy(node_id, data)))

        return handle

    def drain_events(self) -> list[DriveEvent]:
        return self.events.drain()

    # ---- power state machine ----------------------------------------------------------

    def request(
        self, target: PowerTarget, axes: list[int] | None = None, reset_faults: bool = False
    ) -> None:
        """Drive the given axes (default all) toward ``target`` from the next tick on."""
        self.drives.request(target, axes, reset_faults, self.clock())

    def reached(self, target: PowerTarget, axes: list[int] | None = None) -> bool:
        return self.drives.reached(target, axes)

    # ---- cyclic exchange ---------------------------------------------------------------

    async def exchange(
        self, setpoints: Setpoints, deadline: float, sync_s: float | None = None
    ) -> Feedback:
        """Send RPDOs + SYNC on all buses and return this tick's feedback: the TPDOs that
        answer this SYNC, gathered until all are in or ``deadline`` (event-loop time), or
        with ``feedback_latency_ticks`` = 1 those that answered the previous one, at once.
        ``sync_s`` is the deadline of the cycle's grid this SYNC is for (default now): its
        counter names that slot, however late the SYNC leaves."""
        loop = asyncio.get_running_loop()
        self.clock.bind(loop)
        now = self.clock()
        slot_s = now if sync_s is None else sync_s
        self._tick += 1
        if self.settings.feedback_latency_ticks:
            # let the loop read what came in while the ticker slept: the first yield only
            # polls (the readers' callbacks queue behind this task), the second runs them
            await asyncio.sleep(0)
            await asyncio.sleep(0)
            previous = self._sync_time if math.isfinite(self._sync_time) else now
            feedback = self._feedback(previous, self._sync_counter)
            self._fb.begin_tick()
            self._send(setpoints, now, slot_s)
            return feedback
        self._fb.begin_tick()
        self._send(setpoints, now, slot_s)
        await self._fb.gather(loop, deadline)
        return self._feedback(now, self._sync_counter)

    def _send(self, setpoints: Setpoints, now: float, slot_s: float) -> None:
        """This tick's RPDOs, then SYNC for the grid slot at ``slot_s``, then (when due)
        the master heartbeat."""
        counts, torques = self._fields.encode(setpoints)
        self._slot = self._slot_of(slot_s)
        self._sync_counter = self._slot % SYNC_OVERFLOW + 1
        words = self.drives.controlwords(bool(self._tick & 1))
        self._frames.send(words, counts, torques, self._sync_counter)
        self._sync_time = now
        self._master_heartbeat(now)

    def _slot_of(self, slot_s: float) -> int:
        """The slot of the SYNC grid at ``slot_s``, numbered from the first SYNC's: whole
        periods since it, never the same as the last one's. Its counter (1..240) lets a
        drive tell lost SYNCs from late ones. The cycle names the deadline it ticks for: a
        tick that ran as the latest deadline passed (up to a period late) and then spent
        its catch-up left after the next deadline; numbered by the clock, its SYNC and the
        two after it took the slots one ahead, the drives took them as early and moved
        their grid to each, and the segments bunched (IPAnema's w6 paused a period, then
        raced: 53 → 26 N, a false slack after a 3-period stall at 1 kHz)."""
        if self._first_sync is None or self._period_s is None:
            self._first_sync = slot_s
            return self._slot + 1
        elapsed = math.floor((slot_s - self._first_sync) / self._period_s + 1e-6)
        return max(self._slot + 1, elapsed)

    def _feedback(self, sync_time: float, sync_counter: int) -> Feedback:
        """The gathered frames as the feedback of the SYNC sent at ``sync_time``."""
        self.drives.watch_heartbeats(self.clock())
        statusword = self._fb.statusword
        self.drives.update(statusword.tobytes(), statusword.tolist(), self._fb.state, sync_time)
        missing = self._fb.missing
        self.missing_total += missing
        return self._fb.snapshot(sync_time, sync_counter, missing)

    def _master_heartbeat(self, now: float) -> None:
        if now - self._last_master_hb < self.settings.heartbeat_period_s:
            return
        self._last_master_hb = now
        msg = can.Message(
            arbitration_id=0x700 + self.settings.master_node_id, data=b"\x05", is_extended_id=False
        )
        for name in self._frames.cycles:
            self.ports[name].send(msg)

    # ---- start-up and shutdown ---------------------------------------------------------

    async def start_up(self, period_s: float, timeout_s: float = 5.0) -> None:
        """Configure every drive over SDO, start them, and wait for OPERATIONAL heartbeats."""
        self.clock.bind(asyncio.get_running_loop())
        interpolation_period(period_s)  # refused before any drive is touched
        self._period_s = period_s
        info = canopen.import_od(self.eds).device_information
        for axis, spec in zip(self.drives.axes, self.specs, strict=True):
            await configure_drive(
                self.ports[spec.bus], spec, self.settings, self.eds, info, period_s
            )
            axis.nmt = "UNKNOWN"
        for name in self._frames.cycles:
            self.ports[name].send(nmt(proto.NmtCommand.START, 0))
        loop = asyncio.get_running_loop()
        end = loop.time() + timeout_s
        while loop.time() < end:
            if not self.drives.not_operational():
                return
            await asyncio.sleep(0.005)
        raise StartupError(
            f"no OPERATIONAL heartbeat within {timeout_s:g} s from "
            + ", ".join(self.drives.not_operational())
        )

    async def shutdown(self, timeout_s: float = 1.0) -> None:
        """Quick stop, then disable voltage, then NMT pre-operational; bounded in time."""
        loop = asyncio.get_running_loop()
        position = self._fb.position
        hold = Setpoints(np.where(np.isnan(position), 0.0, position), np.zeros(len(self.specs)))
        period = 0.01
        stopped = (PowerState.QUICK_STOP_ACTIVE, PowerState.SWITCH_ON_DISABLED)
        for target in (PowerTarget.QUICK_STOP, PowerTarget.DISABLED):
            self.request(target)
            end = self.clock() + timeout_s / 2
            while self.clock() < end:
                await self.exchange(hold, loop.time() + period)
                if self.reached(PowerTarget.DISABLED) or (
                    target is PowerTarget.QUICK_STOP
                    and all(a.state in stopped for a in self.drives.axes)
                ):
                    break
        for name in self._frames.cycles:
            self.ports[name].send(nmt(proto.NmtCommand.PRE_OPERATIONAL, 0))
