"""`cdpr-gateway can ...`: CAN helpers."""

from __future__ import annotations

import sys
from typing import Annotated

import typer

from tools.cli.output import fail

can_app = typer.Typer(no_args_is_help=True, help="CAN helpers.")


@can_app.command("serve")
@can_app.command("serve")
def can_serve(
    channel: Annotated[str, typer.Argument(help="Virtual channel name to serve.")],
    port: Annotated[int, typer.Option(help="TCP port on 127.0.0.1 (0: a free one).")] = 0,
) -> None:
    """Serve virtual:CHANNEL to other processes on 127.0.0.1 until interrupted."""
    import signal
    import threading

    from drivers.serve import ServedBus

    try:
        served = ServedBus(f"virtual:{channel}", port)
    except OSError as error:
        fail(str(error), 1)
        return
    typer.echo(f"serving virtual:{channel} at {served.url}", err=False)
    sys.stdout.flush()
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    stop.wait()
    served.close()
