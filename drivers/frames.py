"""A CAN frame as plain values, and the one place that builds a ``can.Message`` from them.

In the hot path a frame travels as ``(arbitration_id, data, flags)``: ``data`` is immutable
``bytes`` (every receiver may keep it), ``flags`` the bits below, those of
python-can-remote's binary protocol. A remote frame carries no data; its requested length
travels as that many zero bytes. A ``can.Message`` is made only where one is needed (a
receive queue, a python-can listener, a socket), by :func:`message`, without the checks of
its constructor (the frame passed them, or was built to).
"""

from __future__ import annotations

from collections.abc import Sequence

import can

EXTENDED, REMOTE, ERROR, FD, BRS, ESI = 0x1, 0x2, 0x4, 0x8, 0x10, 0x20
#: Flags of a frame that a plain data-frame handler cannot take (it wants the message).
SPECIAL = EXTENDED | REMOTE | ERROR

Frame = tuple[int, bytes, int]
"""(arbitration_id, data, flags)."""


def flags_of(msg: can.Message) -> int:
    """The flag bits of ``msg``."""
    return (
        (EXTENDED if msg.is_extended_id else 0)
        | (REMOTE if msg.is_remote_frame else 0)
        | (ERROR if msg.is_error_frame else 0)
        | (FD if msg.is_fd else 0)
        | (BRS if msg.bitrate_switch else 0)
        | (ESI if msg.error_state_indicator else 0)
    )


def refuse_fd(batch: Sequence[Frame], where: str) -> None:
    """:class:`can.CanOperationError` if ``batch`` holds an FD frame (for a classical bus)."""
    if any(flags & FD for _, _, flags in batch):
        raise can.CanOperationError(f"{where}: CAN FD frame on a classical bus")


def frame_of(msg: can.Message) -> Frame:
    """``msg`` as a plain frame (its data copied into bytes)."""
    data = bytes(msg.dlc) if msg.is_remote_frame else bytes(msg.data)
    return msg.arbitration_id, data, flags_of(msg)


def message(
    arbitration_id: int,
    data: bytes | bytearray,
    flags: int,
    timestamp: float,
    channel: object,
    rx: bool = True,
) -> can.Message:
    """The ``can.Message`` of a plain frame (its own bytearray of ``data``), received or
    (``rx`` false) to be sent."""
    msg = can.Message.__new__(can.Message)
    msg.timestamp = timestamp
    msg.arbitration_id = arbitration_id
    msg.is_extended_id = bool(flags & EXTENDED)
    msg.is_error_frame = bool(flags & ERROR)
    msg.channel = channel
    if flags & REMOTE:
        msg.is_remote_frame, msg.dlc, msg.data = True, len(data), bytearray()
    else:
        msg.is_remote_frame, msg.dlc, msg.data = False, len(data), bytearray(data)
    msg.is_fd = bool(flags & FD)
    msg.is_rx = rx
    msg.bitrate_switch = bool(flags & BRS)
    msg.error_state_indicator = bool(flags & ESI)
    return msg
