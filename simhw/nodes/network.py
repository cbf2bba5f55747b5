"""A canopen Network whose periodic messages run on the emulator's clock, not on threads.

canopen's NMT slave starts its heartbeat with ``network.send_periodic``; python-can would
run that in a thread on wall-clock time. Here the task is a record the emulator fires from
its own timer (:meth:`SimNetwork.fire_due`), so heartbeats follow simulated time.
Received frames go to canopen's subscribers from the bus callback (:meth:`SimNetwork.on_raw`,
plain frames of an in-process bus; :meth:`SimNetwork.on_frame` for other buses), and what
the subscribers answer goes out in one batch.
"""

from __future__ import annotations

import asyncio
import math

import can
import canopen
import numpy as np

from drivers import frames
from drivers.bus import send_in_order
from drivers.frames import Frame
from drivers.inproc import InProcessBus


class _Periodic:
    def __init__(self, network: SimNetwork, can_id: int, data: bytes, period: float) -> None:
        self.network, self.can_id, self.period = network, can_id, period
        self.data = bytes(data)
        self.next_s = network.now() + period
        network.periodic.append(self)
        network.next_due_s = -math.inf

    def update(self, data: bytes) -> None:
        self.data = bytes(data)

    def stop(self) -> None:
        if self in self.network.periodic:
            self.network.periodic.remove(self)


class SimNetwork(canopen.Network):
    """canopen network on an emulator bus endpoint; ``now`` is the emulator's clock."""

    def __init__(self, bus: can.BusABC, now, fd: bool = False) -> None:
        super().__init__(bus)
        self.now = now
        self.fd = fd
        """On a CAN FD bus the drives send FD frames with bit-rate switching (CANopen FD)."""
        self.periodic: list[_Periodic] = []
        self.next_due_s = -math.inf
        """When the earliest periodic message is due (−∞: look again)."""
        self.muted: set[int] = set()
        """COB-IDs this network must not send (a silent node's heartbeat)."""
        self.drop_probability = 0.0
        self.delay_s = 0.0
        self.bus_off = False
        self.stopped = False
        """The emulator stopped: frames still queued for it are not answered (its bus is
        closed; answering raised into the loop's handler at every shutdown)."""
        self.dropped = 0
        self.rng = np.random.default_rng(0)
        self.loop: asyncio.AbstractEventLoop | None = None
        self.flags = frames.FD | frames.BRS if fd else 0
        """The flags of the frames it sends (FD with bit-rate switching on a CAN FD bus)."""
        self._plain = isinstance(bus, InProcessBus)
        """An in-process bus takes and gives plain frames (:mod:`drivers.frames`)."""
        self._batch: list[Frame] | None = None
        """While a received frame is handled: what the handlers send, sent in one batch
        after them (a SYNC's TPDOs from every node on the bus)."""
        self.plain_batch: list[Frame] | None = None
        """:attr:`_batch` while no fault stands between a node and the wire (nothing muted,
        dropped or delayed, not bus-off): a node's cyclic frames go straight into it, as
        ``(COB-ID, bytes, flags)``, without :meth:`send_message`'s checks."""

    def send_periodic(
        self, can_id: int, data: bytes, period: float, remote: bool = False
    ) -> _Periodic:
        return _Periodic(self, can_id, data, period)

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        if can_id in self.muted or self.bus_off:
            return
        if self.drop_probability and self.rng.random() < self.drop_probability:
            self.dropped += 1
            return
        if remote:  # no data: the length it asks for, as zero bytes (drivers.frames)
            frame = (can_id, bytes(len(data)), self.flags | frames.REMOTE)
        else:
            frame = (can_id, data if type(data) is bytes else bytes(data), self.flags)
        if self.delay_s and self.loop is not None:
            self.loop.call_later(self.delay_s, self._send, [frame])
            return
        batch = self._batch
        if batch is not None:
            batch.append(frame)
        else:
            self._send([frame])

    def _send(self, batch: list[Frame]) -> None:
        """Our own frames, in order: as they are to an in-process bus, else as messages
        one by one; a failure raises."""
        if self.stopped:  # a delayed frame (frame_delay) due after the stop
            return
        if self._plain:
            self.bus.send_frames(batch)
            return
        msgs = [frames.message(*frame, 0.0, None, rx=False) for frame in batch]
        _, error = send_in_order(self.bus, msgs)
        if error is not None:
            raise error

    def go_bus_off(self) -> None:
        """The controller leaves the bus: one bus-off error frame, then silence both ways."""
        self.bus.send(can.Message(arbitration_id=0x040, is_error_frame=True, data=bytes(8)))
        self.bus_off = True

    def fire_due(self, now: float) -> None:
        """Send the periodic messages that are due at ``now``."""
        if now + 1e-12 < self.next_due_s:
            return
        earliest = math.inf
        for task in list(self.periodic):
            if now + 1e-12 >= task.next_s:
                self.send_message(task.can_id, task.data)
                task.next_s += task.period
                if task.next_s <= now:  # we were late: no burst of old beats
                    task.next_s = now + task.period
            earliest = min(earliest, task.next_s)
        self.next_due_s = earliest

    def on_frame(self, msg: can.Message) -> None:
        """python-can listener (a bus other than in-process): :meth:`on_raw`, the frame
        counted from now (such a bus stamps on its own clock)."""
        self.on_raw(
            msg.arbitration_id, msg.data, frames.ERROR if msg.is_error_frame else 0, self.now()
        )

    def on_raw(self, can_id: int, data: bytes, flags: int, timestamp: float) -> None:
        """Bus callback: hand a received frame to canopen's subscribers (as
        :meth:`canopen.Network.notify` does; no node scanner runs here), then send what
        they answered in one batch. ``timestamp`` is its arrival on the loop's clock: a
        frame handled late (the loop was busy) still counts from then."""
        if self.bus_off or self.stopped or flags & frames.ERROR:
            return
        if self.drop_probability and self.rng.random() < self.drop_probability:
            self.dropped += 1
            return
        callbacks = self.subscribers.get(can_id)
        if not callbacks:
            return
        batch: list[Frame] = []
        self._batch = batch
        if not (self.muted or self.drop_probability or self.delay_s):
            self.plain_batch = batch
        try:
            for callback in callbacks:
                callback(can_id, data, timestamp)
        finally:
            self._batch = self.plain_batch = None
        if batch:
            self._send(batch)
