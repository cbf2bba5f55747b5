"""CANopen / CiA 402 on the wire: COB-IDs, objects, power states and PDO codecs.

Shared by the gateway's master (drivers.cia402) and the emulator's slave nodes (simhw), so
both ends agree on one layout (DESIGN §5), default mapping for drive node n:

* RPDO1 0x200+n: controlword u16, target position i32 (counts), torque offset i16 (‰ rated)
* TPDO1 0x180+n: statusword u16, position actual i32 (counts), torque actual i16 (‰ rated)
* TPDO2 0x280+n: drum encoder i32 (counts), load-cell tension i32 (mN)   [winch axes only]
* TPDO3 0x380+n: velocity actual i32 (counts/s), mode display i8, error code u16, sent at
  the SYNC whose counter ≡ n (mod k) — the slow status, staggered over the nodes
* SYNC 0x080 with a 1-byte counter (CiA 301 §7.2.5), heartbeat 0x700+n, EMCY 0x080+n,
  NMT 0x000, SDO 0x600+n / 0x580+n (start-up only).

Little-endian, as CANopen requires. Codecs are precompiled :class:`struct.Struct` objects.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import IntEnum

from drivers.busload import FrameSpec

SYNC_ID = 0x080
NMT_ID = 0x000

RPDO1 = struct.Struct("<Hih")
RPDO1_LEVEL_WIND = struct.Struct("<Hi")
TPDO1 = struct.Struct("<Hih")
TPDO2 = struct.Struct("<ii")
TPDO3 = struct.Struct("<ibH")
SYNC_COUNTER = struct.Struct("<B")
EMCY = struct.Struct("<HB5s")


class Obj(IntEnum):
    """Object dictionary indices used by the master (CiA 301 / CiA 402)."""

    DEVICE_TYPE = 0x1000
    ERROR_REGISTER = 0x1001
    SYNC_COB_ID = 0x1005
    COMM_CYCLE_PERIOD = 0x1006
    CONSUMER_HEARTBEAT = 0x1016
    PRODUCER_HEARTBEAT = 0x1017
    IDENTITY = 0x1018
    SYNC_OVERFLOW = 0x1019
    RPDO1_COMM = 0x1400
    RPDO1_MAP = 0x1600
    TPDO1_COMM = 0x1800
    TPDO2_COMM = 0x1801
    TPDO3_COMM = 0x1802
    TPDO1_MAP = 0x1A00
    TPDO2_MAP = 0x1A01
    TPDO3_MAP = 0x1A02
    DRUM_ENCODER = 0x2000
    LOAD_CELL_MN = 0x2001
    MOTOR_TEMPERATURE = 0x2002
    ERROR_CODE = 0x603F
    CONTROLWORD = 0x6040
    STATUSWORD = 0x6041
    MODES_OF_OPERATION = 0x6060
    MODES_DISPLAY = 0x6061
    POSITION_ACTUAL = 0x6064
    VELOCITY_ACTUAL = 0x606C
    TORQUE_ACTUAL = 0x6077
    TARGET_POSITION = 0x607A
    TORQUE_OFFSET = 0x60B2
    INTERPOLATION_PERIOD = 0x60C2


#: CiA 402 device type: profile 402 (servo drive), low word.
DEVICE_TYPE_402 = 0x0192
MODE_CSP = 8


def mapping_entry(index: int, subindex: int, bits: int) -> int:
    """PDO mapping entry (CiA 301 §7.5.2.36): index << 16 | subindex << 8 | length in bits."""
    return (index << 16) | (subindex << 8) | bits


#: Default mappings: PDO → list of (object index, subindex, bits).
RPDO1_WINCH_MAP = [
    (Obj.CONTROLWORD, 0, 16),
    (Obj.TARGET_POSITION, 0, 32),
    (Obj.TORQUE_OFFSET, 0, 16),
]
RPDO1_LEVEL_WIND_MAP = [(Obj.CONTROLWORD, 0, 16), (Obj.TARGET_POSITION, 0, 32)]
TPDO1_MAP = [(Obj.STATUSWORD, 0, 16), (Obj.POSITION_ACTUAL, 0, 32), (Obj.TORQUE_ACTUAL, 0, 16)]
TPDO2_MAP = [(Obj.DRUM_ENCODER, 0, 32), (Obj.LOAD_CELL_MN, 0, 32)]
TPDO3_MAP = [(Obj.VELOCITY_ACTUAL, 0, 32), (Obj.MODES_DISPLAY, 0, 8), (Obj.ERROR_CODE, 0, 16)]


class Command(IntEnum):
    """Controlword commands of the CiA 402 power state machine (CiA 402-2 §8.4.1)."""

    SHUTDOWN = 0x0006
    SWITCH_ON = 0x0007
    ENABLE_OPERATION = 0x000F
    DISABLE_VOLTAGE = 0x0000
    QUICK_STOP = 0x0002
    DISABLE_OPERATION = 0x0007
    FAULT_RESET = 0x0080


class PowerState(IntEnum):
    """Statusword-decoded states (CiA 402-2 §8.4.1, table 30)."""

    NOT_READY_TO_SWITCH_ON = 0
    SWITCH_ON_DISABLED = 1
    READY_TO_SWITCH_ON = 2
    SWITCHED_ON = 3
    OPERATION_ENABLED = 4
    QUICK_STOP_ACTIVE = 5
    FAULT_REACTION_ACTIVE = 6
    FAULT = 7
    UNKNOWN = 8
    """A statusword that matches no state of the standard (a drive bug or a bad frame)."""


_STATE_MASKS = (
    (0x4F, 0x00, PowerState.NOT_READY_TO_SWITCH_ON),
    (0x4F, 0x40, PowerState.SWITCH_ON_DISABLED),
    (0x6F, 0x21, PowerState.READY_TO_SWITCH_ON),
    (0x6F, 0x23, PowerState.SWITCHED_ON),
    (0x6F, 0x27, PowerState.OPERATION_ENABLED),
    (0x6F, 0x07, PowerState.QUICK_STOP_ACTIVE),
    (0x4F, 0x0F, PowerState.FAULT_REACTION_ACTIVE),
    (0x4F, 0x08, PowerState.FAULT),
)

#: Statusword bits for each state (the value a slave reports; bit 5 "quick stop" high
#: outside quick stop). Used by the emulator and by tests.
STATUSWORD_OF = {
    PowerState.NOT_READY_TO_SWITCH_ON: 0x0000,
    PowerState.SWITCH_ON_DISABLED: 0x0040,
    PowerState.READY_TO_SWITCH_ON: 0x0021,
    PowerState.SWITCHED_ON: 0x0023,
    PowerState.OPERATION_ENABLED: 0x0027,
    PowerState.QUICK_STOP_ACTIVE: 0x0007,
    PowerState.FAULT_REACTION_ACTIVE: 0x000F,
    PowerState.FAULT: 0x0008,
}


def power_state(statusword: int) -> PowerState:
    """Decode the power state from a statusword (bits 0–3, 5, 6); UNKNOWN if none fits."""
    for mask, value, state in _STATE_MASKS:
        if statusword & mask == value:
            return state
    return PowerState.UNKNOWN


class NmtCommand(IntEnum):
    START = 0x01
    STOP = 0x02
    PRE_OPERATIONAL = 0x80
    RESET_NODE = 0x81
    RESET_COMMUNICATION = 0x82


#: Heartbeat state byte → name (CiA 301 §7.2.8.3.2.1).
HEARTBEAT_STATES = {0x00: "BOOTUP", 0x04: "STOPPED", 0x05: "OPERATIONAL", 0x7F: "PRE-OPERATIONAL"}


#: EMCY error code classes (CiA 301 table 21 and CiA 402 additions), by the high byte(s).
EMCY_TEXT = {
    0x0000: "error reset or no error",
    0x1000: "generic error",
    0x2000: "current",
    0x2310: "continuous over-current",
    0x3000: "voltage",
    0x3210: "DC-link over-voltage",
    0x3220: "DC-link under-voltage",
    0x4000: "temperature",
    0x4310: "drive temperature too high",
    0x5000: "device hardware",
    0x6000: "device software",
    0x7000: "additional modules",
    0x7305: "incremental sensor 1 fault",
    0x8000: "monitoring",
    0x8110: "CAN overrun (objects lost)",
    0x8120: "CAN in error passive mode",
    0x8130: "life guard or heartbeat error",
    0x8140: "recovered from bus off",
    0x8611: "following error",
    0x9000: "external error",
    0xFF00: "device specific",
}


@dataclass(frozen=True, slots=True)
class Emergency:
    node_id: int
    error_code: int
    error_register: int
    vendor: bytes

    @property
    def text(self) -> str:
        """Most specific description known for the error code."""
        code = self.error_code
        for key in (code, code & 0xFF00, code & 0xF000):
            if key in EMCY_TEXT:
                return EMCY_TEXT[key]
        return "unknown error code"

    def __str__(self) -> str:
        return (
            f"EMCY node {self.node_id}: 0x{self.error_code:04X} {self.text}, "
            f"register 0x{self.error_register:02X}, vendor {self.vendor.hex()}"
        )


def decode_emcy(node_id: int, data: bytes) -> Emergency:
    """EMCY payload: error code u16, error register u8, 5 vendor bytes."""
    code, register, vendor = EMCY.unpack(bytes(data).ljust(8, b"\0"))
    return Emergency(node_id, code, register, vendor)


@dataclass(frozen=True, slots=True)
class NodePlan:
    """One drive on a bus: its node id and whether it is a winch (with drum/load cell)."""

    node_id: int
    winch: bool


def cycle_frames(nodes: list[NodePlan], fd: bool, slow_every: int) -> list[FrameSpec]:
    """Frames of the worst cycle on one bus: SYNC, RPDOs, TPDOs, staggered slow status."""
    if not nodes:
        return []
    frames = [FrameSpec(SYNC_ID, SYNC_COUNTER.size, fd=fd, brs=fd)]
    for node in nodes:
        rpdo = RPDO1 if node.winch else RPDO1_LEVEL_WIND
        frames.append(FrameSpec(0x200 + node.node_id, rpdo.size, fd=fd, brs=fd))
        frames.append(FrameSpec(0x180 + node.node_id, TPDO1.size, fd=fd, brs=fd))
        if node.winch:
            frames.append(FrameSpec(0x280 + node.node_id, TPDO2.size, fd=fd, brs=fd))
    slow = -(-len(nodes) // slow_every)
    frames += [FrameSpec(0x380 + n.node_id, TPDO3.size, fd=fd, brs=fd) for n in nodes[:slow]]
    return frames
