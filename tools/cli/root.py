"""The `cdpr-gateway` command line (typer: typed options, nested subcommands, help for free).

Exit codes: 0 success, 1 the answer is "no" (invalid profile, FK not converged),
2 bad usage (a flag value that does not fit the profile).
"""

from __future__ import annotations

import sys

import typer

from tools.cli.bench import bench_app
from tools.cli.can import can_app
from tools.cli.commission import commission_app
from tools.cli.daemon import daemon_app
from tools.cli.faults import faults_app
from tools.cli.model import busload_app, kin_app, profile_app
from tools.cli.site import site_app

app = typer.Typer(
    no_args_is_help=True,
    add_completion=False,
    help="Hardware-in-the-loop winch gateway for cable-driven parallel robots.",
)
app.add_typer(profile_app, name="profile")
app.add_typer(kin_app, name="kin")
app.add_typer(bench_app, name="bench")
app.add_typer(busload_app, name="busload")
app.add_typer(can_app, name="can")
app.add_typer(faults_app, name="faults")
app.add_typer(commission_app, name="commission")
app.registered_commands += daemon_app.registered_commands + site_app.registered_commands


def main() -> None:
    # one line at a time also into a pipe (a supervisor, a test reading the start line)
    sys.stdout.reconfigure(line_buffering=True)  # type: ignore[union-attr]
    app(prog_name="cdpr-gateway")
