"""CAN frames between processes on one machine over AF_UNIX ``SOCK_SEQPACKET``, in
SocketCAN's frame layout (python-can interface ``cdpr_unix``, bus URL ``unix:/PATH``).

A packet carries a batch — a cycle's frames on one bus — as SocketCAN records back to
back (``linux/can.h``): ``struct can_frame`` (16 bytes: ``can_id`` u32 with the
``CAN_EFF_FLAG``/``CAN_RTR_FLAG``/``CAN_ERR_FLAG`` bits, ``len``, pad, two reserved bytes,
8 data bytes) for a classical frame, ``struct canfd_frame`` (72 bytes: the same head with
``flags`` = ``CANFD_FDF`` | ``CANFD_BRS`` | ``CANFD_ESI``, then 64 data bytes) for an FD
frame, told apart by ``CANFD_FDF`` (the mark Linux ≥ 5.14 sets for that dual use). The
records carry no timestamp: a receiver stamps a frame when it reads it, as SocketCAN does.

Why this transport: ``SOCK_SEQPACKET`` keeps a packet whole and in order (no framing to
parse, no partial reads), loopback only by construction (a path in a 0700 directory, not a
port any local user can reach), one ``send`` and one ``recv`` per batch, and nothing to
mask. The server (:class:`SeqpacketServer`) runs in the emulator's event loop on its
in-process channel: no thread, no GIL hand-off between a server thread and the emulator
(python-can-remote's server has two threads per client, and a frame waits for the GIL
while the emulator computes). A python-can-remote websocket (:mod:`drivers.remote`) stays
the transport to a bus served on another machine's loopback through an SSH tunnel, or to
python-can-remote's own peers.

A packet that does not parse is dropped whole and counted (``malformed_packets``), never
raised into the reader: garbage on a link must not stop it.
"""

from __future__ import annotations

import asyncio
import collections
import logging
import os
import select
import socket
import struct
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import can

from drivers import frames
from drivers.busload import FD_LENGTHS
from drivers.frames import Frame
from drivers.inproc import InProcessBus

log = logging.getLogger(__name__)

CAN_EFF_FLAG, CAN_RTR_FLAG, CAN_ERR_FLAG = 0x80000000, 0x40000000, 0x20000000
CAN_EFF_MASK = 0x1FFFFFFF
CANFD_BRS, CANFD_ESI, CANFD_FDF = 0x01, 0x02, 0x04
CAN_MTU, CANFD_MTU = 16, 72
_HEAD = struct.Struct("<IBB2x")
"""can_id, len, flags (pad in a can_frame), __res0, __res1 (len8_dlc)."""
#: Bytes one packet holds at most: 227 FD or 1024 classical frames; a longer batch is split.
MAX_PACKET = 16384
#: Bytes one ``recv`` takes (a whole packet always fits).
RECV_BYTES = 65536
#: Packets one readable event reads at most, so one busy link cannot starve the loop.
READ_BURST = 64
#: The longest path an AF_UNIX address holds (``sun_path``, NUL included).
SUN_PATH_MAX = 108


class MalformedPacketError(ValueError):
    """A packet that is not whole SocketCAN records."""


def encode(batch: Sequence[Frame]) -> list[bytes]:
    """The packets of ``batch`` (plain frames, :mod:`drivers.frames`), in order."""
    packets, out = [], bytearray()
    pack = _HEAD.pack
    for arbitration_id, data, flags in batch:
        can_id = arbitration_id
        if flags & frames.EXTENDED:
            can_id |= CAN_EFF_FLAG
        if flags & frames.ERROR:
            can_id |= CAN_ERR_FLAG
        if flags & frames.FD:
            fd_flags = (
                CANFD_FDF
                | (CANFD_BRS if flags & frames.BRS else 0)
                | (CANFD_ESI if flags & frames.ESI else 0)
            )
            record = pack(can_id, len(data), fd_flags) + data.ljust(64, b"\0")
        else:
            if flags & frames.REMOTE:
                can_id |= CAN_RTR_FLAG
            record = pack(can_id, len(data), 0) + data.ljust(8, b"\0")
        if len(out) + len(record) > MAX_PACKET:
            packets.append(bytes(out))
            out.clear()
        out += record
    if out:
        packets.append(bytes(out))
    return packets


def decode(packet: bytes) -> list[Frame]:
    """The plain frames of one packet; :class:`MalformedPacketError` names the first record
    that is cut short or holds a length its kind cannot have."""
    out: list[Frame] = []
    pos, end = 0, len(packet)
    unpack = _HEAD.unpack_from
    while pos < end:
        if end - pos < CAN_MTU:
            raise MalformedPacketError(f"record at byte {pos}: {end - pos} bytes, a frame has 16")
        can_id, length, fd_flags = unpack(packet, pos)
        extended = bool(can_id & CAN_EFF_FLAG)
        flags = frames.EXTENDED if extended else 0
        if can_id & CAN_ERR_FLAG:
            flags |= frames.ERROR
        arbitration_id = can_id & (CAN_EFF_MASK if extended or flags & frames.ERROR else 0x7FF)
        if fd_flags & CANFD_FDF:
            if end - pos < CANFD_MTU:
                raise MalformedPacketError(
                    f"FD record at byte {pos}: {end - pos} bytes, an FD frame has 72"
                )
            if length not in FD_LENGTHS:
                raise MalformedPacketError(
                    f"FD record at byte {pos}: len {length} not in {FD_LENGTHS}"
                )
            flags |= frames.FD
            if fd_flags & CANFD_BRS:
                flags |= frames.BRS
            if fd_flags & CANFD_ESI:
                flags |= frames.ESI
            size = CANFD_MTU
        else:
            if length > 8:
                raise MalformedPacketError(f"record at byte {pos}: len {length} above 8")
            if can_id & CAN_RTR_FLAG:
                flags |= frames.REMOTE
            size = CAN_MTU
        data = bytes(length) if flags & frames.REMOTE else packet[pos + 8 : pos + 8 + length]
        out.append((arbitration_id, data, flags))
        pos += size
    return out


def socket_dir() -> Path:
    """Where served sockets go: ``$XDG_RUNTIME_DIR/cdpr-gateway`` (else the temporary
    directory's ``cdpr-gateway-UID``), made 0700 so only this user reaches them."""
    runtime = os.environ.get("XDG_RUNTIME_DIR")
    base = Path(runtime) / "cdpr-gateway" if runtime else None
    if base is None or not base.parent.is_dir():
        base = Path(tempfile.gettempdir()) / f"cdpr-gateway-{os.getuid()}"
    base.mkdir(mode=0o700, exist_ok=True)
    return base


def check_path(path: str) -> None:
    """ValueError unless ``path`` is an absolute socket path that fits ``sun_path``."""
    if not path.startswith("/"):
        raise ValueError(f"socket path {path!r} is not absolute")
    if len(os.fsencode(path)) >= SUN_PATH_MAX:
        raise ValueError(
            f"socket path {path!r}: {len(os.fsencode(path))} bytes, an AF_UNIX address holds "
            f"at most {SUN_PATH_MAX - 1}"
        )


class _Link:
    """One connected socket: batches out as packets, packets in as plain frames."""

    def __init__(self, sock: socket.socket, name: str) -> None:
        sock.setblocking(False)
        self.sock, self.name = sock, name
        self.malformed_packets = 0
        self.closed = False

    def send(self, batch: Sequence[Frame]) -> None:
        """Every packet of ``batch`` or :class:`can.CanOperationError` (the peer is gone,
        or its socket buffer is full: the peer does not read)."""
        if self.closed:
            raise can.CanOperationError(f"{self.name}: send on a closed link")
        try:
            for packet in encode(batch):
                self.sock.send(packet)
        except BlockingIOError:
            raise can.CanOperationError(
                f"{self.name}: the peer's receive buffer is full (it does not read)"
            ) from None
        except OSError as error:
            self.closed = True
            raise can.CanOperationError(f"{self.name}: {error.strerror or error}") from None

    def read(self) -> list[Frame] | None:
        """Every frame of the packets that are in (at most :data:`READ_BURST`); None when
        the peer has closed."""
        out: list[Frame] = []
        for _ in range(READ_BURST):
            try:
                packet = self.sock.recv(RECV_BYTES)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                packet = b""
            if not packet:
                self.closed = True
                return out or None
            try:
                out += decode(packet)
            except MalformedPacketError as error:
                self.malformed_packets += 1
                log.warning("%s: packet of %d bytes dropped: %s", self.name, len(packet), error)
        return out

    def close(self) -> None:
        self.closed = True
        self.sock.close()


class SeqpacketBus(can.BusABC):
    """The client end (python-can ``interface="cdpr_unix"``, ``channel`` the socket path).

    It is a :class:`drivers.bus.FrameBus`: with a callback it is read in the event loop
    (``add_reader``) and hands plain frames over without a ``can.Message``; without one,
    :meth:`recv` reads like any python-can bus."""

    def __init__(self, channel: Any, fd: bool = True, **kwargs: Any) -> None:
        path = str(channel)
        check_path(path)
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        try:
            sock.connect(path)
        except OSError as error:
            sock.close()
            raise can.CanInitializationError(f"unix:{path}: {error.strerror or error}") from None
        self.channel_info = f"unix:{path}"
        self._link = _Link(sock, self.channel_info)
        self._classic = not fd
        self._can_protocol = can.CanProtocol.CAN_FD if fd else can.CanProtocol.CAN_20
        self._pending: collections.deque[Frame] = collections.deque()
        self._reader: asyncio.AbstractEventLoop | None = None
        super().__init__(channel=path, **kwargs)

    @property
    def malformed_packets(self) -> int:
        return self._link.malformed_packets

    def fileno(self) -> int:
        return self._link.sock.fileno()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.send_frames([frames.frame_of(msg)])

    def send_batch(self, msgs: Sequence[can.Message]) -> None:
        """Send ``msgs`` in order, in one packet (a cycle's frames on this bus)."""
        self.send_frames([frames.frame_of(m) for m in msgs])

    def send_frames(self, batch: Sequence[Frame]) -> None:
        if self._classic:
            frames.refuse_fd(batch, self.channel_info)
        self._link.send(batch)

    def set_callback(
        self,
        callback: Callable[..., None] | None,
        loop: asyncio.AbstractEventLoop | None = None,
        raw: bool = False,
    ) -> None:
        """Read in ``loop`` and hand each frame to ``callback`` (``raw``: as
        ``callback(arbitration_id, data, flags, timestamp)``, else as a ``can.Message``),
        or (None) stop and let :meth:`recv` read."""
        if self._reader is not None:
            self._reader.remove_reader(self.fileno())
            self._reader = None
        if callback is None or loop is None:
            return
        clock = loop.time

        def pump() -> None:
            got = self._link.read()
            if got is None:
                loop.remove_reader(self.fileno())
                self._reader = None
                log.warning("%s: the server closed the link", self.channel_info)
                return
            for arbitration_id, data, flags in got:
                now = clock()
                if raw:
                    callback(arbitration_id, data, flags, now)
                else:
                    callback(frames.message(arbitration_id, data, flags, now, self.channel_info))

        loop.add_reader(self.fileno(), pump)
        self._reader = loop

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self._pending:
            got = self._link.read()
            if got is None:
                raise can.CanOperationError(f"{self.channel_info}: the server closed the link")
            self._pending.extend(got)
            if self._pending:
                break
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                return None, False
            select.select([self._link.sock], [], [], left)
        frame = self._pending.popleft()
        return frames.message(*frame, time.monotonic(), self.channel_info), False

    def shutdown(self) -> None:
        if self._is_shutdown:
            return
        self.set_callback(None)
        self._link.close()
        super().shutdown()


class _Client:
    """One connected client of a :class:`SeqpacketServer`: its own endpoint on the
    channel, so that the frames of all clients and of the server's process meet as on one
    wire."""

    def __init__(
        self, server: SeqpacketServer, sock: socket.socket, loop: asyncio.AbstractEventLoop
    ) -> None:
        self.server, self.loop = server, loop
        self.link = _Link(sock, f"{server.url} client")
        self.endpoint = InProcessBus(server.channel, fd=True)
        self.outbox: list[Frame] = []
        self.dropped_frames = 0
        self.endpoint.set_callback(self._collect, loop, raw=True)
        loop.add_reader(sock.fileno(), self._pump)

    def _collect(self, arbitration_id: int, data: bytes, flags: int, timestamp: float) -> None:
        """A frame for the client: sent with the others delivered in this loop pass (the
        first one schedules the flush behind them)."""
        if not self.outbox:
            self.loop.call_soon(self._flush)
        self.outbox.append((arbitration_id, data, flags))

    def _flush(self) -> None:
        batch, self.outbox = self.outbox, []
        if self.link.closed or not batch:
            return
        try:
            self.link.send(batch)
        except can.CanOperationError as error:
            self.dropped_frames += len(batch)
            log.warning("%s: %d frames dropped: %s", self.link.name, len(batch), error)
            if self.link.closed:
                self.close()

    def _pump(self) -> None:
        got = self.link.read()
        if got:
            self.endpoint.send_frames(got)
        if got is None or self.link.closed:
            self.close()

    def close(self) -> None:
        if self in self.server.clients:
            self.server.clients.remove(self)
        self.loop.remove_reader(self.link.sock.fileno())
        self.endpoint.shutdown()
        self.link.close()


class SeqpacketServer:
    """Serves the in-process channel ``inproc:CHANNEL`` at the socket ``path``, in ``loop``
    (its thread only): every client gets an endpoint on the channel."""

    def __init__(self, url: str, path: str, loop: asyncio.AbstractEventLoop) -> None:
        scheme, _, channel = url.partition(":")
        if scheme != "inproc" or not channel:
            raise ValueError(f"cannot serve {url!r} over unix: only inproc:NAME is")
        check_path(path)
        self.channel, self.path, self.loop = channel, path, loop
        self.clients: list[_Client] = []
        if os.path.exists(path):
            os.unlink(path)  # a socket left by a process that died: nothing listens on it
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        try:
            self._sock.bind(path)
        except OSError as error:
            self._sock.close()
            raise OSError(f"cannot serve {url} at {path}: {error.strerror}") from None
        self._sock.listen(8)
        self._sock.setblocking(False)
        loop.add_reader(self._sock.fileno(), self._accept)

    @property
    def url(self) -> str:
        """The bus URL other processes open: ``unix:PATH``."""
        return f"unix:{self.path}"

    def _accept(self) -> None:
        try:
            sock, _ = self._sock.accept()
        except (BlockingIOError, InterruptedError):
            return
        self.clients.append(_Client(self, sock, self.loop))

    def close(self) -> None:
        for client in list(self.clients):
            client.close()
        self.loop.remove_reader(self._sock.fileno())
        self._sock.close()
        if os.path.exists(self.path):
            os.unlink(self.path)

    def __enter__(self) -> SeqpacketServer:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()
