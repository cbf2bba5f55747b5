"""What the cycle produces each tick, for telemetry and the recorder: the stage names, the
tick record, events, and the per-stage timing history."""

from __future__ import annotations

import asyncio
from collections import deque
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from gateway.safety.verdict import Verdict
from gateway.stats import summaries_us

STAGES = ("exchange", "fk", "monitors", "trajectory", "td", "encode")


@dataclass(frozen=True, slots=True)
class Event:
    """A state change, a command outcome or a monitor verdict, for telemetry and records."""

    time_s: float
    kind: str
    """state | command | verdict"""
    message: str
    verdict: Verdict | None = None


class TickRecord(NamedTuple):
    """What one tick saw and did; arrays (N,) in cable order, poses (dof,)."""

    index: int
    time_s: float
    mode: str
    pose_command: np.ndarray
    pose_velocity: np.ndarray
    pose_estimate: np.ndarray
    unstretched_command_m: np.ndarray
    tension_desired_N: np.ndarray
    tension_measured_N: np.ndarray
    residual_m: np.ndarray
    active: np.ndarray
    degraded: np.ndarray
    """(N,) the cable is in the distribution / its load cell is replaced by the torque view."""
    progress: float
    compute_s: float
    lateness_s: float


RECENT_TICKS = 2048
"""The ticks the live diagnostics summarise (2 s at 1 kHz, 10 s at 200 Hz)."""


@dataclass
class Timing:
    """Per-stage durations (s) of the last ``history`` ticks."""

    history: int = 100_000
    stages: dict[str, np.ndarray] = field(default_factory=dict)
    count: int = 0

    def __post_init__(self) -> None:
        names = (*STAGES, "compute")
        self._table = np.zeros((self.history, len(names)))
        self.stages = {name: self._table[:, j] for j, name in enumerate(names)}
        """Each stage's column of the table (views: one row written a tick)."""

    def add(self, durations: tuple[float, ...]) -> None:
        """One tick's durations (s): the :data:`STAGES` in order, then the whole tick."""
        self._table[self.count % self.history] = durations
        self.count += 1

    def last(self, stage: str) -> float:
        """The last tick's duration (s) of ``stage``."""
        return float(self.stages[stage][(self.count - 1) % self.history])

    def since(self, stage: str, first: int) -> np.ndarray:
        """Durations (s) of ``stage`` from tick index ``first`` on (those still held)."""
        n = min(self.count - first, self.history)
        if n <= 0:
            return np.zeros(0)
        at = np.arange(self.count - n, self.count) % self.history
        return self.stages[stage][at]

    def stats_us(self, last: int = RECENT_TICKS) -> dict[str, dict[str, float]]:
        """{stage: {median_us, p99_us, max_us}} of the last ``last`` ticks
        (:func:`~gateway.stats.summaries_us` of their rows). The diagnostics ask once
        a second from the cycle's own loop: over the whole history (100,000 ticks) it took
        20–26 ms, and the daemon overran every second once it had run a few minutes
        (skycam at 200 Hz: 168 overruns in 5 min at rest); 2048 ticks take ~0.4 ms."""
        n = min(self.count, self.history, last)
        first = (self.count - n) % self.history
        rows = (
            self._table[first : first + n]
            if first + n <= self.history
            else np.concatenate((self._table[first:], self._table[: first + n - self.history]))
        )
        return dict(zip(self.stages, summaries_us(rows.T), strict=True))


class Outbox:
    """Bounded queues to every subscriber of the tick records and events, and the last
    10,000 events; a full queue drops the item (counted), the tick never waits."""

    def __init__(self, queue_size: int) -> None:
        self.queue_size = queue_size
        self.events: deque[Event] = deque(maxlen=10_000)
        self._subscribers: list[asyncio.Queue[TickRecord | Event]] = []
        self.dropped = 0

    def subscribe(self, size: int | None = None) -> asyncio.Queue[TickRecord | Event]:
        """A bounded queue of every tick record and event; when full, new items drop."""
        queue: asyncio.Queue[TickRecord | Event] = asyncio.Queue(size or self.queue_size)
        self._subscribers.append(queue)
        return queue

    def publish(self, item: TickRecord | Event) -> None:
        if isinstance(item, Event):
            self.events.append(item)
        for queue in self._subscribers:
            try:
                queue.put_nowait(item)
            except asyncio.QueueFull:
                self.dropped += 1
