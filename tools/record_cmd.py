"""`cdpr-gateway record DIR`: record remote robots' telemetry to MCAP (DESIGN §7).

A recorder on a server keeps every robot's runs: it follows the live robots (liveliness
tokens; only those named with ``--robot`` if any), subscribes to each one's ``state``,
``cables`` and ``events``, and writes one file per robot with the channels and schemas of
the daemon's own recorder (:mod:`gateway.recorder`), so ``replay`` and Foxglove read both
alike. Subscribing never slows a gateway: zenoh drops for a slow subscriber, the writer
thread does the JSON and the MCAP.
"""

from __future__ import annotations

import json
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path

import zenoh

from gateway.profile.schema import ZenohSettings
from gateway.recorder import SCHEMAS, Recorder
from gateway.telemetry.session import open_session

TOPICS = tuple(topic.lstrip("/") for topic in SCHEMAS)
"""The telemetry recorded: state, cables, events."""


class RemoteRecorder:
    """One :class:`Recorder` per live robot, fed from its zenoh topics."""

    def __init__(
        self,
        session: zenoh.Session,
        out_dir: Path,
        robots: list[str] | None,
        echo: Callable[[str], None],
    ) -> None:
        self.session, self.out_dir, self.wanted, self.echo = session, out_dir, robots, echo
        self.recorders: dict[str, Recorder] = {}
        self._subscribers: list[zenoh.Subscriber] = []
        self._lock = threading.Lock()
        self._tokens = session.liveliness().declare_subscriber(
            "cdpr/*/alive", self._on_token, history=True
        )

    def _on_token(self, sample: zenoh.Sample) -> None:
        robot = str(sample.key_expr).split("/")[1]
        if sample.kind != zenoh.SampleKind.PUT or (self.wanted and robot not in self.wanted):
            return
        with self._lock:
            if robot in self.recorders:
                return
            stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
            recorder = Recorder(self.out_dir / f"{robot}-{stamp}.mcap", robot)
            self.recorders[robot] = recorder
        for topic in TOPICS:
            self._subscribers.append(
                self.session.declare_subscriber(
                    f"cdpr/{robot}/{topic}",
                    lambda s, t=f"/{topic}", r=recorder: r.put_payload(
                        t, json.loads(s.payload.to_string())
                    ),
                )
            )
        self.echo(f"recording {robot} to {recorder.path}")

    def close(self) -> dict[str, Path]:
        """Stop and finish every file; the file of each robot recorded."""
        self._tokens.undeclare()
        for sub in self._subscribers:
            sub.undeclare()
        with self._lock:
            for recorder in self.recorders.values():
                recorder.close()
            return {robot: r.path for robot, r in self.recorders.items()}


def record(
    connect: list[str],
    out_dir: Path,
    robots: list[str] | None,
    duration_s: float | None,
    settings: ZenohSettings | None,
    echo: Callable[[str], None],
) -> dict[str, Path]:
    """Record until SIGINT/SIGTERM (or ``duration_s``); the file of each robot."""
    out_dir.mkdir(parents=True, exist_ok=True)
    session = open_session([], connect, settings)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        remote = RemoteRecorder(session, out_dir, robots, echo)
        what = ", ".join(robots) if robots else "every live robot"
        echo(f"recording {what} via {', '.join(connect) or 'the zenoh config'}")
        stop.wait(duration_s)
        files = remote.close()
    finally:
        session.close()
    for robot, path in files.items():
        echo(f"recorded {robot}: {path}")
    return files
