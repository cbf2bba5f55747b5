"""python-can-remote's wire protocol with batched framing, both ends.

python-can-remote carries CAN frames over a websocket (RFC 6455) as binary messages of its
``can.binary+json.v1`` protocol: a type byte (1), ``>dIBB`` timestamp, arbitration id, DLC
and flags, then the data; everything else (bus request and response, errors, periodic
tasks) is JSON text. Its own client and server write one websocket frame per CAN frame
with a syscall each, mask byte by byte in Python and read a frame with three or four
``recv`` calls: one served bus carried 26 000–30 000 frames/s here (``bench can``), while a
500 Hz cycle of the IPAnema profile moves ~22 000 frames/s between two processes that also
have to compute.

Here the same bytes go in batches: :class:`WireCodec` encodes a cycle's frames into one
buffer (one ``sendall``) and decodes every complete frame in whatever arrived (one
``recv``). :class:`RemoteBus` is the client (python-can interface ``cdpr_remote``; it
connects with python-can-remote's own handshake and bus request), :class:`BatchedServer`
the server (python-can-remote's HTTP server and bus set-up, with batched transfer): 69 000
frames/s in batches of 12, 34 000 one by one. Either end still talks to the other project's
unchanged peer.
"""

from __future__ import annotations

import collections
import json
import random
import select
import socket
import struct
import time
from collections.abc import Sequence
from typing import Any

import can
import can_remote
from can_remote.protocol import BINARY_MESSAGE_TYPE, BINARY_MSG_STRUCT
from can_remote.server import ClientRequestHandler, RemoteServer, RemoteServerProtocol
from can_remote.websocket import WebSocket, get_accept_key

from drivers import frames
from drivers.bus import send_in_order

# websocket opcodes (RFC 6455 §5.2); the protocol's flag bits are drivers.frames'
_TEXT, _BINARY, _CLOSE, _PING, _PONG = 0x1, 0x2, 0x8, 0x9, 0xA
_HEADER = BINARY_MSG_STRUCT.size + 1
#: Bytes one ``recv`` takes at most (a few hundred frames).
RECV_BYTES = 1 << 16


class RemoteClosed(can.CanOperationError):
    """The peer closed the websocket (CLOSE frame or end of stream)."""


def _message(payload: bytes | bytearray) -> can.Message:
    """The CAN frame of a binary protocol message (type byte already checked)."""
    timestamp, arbitration_id, dlc, flags = BINARY_MSG_STRUCT.unpack_from(payload, 1)
    data = bytes(dlc) if flags & frames.REMOTE else payload[_HEADER:]
    return frames.message(arbitration_id, data, flags, timestamp, None)


class WireCodec:
    """Websocket frames of the protocol, one end's view: a client masks what it sends
    (RFC 6455 §5.3; one key per batch), a server does not; either end unmasks what it gets.

    :meth:`decode` yields CAN frames as :class:`can.Message`, text messages as ``str`` and
    control frames as ``(opcode, payload)``."""

    def __init__(self, masked: bool) -> None:
        self.masked = masked
        self._buffer = bytearray()
        self._pack = BINARY_MSG_STRUCT.pack

    def encode(self, msgs: Sequence[can.Message]) -> bytes:
        """One buffer with a binary websocket message per CAN frame."""
        out = bytearray()
        key = random.getrandbits(32).to_bytes(4, "big") if self.masked else b""
        for msg in msgs:
            flags = frames.flags_of(msg)
            payload = (
                bytes((BINARY_MESSAGE_TYPE,))
                + self._pack(msg.timestamp, msg.arbitration_id, msg.dlc, flags)
                + bytes(msg.data)
            )
            out += self.frame(_BINARY, payload, key)
        return bytes(out)

    def frame(self, opcode: int, payload: bytes, key: bytes = b"") -> bytes:
        """One final websocket frame; ``key`` (4 bytes) masks it (a client's frame)."""
        length = len(payload)
        mask_bit = 0x80 if key else 0
        if length <= 125:
            header = bytes((0x80 | opcode, mask_bit | length))
        elif length <= 0xFFFF:
            header = bytes((0x80 | opcode, mask_bit | 126)) + struct.pack(">H", length)
        else:
            header = bytes((0x80 | opcode, mask_bit | 127)) + struct.pack(">Q", length)
        if not key:
            return header + payload
        return header + key + _xor(payload, key)

    def feed(self, data: bytes) -> None:
        self._buffer += data

    def decode(self) -> list[can.Message | str | tuple[int, bytes]]:
        """Everything complete in what was fed; a partial frame waits for more bytes."""
        buf, out, pos = self._buffer, [], 0
        end = len(buf)
        while end - pos >= 2:
            b0, b1 = buf[pos], buf[pos + 1]
            length, at = b1 & 0x7F, pos + 2
            if length == 126:
                if end - at < 2:
                    break
                (length,) = struct.unpack_from(">H", buf, at)
                at += 2
            elif length == 127:
                if end - at < 8:
                    break
                (length,) = struct.unpack_from(">Q", buf, at)
                at += 8
            key = b""
            if b1 & 0x80:
                if end - at < 4:
                    break
                key, at = bytes(buf[at : at + 4]), at + 4
            if end - at < length:
                break
            payload = bytes(buf[at : at + length])
            pos = at + length
            if key:
                payload = _xor(payload, key)
            opcode = b0 & 0x0F
            if opcode == _BINARY:
                if payload[:1] == bytes((BINARY_MESSAGE_TYPE,)) and length >= _HEADER:
                    out.append(_message(payload))
            elif opcode == _TEXT:
                out.append(payload.decode("utf-8", "replace"))
            else:
                out.append((opcode, payload))
        del buf[:pos]
        return out


def _xor(payload: bytes, key: bytes) -> bytes:
    """RFC 6455 masking: payload XOR the 4-byte key repeated (its own inverse)."""
    n = len(payload)
    if not n:
        return b""
    pad = (key * (n // 4 + 1))[:n]
    return (int.from_bytes(payload, "big") ^ int.from_bytes(pad, "big")).to_bytes(n, "big")


class _Endpoint:
    """One end of an open protocol connection on ``sock``: batched sends, buffered
    receives, control frames answered."""

    def __init__(self, ws: WebSocket, masked: bool) -> None:
        self.ws, self.sock = ws, ws.socket
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.codec = WireCodec(masked)
        self.frames: collections.deque[can.Message] = collections.deque()
        self.texts: collections.deque[str] = collections.deque()

    def send(self, msgs: Sequence[can.Message]) -> None:
        data = self.codec.encode(msgs)
        with self.ws._send_lock:
            if self.ws.closed:
                raise RemoteClosed("remote bus: the connection is closed")
            self.sock.sendall(data)

    def fill(self, timeout: float | None) -> bool:
        """Wait up to ``timeout`` for bytes and decode them; False when none came. A
        poll (timeout 0, the event loop's reader) costs one syscall."""
        if timeout == 0:
            try:
                data = self.sock.recv(RECV_BYTES, socket.MSG_DONTWAIT)
            except (BlockingIOError, InterruptedError):
                return False
        elif not select.select([self.sock], [], [], timeout)[0]:
            return False
        else:
            data = self.sock.recv(RECV_BYTES)
        if not data:
            raise RemoteClosed("remote bus: the peer closed the connection")
        self.codec.feed(data)
        for item in self.codec.decode():
            if isinstance(item, can.Message):
                self.frames.append(item)
            elif isinstance(item, str):
                self.texts.append(item)
            else:
                self._control(*item)
        return True

    def _control(self, opcode: int, payload: bytes) -> None:
        if opcode == _PING:
            key = random.getrandbits(32).to_bytes(4, "big") if self.codec.masked else b""
            with self.ws._send_lock:
                self.sock.sendall(self.codec.frame(_PONG, payload, key))
        elif opcode == _CLOSE:
            self.ws.close()
            raise RemoteClosed("remote bus: the peer closed the connection")


class RemoteBus(can_remote.RemoteBus):
    """A python-can-remote client (``interface="cdpr_remote"``) that sends a batch in one
    write and reads every frame that is in with one ``recv``."""

    def __init__(self, channel: str, **config: Any) -> None:
        super().__init__(channel, **config)
        self._end = _Endpoint(self.remote_protocol._ws, masked=True)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._end.send((msg,))

    def send_batch(self, msgs: Sequence[can.Message]) -> None:
        """Send ``msgs`` in order in one write (a cycle's frames on this bus)."""
        self._end.send(msgs)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next frame, waiting up to ``timeout`` (None: for ever; 0: one poll) — also
        through reads that brought only part of a frame, or only events."""
        end = self._end
        deadline = None if timeout is None else time.monotonic() + timeout
        while not end.frames:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            came = end.fill(left)
            while end.texts:
                self._event(end.texts.popleft())
            if not came or left == 0.0:
                break
        return end.frames.popleft() if end.frames else None

    def shutdown(self) -> None:
        """Close the websocket (CLOSE frame, as python-can-remote's client does) and wait
        up to a second for the server's CLOSE, reading through this end's buffer."""
        if self._is_shutdown:
            return
        end = self._end
        try:
            self.remote_protocol._ws.close()
            until = time.monotonic() + 1.0
            while time.monotonic() < until:
                end.fill(max(0.0, until - time.monotonic()))
        except (OSError, RemoteClosed):
            pass
        self.socket.close()
        can.BusABC.shutdown(self)

    def _event(self, text: str) -> None:
        try:
            event = json.loads(text)
        except ValueError:
            return
        if isinstance(event, dict) and event.get("type") == "error":
            raise can_remote.protocol.RemoteError(event.get("payload"))


class _BatchedProtocol(RemoteServerProtocol):
    """python-can-remote's server side of one client (bus request, bus set-up), with its
    two transfer loops batched."""

    def __init__(self, config: dict, websocket: WebSocket) -> None:
        super().__init__(config, websocket)
        self._end = _Endpoint(websocket, masked=False)

    def _send_to_client(self) -> None:
        """Every frame the bus has when the first one comes, in one write."""
        while self.running:
            msg = self.bus.recv(0.5)
            if msg is None:
                continue
            batch = [msg]
            while len(batch) < 256 and (more := self.bus.recv(0)) is not None:
                batch.append(more)
            try:
                self._end.send(batch)
            except (OSError, RemoteClosed):
                break
        self.bus.shutdown()

    def _receive_from_client(self) -> None:
        """Every frame in one read onto the bus in one call (in order)."""
        end = self._end
        while self.running:
            try:
                if not end.fill(0.5):
                    continue
            except (OSError, RemoteClosed):
                break
            if end.frames:
                batch = list(end.frames)
                end.frames.clear()
                _, error = send_in_order(self.bus, batch)
                if error is not None:
                    self.send_error(error)
            while end.texts:
                self._text(end.texts.popleft())

    def _text(self, text: str) -> None:
        """A JSON event: periodic tasks as python-can-remote's server runs them."""
        try:
            event = json.loads(text)
        except ValueError:
            return
        if not isinstance(event, dict):
            return
        if event.get("type") == "periodic_start":
            payload = event["payload"]
            msg = can.Message(**payload["msg"])
            task = self._send_tasks.get(msg.arbitration_id)
            if task is not None:
                task.modify_data(msg)
            else:
                self._send_tasks[msg.arbitration_id] = self.bus.send_periodic(
                    msg, payload["period"], payload.get("duration")
                )
        elif event.get("type") == "periodic_stop":
            task = self._send_tasks.pop(event.get("payload"), None)
            if task is not None:
                task.stop()


class _BatchedHandler(ClientRequestHandler):
    def start_websocket(self) -> None:
        """The RFC 6455 upgrade (as python-can-remote answers it), then one client."""
        offered = [p.strip() for p in self.headers.get("Sec-WebSocket-Protocol", "").split(",")]
        if "can.binary+json.v1" not in offered:
            self.send_error(400, "only the can.binary+json.v1 protocol is served")
            return
        self.send_response(101)
        self.send_header("Upgrade", "WebSocket")
        self.send_header("Connection", "Upgrade")
        self.send_header("Sec-WebSocket-Accept", get_accept_key(self.headers["Sec-WebSocket-Key"]))
        self.send_header("Sec-WebSocket-Protocol", "can.binary+json.v1")
        self.end_headers()
        protocol = _BatchedProtocol(
            self.server.config, WebSocket(None, "can.binary+json.v1", sock=self.request)
        )
        self.server.clients.append(protocol)
        try:
            protocol.run()
        finally:
            self.server.clients.remove(protocol)


class BatchedServer(RemoteServer):
    """python-can-remote's server with :class:`_BatchedProtocol` per client."""

    def __init__(self, host: str, port: int, **config: Any) -> None:
        super().__init__(host=host, port=port, **config)
        self.RequestHandlerClass = _BatchedHandler
