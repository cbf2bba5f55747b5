"""CiA 402 master: SDO start-up of every drive, then one cyclic exchange per tick.

Start-up (per node, expedited SDO in the event loop, never in the hot path; canopen parses
the EDS): pre-operational, device
type and identity against the EDS, mode 8 (CSP), interpolation period 0x60C2, cycle period
0x1006, SYNC counter overflow 0x1019, heartbeat producer 0x1017 and consumer 0x1016, the PDO
mappings of :mod:`drivers.protocol.cia402`, NMT start, and a heartbeat saying OPERATIONAL.

Cyclic exchange (``await exchange(setpoints, deadline)``): every RPDO and then SYNC on every
bus, then TPDOs are decoded into preallocated arrays as they arrive (handlers indexed by
COB-ID, precompiled struct codecs) until all expected frames of the tick are in or the
deadline passes. What did not arrive is counted and flagged stale, never waited for.
"""

from __future__ import annotations

import asyncio
import math
import struct
from collections.abc import Awaitable
from dataclasses import dataclass
from pathlib import Path

import can
import canopen
import numpy as np
from numba import njit

from drivers import frames
from drivers.bus import BusPort, FrameHandler
from drivers.cia402.power import REACHED, next_controlword
from drivers.cia402.sdo import SdoClient, SdoError
from drivers.driver import DriveEvent, DriveSpec, Feedback, PowerTarget, Setpoints, StartupError
from drivers.feedback import EventLog, FeedbackBuffers, LoopClock
from drivers.protocol import cia402 as proto
from drivers.protocol.cia402 import Obj, PowerState

U8, I8, U16, U32 = (
    struct.Struct("<B"),
    struct.Struct("<b"),
    struct.Struct("<H"),
    struct.Struct("<I"),
)
_I16_MAX = 32767
_I32_MAX = 2**31 - 1
_FAULT = PowerState.FAULT
#: Seconds a drive may stay in one power state on the way to its target.
STATE_TIMEOUT_S = 0.5


@dataclass(frozen=True, slots=True)
class MasterSettings:
    heartbeat_period_s: float = 0.1
    """Producer heartbeat of every drive; a drive silent for 1.5× this is reported lost."""
    master_node_id: int = 0x7F
    """Node id of the gateway's own heartbeat, which the drives consume."""
    slow_status_every: int = 10
    sdo_timeout_s: float = 0.3
    feedback_latency_ticks: int = 0
    """0: a tick waits for the TPDOs answering its own SYNC (until the deadline); 1: it
    takes those that answered the previous SYNC and does not wait, for links whose round
    trip does not fit in a period (python-can-remote: ~1–1.5 ms)."""


@njit(cache=True)
def _to_fields(
    position: np.ndarray,
    counts_per_unit: np.ndarray,
    torque_ff_Nm: np.ndarray,
    permille_per_Nm: np.ndarray,
    last_counts: np.ndarray,
    last_torques: np.ndarray,
    counts: np.ndarray,
    torques: np.ndarray,
    raw: np.ndarray,
) -> bool:
    """The RPDO fields of M axes, in place: counts = rint(position·counts per unit) in i32,
    torques = rint(τ_ff·1000/τ_rated) (‰) in i16, raw (2, M) those two before repair. A
    non-finite pair keeps the axis' last values, a value beyond its field is clamped to it;
    last_* become what is sent. True when nothing needed repair."""
    clean = True
    for k in range(position.size):
        count = np.rint(position[k] * counts_per_unit[k])
        torque = np.rint(torque_ff_Nm[k] * permille_per_Nm[k])
        raw[0, k], raw[1, k] = count, torque
        if not (math.isfinite(count) and math.isfinite(torque)):
            clean = False
            counts[k], torques[k] = last_counts[k], last_torques[k]
            continue
        if abs(count) > _I32_MAX or abs(torque) > _I16_MAX:
            clean = False
        counts[k] = int(min(max(count, -_I32_MAX), _I32_MAX))
        torques[k] = int(min(max(torque, -_I16_MAX), _I16_MAX))
        last_counts[k], last_torques[k] = counts[k], torques[k]
    return clean


def interpolation_period(period_s: float) -> tuple[int, int]:
    """0x60C2 encoding: period = value·10^index, value u8, the coarsest exact index."""
    for index in range(0, -7, -1):
        value = period_s / 10.0**index
        if abs(value - round(value)) < 1e-9 and 1 <= round(value) <= 255:
            return round(value), index
    raise ValueError(f"cycle period {period_s} s has no exact 0x60C2 encoding (u8 · 10^n)")


class _Axis:
    """Mutable per-axis state of the master (the hot path writes here)."""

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
        self._axes = [_Axis(s) for s in specs]
        self.clock = LoopClock()
        self.events = EventLog(specs, self.clock)
        self.missing_total = 0
        self._sync_counter = 0
        self._tick = 0
        self._last_master_hb = -math.inf
        self._sync_time = -math.inf
        self._decoded_words = b""
        self._words: list[int] | None = None
        """The controlwords of the last tick, while they hold (:meth:`_controlwords`)."""
        self._settled = False
        """Every axis is at its target or reported stuck (as of the last decode)."""
        self._next_heartbeat_deadline = -math.inf
        self._fb = FeedbackBuffers(len(specs), expected=sum(2 if s.winch else 1 for s in specs))
        # precomputed scaling
        self._per_unit = np.array([s.counts_per_unit for s in specs])
        self._last_counts = np.zeros(len(specs), dtype=np.int64)
        self._last_torques = np.zeros(len(specs), dtype=np.int64)
        self._counts = np.zeros(len(specs), dtype=np.int64)
        self._torques = np.zeros(len(specs), dtype=np.int64)
        self._raw = np.zeros((2, len(specs)))
        """This tick's rounded setpoints before any repair: counts, then torques (‰)."""
        zeros = np.zeros(len(specs))  # all-zero setpoints: loads the compiled code now
        _to_fields(
            zeros,
            zeros,
            zeros,
            zeros,
            self._last_counts,
            self._last_torques,
            self._counts,
            self._torques,
            self._raw,
        )
        self._torque_scale = np.array([1000.0 / s.rated_torque_Nm for s in specs])
        flags = {name: frames.FD | frames.BRS if port.fd else 0 for name, port in ports.items()}
        # each axis' RPDO as (COB-ID, codec, winch, flags), packed anew every tick
        self._rpdo = [
            (
                0x200 + spec.node_id,
                proto.RPDO1 if spec.winch else proto.RPDO1_LEVEL_WIND,
                spec.winch,
                flags[spec.bus],
            )
            for spec in specs
        ]
        # each bus's cycle: its axes' RPDOs, then its SYNC, in one batched send (DESIGN §5)
        self._cycles = {
            name: (flags[name], axes)
            for name in ports
            if (axes := [k for k, spec in enumerate(specs) if spec.bus == name])
        }
        """Each bus with axes: its SYNC's flags and its axes, in the order of its RPDOs."""
        self._subscribe()

    # ---- receive side -------------------------------------------------------------------

    def _subscribe(self) -> None:
        for k, spec in enumerate(self.specs):
            port = self.ports[spec.bus]
            n = spec.node_id
            port.subscribe(0x180 + n, self._on_tpdo1(k))
            if spec.winch:
                port.subscribe(0x280 + n, self._on_tpdo2(k))
            port.subscribe(0x380 + n, self._on_tpdo3(k))
            port.subscribe(0x700 + n, self._on_heartbeat(k))
            port.subscribe(0x080 + n, self._on_emcy(k))

    def _on_tpdo1(self, k: int) -> FrameHandler:
        unpack = proto.TPDO1.unpack_from
        scale = 1.0 / self.specs[k].counts_per_unit
        per_permille = self.specs[k].rated_torque_Nm / 1000.0
        fb = self._fb
        statusword, position, torque, mark = fb.statusword, fb.position, fb.torque, fb.mark_main

        def handle(data: bytes) -> None:
            status, counts, torque_pm = unpack(data)
            statusword[k] = status
            position[k] = counts * scale
            torque[k] = torque_pm * per_permille
            mark(k)

        return handle

    def _on_tpdo2(self, k: int) -> FrameHandler:
        unpack = proto.TPDO2.unpack_from
        scale = 1.0 / self.specs[k].drum_counts_per_rad
        fb = self._fb
        drum, tension, mark = fb.drum, fb.tension, fb.mark_aux

        def handle(data: bytes) -> None:
            counts, load_mN = unpack(data)
            drum[k] = counts * scale
            tension[k] = load_mN * 1e-3
            mark(k)

        return handle

    def _on_tpdo3(self, k: int) -> FrameHandler:
        unpack = proto.TPDO3.unpack_from
        scale = 1.0 / self.specs[k].counts_per_unit
        velocity, error = self._fb.velocity, self._fb.error

        def handle(data: bytes) -> None:
            counts_s, _mode, code = unpack(data)
            velocity[k] = counts_s * scale
            error[k] = code

        return handle

    def _on_heartbeat(self, k: int) -> FrameHandler:
        axis = self._axes[k]

        def handle(data: bytes) -> None:
            axis.last_hb = self.clock()
            state = proto.HEARTBEAT_STATES.get(data[0] & 0x7F, f"0x{data[0]:02X}")
            if state != axis.nmt:
                if axis.nmt not in ("UNKNOWN", "LOST"):
                    self._event(k, "nmt_state", f"{axis.nmt} → {state}")
                axis.nmt = state
                self._next_heartbeat_deadline = -math.inf  # watched again from the next tick

        return handle

    def _on_emcy(self, k: int) -> FrameHandler:
        def handle(data: bytes) -> None:
            self._event(k, "emcy", str(proto.decode_emcy(self.specs[k].node_id, data)))

        return handle

    def _event(self, k: int, kind: str, detail: str) -> None:
        self.events.add(k, kind, detail)

    def drain_events(self) -> list[DriveEvent]:
        return self.events.drain()

    # ---- power state machine ----------------------------------------------------------

    def request(
        self, target: PowerTarget, axes: list[int] | None = None, reset_faults: bool = False
    ) -> None:
        """Drive the given axes (default all) toward ``target`` from the next tick on."""
        now = self.clock()
        for k in range(len(self.specs)) if axes is None else axes:
            axis = self._axes[k]
            axis.target, axis.reset_faults = target, reset_faults
            axis.since, axis.timed_out = now, False
        self._settled = False
        self._words = None

    def reached(self, target: PowerTarget, axes: list[int] | None = None) -> bool:
        want = REACHED[target]
        ks = range(len(self.specs)) if axes is None else axes
        return all(self._axes[k].state is want for k in ks)

    def _update_states(self, now: float) -> None:
        """Decode every statusword; report a drive stuck on the way to its target. Skipped
        on a tick whose statuswords are those of the last while every axis is at its target
        (or already reported stuck): nothing could change then."""
        statusword = self._fb.statusword
        words = statusword.tobytes()
        if words == self._decoded_words and self._settled:
            return
        self._decoded_words = words
        self._words = None
        settled = True
        for k, (axis, status) in enumerate(zip(self._axes, statusword.tolist(), strict=True)):
            state = proto.power_state(status)
            if axis.since is None:
                axis.since = now
            if state is not axis.state:
                if state is PowerState.UNKNOWN:
                    self._event(k, "bad_statusword", f"0x{status:04X} matches no CiA 402 state")
                axis.state, axis.since, axis.timed_out = state, now, False
            self._fb.state[k] = state
            if state is not REACHED[axis.target] and not axis.timed_out:
                if now - axis.since > STATE_TIMEOUT_S:
                    axis.timed_out = True
                    self._event(
                        k,
                        "state_timeout",
                        f"stuck in {state.name} for "
                        f"{now - axis.since:.2f} s on the way to {REACHED[axis.target].name}",
                    )
                else:
                    settled = False
        self._settled = settled

    # ---- cyclic exchange ---------------------------------------------------------------

    async def exchange(self, setpoints: Setpoints, deadline: float) -> Feedback:
        """Send RPDOs + SYNC on all buses and return this tick's feedback: the TPDOs that
        answer this SYNC, gathered until all are in or ``deadline`` (event-loop time), or
        with ``feedback_latency_ticks`` = 1 those that answered the previous one, at once."""
        loop = asyncio.get_running_loop()
        self.clock.bind(loop)
        now = self.clock()
        self._tick += 1
        if self.settings.feedback_latency_ticks:
            # let the loop read what came in while the ticker slept: the first yield only
            # polls (the readers' callbacks queue behind this task), the second runs them
            await asyncio.sleep(0)
            await asyncio.sleep(0)
            previous = self._sync_time if math.isfinite(self._sync_time) else now
            feedback = self._feedback(previous, self._sync_counter)
            self._fb.begin_tick()
            self._send(setpoints, now)
            return feedback
        self._fb.begin_tick()
        self._send(setpoints, now)
        await self._fb.gather(loop, deadline)
        return self._feedback(now, self._sync_counter)

    def _send(self, setpoints: Setpoints, now: float) -> None:
        """This tick's RPDOs, then SYNC, then (when due) the master heartbeat."""
        counts, torques = self._counts, self._torques
        if not _to_fields(
            setpoints.position,
            self._per_unit,
            setpoints.torque_ff_Nm,
            self._torque_scale,
            self._last_counts,
            self._last_torques,
            counts,
            torques,
            self._raw,
        ):
            self._report_repaired(counts, torques)
        rpdos = [
            (cob_id, codec.pack(cw, count, torque) if winch else codec.pack(cw, count), flags)
            for (cob_id, codec, winch, flags), cw, count, torque in zip(
                self._rpdo, self._controlwords(), counts.tolist(), torques.tolist(), strict=True
            )
        ]
        self._sync_counter = self._sync_counter % 240 + 1
        counter = bytes((self._sync_counter,))
        for name, (flags, axes) in self._cycles.items():
            batch = [rpdos[k] for k in axes]
            batch.append((proto.SYNC_ID, counter, flags))
            self.ports[name].send_frames(batch)
        self._sync_time = now
        self._master_heartbeat(now)

    def _feedback(self, sync_time: float, sync_counter: int) -> Feedback:
        """The gathered frames as the feedback of the SYNC sent at ``sync_time``."""
        self._watch_heartbeats(self.clock())
        self._update_states(sync_time)
        missing = self._fb.missing
        self.missing_total += missing
        return self._fb.snapshot(sync_time, sync_counter, missing)

    def _controlwords(self) -> list[int]:
        """Each axis' controlword this tick: the last ones while no state or target
        changed, except while a fault reset alternates its bit 7."""
        words = self._words
        if words is None:
            odd = bool(self._tick & 1)
            words = [next_controlword(a.state, a.target, a.reset_faults, odd) for a in self._axes]
            resetting = any(a.reset_faults and a.state is _FAULT for a in self._axes)
            self._words = None if resetting else words
        return words

    def _report_repaired(self, counts: np.ndarray, torques: np.ndarray) -> None:
        """An event for each axis :func:`_to_fields` repaired: a non-finite setpoint (the
        last value kept) or one beyond its i32/i16 field (clamped)."""
        raw_counts, raw_torques = self._raw.tolist()
        for k in range(counts.size):
            position, torque = raw_counts[k], raw_torques[k]
            if not (math.isfinite(position) and math.isfinite(torque)):
                self._event(
                    k,
                    "setpoint_invalid",
                    f"non-finite setpoint (position {position}, torque {torque}): last value kept",
                )
            elif counts[k] != position or torques[k] != torque:
                self._event(
                    k,
                    "setpoint_saturated",
                    f"position {position:.0f} counts, "
                    f"torque {torque:.0f} ‰ outside i32/i16: clamped",
                )

    def _master_heartbeat(self, now: float) -> None:
        if now - self._last_master_hb < self.settings.heartbeat_period_s:
            return
        self._last_master_hb = now
        msg = can.Message(
            arbitration_id=0x700 + self.settings.master_node_id, data=b"\x05", is_extended_id=False
        )
        for name in self._cycles:
            self.ports[name].send(msg)

    def _watch_heartbeats(self, now: float) -> None:
        """Report each drive whose heartbeat is older than 1.5 periods. A heartbeat only
        moves a deadline later, so nothing is looked at before the earliest one."""
        if now <= self._next_heartbeat_deadline:
            return
        limit = 1.5 * self.settings.heartbeat_period_s
        earliest = math.inf
        for k, axis in enumerate(self._axes):
            if axis.nmt in ("UNKNOWN", "LOST"):
                continue
            if now - axis.last_hb > limit:
                self._event(
                    k,
                    "heartbeat_lost",
                    f"no heartbeat for {now - axis.last_hb:.3f} s (limit {limit:.3f} s)",
                )
                axis.nmt = "LOST"
            else:
                earliest = min(earliest, axis.last_hb + limit)
        self._next_heartbeat_deadline = earliest

    # ---- start-up and shutdown ---------------------------------------------------------

    async def start_up(self, period_s: float, timeout_s: float = 5.0) -> None:
        """Configure every drive over SDO, start them, and wait for OPERATIONAL heartbeats."""
        self.clock.bind(asyncio.get_running_loop())
        value, index = interpolation_period(period_s)
        info = canopen.import_od(self.eds).device_information
        for k, spec in enumerate(self.specs):
            port = self.ports[spec.bus]
            port.send(_nmt(proto.NmtCommand.PRE_OPERATIONAL, spec.node_id))
            await self._configure(SdoClient(port, spec.node_id), spec, info, period_s, value, index)
            self._axes[k].nmt = "UNKNOWN"
        for name in self._cycles:
            self.ports[name].send(_nmt(proto.NmtCommand.START, 0))
        await self._await_operational(timeout_s)

    async def _await_operational(self, timeout_s: float) -> None:
        loop = asyncio.get_running_loop()
        end = loop.time() + timeout_s
        while loop.time() < end:
            if all(a.nmt == "OPERATIONAL" for a in self._axes):
                return
            await asyncio.sleep(0.005)
        late = [
            f"node {a.spec.node_id} ({a.spec.name}): {a.nmt}"
            for a in self._axes
            if a.nmt != "OPERATIONAL"
        ]
        raise StartupError(
            f"no OPERATIONAL heartbeat within {timeout_s:g} s from " + ", ".join(late)
        )

    async def _configure(
        self,
        sdo: SdoClient,
        spec: DriveSpec,
        info: object,
        period_s: float,
        ip_value: int,
        ip_index: int,
    ) -> None:
        """The SDO sequence for one drive; every failure names node, object and reason."""
        s = self.settings

        async def read(index: int, sub: int, codec: struct.Struct) -> int:
            data = await self._sdo(
                sdo.upload(index, sub, s.sdo_timeout_s), spec, "read", index, sub
            )
            return codec.unpack(data.ljust(codec.size, b"\0")[: codec.size])[0]

        async def write(index: int, sub: int, codec: struct.Struct, value: int) -> None:
            await self._sdo(
                sdo.download(index, sub, codec.pack(value), s.sdo_timeout_s),
                spec,
                "write",
                index,
                sub,
            )

        device_type = await read(Obj.DEVICE_TYPE, 0, U32)
        if device_type & 0xFFFF != proto.DEVICE_TYPE_402:
            raise StartupError(
                f"node {spec.node_id} ({spec.name}): device type 0x"
                f"{device_type:08X} is not a CiA 402 drive (0x…0192)"
            )
        for sub, name, want in (
            (1, "vendor id", info.vendor_number),
            (2, "product code", info.product_number),
            (3, "revision", info.revision_number),
        ):
            got = await read(Obj.IDENTITY, sub, U32)
            if want is not None and got != want:
                raise StartupError(
                    f"node {spec.node_id} ({spec.name}): identity 0x1018:"
                    f"{sub:02X} {name} is 0x{got:08X}, the EDS {self.eds} says "
                    f"0x{want:08X}"
                )
        await write(Obj.MODES_OF_OPERATION, 0, I8, proto.MODE_CSP)
        await write(Obj.INTERPOLATION_PERIOD, 1, U8, ip_value)
        await write(Obj.INTERPOLATION_PERIOD, 2, I8, ip_index)
        await write(Obj.COMM_CYCLE_PERIOD, 0, U32, round(period_s * 1e6))
        await write(Obj.SYNC_OVERFLOW, 0, U8, 240)
        await write(Obj.PRODUCER_HEARTBEAT, 0, U16, round(s.heartbeat_period_s * 1e3))
        consumer_ms = round(3 * s.heartbeat_period_s * 1e3)
        await write(Obj.CONSUMER_HEARTBEAT, 1, U32, (s.master_node_id << 16) | consumer_ms)
        n = spec.node_id
        k_slow = s.slow_status_every
        rpdo_map = proto.RPDO1_WINCH_MAP if spec.winch else proto.RPDO1_LEVEL_WIND_MAP
        pdos = [
            (Obj.RPDO1_COMM, Obj.RPDO1_MAP, 0x200 + n, rpdo_map, 1, None),
            (Obj.TPDO1_COMM, Obj.TPDO1_MAP, 0x180 + n, proto.TPDO1_MAP, 1, None),
            (Obj.TPDO3_COMM, Obj.TPDO3_MAP, 0x380 + n, proto.TPDO3_MAP, k_slow, n % k_slow + 1),
        ]
        if spec.winch:
            pdos.insert(2, (Obj.TPDO2_COMM, Obj.TPDO2_MAP, 0x280 + n, proto.TPDO2_MAP, 1, None))
        else:
            await write(Obj.TPDO2_COMM, 1, U32, 0x80000000 | (0x280 + n))  # disabled
        for comm, mapping, cob, entries, ttype, start in pdos:
            await write(comm, 1, U32, 0x80000000 | cob)
            await write(mapping, 0, U8, 0)
            for j, (index, sub, bits) in enumerate(entries, start=1):
                await write(mapping, j, U32, proto.mapping_entry(index, sub, bits))
            await write(mapping, 0, U8, len(entries))
            await write(comm, 2, U8, ttype)
            if start is not None:
                await write(comm, 6, U8, start)
            await write(comm, 1, U32, cob)

    @staticmethod
    async def _sdo(
        transfer: Awaitable[bytes | None], spec: DriveSpec, op: str, index: int, sub: int
    ) -> bytes:
        try:
            return (await transfer) or b""
        except SdoError as error:
            raise StartupError(
                f"node {spec.node_id} ({spec.name}): SDO {op} 0x{index:04X}:{sub:02X} {error}"
            ) from None

    async def shutdown(self, timeout_s: float = 1.0) -> None:
        """Quick stop, then disable voltage, then NMT pre-operational; bounded in time."""
        loop = asyncio.get_running_loop()
        position = self._fb.position
        hold = Setpoints(np.where(np.isnan(position), 0.0, position), np.zeros(len(self.specs)))
        period = 0.01
        for target in (PowerTarget.QUICK_STOP, PowerTarget.DISABLED):
            self.request(target)
            end = self.clock() + timeout_s / 2
            while self.clock() < end:
                await self.exchange(hold, loop.time() + period)
                if self.reached(PowerTarget.DISABLED) or (
                    target is PowerTarget.QUICK_STOP
                    and all(
                        a.state in (PowerState.QUICK_STOP_ACTIVE, PowerState.SWITCH_ON_DISABLED)
                        for a in self._axes
                    )
                ):
                    break
        for name in self._cycles:
            self.ports[name].send(_nmt(proto.NmtCommand.PRE_OPERATIONAL, 0))


def _nmt(command: int, node_id: int) -> can.Message:
    """NMT command to one node (0: all nodes)."""
    return can.Message(
        arbitration_id=proto.NMT_ID, data=bytes([command, node_id]), is_extended_id=False
    )
