"""`cdpr-gateway cmd NAME [JSON]`: one authorized command to a running gateway over zenoh."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import zenoh

from gateway.telemetry.auth import load_key, sign
from gateway.telemetry.session import zenoh_config


def send_command(
    robot: str,
    name: str,
    args: dict[str, Any],
    connect: list[str],
    key_file: Path | None,
    timeout_s: float = 10.0,
) -> dict[str, Any]:
    """The gateway's reply (``{"ok": ...}``); signed with ``key_file`` unless it is None
    (then the gateway refuses, which is what a monitor without the key gets)."""
    body = dict(args)
    if key_file is not None:
        body["auth"] = sign(load_key(key_file), name, args)
    session = zenoh.open(zenoh_config([], connect))
    try:
        replies = list(
            session.get(f"cdpr/{robot}/cmd/{name}", payload=json.dumps(body), timeout=timeout_s)
        )
    finally:
        session.close()
    for reply in replies:
        if reply.ok is not None:
            return json.loads(reply.ok.payload.to_string())
    return {"ok": False, "error": f"no gateway answered on cdpr/{robot}/cmd/{name} via {connect}"}
