"""A canopen Network whose periodic messages run on the emulator's clock, not on threads.

canopen's NMT slave starts its heartbeat with ``network.send_periodic``; python-can would
run that in a thread on wall-clock time. Here the task is a record the emulator fires from
its own timer (:meth:`SimNetwork.fire_due`), so heartbeats follow simulated time.
Received frames are fed with :meth:`canopen.Network.notify` from the bus callback.
"""

from __future__ import annotations

import asyncio
import math

import can
import canopen
import numpy as np

from drivers.bus import send_in_order
from drivers.inproc import InProcessBus, copy_frame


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
        self.dropped = 0
        self.rng = np.random.default_rng(0)
        self.loop: asyncio.AbstractEventLoop | None = None
        self._templates: dict[tuple[int, bool], can.Message] = {}
        self._owned = self._loop_stamps = isinstance(bus, InProcessBus)
        self._channel = getattr(bus, "channel", None)
        self._batch: list[can.Message] | None = None
        """While a received frame is handled: what the handlers send, sent in one batch
        after them (a SYNC's TPDOs from every node on the bus)."""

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
        template = self._templates.get((can_id, remote)) or self._template(can_id, remote)
        msg = copy_frame(template, self._channel, 0.0, data)
        if self.delay_s and self.loop is not None:
            self.loop.call_later(self.delay_s, self._send, [msg])
            return
        batch = self._batch
        if batch is not None:
            batch.append(msg)
        else:
            self._send([msg])

    def _template(self, can_id: int, remote: bool) -> can.Message:
        """The frame this network's messages of ``can_id`` are copies of."""
        template = self._templates[(can_id, remote)] = can.Message(
            arbitration_id=can_id,
            is_extended_id=False,
            is_remote_frame=remote,
            is_fd=self.fd,
            bitrate_switch=self.fd,
        )
        return template

    def _send(self, frames: list[can.Message]) -> None:
        """Our own frames, in order: handed over to an in-process bus (no copy), else sent
        one by one; a failure raises."""
        if self._owned:
            self.bus.send_batch(frames, owned=True)
            return
        _, error = send_in_order(self.bus, frames)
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
        """Bus callback: hand a received frame to canopen's subscribers (as
        :meth:`canopen.Network.notify` does; no node scanner runs here), then send what
        they answered in one batch."""
        if self.bus_off or msg.is_error_frame:
            return
        if self.drop_probability and self.rng.random() < self.drop_probability:
            self.dropped += 1
            return
        callbacks = self.subscribers.get(msg.arbitration_id)
        if not callbacks:
            return
        # an in-process bus stamps a frame when it arrives, on the loop's clock: a frame
        # handled late (the loop was busy) still counts from then; other buses stamp on
        # their own clocks (epoch), so their frames count from now
        timestamp = msg.timestamp if self._loop_stamps else self.now()
        can_id, data, batch = msg.arbitration_id, msg.data, []  # the frame is ours alone
        self._batch = batch
        try:
            for callback in callbacks:
                callback(can_id, data, timestamp)
        finally:
            self._batch = None
        if batch:
            self._send(batch)
