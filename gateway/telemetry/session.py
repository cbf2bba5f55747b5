"""One zenoh session per process (DESIGN §7), configured as its operator says.

Endpoints are the operator's (:mod:`gateway.telemetry.endpoints`): a router on another
machine, ``tls/host:port``. The defaults stay on this machine: ``tcp/127.0.0.1:7447``, and
multicast and gossip scouting off (every link is an endpoint someone wrote down). A process
that connects to one endpoint only (a router, or one gateway) is a client; one that
listens, or connects to several peers directly, is a peer. What secures a remote link is
zenoh's own — TLS with a CA, optionally mutual, and user/password authentication —
configured in the profile's ``zenoh:`` section or zenoh's own JSON5 file
(``--zenoh-config``); commands are HMAC-authorized on top, whatever the transport
(:mod:`gateway.telemetry.auth`).
"""

from __future__ import annotations

import json
from pathlib import Path

import zenoh

from gateway.profile.schema import ZenohSettings
from gateway.telemetry.endpoints import DEFAULT_ENDPOINT, check_endpoint

__all__ = ["DEFAULT_ENDPOINT", "SessionError", "open_session", "zenoh_config"]


class SessionError(RuntimeError):
    """zenoh could not open the session (nothing to connect to, a refused certificate,
    a port in use); the message names the endpoints."""


def open_session(
    listen: list[str], connect: list[str], settings: ZenohSettings | None = None
) -> zenoh.Session:
    """:func:`zenoh_config` opened; ValueError for a bad setting, SessionError when zenoh
    refuses (a client fails at once when nothing answers on its endpoints)."""
    config = zenoh_config(listen, connect, settings)
    try:
        return zenoh.open(config)
    except Exception as error:  # zenoh raises its own ZError
        where = ", ".join(listen + connect) or "the endpoints of the zenoh config file"
        hint = ""
        if any(e.startswith(("tls/", "quic/")) for e in connect):
            hint = (
                "; a tls/ endpoint needs the CA that signed its certificate "
                "(zenoh.tls.root_ca_certificate, or --zenoh-config)"
            )
        reason = str(error).split("  at ")[0]
        raise SessionError(f"zenoh via {where}: {reason} (is it running?{hint})") from None


def zenoh_config(
    listen: list[str], connect: list[str], settings: ZenohSettings | None = None
) -> zenoh.Config:
    """The session's config: zenoh's own file first (``settings.config_file``; an empty
    endpoint list here keeps the file's), then the settings, then these endpoints.
    ValueError names a bad endpoint, or a tls/ listener without its certificate."""
    settings = settings or ZenohSettings()
    for kind, endpoints in (("listen", listen), ("connect", connect)):
        for endpoint in endpoints:
            check_endpoint(endpoint, f"zenoh {kind}")
    from_file = settings.config_file is not None
    config = zenoh.Config.from_file(str(settings.config_file)) if from_file else zenoh.Config()
    # a router routes to its clients, not between peers (zenoh 1.x: a peer's declarations
    # through a router reach no other peer); a client keeps one link, so a process that
    # connects to several peers directly stays a peer
    single = not listen and len(connect) == 1
    mode = settings.mode or json.loads(config.get_json("mode")) or ("client" if single else "peer")
    config.insert_json5("mode", json.dumps(mode))
    scouting = json.dumps(settings.multicast_scouting)
    config.insert_json5("scouting/multicast/enabled", scouting)
    config.insert_json5("scouting/gossip/enabled", scouting)
    for key, endpoints in (("listen", listen), ("connect", connect)):
        if endpoints or not from_file:
            config.insert_json5(f"{key}/endpoints", json.dumps(endpoints))
    if settings.tls is not None:
        for key, value in settings.tls.model_dump(exclude_none=True).items():
            value = str(value) if isinstance(value, Path) else value
            config.insert_json5(f"transport/link/tls/{key}", json.dumps(value))
    auth = settings.auth
    if auth is not None and auth.user is not None and auth.password_file is not None:
        config.insert_json5("transport/auth/usrpwd/user", json.dumps(auth.user))
        password = auth.password_file.read_text(encoding="utf-8").strip()
        config.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
    if auth is not None and auth.dictionary_file is not None:
        path = json.dumps(str(auth.dictionary_file))
        config.insert_json5("transport/auth/usrpwd/dictionary_file", path)
    _check_tls(config)
    return config


def listen_endpoints(config: zenoh.Config) -> list[str]:
    """The endpoints ``config`` listens on (a plain list however the file wrote them)."""
    value = json.loads(config.get_json("listen/endpoints"))
    if isinstance(value, dict):  # per mode: {"router": [...], "peer": [...]}
        mode = json.loads(config.get_json("mode")) or "peer"
        value = value.get(mode, [])
    return list(value or [])


def _check_tls(config: zenoh.Config) -> None:
    if not any(e.startswith(("tls/", "quic/")) for e in listen_endpoints(config)):
        return
    for key in ("listen_certificate", "listen_private_key"):
        if json.loads(config.get_json(f"transport/link/tls/{key}")) is None:
            raise ValueError(
                f"zenoh listen: a tls/ endpoint needs zenoh.tls.{key} (a PEM file; "
                "see README, Several robots, one router)"
            )
