"""Bus URLs → python-can buses, and one asyncio reader per bus with its counters.

URLs (DESIGN §5): ``virtual:NAME`` (python-can virtual bus, in-process), ``inproc:NAME``
(this project's lean in-process bus, :mod:`drivers.inproc`), ``socketcan:IFACE``
(Linux SocketCAN, classical or FD), ``unix:/PATH`` (an AF_UNIX
seqpacket socket in SocketCAN's frame layout, to a bus served by another process on this
machine: :mod:`drivers.seqpacket`), ``remote:ws://127.0.0.1:PORT/`` (python-can-remote, the
same over a websocket). A bus that cannot be opened raises
:class:`BusOpenError` saying which URL, why, and what to do.
"""

from __future__ import annotations

import asyncio
import ipaddress
import logging
import socket
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable
from urllib.parse import urlparse

import can

from drivers import frames
from drivers.seqpacket import check_path

log = logging.getLogger(__name__)

SCHEMES = ("virtual", "inproc", "socketcan", "unix", "remote")
USAGE = (
    "expected virtual:NAME, inproc:NAME, socketcan:IFACE, unix:/PATH or remote:ws://127.0.0.1:PORT/"
)


class BusOpenError(RuntimeError):
    """A bus URL that is malformed or whose bus cannot be opened."""


@dataclass(frozen=True, slots=True)
class BusUrl:
    scheme: str
    channel: str

    @classmethod
    def parse(cls, url: str) -> BusUrl:
        scheme, sep, channel = url.partition(":")
        if not sep or scheme not in SCHEMES or not channel:
            raise BusOpenError(f"bus URL {url!r}: {USAGE}")
        if scheme == "remote":
            parsed = urlparse(channel)
            if parsed.scheme not in ("ws", "wss") or parsed.hostname is None or parsed.port is None:
                raise BusOpenError(f"bus URL {url!r}: remote needs ws://HOST:PORT/")
            if not _is_loopback(parsed.hostname):
                raise BusOpenError(
                    f"bus URL {url!r}: remote buses are served on loopback only "
                    "(127.0.0.1 or localhost); use a zenoh router to join machines"
                )
        if scheme == "unix":
            try:
                check_path(channel)
            except ValueError as error:
                raise BusOpenError(f"bus URL {url!r}: {error}") from None
        if scheme in ("virtual", "inproc") and any(c.isspace() for c in channel):
            raise BusOpenError(f"bus URL {url!r}: an in-process bus name has no spaces")
        return cls(scheme, channel)

    def __str__(self) -> str:
        return f"{self.scheme}:{self.channel}"


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def kernel_has_can() -> bool:
    """True if this kernel offers AF_CAN raw sockets (SocketCAN)."""
    try:
        sock = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except (AttributeError, OSError):
        return False
    sock.close()
    return True


def open_bus(url: str, *, fd: bool = False) -> can.BusABC:
    """Open the bus of ``url``; ``fd`` asks for CAN FD frames (virtual and socketcan)."""
    parsed = BusUrl.parse(url)
    if parsed.scheme == "virtual":
        protocol = can.CanProtocol.CAN_FD if fd else can.CanProtocol.CAN_20
        return can.Bus(
            interface="virtual", channel=parsed.channel, preserve_timestamps=True, protocol=protocol
        )
    if parsed.scheme == "inproc":
        return can.Bus(interface="cdpr_inproc", channel=parsed.channel, fd=fd)
    if parsed.scheme == "socketcan":
        return _open_socketcan(url, parsed.channel, fd)
    if parsed.scheme == "unix":
        try:
            return can.Bus(interface="cdpr_unix", channel=parsed.channel, fd=fd)
        except can.CanError as error:
            raise BusOpenError(
                f"bus URL {url!r}: cannot connect ({error}). Is the bus served? Start "
                "`cdpr-gateway sim --serve` and use the URL it prints"
            ) from None
    try:
        bus = can.Bus(interface="cdpr_remote", channel=parsed.channel)
    except (OSError, can.CanError) as error:
        raise BusOpenError(
            f"bus URL {url!r}: cannot connect ({error}). Is the bus served? Start "
            "`cdpr-gateway can serve NAME` and use the URL it prints"
        ) from None
    return bus


def _open_socketcan(url: str, iface: str, fd: bool) -> can.BusABC:
    if not kernel_has_can():
        raise BusOpenError(
            f"bus URL {url!r}: this kernel has no SocketCAN (AF_CAN sockets are not "
            "available). Use virtual:NAME in-process or remote:ws://127.0.0.1:PORT/ across "
            "processes"
        )
    try:
        return can.Bus(interface="socketcan", channel=iface, fd=fd)
    except (OSError, can.CanError) as error:
        mtu = " mtu 72" if fd else ""
        raise BusOpenError(
            f"bus URL {url!r}: cannot open {iface} ({error}). Create it with `ip link add dev "
            f"{iface} type vcan && ip link set {iface}{mtu} up` (virtual) or bring the "
            f"adapter up with `ip link set {iface} type can bitrate 1000000 up`"
        ) from None


@dataclass(slots=True)
class BusCounters:
    """Everything that went wrong or through on one bus since it was opened."""

    rx_frames: int = 0
    tx_frames: int = 0
    error_frames: int = 0
    send_failures: int = 0
    bus_off: int = 0
    reader_errors: int = 0
    unexpected_frames: int = 0


@dataclass(frozen=True, slots=True)
class BusEvent:
    """A bus-level event: ``kind`` in {error_frame, bus_off, send_failure, reader_error}."""

    bus: str
    kind: str
    detail: str
    time_s: float


FrameHandler = Callable[[bytes | bytearray], None]
"""Takes the data of a frame of its arbitration id."""


@runtime_checkable
class FrameBus(Protocol):
    """A bus that also sends and delivers plain frames (:mod:`drivers.frames`) without
    building a ``can.Message`` (the in-process bus): the hot path skips the conversion."""

    def set_callback(
        self,
        callback: Callable[..., None] | None,
        loop: asyncio.AbstractEventLoop | None = None,
        raw: bool = False,
    ) -> None: ...

    def send_frames(self, batch: Sequence[frames.Frame]) -> None: ...


#: After an event is logged, repeats of its kind on that bus are only counted for this long
#: (a lost link fails every send of every tick: one line a second says it, not 2000).
LOG_QUIET_S = 1.0
#: Frames one readable event of a bus hands to the handlers at most.
READ_BURST = 64


def _fileno(bus: can.BusABC) -> int | None:
    """The bus's file descriptor to wait on in the loop, or None (python-can says -1 or
    raises when it has none)."""
    try:
        fileno = bus.fileno()
    except (NotImplementedError, AttributeError, OSError):
        return None
    return fileno if isinstance(fileno, int) and fileno >= 0 else None


def send_in_order(
    bus: can.BusABC, msgs: Sequence[can.Message]
) -> tuple[int, can.CanError | OSError | ValueError | None]:
    """Send a cycle's frames in order without blocking: in one call where the bus takes a
    batch (the in-process bus: all or none), else frame by frame up to the first failure.
    Returns how many went and the failure, if any."""
    batch = getattr(bus, "send_batch", None)
    sent = 0
    try:
        if batch is not None:
            batch(msgs)
            return len(msgs), None
        for msg in msgs:
            bus.send(msg, timeout=0.0)
            sent += 1
    except (can.CanError, OSError, ValueError) as error:
        return sent, error
    return sent, None


#: python-can error-frame class bit in the error-frame id (Linux can/error.h CAN_ERR_BUSOFF).
_CAN_ERR_BUSOFF = 0x40


@dataclass
class BusPort:
    """One open bus: sends, dispatches received frames by id in the event loop, counts.

    Handlers are looked up in a 2048-entry table by 11-bit arbitration id (a dict for
    29-bit ids); frames nobody subscribed to are counted. Events go to a bounded queue; when
    it is full the new event is dropped and counted in ``dropped_events``, the reader never
    blocks.
    """

    name: str
    url: str
    bus: can.BusABC
    fd: bool = False
    counters: BusCounters = field(default_factory=BusCounters)
    events: asyncio.Queue[BusEvent] = field(default_factory=lambda: asyncio.Queue(256))
    dropped_events: int = 0
    _handlers: list[FrameHandler | None] = field(default_factory=lambda: [None] * 2048)
    _ext_handlers: dict[int, FrameHandler] = field(default_factory=dict)
    _notifier: can.Notifier | None = None
    _reader: tuple[asyncio.AbstractEventLoop, int] | None = None
    _logged: dict[str, tuple[float, int]] = field(default_factory=dict)
    """Per event kind: until when its repeats are only counted, and how many were."""
    _plain: bool = False
    """The bus is a :class:`FrameBus` (decided once: a protocol check costs µs)."""

    def __post_init__(self) -> None:
        self._plain = isinstance(self.bus, FrameBus)

    def subscribe(self, arbitration_id: int, handler: FrameHandler, extended: bool = False) -> None:
        if extended:
            self._ext_handlers[arbitration_id] = handler
        else:
            self._handlers[arbitration_id] = handler

    def drain_events(self) -> list[BusEvent]:
        """Every event queued since the last call."""
        out = []
        while not self.events.empty():
            out.append(self.events.get_nowait())
        return out

    def unsubscribe(self, arbitration_id: int, extended: bool = False) -> None:
        if extended:
            self._ext_handlers.pop(arbitration_id, None)
        else:
            self._handlers[arbitration_id] = None

    def start(self, loop: asyncio.AbstractEventLoop) -> None:
        """Start the reader; handlers then run in ``loop``'s thread (call it from there).

        A bus with a file descriptor (SocketCAN, remote) is read in the loop itself, every
        frame that is in when it becomes readable (a tick's TPDOs in one wake-up); others
        get python-can's reader thread."""
        if self._plain:
            self.bus.set_callback(self.on_raw, loop, raw=True)  # type: ignore[attr-defined]
            return
        fileno = _fileno(self.bus)
        if fileno is None:
            self._notifier = can.Notifier(self.bus, [self], timeout=0.1, loop=loop)
            return
        loop.add_reader(fileno, self._read_available)
        self._reader = (loop, fileno)

    def _read_available(self) -> None:
        for _ in range(READ_BURST):  # bounded: one busy bus must not starve the loop
            try:
                msg = self.bus.recv(0.0)
            except (can.CanError, OSError, ValueError) as error:
                self._stop_reader()
                self.on_error(error)
                return
            if msg is None:
                return
            self(msg)
        # more may be in: a remote bus holds what one read decoded, which its descriptor
        # no longer signals, so come back after what else the loop has to do
        if self._reader is not None:
            self._reader[0].call_soon(self._read_available)

    def _stop_reader(self) -> None:
        if self._reader is not None:
            loop, fileno = self._reader
            loop.remove_reader(fileno)
            self._reader = None

    def __call__(self, msg: can.Message) -> None:
        """python-can listener entry point (runs in the event loop)."""
        counters = self.counters
        counters.rx_frames += 1
        if msg.is_error_frame:
            counters.error_frames += 1
            bus_off = bool(msg.arbitration_id & _CAN_ERR_BUSOFF)
            if bus_off:
                counters.bus_off += 1
            self._event(
                "bus_off" if bus_off else "error_frame",
                f"id=0x{msg.arbitration_id:X} data={bytes(msg.data).hex()}",
            )
            return
        handler = (
            self._ext_handlers.get(msg.arbitration_id)
            if msg.is_extended_id
            else self._handlers[msg.arbitration_id]
        )
        if handler is None:
            counters.unexpected_frames += 1
            return
        handler(msg.data)

    def on_raw(self, arbitration_id: int, data: bytes, flags: int, timestamp: float) -> None:
        """An in-process bus's plain frame (:mod:`drivers.frames`): a data frame with an
        11-bit id straight to its handler, anything else as a message through
        :meth:`__call__`."""
        if flags & frames.SPECIAL:
            self(frames.message(arbitration_id, data, flags, timestamp, self.name))
            return
        counters = self.counters
        counters.rx_frames += 1
        handler = self._handlers[arbitration_id]
        if handler is None:
            counters.unexpected_frames += 1
            return
        handler(data)

    def on_error(self, exc: Exception) -> None:
        """python-can reports a reader failure here (the reader thread then stops)."""
        self.counters.reader_errors += 1
        self._event("reader_error", repr(exc))

    def send(self, msg: can.Message) -> bool:
        """Send without blocking; a failure is counted and reported, never raised."""
        return self.send_batch((msg,)) == 1

    def send_batch(self, msgs: Sequence[can.Message]) -> int:
        """:func:`send_in_order`; returns how many went. A failure is counted and
        reported, never raised."""
        sent, error = send_in_order(self.bus, msgs)
        failed_id = msgs[sent].arbitration_id if error is not None else 0
        return self._count_sent(sent, error, failed_id)

    def send_frames(self, batch: list[frames.Frame]) -> int:
        """:meth:`send_batch` of plain frames: as they are to an in-process bus (all or
        none), else as messages."""
        if not self._plain:
            return self.send_batch(
                [frames.message(*frame, 0.0, self.name, rx=False) for frame in batch]
            )
        try:
            self.bus.send_frames(batch)  # type: ignore[attr-defined]
        except can.CanError as error:
            return self._count_sent(0, error, batch[0][0])
        return self._count_sent(len(batch), None, 0)

    def _count_sent(self, sent: int, error: Exception | None, failed_id: int) -> int:
        """Count ``sent`` frames and, if ``error``, the failure at ``failed_id``."""
        if error is not None:
            self.counters.send_failures += 1
            self._event("send_failure", f"id=0x{failed_id:X}: {error}")
        self.counters.tx_frames += sent
        return sent

    def _event(self, kind: str, detail: str) -> None:
        now = time.monotonic()
        event = BusEvent(self.name, kind, detail, now)
        quiet_until, repeats = self._logged.get(kind, (0.0, 0))
        if now >= quiet_until:
            more = f" ({repeats} more in the last {LOG_QUIET_S:g} s)" if repeats else ""
            log.warning("bus %s: %s %s%s", self.name, kind, detail, more)
            self._logged[kind] = (now + LOG_QUIET_S, 0)
        else:
            self._logged[kind] = (quiet_until, repeats + 1)
        try:
            self.events.put_nowait(event)
        except asyncio.QueueFull:
            self.dropped_events += 1

    def close(self) -> None:
        self._stop_reader()
        if self._notifier is not None:
            self._notifier.stop(timeout=1.0)
            self._notifier = None
        self.bus.shutdown()


def open_ports(buses: list[tuple[str, str, bool]]) -> dict[str, BusPort]:
    """Open every (name, url, fd) bus; on a failure close those already open and raise the
    :class:`BusOpenError` of the one that failed (with its bus name)."""
    ports: dict[str, BusPort] = {}
    try:
        for name, url, fd in buses:
            try:
                ports[name] = BusPort(name, url, open_bus(url, fd=fd), fd=fd)
            except BusOpenError as error:
                raise BusOpenError(f"bus {name}: {error}") from None
    except BusOpenError:
        for port in ports.values():
            port.close()
        raise
    return ports
