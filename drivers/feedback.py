"""Buffers the drivers' receive handlers write into, and the bounded event log they share."""

from __future__ import annotations

import asyncio
import time

import numpy as np
from numba import njit

from drivers.driver import DriveEvent, DriveSpec, Feedback


class LoopClock:
    """Time of the event loop the driver runs in (real, or simulated in lockstep tests);
    monotonic time until a loop is bound."""

    def __init__(self) -> None:
        self._source = time.monotonic

    def bind(self, loop: asyncio.AbstractEventLoop) -> None:
        self._source = loop.time

    def __call__(self) -> float:
        return self._source()


class FeedbackBuffers:
    """Preallocated (M,) arrays for one tick; :meth:`snapshot` copies them into a record.

    Receive handlers call :meth:`mark_main` / :meth:`mark_aux` when an axis' main or
    auxiliary frame arrives; :meth:`gather` returns when all ``expected`` frames of the tick
    are in or at the deadline, whichever is first. The measured values are rows of one
    (5, M) table (one copy per snapshot); the marks are Python lists (a handler's check
    and set cost less there than on a numpy array).
    """

    def __init__(self, n_axes: int, expected: int = 0) -> None:
        self.expected = expected
        self.received = 0
        self._waiter: asyncio.Future[None] | None = None
        self.statusword = np.zeros(n_axes, dtype=np.uint16)
        self.state = np.zeros(n_axes, dtype=np.int8)
        self._values = np.full((5, n_axes), np.nan)
        self.position, self.torque, self.drum, self.tension, self.velocity = self._values
        self.error = np.zeros(n_axes, dtype=np.uint32)
        self._fresh = [False] * n_axes
        self._fresh_aux = [False] * n_axes
        self.last_main = np.full(n_axes, -np.inf)
        # load (or compile) the snapshot's code now, not in a real-time run's first tick
        _copies(0.0, self._values, np.array(self._fresh), self.last_main)

    def begin_tick(self) -> None:
        n = len(self._fresh)
        self._fresh = [False] * n
        self._fresh_aux = [False] * n
        self.received = 0

    def mark_main(self, k: int) -> None:
        fresh = self._fresh
        if not fresh[k]:
            fresh[k] = True
            self._count()

    def mark_aux(self, k: int) -> None:
        fresh = self._fresh_aux
        if not fresh[k]:
            fresh[k] = True
            self._count()

    def _count(self) -> None:
        self.received = received = self.received + 1
        waiter = self._waiter
        if received == self.expected and waiter is not None and not waiter.done():
            waiter.set_result(None)

    @property
    def missing(self) -> int:
        return self.expected - self.received

    async def gather(self, loop: asyncio.AbstractEventLoop, deadline: float) -> None:
        """Wait until every expected frame arrived or ``deadline`` (loop time) passed."""
        if self.received >= self.expected:
            return
        waiter = loop.create_future()
        self._waiter = waiter
        timer = loop.call_at(deadline, _expire, waiter)
        try:
            await waiter
        finally:
            timer.cancel()
            self._waiter = None

    def snapshot(self, now: float, sync_counter: int, missing: int) -> Feedback:
        """The tick's record; an axis whose main frame came is ``now`` old (the time of
        the SYNC it answered), the others as old as their last one."""
        fresh = np.array(self._fresh)
        values, age = _copies(now, self._values, fresh, self.last_main)
        position, torque, drum, tension, velocity = values
        return Feedback(  # positional: a named tuple's keywords cost twice as much
            now,
            sync_counter,
            self.statusword.copy(),
            self.state.copy(),
            position,
            torque,
            drum,
            tension,
            velocity,
            self.error.copy(),
            fresh,
            np.array(self._fresh_aux),
            age,
            missing,
        )


@njit(cache=True)
def _copies(
    now: float, values: np.ndarray, fresh: np.ndarray, last_main: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """A copy of the tick's values (5, M) and the age (M,) of each axis' main feedback,
    last_main (M,) set to ``now`` where ``fresh``: one compiled call."""
    age = np.empty(last_main.size)
    for k in range(last_main.size):
        if fresh[k]:
            last_main[k] = now
        age[k] = max(now - last_main[k], 0.0)
    return values.copy(), age


class EventLog:
    """Bounded list of drive events between two drains; overflow is counted, not kept."""

    def __init__(self, specs: list[DriveSpec], clock: LoopClock, capacity: int = 1024) -> None:
        self._specs = specs
        self.clock = clock
        self._events: list[DriveEvent] = []
        self.capacity = capacity
        self.dropped = 0

    def add(self, k: int, kind: str, detail: str) -> None:
        if len(self._events) >= self.capacity:
            self.dropped += 1
            return
        spec = self._specs[k]
        self._events.append(DriveEvent(spec.name, spec.node_id, kind, detail, self.clock()))

    def drain(self) -> list[DriveEvent]:
        events, self._events = self._events, []
        return events


def _expire(waiter: asyncio.Future[None]) -> None:
    if not waiter.done():
        waiter.set_result(None)
