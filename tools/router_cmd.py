"""`cdpr-gateway router`: a zenoh router for a site (zenoh-python in router mode).

Gateways, monitors, recorders and commissioning tools on several machines connect to it
(``--zenoh-connect`` / ``--connect``) instead of to each other; it routes their
publications, queries and liveliness tokens. ``zenohd`` does the same where it is
installed; this one needs nothing but the gateway's own dependencies.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable

from gateway.profile.schema import ZenohSettings
from gateway.telemetry.endpoints import exposure_warnings
from gateway.telemetry.session import listen_endpoints, open_session, zenoh_config


def run_router(
    listen: list[str],
    settings: ZenohSettings,
    duration_s: float | None,
    echo: Callable[[str], None],
) -> None:
    """Route until SIGINT/SIGTERM (or ``duration_s``)."""
    router = settings.model_copy(update={"mode": "router"})
    config = zenoh_config(listen, [], router)
    endpoints = listen_endpoints(config)
    for line in exposure_warnings(endpoints):
        echo(line)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    session = open_session(listen, [], router)
    try:
        echo(f"zenoh router {session.zid()} listening on {', '.join(endpoints)}")
        stop.wait(duration_s)
    finally:
        session.close()
