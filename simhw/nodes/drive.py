"""A CiA 402 winch or level-wind drive as the emulator presents it on the bus.

canopen's LocalNode (loaded from the same EDS as the master) is the SDO server and NMT
slave and holds the object dictionary; this class adds what a drive does on top: the CiA
402 power state machine with its fault reaction, synchronous RPDOs applied at the next SYNC,
synchronous TPDOs sent on SYNC from whatever mapping the master wrote (compiled into struct
codecs when the node becomes operational), EMCY, the error register and error code, and a
heartbeat consumer that faults the drive when the gateway falls silent.
"""

from __future__ import annotations

import collections
import functools
import math
import operator
import struct
from collections.abc import Callable
from dataclasses import dataclass

import canopen

from drivers.protocol.cia402 import STATUSWORD_OF, Obj, PowerState
from simhw.nodes.network import SimNetwork

_STRUCT_OF = {
    0x0001: "?",
    0x0002: "b",
    0x0003: "h",
    0x0004: "i",
    0x0005: "B",
    0x0006: "H",
    0x0007: "I",
}
#: States in which the servo is powered (CiA 402-2 table 30 "power enabled").
POWERED = (
    PowerState.OPERATION_ENABLED,
    PowerState.QUICK_STOP_ACTIVE,
    PowerState.FAULT_REACTION_ACTIVE,
)
# members looked up once: an enum attribute access costs ~70 ns, on every SYNC of every node
_ENABLED = PowerState.OPERATION_ENABLED
_FAULT = PowerState.FAULT
_REACTING = PowerState.FAULT_REACTION_ACTIVE
#: Time the fault reaction (a quick stop) takes before the drive drops into FAULT.
FAULT_REACTION_S = 0.05
#: Share of a late SYNC's lateness the drive's SYNC lock follows per period.
SYNC_LOCK_GAIN = 0.005
#: A SYNC whose counter names its slot keeps the grid up to this many periods late (a
#: stall of the master); later, the grid locks to it again (the drive has held meanwhile).
LATE_SYNC_PERIODS = 10
#: The SYNC counter runs 1..SYNC_OVERFLOW (0x1019 as the master writes it).
SYNC_OVERFLOW = 240


@dataclass
class _Pdo:
    cob_id: int
    codec: struct.Struct
    objects: list[int]
    """The mapped objects as :func:`od_key` keys, in order."""
    trans_type: int
    sync_start: int

    def __post_init__(self) -> None:
        # the mapped values in order; itemgetter of one key gives the value, not a tuple
        if not self.objects:
            self.pick = lambda values: ()
        elif len(self.objects) == 1:
            key = self.objects[0]
            self.pick = lambda values: (values[key],)
        else:
            self.pick = operator.itemgetter(*self.objects)


def od_key(index: int, sub: int = 0) -> int:
    """An object dictionary entry as one int, index·256 + subindex: the key of a drive's
    ``values`` (an int hashes at once; a tuple of two is hashed anew on every lookup)."""
    return int(index) << 8 | sub


_STATUSWORD = od_key(Obj.STATUSWORD)
_ERROR_CODE = od_key(Obj.ERROR_CODE)

#: RPDO objects a drive acts on, by the attribute that holds the received value.
_RPDO_TARGETS = {
    od_key(Obj.CONTROLWORD): "controlword",
    od_key(Obj.TARGET_POSITION): "target",
    od_key(Obj.TORQUE_OFFSET): "torque_offset",
}


def _nothing() -> None:
    pass


@functools.cache  # a pure function of few values, evaluated by every drive on every SYNC
def next_state(state: PowerState, controlword: int, previous_cw: int) -> PowerState:
    """Slave side of the CiA 402 power state machine (CiA 402-2 §8.4.1, table 27)."""
    if state is PowerState.FAULT:
        rising = controlword & 0x80 and not previous_cw & 0x80
        return PowerState.SWITCH_ON_DISABLED if rising else state
    if state in (PowerState.NOT_READY_TO_SWITCH_ON, PowerState.FAULT_REACTION_ACTIVE):
        return state
    if not controlword & 0x02:  # disable voltage
        return PowerState.SWITCH_ON_DISABLED
    if not controlword & 0x04:  # quick stop
        if state in (PowerState.OPERATION_ENABLED, PowerState.QUICK_STOP_ACTIVE):
            return PowerState.QUICK_STOP_ACTIVE
        return PowerState.SWITCH_ON_DISABLED
    if state is PowerState.QUICK_STOP_ACTIVE:
        return state  # quick stop option 6: stay until "disable voltage"
    low = controlword & 0x0F
    if low in (0x06, 0x0E):  # shutdown
        return PowerState.READY_TO_SWITCH_ON
    if low == 0x07:  # switch on / disable operation
        if state in (
            PowerState.READY_TO_SWITCH_ON,
            PowerState.SWITCHED_ON,
            PowerState.OPERATION_ENABLED,
        ):
            return PowerState.SWITCHED_ON
        return state
    if low == 0x0F:  # enable operation
        if state in (PowerState.SWITCHED_ON, PowerState.OPERATION_ENABLED):
            return PowerState.OPERATION_ENABLED
        if state is PowerState.READY_TO_SWITCH_ON:
            return PowerState.SWITCHED_ON
    return state


@functools.lru_cache(maxsize=64)  # every drive on a bus locks the same SYNC the same way
def locked_sync_s(
    arrival: float, counter: int | None, previous: int | None, grid_s: float, period_s: float
) -> float:
    """:meth:`DriveNode._lock_sync` of a SYNC arriving at ``arrival`` with ``counter`` after
    one with ``previous`` that the grid put at ``grid_s``."""
    slots, kept = 1, period_s
    if counter is not None and previous is not None:
        slots = (counter - previous) % SYNC_OVERFLOW or SYNC_OVERFLOW
        # a gap of whole counter cycles: the time says how many
        cycles = round(((arrival - grid_s) / period_s - slots) / SYNC_OVERFLOW)
        slots += SYNC_OVERFLOW * max(0, cycles)
        kept = LATE_SYNC_PERIODS * period_s
    expected = grid_s + slots * period_s
    late = arrival - expected
    if late < 0.0 or late > kept:
        return arrival
    return expected + SYNC_LOCK_GAIN * min(late, period_s)


class DriveNode:
    """One emulated drive; ``values`` is what its sensors and state put into TPDOs."""

    def __init__(self, network: SimNetwork, node_id: int, eds: str, name: str) -> None:
        self.network, self.node_id, self.name = network, node_id, name
        self.node = canopen.LocalNode(node_id, eds)
        network.add_node(self.node)
        network.subscribe(0x000, self._on_nmt)  # after canopen's NMT slave has taken it
        network.subscribe(0x080, self._on_sync)
        network.subscribe(0x200 + node_id, self._on_rpdo)
        self.state = PowerState.SWITCH_ON_DISABLED
        self.controlword = 0
        self.target = 0
        self.torque_offset = 0
        self._pending_rpdo: bytes | None = None
        self._rpdo: _Pdo | None = None
        self._tpdos: list[_Pdo] = []
        self._every_sync: list[tuple[int, Callable[..., bytes], Callable]] = []
        """(COB-ID, pack, pick) of the TPDOs sent on every SYNC (transmission type 0 or 1)."""
        self._counted: list[_Pdo] = []
        """TPDOs sent on every n-th SYNC (2..240); above 240 none is sent on SYNC."""
        self._compiled_for = ""
        """The NMT state the PDO mappings were compiled in."""
        self.values: dict[int, int] = {}
        """Mapped objects' values by :func:`od_key`."""
        self.error_code = 0
        self.silent = False
        self.fault_since: float | None = None
        self.master_heartbeat_s: float | None = None
        self.consumer_timeout_s: float | None = None
        """The gateway's heartbeat period limit from 0x1016:1, read on entering OPERATIONAL."""
        self.setpoints: collections.deque[tuple[float, int, int]] = collections.deque(maxlen=16)
        """(SYNC time on the drive's grid, target, torque offset) of each SYNC in operation,
        oldest first, until the physics takes them (in order, as its time reaches them)."""
        self.sync_count = 0
        self._sync_counter: int | None = None
        """The counter of the last SYNC (None: it had none)."""
        self.sync_time_s = 0.0
        """Where the last SYNC falls on the drive's SYNC-locked time grid: the CSP target's
        interpolation starts there (:meth:`_lock_sync`)."""
        self.interpolation_period_s: float | None = None
        """0x60C2 as the master wrote it: the CSP target is interpolated over this time."""
        self._watched_producer: int | None = None
        self.wake: Callable[[], None] = _nothing
        """Called when :meth:`due_s` may have come earlier (a fault, a power state, the
        first heartbeat watched): whoever runs :meth:`update` only when due asks again."""
        network.send_message(0x700 + node_id, b"\x00")  # boot-up
        self.node.nmt.state = "PRE-OPERATIONAL"
        self.nmt_state = self.node.nmt.state
        """canopen's NMT state of the node, as of the last NMT command."""

    # ---- object dictionary helpers ------------------------------------------------------

    def _raw(self, index: int, sub: int | None = None) -> int:
        """A value of the node's own object dictionary (start-up only, not per frame)."""
        obj = self.node.sdo[index]
        return int(obj.raw if sub is None else obj[sub].raw)

    def _compile(self, comm: int, mapping: int) -> _Pdo | None:
        cob = self._raw(comm, 1)
        if cob & 0x80000000:
            return None
        entries, fmt = [], "<"
        for k in range(1, self._raw(mapping, 0) + 1):
            entry = self._raw(mapping, k)
            index, sub = entry >> 16, (entry >> 8) & 0xFF
            od = self.node.object_dictionary[index]
            var = od if not hasattr(od, "subindices") else od[sub]
            fmt += _STRUCT_OF[var.data_type]
            entries.append(od_key(index, sub))
        start = self._raw(comm, 6) if comm >= 0x1800 else 0
        return _Pdo(cob & 0x7FF, struct.Struct(fmt), entries, self._raw(comm, 2), start)

    def _ensure_compiled(self) -> None:
        """Compile the PDO mappings the master wrote, once per entry into OPERATIONAL."""
        key = self._compiled_for = self.nmt_state
        if key != "OPERATIONAL":
            return
        self._rpdo = self._compile(Obj.RPDO1_COMM, Obj.RPDO1_MAP)
        targets = [_RPDO_TARGETS.get(o) for o in self._rpdo.objects] if self._rpdo else []
        self._rpdo_plain = [
            (i, name) for i, name in enumerate(targets) if name not in (None, "controlword")
        ]
        self._controlword_at = targets.index("controlword") if "controlword" in targets else None
        self._tpdos = [
            p
            for p in (self._compile(Obj.TPDO1_COMM + k, Obj.TPDO1_MAP + k) for k in range(3))
            if p is not None
        ]
        self._every_sync = [
            (p.cob_id, p.codec.pack, p.pick) for p in self._tpdos if p.trans_type <= 1
        ]
        self._counted = [p for p in self._tpdos if 1 < p.trans_type <= 240]
        for pdo in self._tpdos:  # an object nothing measures is sent as 0
            for key in pdo.objects:
                self.values.setdefault(key, 0)
        self.values[od_key(Obj.MODES_DISPLAY)] = self._raw(Obj.MODES_OF_OPERATION)
        ip_value = self._raw(Obj.INTERPOLATION_PERIOD, 1)
        ip_index = self._raw(Obj.INTERPOLATION_PERIOD, 2)
        if ip_index > 127:  # the i8 exponent as stored
            ip_index -= 256
        self.interpolation_period_s = ip_value * 10.0**ip_index if ip_value else None
        consumer = self._raw(Obj.CONSUMER_HEARTBEAT, 1)
        producer, consumer_ms = (consumer >> 16) & 0x7F, consumer & 0xFFFF
        self.consumer_timeout_s = consumer_ms / 1000.0 if consumer_ms and producer else None
        if self._watched_producer is not None:
            self.network.unsubscribe(0x700 + self._watched_producer, self._on_master_heartbeat)
            self._watched_producer = None
        if self.consumer_timeout_s is not None:
            self.network.subscribe(0x700 + producer, self._on_master_heartbeat)
            self._watched_producer = producer
        self.wake()

    # ---- bus handlers -------------------------------------------------------------------

    def _on_nmt(self, can_id: int, data: bytes, timestamp: float) -> None:
        state = self.node.nmt.state
        if state != self.nmt_state:
            # left OPERATIONAL and back (a master configuring again: PRE-OPERATIONAL, SDO,
            # START) with no SYNC between: the mappings and 0x60C2 are compiled anew
            self._compiled_for = ""
        self.nmt_state = state

    def _on_rpdo(self, can_id: int, data: bytes, timestamp: float) -> None:
        if self.nmt_state == "OPERATIONAL":
            self._pending_rpdo = data  # the received frame's own bytes, not reused

    def _on_master_heartbeat(self, can_id: int, data: bytes, timestamp: float) -> None:
        first = self.master_heartbeat_s is None  # a later beat only moves the deadline on
        self.master_heartbeat_s = self.network.now()
        if first:
            self.wake()

    def _on_sync(self, can_id: int, data: bytes, timestamp: float) -> None:
        nmt = self.nmt_state
        if nmt != self._compiled_for:
            self._ensure_compiled()
        if nmt != "OPERATIONAL":
            return
        self.sync_count += 1
        counter = data[0] if data else None
        self.sync_time_s = self._lock_sync(timestamp, counter)
        pending = self._pending_rpdo
        if pending is not None:
            self._pending_rpdo = None
            if self._rpdo is not None:
                self._apply_rpdo(self._rpdo.codec.unpack_from(pending))
        state = self.state
        if state is _ENABLED:
            self.setpoints.append((self.sync_time_s, self.target, self.torque_offset))
        if self.silent:
            return
        values = self.values
        values[_STATUSWORD] = STATUSWORD_OF[state]
        values[_ERROR_CODE] = self.error_code
        network = self.network
        batch = network.plain_batch
        if batch is not None:
            flags = network.flags
            for cob_id, pack, pick in self._every_sync:
                batch.append((cob_id, pack(*pick(values)), flags))
        else:
            send = network.send_message
            for cob_id, pack, pick in self._every_sync:
                send(cob_id, pack(*pick(values)))
        if self._counted:
            for pdo in self._counted:
                if self._every_nth(pdo, counter or 0):
                    network.send_message(pdo.cob_id, pdo.codec.pack(*pdo.pick(values)))

    def _lock_sync(self, arrival: float, counter: int | None = None) -> float:
        """The SYNC's time on the drive's grid of interpolation periods (0x60C2), locked
        to the SYNCs like a drive's PLL: a SYNC earlier than the grid expects moves the grid
        to it; a later one (the wire's delay varies) moves it by ``SYNC_LOCK_GAIN`` of its
        lateness, so the targets are interpolated on a steady time base. The SYNC counter
        (0x1019) says which slot of the grid a SYNC is for — the master numbers its grid's
        slots, so a jump of the counter is SYNCs lost and the grid goes on (a flywheel;
        re-locking to a SYNC late after a stall of the master put the drive's segments up
        to a period off the master's: v·T of cable, 0.1–1 kN on ipanema1's cables). Without
        a counter, a SYNC more than a period late locks the grid again; with one it is
        its slot's SYNC, late from a stall of the master (re-locked to its arrival, a
        1.5 ms stall at 1 kHz put the segments 1.1 ms behind, then 0.6 ms ahead: a 50 N
        ringing on ipanema1 and a false slack), up to ``LATE_SYNC_PERIODS``."""
        period = self.interpolation_period_s
        previous, self._sync_counter = self._sync_counter, counter
        if period is None or self.sync_count == 1:
            return arrival
        return locked_sync_s(arrival, counter, previous, self.sync_time_s, period)

    def _apply_rpdo(self, values: tuple[int, ...]) -> None:
        for i, name in self._rpdo_plain:
            setattr(self, name, values[i])
        if self._controlword_at is not None:
            value = values[self._controlword_at]
            previous, self.controlword = self.controlword, value
            before = self.state
            self.state = next_state(before, value, previous)
            if self.state is not before:
                self.wake()
                if before is _FAULT:
                    self.reset_fault()

    def _every_nth(self, pdo: _Pdo, counter: int) -> bool:
        """Whether a TPDO of transmission type n (2..240) is due: every n-th SYNC, from
        its SYNC start value when the SYNC carries a counter."""
        if pdo.sync_start and counter:
            return (counter - pdo.sync_start) % pdo.trans_type == 0
        return self.sync_count % pdo.trans_type == 0

    # ---- faults -------------------------------------------------------------------------

    def fault(self, code: int, register: int = 0x01, vendor: bytes = b"") -> None:
        """Drive fault: EMCY, error register/code, fault reaction (quick stop), then FAULT."""
        if self.state in (PowerState.FAULT, PowerState.FAULT_REACTION_ACTIVE):
            return
        self.error_code = code
        self.node.sdo[Obj.ERROR_REGISTER].raw = register
        self.node.emcy.send(code, register, vendor[:5])
        self.state = PowerState.FAULT_REACTION_ACTIVE
        self.fault_since = self.network.now()
        self.wake()

    def due_s(self) -> float:
        """The earliest time at which :meth:`update` may act (∞: not until :attr:`wake`
        is called): the end of a fault reaction, the gateway's heartbeat deadline."""
        due = math.inf
        if self.state is _REACTING and self.fault_since is not None:
            due = self.fault_since + FAULT_REACTION_S
        timeout = self.consumer_timeout_s
        if timeout and self.master_heartbeat_s is not None and self.state in POWERED:
            due = min(due, self.master_heartbeat_s + timeout)
        return due

    def update(self, now: float) -> None:
        """Time-driven behaviour: finish a fault reaction, watch the gateway's heartbeat."""
        state = self.state
        if (
            state is _REACTING
            and self.fault_since is not None
            and now - self.fault_since >= FAULT_REACTION_S
        ):
            self.state = _FAULT
        consumer_timeout_s = self.consumer_timeout_s
        if (
            consumer_timeout_s
            and self.master_heartbeat_s is not None
            and now - self.master_heartbeat_s > consumer_timeout_s
            and self.state in POWERED
        ):
            self.fault(0x8130, 0x11)  # life guard / heartbeat error, communication bit

    def reset_fault(self) -> None:
        self.error_code = 0
        self.node.sdo[Obj.ERROR_REGISTER].raw = 0
        self.node.emcy.reset()

    @property
    def powered(self) -> bool:
        return self.state in POWERED
