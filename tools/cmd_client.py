"""`cdpr-gateway cmd NAME [JSON]`: authorized commands to a running gateway over zenoh.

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

import zenoh

from gateway.profile.schema import ZenohSettings
from gateway.telemetry.auth import load_key, sign
from gateway.telemetry.discovery import NoGatewayError, choose_robot, wait_for_robots
from gateway.telemetry.session import open_session

UNMATCHED_S = 0.05
"""A query that ends sooner than this without a reply matched no gateway."""

RENEWALS_PER_TIMEOUT = 4
"""A held jog is renewed this many times per the gateway's ``jog_timeout_s``: a renewal
may come a quarter of it late (a loaded client, a router hop) before the dead man stops."""


class CommandClient:
    """One zenoh session to ``robot`` (or the one live robot) for several commands, each
    signed with the key in ``key_file`` unless it is None (then the gateway refuses, which
    is what a monitor without the key gets). NoGatewayError when none appears within
    ``timeout_s``; ValueError when ``robot`` is None and several are live."""

    def __init__(
        self,
        robot: str | None,
        connect: list[str],
        key_file: Path | None,
        timeout_s: float = 10.0,
        settings: ZenohSettings | None = None,
    ) -> None:
        self._key = load_key(key_file) if key_file is not None else None
        self._connect = connect
        self._session: zenoh.Session = open_session([], connect, settings)
        try:
            self.robot = choose_robot(
                wait_for_robots(self._session, robot, connect, timeout_s), robot
            )
        except BaseException:
            self._session.close()
            raise

    def __enter__(self) -> CommandClient:
        return self

    def __exit__(self, *_: object) -> None:
        self._session.close()

    def send(self, name: str, args: dict[str, Any], timeout_s: float) -> dict[str, Any]:
        """The gateway's reply to command ``name`` with ``args`` (``{"ok": ...}``)."""
        end = time.monotonic() + timeout_s
        topic = f"cdpr/{self.robot}/cmd/{name}"
        while True:
            body = dict(args)
            if self._key is not None:
                body["auth"] = sign(self._key, name, args)  # a fresh nonce each time
            left = max(0.1, end - time.monotonic())
            started = time.monotonic()
            replies = list(self._session.get(topic, payload=json.dumps(body), timeout=left))
            for reply in replies:
                if reply.ok is not None:
                    return json.loads(reply.ok.payload.to_string())
            if replies or time.monotonic() - started > UNMATCHED_S or time.monotonic() > end:
                break
            time.sleep(UNMATCHED_S)
        raise NoGatewayError(
            f"no gateway answered on {topic} via {', '.join(self._connect)} in {timeout_s:g} s"
        )

    def hold_jog(self, args: dict[str, Any], hold_s: float, timeout_s: float) -> dict[str, Any]:
        """Jog with ``args`` for ``hold_s`` seconds, as a held jog key: renewed within the
        gateway's dead-man time until then, then ``hold`` (the platform comes to rest).
        The reply: ``ok``, ``renewals`` taken, ``held_s``, the ``hold`` reply as ``stop``;
        and the ``error`` of the first refused renewal (a guard stopped the jog: it is not
        sent again) or ``interrupted`` (Ctrl-C, the key let go early)."""
        first = self.send("jog", args, timeout_s)
        if not first.get("ok"):
            return first
        every_s = first["result"]["jog_timeout_s"] / RENEWALS_PER_TIMEOUT
        started = time.monotonic()
        end = started + hold_s
        summary: dict[str, Any] = {"ok": True, "renewals": 0}
        try:
            while end - time.monotonic() > every_s:  # the last renewal lasts to the end
                time.sleep(every_s)
                reply = self.send("jog", args, timeout_s)
                if not reply.get("ok"):
                    summary.update(ok=False, error=reply.get("error", ""))
                    break
                summary["renewals"] += 1
            else:
                time.sleep(max(0.0, end - time.monotonic()))
        except KeyboardInterrupt:
            summary["interrupted"] = True
        summary["held_s"] = round(time.monotonic() - started, 3)
        summary["stop"] = self.send("hold", {}, timeout_s)
        return summary


def send_command(
    robot: str | None,
    name: str,
    args: dict[str, Any],
    connect: list[str],
    key_file: Path | None,
    timeout_s: float = 10.0,
    settings: ZenohSettings | None = None,
) -> dict[str, Any]:
    """The reply to one command (see :class:`CommandClient`), in a session of its own."""
    end = time.monotonic() + timeout_s
    with CommandClient(robot, connect, key_file, timeout_s, settings) as client:
        return client.send(name, args, max(0.1, end - time.monotonic()))
