"""A site of several robots: `router` (one zenoh router) and `record` (a recorder
elsewhere)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from tools.cli.options import ConnectOpt, ZenohConfigOpt, client_zenoh
from tools.cli.output import fail

site_app = typer.Typer()
"""Holds the top-level commands of this family (registered on the root app)."""


def _echo(line: str) -> None:
    typer.echo(line)
    sys.stdout.flush()


@site_app.command("router")
def router_cmd(
    listen: Annotated[
        list[str] | None,
        typer.Option(help="Endpoint to listen on (repeat) [tcp/127.0.0.1:7447]."),
    ] = None,
    zenoh_config: ZenohConfigOpt = None,
    duration: Annotated[float | None, typer.Option(help="Stop after this many s.")] = None,
) -> None:
    """A zenoh router: gateways, monitors and recorders on several machines meet here."""
    from tools.router_cmd import run_router

    endpoints, settings = client_zenoh(listen, zenoh_config)
    try:
        run_router(endpoints, settings, duration, _echo)
    except ValueError as error:
        fail(str(error), 2)
    except Exception as error:  # zenoh's own ZError (a port in use, a bad certificate)
        fail(f"zenoh router on {', '.join(endpoints)}: {error}", 1)


@site_app.command("record")
def record_cmd(
    out_dir: Annotated[Path, typer.Argument(help="Directory for the MCAP files.")],
    robot: Annotated[
        list[str] | None, typer.Option(help="Robot to record (repeat; default: every live one).")
    ] = None,
    connect: ConnectOpt = None,
    zenoh_config: ZenohConfigOpt = None,
    duration: Annotated[float | None, typer.Option(help="Stop after this many s.")] = None,
) -> None:
    """Record remote robots' telemetry to MCAP (one file per robot, the daemon's channels)."""
    from tools.record_cmd import record

    endpoints, settings = client_zenoh(connect, zenoh_config)
    try:
        record(endpoints, out_dir, robot, duration, settings, _echo)
    except ValueError as error:
        fail(str(error), 2)
