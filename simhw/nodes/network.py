"""A canopen Network whose periodic messages run on the emulator's clock, not on threads.

canopen's NMT slave starts its heartbeat with ``network.send_periodic``; python-can would
run that in a thread on wall-clock time. Here the task is a record the emulator fires from
its own timer (:meth:`SimNetwork.fire_due`), so heartbeats follow simulated time.
Received frames are fed with :meth:`canopen.Network.notify` from the bus callback.
"""

from __future__ import annotations

import asyncio

import can
import canopen
import numpy as np

from drivers.bus import send_in_order
from drivers.inproc import InProcessBus


class _Periodic:
    def __init__(self, network: SimNetwork, can_id: int, data: bytes, period: float) -> None:
        self.network, self.can_id, self.period = network, can_id, period
        self.data = bytes(data)
        self.next_s = network.now() + period
        network.periodic.append(self)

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
        self.muted: set[int] = set()
        """COB-IDs this network must not send (a silent node's heartbeat)."""
        self.drop_probability = 0.0
        self.delay_s = 0.0
        self.bus_off = False
        self.dropped = 0
        self.rng = np.random.default_rng(0)
        self.loop: asyncio.AbstractEventLoop | None = None
        self._outbox: dict[tuple[int, bool], can.Message] = {}
        self._loop_stamps = isinstance(bus, InProcessBus)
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
        if self.delay_s and self.loop is not None:
            self.loop.call_later(self.delay_s, self.bus.send, self._message(can_id, data, remote))
            return
        # one message object per COB-ID, refilled: every bus copies a frame as it sends it
        # (a second frame of that COB-ID in one batch gets its own)
        msg = self._outbox.get((can_id, remote))
        batch = self._batch
        if batch is not None and msg is not None and msg in batch:
            msg = self._message(can_id, data, remote)
        elif msg is None:
            msg = self._outbox[(can_id, remote)] = self._message(can_id, data, remote)
        else:
            msg.data = bytearray(data)
            msg.dlc = len(msg.data)
        if batch is not None:
            batch.append(msg)
        else:
            self.bus.send(msg)

    def _message(self, can_id: int, data: bytes, remote: bool) -> can.Message:
        return can.Message(
            arbitration_id=can_id,
            data=data,
            is_extended_id=False,
            is_remote_frame=remote,
            is_fd=self.fd,
            bitrate_switch=self.fd,
        )

    def go_bus_off(self) -> None:
        """The controller leaves the bus: one bus-off error frame, then silence both ways."""
        self.bus.send(can.Message(arbitration_id=0x040, is_error_frame=True, data=bytes(8)))
        self.bus_off = True

    def fire_due(self, now: float) -> None:
        for task in list(self.periodic):
            if now + 1e-12 >= task.next_s:
                self.send_message(task.can_id, task.data)
                task.next_s += task.period
                if task.next_s <= now:  # we were late: no burst of old beats
                    task.next_s = now + task.period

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
        data, batch = bytes(msg.data), []
        self._batch = batch
        try:
            for callback in callbacks:
                callback(msg.arbitration_id, data, timestamp)
        finally:
            self._batch = None
        if batch:
            _, error = send_in_order(self.bus, batch)
            if error is not None:
                raise error
