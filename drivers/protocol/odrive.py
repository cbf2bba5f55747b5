"""ODrive CANSimple on the wire (ODrive firmware 0.6 "CAN Protocol", DBC 0.6.10).

Arbitration id = node_id << 5 | cmd_id (11-bit, classical CAN, 8-byte little-endian
payloads). Cyclic messages are sent by the axis at configured rates (heartbeat, encoder
estimates, torques); the rest are commands or Get_* requests answered by the axis.
"""

from __future__ import annotations

import struct
from enum import IntEnum

from drivers.busload import FrameSpec


class Cmd(IntEnum):
    HEARTBEAT = 0x001
    ESTOP = 0x002
    GET_ERROR = 0x003
    SET_AXIS_STATE = 0x007
    GET_ENCODER_ESTIMATES = 0x009
    SET_CONTROLLER_MODE = 0x00B
    SET_INPUT_POS = 0x00C
    SET_INPUT_VEL = 0x00D
    SET_INPUT_TORQUE = 0x00E
    SET_LIMITS = 0x00F
    GET_IQ = 0x014
    GET_TEMPERATURE = 0x015
    REBOOT = 0x016
    GET_BUS_VOLTAGE_CURRENT = 0x017
    CLEAR_ERRORS = 0x018
    SET_ABSOLUTE_POSITION = 0x019
    GET_TORQUES = 0x01C


class AxisState(IntEnum):
    UNDEFINED = 0
    IDLE = 1
    STARTUP_SEQUENCE = 2
    FULL_CALIBRATION_SEQUENCE = 3
    MOTOR_CALIBRATION = 4
    ENCODER_INDEX_SEARCH = 6
    ENCODER_OFFSET_CALIBRATION = 7
    CLOSED_LOOP_CONTROL = 8


class ControlMode(IntEnum):
    VOLTAGE = 0
    TORQUE = 1
    VELOCITY = 2
    POSITION = 3


class InputMode(IntEnum):
    INACTIVE = 0
    PASSTHROUGH = 1
    VEL_RAMP = 2
    POS_FILTER = 3
    TRAP_TRAJ = 5
    TORQUE_RAMP = 6


def can_id(node_id: int, cmd: Cmd) -> int:
    return (node_id << 5) | int(cmd)


def split_id(arbitration_id: int) -> tuple[int, int]:
    """(node_id, cmd_id) of a CANSimple arbitration id."""
    return arbitration_id >> 5, arbitration_id & 0x1F


HEARTBEAT = struct.Struct("<IBBBB")
"""axis error u32, axis state u8, procedure result u8, trajectory done u8 (bit 0), pad."""
SET_AXIS_STATE = struct.Struct("<I")
SET_CONTROLLER_MODE = struct.Struct("<II")
SET_INPUT_POS = struct.Struct("<fhh")
"""position (turns) f32, velocity feed-forward (0.001 rev/s) i16, torque ff (0.001 Nm) i16."""
SET_LIMITS = struct.Struct("<ff")
ENCODER_ESTIMATES = struct.Struct("<ff")
"""position (turns) f32, velocity (turns/s) f32."""
TORQUES = struct.Struct("<ff")
"""torque target (Nm) f32, torque estimate (Nm) f32."""
GET_IQ = struct.Struct("<ff")
GET_ERROR = struct.Struct("<II")
TEMPERATURE = struct.Struct("<ff")

VEL_FF_SCALE = 0.001
TORQUE_FF_SCALE = 0.001


def cycle_frames(node_ids: list[int], heartbeat_every: int) -> list[FrameSpec]:
    """Worst cycle on one bus: per axis Set_Input_Pos, encoder estimates and torques, and
    the heartbeats of the axes due in this cycle (staggered, one per ``heartbeat_every``)."""
    frames = []
    for node in node_ids:
        frames.append(FrameSpec(can_id(node, Cmd.SET_INPUT_POS), SET_INPUT_POS.size))
        frames.append(FrameSpec(can_id(node, Cmd.GET_ENCODER_ESTIMATES), 8))
        frames.append(FrameSpec(can_id(node, Cmd.GET_TORQUES), 8))
    due = -(-len(node_ids) // heartbeat_every)
    frames += [FrameSpec(can_id(n, Cmd.HEARTBEAT), 8) for n in node_ids[:due]]
    return frames
