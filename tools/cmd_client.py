"""`cdpr-gateway cmd NAME [JSON]`: one authorized command to a running gateway over zenoh.

The client waits (within its timeout) until the gateway's token is routed to it, then
queries. Nothing answering at once (no queryable matched yet: through a router the
gateway's declarations may trail its token) is asked again until the timeout; a query the
gateway received is never sent twice.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from gateway.profile.schema import ZenohSettings
from gateway.telemetry.auth import load_key, sign
from gateway.telemetry.discovery import NoGatewayError, choose_robot, wait_for_robots
from gateway.telemetry.session import open_session

UNMATCHED_S = 0.05
"""A query that ends sooner than this without a reply matched no gateway."""


def send_command(
    robot: str | None,
    name: str,
    args: dict[str, Any],
    connect: list[str],
    key_file: Path | None,
    timeout_s: float = 10.0,
    settings: ZenohSettings | None = None,
) -> dict[str, Any]:
    """The gateway's reply (``{"ok": ...}``), from ``robot`` or the one live robot; signed
    with ``key_file`` unless it is None (then the gateway refuses, which is what a monitor
    without the key gets). NoGatewayError when none appears; ValueError when ``robot`` is None
    and several are live."""
    key = load_key(key_file) if key_file is not None else None
    session = open_session([], connect, settings)
    try:
        end = time.monotonic() + timeout_s
        robot = choose_robot(wait_for_robots(session, robot, connect, timeout_s), robot)
        topic = f"cdpr/{robot}/cmd/{name}"
        while True:
            body = dict(args)
            if key is not None:
                body["auth"] = sign(key, name, args)  # a fresh nonce each time
            left = max(0.1, end - time.monotonic())
            started = time.monotonic()
            replies = list(session.get(topic, payload=json.dumps(body), timeout=left))
            for reply in replies:
                if reply.ok is not None:
                    return json.loads(reply.ok.payload.to_string())
            if replies or time.monotonic() - started > UNMATCHED_S or time.monotonic() > end:
                break
            time.sleep(UNMATCHED_S)
    finally:
        session.close()
    raise NoGatewayError(
        f"no gateway answered on {topic} via {', '.join(connect)} in {timeout_s:g} s"
    )
