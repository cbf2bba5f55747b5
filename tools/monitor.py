"""`cdpr-gateway monitor`: a terminal view of running gateways, over zenoh (read-only).

It follows the live robots (their liveliness tokens ``cdpr/<robot>/alive``) and watches
one — the one asked for, else the first live one; keys 1–9 switch to another, ``n`` to the
next. For the watched robot it asks ``cdpr/<robot>/info`` once (cable names, tension
boxes), subscribes to ``state``, ``cables``, ``events`` and ``diag/cycle``, and redraws with
rich: mode and pose, one tension bar per cable inside its box with the desired tension
marked, FK residuals, the last events, and the cycle's timing. :class:`View` holds what was
received (pure, testable); :func:`render` draws it.
"""

from __future__ import annotations

import json
import select
import sys
import termios
import threading
import time
import tty
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import zenoh
from rich.console import Console, Group
from rich.live import Live
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from gateway.profile.schema import ZenohSettings
from gateway.telemetry.discovery import wait_for_robots
from gateway.telemetry.session import open_session

BAR = 30
"""Characters of a tension bar (t_min at the left end, t_max at the right)."""


@dataclass
class View:
    info: dict[str, Any]
    state: dict[str, Any] | None = None
    cables: dict[str, Any] | None = None
    diag: dict[str, Any] | None = None
    events: deque[dict[str, Any]] = field(default_factory=lambda: deque(maxlen=8))
    received: int = 0
    robots: list[str] = field(default_factory=list)
    """Every live robot (the watched one among them), in key order."""
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def apply(self, topic: str, payload: dict[str, Any]) -> None:
        """Take one message (zenoh threads call this)."""
        with self._lock:
            self.received += 1
            if topic == "state":
                self.state = payload
            elif topic == "cables":
                self.cables = payload
            elif topic == "diag/cycle":
                self.diag = payload
            elif topic == "events":
                self.events.append(payload)


def tension_bar(t: float | None, desired: float | None, lo: float, hi: float) -> Text:
    """``[####|....]``: filled to t within [lo, hi], ``|`` at the desired tension; red
    outside the box."""
    if t is None:
        return Text("[" + "?" * BAR + "]", style="yellow")
    fill = round((min(max(t, lo), hi) - lo) / (hi - lo) * BAR)
    mark = None if desired is None else round((min(max(desired, lo), hi) - lo) / (hi - lo) * BAR)
    chars = ["#" if k < fill else "." for k in range(BAR)]
    if mark is not None:
        chars[min(mark, BAR - 1)] = "|"
    style = "red" if not lo <= t <= hi else "green"
    return Text("[" + "".join(chars) + "]", style=style)


def render(view: View) -> Group:
    with view._lock:
        state, cables, diag = view.state, view.cables, view.diag
        events = list(view.events)
    info = view.info
    head = Text(f"{info['robot']}  ", style="bold")
    if len(view.robots) > 1:
        head.append(
            "  ".join(
                f"[{k}] {name}" if name != info["robot"] else f"[{k}] <{name}>"
                for k, name in enumerate(view.robots, start=1)
            )
            + "   (keys 1-9, n: switch)\n"
        )
    if state is None:
        head.append("waiting for state…", style="yellow")
    else:
        head.append(f"{state['mode']}", style="bold cyan")
        head.append(f"  tick {state['tick']}  progress {state['progress']:.0%}")
        pose = ", ".join(
            f"{n}={v:+.4f}" if v is not None else f"{n}=?"
            for n, v in zip(info["pose_names"], state["pose_estimate"], strict=False)
        )
        head.append(f"\npose estimate  {pose}")
    table = Table(expand=False, box=None)
    for column in ("cable", "tension (box)", "N", "desired", "residual mm", "health"):
        table.add_column(column)
    boxes = {c["name"]: (c["t_min_N"], c["t_max_N"]) for c in info["cables"]}
    for c in (cables or {}).get("cables", []):
        lo, hi = boxes[c["name"]]
        t, d = c["tension_measured_N"], c["tension_desired_N"]
        residual = c["residual_m"]
        health = "dropped" if not c["active"] else ("torque view" if c["degraded"] else "ok")
        table.add_row(
            c["name"],
            tension_bar(t, d, lo, hi),
            "?" if t is None else f"{t:7.1f}",
            "?" if d is None else f"{d:7.1f}",
            "?" if residual is None else f"{residual * 1e3:+.2f}",
            health,
        )
    timing = Text("")
    if diag is not None:
        compute = diag["timing"].get("compute", {})
        timing = Text(
            f"ticks {diag['ticks']}  overruns {diag['overruns']}  missed frames "
            f"{diag['missed_frames']}  dropped telemetry {diag['dropped_telemetry']}  "
            f"compute p50 {compute.get('median_us', 0):.0f} µs "
            f"p99 {compute.get('p99_us', 0):.0f} µs"
        )
    log = Text("\n".join(f"{e['time_s']:.3f} {e['kind']:7s} {e['message']}" for e in events))
    return Group(
        Panel(head, title="cdpr-gateway monitor"),
        table,
        Panel(log or Text("no events yet"), title="events"),
        timing,
    )


class _Live:
    """The live robots, kept by a liveliness subscriber (zenoh threads call it)."""

    def __init__(self, session: zenoh.Session) -> None:
        self._lock = threading.Lock()
        self._names: set[str] = set()
        self.subscriber = session.liveliness().declare_subscriber(
            "cdpr/*/alive", self._on_token, history=True
        )

    def _on_token(self, sample: zenoh.Sample) -> None:
        name = str(sample.key_expr).split("/")[1]
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._names.add(name)
            else:
                self._names.discard(name)

    def names(self) -> list[str]:
        with self._lock:
            return sorted(self._names)


class _Watch:
    """The subscriptions of the watched robot."""

    def __init__(self, session: zenoh.Session, robot: str, timeout_s: float) -> None:
        replies = list(session.get(f"cdpr/{robot}/info", timeout=timeout_s))
        answers = [r.ok for r in replies if r.ok is not None]
        if not answers:
            raise RuntimeError(f"the gateway of robot {robot!r} does not answer on info")
        self.view = view = View(json.loads(answers[0].payload.to_string()))
        self.subscribers = [
            session.declare_subscriber(
                f"cdpr/{robot}/{topic}",
                lambda s, t=topic: view.apply(t, json.loads(s.payload.to_string())),
            )
            for topic in ("state", "cables", "events", "diag/cycle")
        ]

    def close(self) -> None:
        for sub in self.subscribers:
            sub.undeclare()


class _Keys:
    """Single key presses from a terminal (cbreak mode, restored on close); none from a
    pipe."""

    def __init__(self) -> None:
        self._saved = None
        if sys.stdin.isatty():
            self._saved = termios.tcgetattr(sys.stdin)
            tty.setcbreak(sys.stdin)

    def read(self) -> str | None:
        if self._saved is None or not select.select([sys.stdin], [], [], 0)[0]:
            return None
        return sys.stdin.read(1)

    def close(self) -> None:
        if self._saved is not None:
            termios.tcsetattr(sys.stdin, termios.TCSADRAIN, self._saved)


def _switch(key: str | None, robots: list[str], current: str) -> str:
    """The robot key ``key`` selects (1–9: by position, n: the next one)."""
    if key is None or not robots:
        return current
    if key.isdigit() and 1 <= int(key) <= len(robots):
        return robots[int(key) - 1]
    if key == "n":
        k = robots.index(current) if current in robots else -1
        return robots[(k + 1) % len(robots)]
    return current


def run_monitor(
    robot: str | None,
    connect: list[str],
    duration_s: float | None,
    console: Console | None = None,
    refresh_hz: float = 10.0,
    settings: ZenohSettings | None = None,
    wait_s: float = 10.0,
) -> View:
    """Watch ``robot`` (None: the first live robot; keys switch) until Ctrl-C (or
    ``duration_s``); returns what was seen of the robot watched last. NoGatewayError when no
    gateway appears within ``wait_s``."""
    session = open_session([], connect, settings)
    keys = _Keys()
    try:
        live = _Live(session)
        current = robot or wait_for_robots(session, robot, connect, wait_s)[0]
        if robot is not None:
            wait_for_robots(session, robot, connect, wait_s)
        watch = _Watch(session, current, wait_s)
        end = None if duration_s is None else time.monotonic() + duration_s
        with Live(render(watch.view), console=console, refresh_per_second=refresh_hz) as screen:
            try:
                while end is None or time.monotonic() < end:
                    time.sleep(1.0 / refresh_hz)
                    watch.view.robots = live.names()
                    chosen = _switch(keys.read(), watch.view.robots, current)
                    if chosen != current:
                        watch.close()
                        watch, current = _Watch(session, chosen, wait_s), chosen
                        watch.view.robots = live.names()
                    screen.update(render(watch.view))
            except KeyboardInterrupt:
                pass
        watch.close()
        live.subscriber.undeclare()
        return watch.view
    finally:
        keys.close()
        session.close()
