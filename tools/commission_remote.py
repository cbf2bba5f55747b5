"""`cdpr-gateway commission ... --connect EP`: one procedure on a running daemon over zenoh.

The command is authorized (the command key); its progress and its report arrive on
``cdpr/<robot>/events`` (kinds ``progress`` and ``report``); a ``state`` event into fault
ends it with the daemon's reason. The daemon must be at rest with its pose known (ready or
holding): the operator enables, pretensions and homes it as on the real robot.
"""

from __future__ import annotations

import json
import queue
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from gateway.profile.schema import Robot
from gateway.telemetry.auth import default_key_path
from gateway.telemetry.session import open_session
from tools.cmd_client import send_command
from tools.commission import CommissionError, Session

REPORT_TIMEOUT_S = 3600.0


def commission_remote(
    robot: Robot,
    procedure: str,
    connect: list[str],
    payload: dict[str, Any] | None,
    progress: Callable[[str], None] | None = None,
    key_file: Path | None = None,
    timeout_s: float = REPORT_TIMEOUT_S,
) -> Session:
    """Run ``procedure`` on the daemon of ``robot`` reachable at ``connect`` (commands signed
    with ``key_file``, default the user's command key); its report."""
    events: queue.Queue[dict[str, Any]] = queue.Queue()
    session = open_session([], connect, robot.zenoh)
    subscriber = session.declare_subscriber(
        f"cdpr/{robot.name}/events", lambda s: events.put(json.loads(s.payload.to_string()))
    )
    started = time.monotonic()
    try:
        reply = send_command(
            robot.name,
            procedure,
            payload or {},
            connect,
            key_file or default_key_path(),
            60.0,
            robot.zenoh,
        )
        if not reply.get("ok"):
            raise CommissionError(reply.get("error", "refused"))
        out = Session(robot.name)
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            try:
                event = events.get(timeout=0.5)
            except queue.Empty:
                continue
            kind, message = event.get("kind"), event.get("message", "")
            if kind == "progress" and progress is not None:
                progress(message)
            elif kind == "report":
                report = json.loads(message)
                if report.get("procedure") == procedure:
                    out.reports.append(report)
            elif kind == "state" and "→ fault" in message:
                raise CommissionError(f"{procedure} ended in fault: {message}")
            elif kind == "state" and "→ ready" in message and out.reports:
                out.timings[procedure] = {"wall_s": round(time.monotonic() - started, 3)}
                return out
        raise CommissionError(f"{procedure}: no report within {timeout_s:g} s")
    finally:
        subscriber.undeclare()
        session.close()
