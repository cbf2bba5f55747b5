"""A lean in-process CAN bus, registered as the python-can interface ``cdpr_inproc``.

Every endpoint opened on one channel sees the frames the others send, as on one wire. An
endpoint either hands frames to a callback scheduled in an asyncio loop (``loop.call_soon``,
FIFO, no threads: deterministic), or queues them for :meth:`recv` like any python-can bus.

Inside, a frame is a plain ``(arbitration_id, data, flags)`` (:mod:`drivers.frames`). A sent
message's data is copied into bytes, so a sender may reuse and mutate its message objects.
A sender of plain frames (:meth:`InProcessBus.send_frames`) and a receiver of them
(``set_callback(..., raw=True)``) never make a ``can.Message``; every other receiver gets
one of its own.

A channel may be given bit rates (:func:`time_channel`): then each frame occupies the wire
for its worst-case time (:mod:`drivers.busload`) after the frames sent before it, and is
delivered when it has been sent — first come, first served (identifier arbitration among
frames pending at the same instant is not modelled). A frame's timestamp is when it was
received: its arrival on a timed wire, else its send on the receiving loop's clock (the
monotonic clock, asyncio's, when it crosses threads or is queued), so a receiver that
handles it late knows when it came. Measured against python-can's ``virtual`` interface,
which deep-copies every frame and needs a reader thread per bus: ``cdpr-gateway bench can``.
"""

from __future__ import annotations

import asyncio
import collections
import functools
import heapq
import itertools
import math
import queue
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import can

from drivers import frames
from drivers.busload import FrameSpec, worst_case_time
from drivers.frames import Frame

_channels: dict[str, list[InProcessBus]] = {}
_lock = threading.Lock()
_version = [0]
"""Bumped whenever an endpoint opens, closes or sets its callback: cached routes expire."""


def _changed() -> None:
    _version[0] += 1


Deliver = Callable[[int, bytes, int, float], None]
"""Takes a frame at a receiver: arbitration id, data, flags, arrival time."""
Route = tuple[Deliver, Callable[[], float]]
"""Where a frame goes, and the clock that stamps its arrival there."""
_InFlight = tuple[float, int, int, bytes, int, list[Route], int, "InProcessBus"]
"""A frame on a timed wire: arrival time, sequence, arbitration id, data, flags, where it
goes (as of ``version``), sender."""


class _WireTiming:
    """When the wire of one channel is free, in its loop's time."""

    def __init__(self, schedule: _Schedule, bitrate: int, data_bitrate: int | None) -> None:
        self.schedule, self.bitrate, self.data_bitrate = schedule, bitrate, data_bitrate
        self.busy_until = 0.0
        self._cache: dict[tuple[int, int, int], float] = {}
        self.frames = 0

    def carry(self, sender: InProcessBus, batch: Sequence[Frame]) -> None:
        """Put the frames of ``batch`` on the wire in order, each for its worst-case time
        after the one before it (or from now, when the wire is idle)."""
        schedule = self.schedule
        now = schedule.loop.time()
        busy = self.busy_until
        if busy < now:
            busy = now
        cache, pending, count = self._cache, schedule.pending, schedule.count
        routes = sender._routes_for(threading.get_ident(), True)
        version = _version[0]
        first = math.inf
        for arbitration_id, data, flags in batch:
            key = (arbitration_id, len(data), flags)
            seconds = cache.get(key)
            if seconds is None:
                seconds = cache[key] = self._time_of(*key)
            busy += seconds  # received when its last bit is on the wire
            if first == math.inf:
                first = busy
            heapq.heappush(
                pending, (busy, next(count), arbitration_id, data, flags, routes, version, sender)
            )
        self.busy_until = busy
        self.frames += len(batch)
        schedule.arm(first)

    def _time_of(self, arbitration_id: int, length: int, flags: int) -> float:
        spec = FrameSpec(
            arbitration_id,
            length,
            extended=bool(flags & frames.EXTENDED),
            fd=bool(flags & frames.FD),
            brs=bool(flags & frames.BRS),
            remote=bool(flags & frames.REMOTE),
        )
        return worst_case_time(spec, self.bitrate, self.data_bitrate).time_s


class _Schedule:
    """The frames on the timed wires of one event loop, in order of arrival, behind one
    loop timer. Due frames are delivered together; on a :class:`LockstepLoop` the timer
    also runs ahead through later frames, moving the clock to each arrival, as long as
    nothing else in the loop would run before it, so a burst of frames costs one loop
    wake-up instead of one per frame, and every frame is still seen at its own time."""

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        self.loop = loop
        self.pending: list[_InFlight] = []
        self.channels = 0
        self.count = itertools.count()
        self._timer: asyncio.TimerHandle | None = None
        self._armed_for = math.inf
        self._advance = getattr(loop, "advance_to", None)

    def arm(self, when: float) -> None:
        """Have the timer fire by ``when`` (a frame was queued to arrive then)."""
        if when < self._armed_for:
            if self._timer is not None:
                self._timer.cancel()
            self._armed_for = when
            self._timer = self.loop.call_at(when, self._fire)

    def _fire(self) -> None:
        self._timer, self._armed_for = None, -math.inf  # frames sent meanwhile: no re-arm
        pending, loop, advance = self.pending, self.loop, self._advance
        here = threading.get_ident()
        now = loop.time()
        while pending:
            when = pending[0][0]
            if when > now:
                if advance is not None:
                    if not advance(when):
                        break
                    now = when
                else:
                    now = loop.time()
                    if when > now:
                        break
            _, _, arbitration_id, data, flags, routes, version, sender = heapq.heappop(pending)
            if version != _version[0]:  # an endpoint came, went or changed its callback
                routes = sender._routes_for(here, True)
            for deliver, _ in routes:
                deliver(arbitration_id, data, flags, when)
        self._armed_for = math.inf
        if pending:
            self.arm(pending[0][0])


_timing: dict[str, _WireTiming] = {}
_schedules: dict[asyncio.AbstractEventLoop, _Schedule] = {}


def time_channel(
    channel: str, loop: asyncio.AbstractEventLoop, bitrate: int, data_bitrate: int | None = None
) -> None:
    """Give ``channel`` a wire with these bit rates, in ``loop``'s time."""
    untime_channel(channel)
    schedule = _schedules.get(loop)
    if schedule is None:
        schedule = _schedules[loop] = _Schedule(loop)
    schedule.channels += 1
    _timing[channel] = _WireTiming(schedule, bitrate, data_bitrate)


def untime_channel(channel: str) -> None:
    wire = _timing.pop(channel, None)
    if wire is not None:
        wire.schedule.channels -= 1
        if not wire.schedule.channels:
            _schedules.pop(wire.schedule.loop, None)


class InProcessBus(can.BusABC):
    """One endpoint on an in-process channel (python-can ``interface="cdpr_inproc"``)."""

    def __init__(
        self,
        channel: Any = "default",
        receive_own_messages: bool = False,
        fd: bool = True,
        **kwargs: Any,
    ) -> None:
        self.channel = str(channel)
        self.channel_info = f"in-process channel {self.channel}"
        self._receive_own = receive_own_messages
        self._queue: queue.SimpleQueue[can.Message] = queue.SimpleQueue()
        self._callback: Callable[..., None] | None = None
        self._deliver: Deliver = self._enqueue
        self._loop: asyncio.AbstractEventLoop | None = None
        self._loop_thread: int | None = None
        self._inbox: collections.deque[tuple[int, bytes, int, float]] = collections.deque()
        self._inbox_pending = False
        self._inbox_lock = threading.Lock()
        self._open = True
        self._can_protocol = can.CanProtocol.CAN_FD if fd else can.CanProtocol.CAN_20
        self._classic = not fd
        self._routes: dict[tuple[int, int, bool], list[Route]] = {}
        with _lock:
            _channels.setdefault(self.channel, []).append(self)
        _changed()
        super().__init__(channel=channel, **kwargs)

    def set_callback(
        self,
        callback: Callable[..., None] | None,
        loop: asyncio.AbstractEventLoop | None = None,
        raw: bool = False,
    ) -> None:
        """Deliver received frames to ``callback`` in ``loop`` instead of queueing them: as
        a ``can.Message``, or ``raw`` as ``callback(arbitration_id, data, flags,
        timestamp)`` (:mod:`drivers.frames`; ``data`` is bytes the callback may keep)."""
        self._callback, self._loop = callback, loop
        self._loop_thread = threading.get_ident() if loop is not None else None
        if callback is None:
            self._deliver = self._enqueue
        else:
            self._deliver = callback if raw else self._as_message
        _changed()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.send_batch((msg,))

    def send_batch(self, msgs: Sequence[can.Message]) -> None:
        """Send ``msgs`` in order: a cycle's frames on this bus in one call (DESIGN §5)."""
        self.send_frames([frames.frame_of(m) for m in msgs])

    def send_frames(self, batch: Sequence[Frame]) -> None:
        """Send plain frames (:mod:`drivers.frames`) in order, all or none; their data
        must be ``bytes``, which every receiver shares."""
        if not self._open:
            raise can.CanOperationError(f"{self.channel_info}: send on a closed bus")
        if self._classic:
            frames.refuse_fd(batch, self.channel_info)
        wire = _timing.get(self.channel)
        if wire is not None:
            wire.carry(self, batch)
            return
        routes = self._routes_for(threading.get_ident(), False)
        for arbitration_id, data, flags in batch:
            for deliver, clock in routes:
                deliver(arbitration_id, data, flags, clock())

    def _routes_for(self, here: int, from_wire: bool) -> list[Route]:
        """How each other endpoint takes a frame sent from thread ``here``: its callback
        now (off the wire, same thread), its callback soon (same thread, from inside a
        send), posted to its loop (another thread), or its receive queue; with the clock
        that stamps the frame's arrival (its loop's; the monotonic clock, asyncio's, for
        another thread's loop and for a queue). Cached until an endpoint of any channel
        opens, closes or changes its callback."""
        key = (_version[0], here, from_wire)
        routes = self._routes.get(key)
        if routes is not None:
            return routes
        routes = []
        for peer in _channels.get(self.channel, ()):
            if peer is self and not self._receive_own:
                continue
            loop = peer._loop
            if peer._callback is None:
                routes.append((peer._enqueue, time.monotonic))
            elif here != peer._loop_thread:
                routes.append((peer._post, time.monotonic))
            elif from_wire:
                routes.append((peer._deliver, loop.time))
            else:
                routes.append((functools.partial(loop.call_soon, peer._deliver), loop.time))
        if len(self._routes) > 8:  # versions gone by
            self._routes.clear()
        self._routes[key] = routes
        return routes

    def _enqueue(self, arbitration_id: int, data: bytes, flags: int, timestamp: float) -> None:
        self._queue.put(frames.message(arbitration_id, data, flags, timestamp, self.channel))

    def _as_message(self, arbitration_id: int, data: bytes, flags: int, timestamp: float) -> None:
        callback = self._callback
        if callback is not None:
            callback(frames.message(arbitration_id, data, flags, timestamp, self.channel))

    def _post(self, arbitration_id: int, data: bytes, flags: int, timestamp: float) -> None:
        """From another thread: queue the frame for the callback, waking the loop only if
        it is not already due to drain the inbox (one wake-up per burst, not per frame)."""
        self._inbox.append((arbitration_id, data, flags, timestamp))
        with self._inbox_lock:
            if self._inbox_pending:
                return
            self._inbox_pending = True
        self._loop.call_soon_threadsafe(self._drain)

    def _drain(self) -> None:
        with self._inbox_lock:
            self._inbox_pending = False
        inbox = self._inbox
        while inbox:
            self._deliver(*inbox.popleft())  # queued, if the callback was taken away

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        try:
            return self._queue.get(
                timeout=timeout
            ) if timeout != 0 else self._queue.get_nowait(), False
        except queue.Empty:
            return None, False

    def shutdown(self) -> None:
        if self._open:
            self._open = False
            with _lock:
                peers = _channels.get(self.channel, [])
                if self in peers:
                    peers.remove(self)
            _changed()
        super().shutdown()
