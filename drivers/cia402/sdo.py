"""Expedited SDO client on a :class:`~drivers.bus.BusPort`, in the event loop (CiA 301 §7.2.4).

Every object the master configures is at most 4 bytes, so the expedited transfer is all it
needs: request 0x600+n, response 0x580+n, one frame each way. Running it in the loop (no
worker thread) keeps start-up deterministic under a simulated clock.
"""

from __future__ import annotations

import asyncio
import struct

import can
from canopen.sdo.exceptions import SdoAbortedError

from drivers.bus import BusPort

_HEADER = struct.Struct("<BHB")
_UPLOAD_REQUEST = 0x40
_DOWNLOAD_EXPEDITED = 0x23  # ccs 1, expedited, size indicated; n in bits 2–3
_ABORT = 0x80


class SdoError(RuntimeError):
    """An SDO transfer that failed; ``abort_code`` is set when the server aborted it."""

    def __init__(self, message: str, abort_code: int | None = None) -> None:
        super().__init__(message)
        self.abort_code = abort_code


def abort_text(code: int) -> str:
    return SdoAbortedError.CODES.get(code, "unknown abort code")


class SdoClient:
    """One outstanding transfer at a time per node, as CANopen requires."""

    def __init__(self, port: BusPort, node_id: int) -> None:
        self.port, self.node_id = port, node_id
        self._pending: asyncio.Future[bytes] | None = None
        port.subscribe(0x580 + node_id, self._on_response)

    def _on_response(self, data: bytes) -> None:
        if self._pending is not None and not self._pending.done():
            self._pending.set_result(bytes(data))

    async def _transfer(self, request: bytes, index: int, sub: int, timeout: float) -> bytes:
        loop = asyncio.get_running_loop()
        self._pending = loop.create_future()
        self.port.send(
            can.Message(arbitration_id=0x600 + self.node_id, data=request, is_extended_id=False)
        )
        try:
            reply = await asyncio.wait_for(self._pending, timeout)
        except TimeoutError:
            raise SdoError(f"no answer within {timeout:g} s") from None
        finally:
            self._pending = None
        command, r_index, r_sub = _HEADER.unpack_from(reply)
        if (r_index, r_sub) != (index, sub):
            raise SdoError(f"answer for 0x{r_index:04X}:{r_sub:02X} instead")
        if command == _ABORT:
            code = struct.unpack_from("<I", reply, 4)[0]
            raise SdoError(f"aborted with 0x{code:08X} ({abort_text(code)})", code)
        return reply

    async def upload(self, index: int, sub: int, timeout: float = 0.3) -> bytes:
        """Read an object of ≤ 4 bytes."""
        request = _HEADER.pack(_UPLOAD_REQUEST, index, sub) + bytes(4)
        reply = await self._transfer(request, index, sub, timeout)
        command = reply[0]
        if command & 0xE0 != 0x40 or not command & 0x02:
            raise SdoError(f"not an expedited upload response (0x{command:02X})")
        size = 4 - ((command >> 2) & 0x3) if command & 0x01 else 4
        return reply[4 : 4 + size]

    async def download(self, index: int, sub: int, data: bytes, timeout: float = 0.3) -> None:
        """Write an object of 1–4 bytes."""
        if not 1 <= len(data) <= 4:
            raise ValueError(f"expedited SDO carries 1–4 bytes, got {len(data)}")
        command = _DOWNLOAD_EXPEDITED | ((4 - len(data)) << 2)
        request = _HEADER.pack(command, index, sub) + data.ljust(4, b"\0")
        reply = await self._transfer(request, index, sub, timeout)
        if reply[0] != 0x60:
            raise SdoError(f"not a download response (0x{reply[0]:02X})")
