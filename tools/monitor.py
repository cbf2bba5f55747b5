"""`cdpr-gateway monitor`: a terminal view of a running gateway, over zenoh (read-only).

It asks ``cdpr/<robot>/info`` once (cable names, tension boxes), subscribes to ``state``,
``cables``, ``events`` and ``diag/cycle``, and redraws with rich: mode and pose, one tension
bar per cable inside its box with the desired tension marked, FK residuals, the last
events, and the cycle's timing. :class:`View` holds what was received (pure, testable);
:func:`render` draws it.
"""

from __future__ import annotations

import json
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import zenoh
from rich.console import Console, Group
from rich.live import Live
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from gateway.telemetry.session import zenoh_config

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


def run_monitor(
    robot: str,
    connect: list[str],
    duration_s: float | None,
    console: Console | None = None,
    refresh_hz: float = 10.0,
) -> View:
    """Watch until Ctrl-C (or ``duration_s``); returns what was seen."""
    session = zenoh.open(zenoh_config([], connect))
    try:
        replies = list(session.get(f"cdpr/{robot}/info", timeout=5.0))
        answers = [r.ok for r in replies if r.ok is not None]
        if not answers:
            raise RuntimeError(f"no gateway for robot {robot!r} answers on {connect}")
        view = View(json.loads(answers[0].payload.to_string()))
        subscribers = [
            session.declare_subscriber(
                f"cdpr/{robot}/{topic}",
                lambda s, t=topic: view.apply(t, json.loads(s.payload.to_string())),
            )
            for topic in ("state", "cables", "events", "diag/cycle")
        ]
        end = None if duration_s is None else time.monotonic() + duration_s
        with Live(render(view), console=console, refresh_per_second=refresh_hz) as live:
            try:
                while end is None or time.monotonic() < end:
                    time.sleep(1.0 / refresh_hz)
                    live.update(render(view))
            except KeyboardInterrupt:
                pass
        for sub in subscribers:
            sub.undeclare()
        return view
    finally:
        session.close()
