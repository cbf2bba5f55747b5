"""A lean in-process CAN bus, registered as the python-can interface ``cdpr_inproc``.

Every endpoint opened on one channel sees the frames the others send, as on one wire. An
endpoint either hands frames to a callback scheduled in an asyncio loop (``loop.call_soon``,
FIFO, no threads: deterministic), or queues them for :meth:`recv` like any python-can bus.
The sender's message is snapshotted on send (data copied), so a sender may reuse and mutate
its message objects, as the CiA 402 master does. A channel may be given bit rates
(:func:`time_channel`): then each frame occupies the wire for its worst-case time
(:mod:`drivers.busload`) after the frames sent before it, and is delivered when it has
been sent — first come, first served (identifier arbitration among frames pending at the
same instant is not modelled). Measured here against python-can's
``virtual`` interface, which deep-copies every frame and needs a reader thread per bus:
see ``cdpr-gateway bench can``.
"""

from __future__ import annotations

import asyncio
import collections
import heapq
import itertools
import math
import queue
import threading
import time
from collections.abc import Callable
from typing import Any

import can

from drivers.busload import FrameSpec, worst_case_time

_channels: dict[str, list[InProcessBus]] = {}
_lock = threading.Lock()


class _WireTiming:
    """When the wire of one channel is free, in its loop's time."""

    def __init__(self, schedule: _Schedule, bitrate: int, data_bitrate: int | None) -> None:
        self.schedule, self.bitrate, self.data_bitrate = schedule, bitrate, data_bitrate
        self.busy_until = 0.0
        self._cache: dict[tuple[int, int, bool, bool, bool, bool], float] = {}
        self.frames = 0

    def duration(self, msg: can.Message) -> float:
        key = (
            msg.arbitration_id,
            len(msg.data),
            msg.is_extended_id,
            msg.is_fd,
            msg.bitrate_switch,
            msg.is_remote_frame,
        )
        seconds = self._cache.get(key)
        if seconds is None:
            spec = FrameSpec(
                msg.arbitration_id,
                msg.dlc if msg.is_remote_frame else len(msg.data),
                msg.is_extended_id,
                msg.is_fd,
                msg.bitrate_switch,
                msg.is_remote_frame,
            )
            seconds = worst_case_time(spec, self.bitrate, self.data_bitrate).time_s
            self._cache[key] = seconds
        return seconds


class _Schedule:
    """The frames on the timed wires of one event loop, in order of arrival, behind one
    loop timer. Due frames are delivered together; on a :class:`LockstepLoop` the timer
    also runs ahead through later frames, moving the clock to each arrival, as long as
    nothing else in the loop would run before it, so a burst of frames costs one loop
    wake-up instead of one per frame, and every frame is still seen at its own time."""

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        self.loop = loop
        self.pending: list[tuple[float, int, InProcessBus, can.Message]] = []
        self.channels = 0
        self._count = itertools.count()
        self._timer: asyncio.TimerHandle | None = None
        self._armed_for = math.inf
        self._advance = getattr(loop, "advance_to", None)

    def push(self, when: float, sender: InProcessBus, frame: can.Message) -> None:
        heapq.heappush(self.pending, (when, next(self._count), sender, frame))
        if when < self._armed_for:
            if self._timer is not None:
                self._timer.cancel()
            self._arm(when)

    def _arm(self, when: float) -> None:
        self._armed_for = when
        self._timer = self.loop.call_at(when, self._fire)

    def _fire(self) -> None:
        self._timer, self._armed_for = None, -math.inf  # frames sent meanwhile: no re-arm
        pending, loop, advance = self.pending, self.loop, self._advance
        while pending:
            when = pending[0][0]
            if when > loop.time() and (advance is None or not advance(when)):
                break
            _, _, sender, frame = heapq.heappop(pending)
            sender._deliver(frame, True)
        if pending:
            self._arm(pending[0][0])
        else:
            self._armed_for = math.inf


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


def _snapshot(msg: can.Message, channel: str) -> can.Message:
    copy = can.Message.__new__(can.Message)
    copy.timestamp = time.monotonic()
    copy.arbitration_id = msg.arbitration_id
    copy.is_extended_id = msg.is_extended_id
    copy.is_remote_frame = msg.is_remote_frame
    copy.is_error_frame = msg.is_error_frame
    copy.channel = channel
    copy.dlc = msg.dlc
    copy.data = bytearray(msg.data)
    copy.is_fd = msg.is_fd
    copy.is_rx = True
    copy.bitrate_switch = msg.bitrate_switch
    copy.error_state_indicator = msg.error_state_indicator
    return copy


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
        self._callback: Callable[[can.Message], None] | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._loop_thread: int | None = None
        self._inbox: collections.deque[can.Message] = collections.deque()
        self._inbox_pending = False
        self._inbox_lock = threading.Lock()
        self._open = True
        self._can_protocol = can.CanProtocol.CAN_FD if fd else can.CanProtocol.CAN_20
        with _lock:
            _channels.setdefault(self.channel, []).append(self)
        super().__init__(channel=channel, **kwargs)

    def set_callback(
        self,
        callback: Callable[[can.Message], None] | None,
        loop: asyncio.AbstractEventLoop | None = None,
    ) -> None:
        """Deliver received frames to ``callback`` in ``loop`` instead of queueing them."""
        self._callback, self._loop = callback, loop
        self._loop_thread = threading.get_ident() if loop is not None else None

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if not self._open:
            raise can.CanOperationError(f"{self.channel_info}: send on a closed bus")
        if msg.is_fd and self._can_protocol is can.CanProtocol.CAN_20:
            raise can.CanOperationError(f"{self.channel_info}: CAN FD frame on a classical bus")
        wire = _timing.get(self.channel)
        if wire is not None:
            start = max(wire.schedule.loop.time(), wire.busy_until)
            wire.busy_until = start + wire.duration(msg)
            wire.frames += 1
            frame = _snapshot(msg, self.channel)
            wire.schedule.push(wire.busy_until, self, frame)
            return
        self._deliver(msg, False)

    def _deliver(self, msg: can.Message, from_wire: bool) -> None:
        """Hand ``msg`` to every other endpoint. Off the wire timer we are already in the
        loop, after the frame's bit time: callbacks run at once, and the snapshot taken at
        send is given to the first receiver."""
        here = threading.get_ident()
        first = from_wire
        for peer in _channels.get(self.channel, ()):
            if peer is self and not self._receive_own:
                continue
            frame = msg if first else _snapshot(msg, self.channel)
            first = False
            callback, loop = peer._callback, peer._loop
            if callback is None:
                peer._queue.put(frame)
            elif here != peer._loop_thread:
                peer._post(frame)
            elif from_wire:
                callback(frame)
            else:
                loop.call_soon(callback, frame)

    def _post(self, frame: can.Message) -> None:
        """From another thread: queue ``frame`` for the callback, waking the loop only if
        it is not already due to drain the inbox (one wake-up per burst, not per frame)."""
        self._inbox.append(frame)
        with self._inbox_lock:
            if self._inbox_pending:
                return
            self._inbox_pending = True
        self._loop.call_soon_threadsafe(self._drain)

    def _drain(self) -> None:
        with self._inbox_lock:
            self._inbox_pending = False
        inbox, callback = self._inbox, self._callback
        while inbox:
            frame = inbox.popleft()
            if callback is not None:
                callback(frame)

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
        super().shutdown()
