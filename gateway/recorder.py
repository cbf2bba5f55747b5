"""Recording a run to MCAP (DESIGN §7), off the control path.

Every tick's record (mode, pose command and estimate, velocity, progress, compute time,
lateness) on ``/state`` and per-cable values (unstretched length command, desired and
measured tension, FK residual, health) on ``/cables``, every event (state changes, command
outcomes, monitor verdicts) on ``/events`` — the payloads of :mod:`gateway.telemetry.payloads`
as JSON messages with JSON-schema channels, which Foxglove opens.

A loop task moves items from the cycle's bounded queue into a writer thread; the thread does
the JSON and the MCAP writing, so a chunk being compressed and written (measured here: a
1 MiB zstd chunk stalls ``add_message`` 9–17 ms) never holds a tick. Chunks are small
(``chunk_size``, default 16 KiB: ~30 ms of a 500 Hz run) and the file is flushed every
``flush_s``, so a SIGKILL loses what was not yet in a finished chunk — well under a second.
A killed file has no summary section: :func:`read_messages` reads it sequentially.

Message log and publish times are wall-clock epoch nanoseconds (so Foxglove shows the day
and two recordings line up); the payloads keep the cycle's own ``time_s``. The cycle time
is mapped to the epoch once, when the recording starts (its clock is monotonic).
"""

from __future__ import annotations

import asyncio
import json
import logging
import queue
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any, BinaryIO

from mcap.exceptions import McapError
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from gateway.cycle import Cycle
from gateway.records import Event, TickRecord
from gateway.telemetry import payloads

_NUMBERS = {"type": "array", "items": {"type": ["number", "null"]}}
SCHEMAS: dict[str, dict[str, Any]] = {
    "/state": {
        "title": "cdpr.State",
        "type": "object",
        "properties": {
            "version": {"type": "integer"},
            "robot": {"type": "string"},
            "tick": {"type": "integer"},
            "time_s": {"type": "number"},
            "mode": {"type": "string"},
            "pose_command": _NUMBERS,
            "pose_velocity": _NUMBERS,
            "pose_estimate": _NUMBERS,
            "progress": {"type": "number"},
            "compute_us": {"type": "number"},
            "lateness_us": {"type": "number"},
        },
    },
    "/cables": {
        "title": "cdpr.Cables",
        "type": "object",
        "properties": {
            "tick": {"type": "integer"},
            "time_s": {"type": "number"},
            "cables": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {
                        "name": {"type": "string"},
                        "active": {"type": "boolean"},
                        "degraded": {"type": "boolean"},
                        "unstretched_command_m": {"type": ["number", "null"]},
                        "tension_desired_N": {"type": ["number", "null"]},
                        "tension_measured_N": {"type": ["number", "null"]},
                        "residual_m": {"type": ["number", "null"]},
                    },
                },
            },
        },
    },
    "/faults": {
        "title": "cdpr.InjectedFault",
        "type": "object",
        "properties": {
            "time_s": {"type": "number"},
            "kind": {"type": "string"},
            "on": {"type": "boolean"},
            "fault": {"type": "object"},
        },
    },
    "/events": {
        "title": "cdpr.Event",
        "type": "object",
        "properties": {
            "time_s": {"type": "number"},
            "kind": {"type": "string"},
            "message": {"type": "string"},
            "verdict": {"type": ["object", "null"]},
        },
    },
}
_STOP = object()
log = logging.getLogger(__name__)


class Recorder:
    """``start(cycle)`` in the cycle's loop; ``close()`` finishes the file (its summary)."""

    def __init__(
        self, path: Path, robot: str, chunk_size: int = 16 * 1024, flush_s: float = 0.5
    ) -> None:
        self.path, self.robot, self.flush_s = path, robot, flush_s
        path.parent.mkdir(parents=True, exist_ok=True)
        self._file: BinaryIO = open(path, "wb")  # noqa: SIM115 - closed in the thread
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="cdpr-gateway")
        self._channels = {
            topic: self._writer.register_channel(
                topic,
                "json",
                self._writer.register_schema(
                    schema["title"], "jsonschema", json.dumps(schema).encode()
                ),
            )
            for topic, schema in SCHEMAS.items()
        }
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._write, name="mcap recorder", daemon=True)
        self._thread.start()
        self.messages = 0
        self.skipped = 0
        """Records that could not be encoded (logged once); the file goes on."""
        self._task: asyncio.Task[None] | None = None
        self._source: asyncio.Queue[TickRecord | Event] | None = None
        self._names: tuple[str, ...] = ()
        self._epoch_ns: int | None = None
        """Epoch ns of cycle time 0 (set from the first clock reading or payload)."""

    def align(self, cycle_time_s: float) -> None:
        """The cycle's clock reads ``cycle_time_s`` now: from here on its times map to the
        wall clock's epoch (the first call wins)."""
        if self._epoch_ns is None:
            self._epoch_ns = time.time_ns() - round(cycle_time_s * 1e9)

    def put(self, names: tuple[str, ...], item: TickRecord | Event) -> None:
        """Hand one record or event to the writer thread (never blocks)."""
        self._queue.put((names, item))

    def put_payload(self, topic: str, body: dict[str, Any]) -> None:
        """Hand one payload as published on zenoh (``topic`` one of :data:`SCHEMAS`) to
        the writer thread: a recorder on another machine writes the same file."""
        if topic not in SCHEMAS:
            raise ValueError(f"recorder: no channel {topic!r} (have {', '.join(SCHEMAS)})")
        self.align(float(body["time_s"]))
        self._queue.put((topic, body))

    def start(self, cycle: Cycle) -> asyncio.Task[None]:
        """Record everything ``cycle`` publishes, from its loop."""
        names = cycle.limits.names
        source = self._source = cycle.subscribe()
        self._names = names
        self.align(asyncio.get_running_loop().time())

        async def forward() -> None:
            while True:
                self.put(names, await source.get())

        self._task = asyncio.create_task(forward(), name="mcap forward")
        return self._task

    def close(self) -> None:
        """Finish the file with everything the cycle published until now (call from the
        cycle's loop when recording a cycle); again: nothing."""
        if not self._thread.is_alive():
            return
        if self._task is not None:
            self._task.cancel()
        if self._source is not None:
            while not self._source.empty():
                self.put(self._names, self._source.get_nowait())
        self._queue.put(_STOP)
        self._thread.join(timeout=10.0)

    def _write(self) -> None:
        next_flush = time.monotonic() + self.flush_s
        writer, channels = self._writer, self._channels
        while True:
            item = self._queue.get()
            if item is _STOP:
                break
            head, record = item
            try:
                encoded = [(head, record)] if isinstance(head, str) else self._encode(head, record)
                epoch = self._epoch_ns or 0
                bodies = [
                    (topic, epoch + round(body["time_s"] * 1e9), payloads.dumps(body).encode())
                    for topic, body in encoded
                ]
            except (TypeError, ValueError, KeyError) as error:  # one bad record, not the file
                self.skipped += 1
                if self.skipped == 1:
                    log.error("recorder: skipped a record it cannot encode: %r", error)
                continue
            for topic, log_ns, data in bodies:
                writer.add_message(channels[topic], log_ns, data, log_ns)
                self.messages += 1
            if time.monotonic() >= next_flush:
                self._file.flush()
                next_flush = time.monotonic() + self.flush_s
        writer.finish()
        self._file.close()

    def _encode(
        self, names: tuple[str, ...], item: TickRecord | Event
    ) -> list[tuple[str, dict[str, Any]]]:
        if isinstance(item, Event):
            return [("/events", payloads.event(self.robot, item))]
        return [
            ("/state", payloads.state(self.robot, item)),
            ("/cables", payloads.cables(self.robot, names, item)),
        ]


def read_messages(path: Path) -> Iterator[tuple[str, dict[str, Any]]]:
    """(topic, payload) of every message, in file order; reads a killed (unfinished) file up
    to its last whole record."""
    channels: dict[int, str] = {}
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f).records:
                if isinstance(record, Channel):
                    channels[record.id] = record.topic
                elif isinstance(record, Message):
                    yield channels[record.channel_id], json.loads(record.data)
        except (McapError, EOFError, ValueError):  # the torn end of a killed file
            return
