"""The processes and their clients: `run` (the gateway), `sim` (the emulator), `cmd`,
`monitor`, `replay`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from gateway.profile.schema import Robot
from tools.cli.options import (
    SITE_SEED,
    ClientRobotOpt,
    ConnectOpt,
    CpusOpt,
    EmulatorSeedOpt,
    JsonOpt,
    ProfileOpt,
    RtPriorityOpt,
    ZenohConfigOpt,
    client_zenoh,
    cycle_scheduling,
    emulator_scheduling,
    load_calibrated,
    load_model,
)
from tools.cli.output import fail, say

daemon_app = typer.Typer()
"""Holds the top-level commands of this family (registered on the root app)."""


@daemon_app.command("run")
def run_cmd(
    profile: ProfileOpt = Path("profiles/ipanema1.yaml"),
    can: Annotated[
        list[str] | None,
        typer.Option("--can", help="Bus URL per profile bus (default: the embedded emulator)."),
    ] = None,
    zenoh_listen: Annotated[
        list[str] | None, typer.Option(help="zenoh endpoint to listen on [tcp/127.0.0.1:7447].")
    ] = None,
    zenoh_connect: Annotated[
        list[str] | None, typer.Option(help="zenoh endpoint to connect to (a router).")
    ] = None,
    zenoh_config: ZenohConfigOpt = None,
    rate: Annotated[
        float | None, typer.Option(min=10, max=5000, help="Cycle rate, Hz (default the profile's).")
    ] = None,
    robot: Annotated[str | None, typer.Option(help="Robot name (default the profile's).")] = None,
    key_file: Annotated[
        Path | None, typer.Option(help="Command key (default ~/.config/cdpr-gateway/command.key).")
    ] = None,
    state_every: Annotated[int, typer.Option(min=1, help="Publish state every N ticks.")] = 1,
    cables_every: Annotated[int, typer.Option(min=1, help="Publish cables every N ticks.")] = 10,
    seed: EmulatorSeedOpt = SITE_SEED,
    duration: Annotated[float | None, typer.Option(help="Stop after this many s.")] = None,
    record: Annotated[Path, typer.Option(help="Directory for the MCAP recording.")] = Path("runs"),
    no_record: Annotated[bool, typer.Option("--no-record", help="Do not record.")] = False,
    cpus: CpusOpt = "auto",
    rt_priority: RtPriorityOpt = "auto",
    rate_check: Annotated[
        bool,
        typer.Option(
            help="Rehearse the tick and refuse (--rate) or lower the rate to leave 40 % free; "
            "--no-rate-check keeps the rate as given (the bus budget still binds it)."
        ),
    ] = True,
    calibration: Annotated[
        Path | None,
        typer.Option(help="Calibration record (default <profile>.calibration.yaml beside it)."),
    ] = None,
) -> None:
    """The gateway daemon: the cycle on zenoh (embedded emulator unless --can)."""
    import asyncio

    from gateway.daemon import DaemonOptions, DaemonStartError, serve
    from gateway.realtime import RealtimeError, check_realtime
    from gateway.telemetry.session import DEFAULT_ENDPOINT
    from tools.rate_fit import RATES_HZ, RateError, choose_rate

    profile_robot, calibration_record = load_calibrated(profile, calibration)
    refuse_unsound(profile, profile_robot)
    surveyed = load_model(profile, calibrated=False).profile
    if robot is not None:
        profile_robot = profile_robot.model_copy(update={"name": robot})
        surveyed = surveyed.model_copy(update={"name": robot})
    scheduling = cycle_scheduling(cpus, rt_priority)
    try:  # before the rate fit, which rehearses the tick with this scheduling
        check_realtime(*scheduling)
    except RealtimeError as error:
        fail(str(error), 1)
    if rate_check:
        say(
            f"measuring this machine's tick on {profile_robot.name} (rate fit: lockstep, "
            "then real time) ..."
        )
    try:
        choice = choose_rate(
            profile_robot,
            rate,
            embedded=not can,
            rehearse=rate_check,
            realtime=True,
            scheduling=scheduling,
        )
    except RateError as error:
        fail(str(error), 2)
    settings = profile_robot.zenoh
    if zenoh_config is not None:
        if not zenoh_config.is_file():
            fail(f"--zenoh-config: no file at {zenoh_config}", 2)
        settings = settings.model_copy(update={"config_file": zenoh_config})
    connect = zenoh_connect if zenoh_connect is not None else settings.connect or []
    listen = zenoh_listen if zenoh_listen is not None else settings.listen
    if listen is None:
        listen = [] if connect or settings.config_file else [DEFAULT_ENDPOINT]
    options = DaemonOptions(
        profile_robot,
        can or [],
        choice.rate_hz,
        listen,
        connect,
        key_file,
        seed,
        state_every,
        cables_every,
        duration,
        None if no_record else record,
        *scheduling,
        rate_why=choice.why,
        tick_p99_s=choice.tick_p99_s,
        zenoh=settings,
        calibration=calibration_record,
        surveyed=surveyed,
        calibration_source=lambda: _reread(profile, calibration, robot),
        link_check=rate_check,
        lower_rates_hz=[r for r in RATES_HZ if r < choice.rate_hz] if rate is None else [],
    )
    try:
        code = asyncio.run(serve(options, say))
    except DaemonStartError as error:
        fail(str(error), error.code)
    raise typer.Exit(code)


def refuse_unsound(path: Path, robot: Robot) -> None:
    """Exit 1 listing every error `profile check` finds on the robot itself (a home pose
    where two cables touch, t_max at the breaking load, ...): such a profile never starts."""
    from gateway.profile.issues import ProfileError
    from gateway.profile.sanity import robot_issues
    from gateway.robot import RobotModel

    errors = [i for i in robot_issues(RobotModel.from_profile(robot)) if i.severity == "error"]
    if errors:
        fail(f"{ProfileError(str(path), errors)}\n(`cdpr-gateway profile check` says why)", 1)


def _reread(profile: Path, calibration: Path | None, name: str | None) -> Robot:
    """The profile merged with its calibration record, read again (reload_calibration)."""
    from gateway.profile.calibration import load_calibrated as merge
    from gateway.profile.loader import load_profile

    merged, _ = merge(profile, load_profile(profile), calibration)
    return merged if name is None else merged.model_copy(update={"name": name})


@daemon_app.command("cmd")
def cmd_cmd(
    name: Annotated[str, typer.Argument(help="enable, pretension, move_to, jog, stop, ...")],
    payload: Annotated[
        str, typer.Argument(help="Arguments as JSON, e.g. '{\"pose\": [...]}'")
    ] = "{}",
    robot: ClientRobotOpt = None,
    connect: ConnectOpt = None,
    zenoh_config: ZenohConfigOpt = None,
    key_file: Annotated[
        Path | None, typer.Option(help="Command key (default ~/.config/cdpr-gateway/command.key).")
    ] = None,
    timeout: Annotated[float, typer.Option(min=0.1, max=600)] = 30.0,
    hold: Annotated[
        float | None,
        typer.Option(
            min=0.0,
            max=600,
            help="jog only: keep the jog going this many seconds (renewed within the "
            "dead-man time, as a held key), then hold. Ctrl-C lets go early.",
        ),
    ] = None,
) -> None:
    """Send one authorized command; prints the reply JSON (exit 1 if refused or no gateway
    appears)."""
    from gateway.telemetry.auth import AuthError, default_key_path
    from gateway.telemetry.discovery import NoGatewayError
    from gateway.telemetry.session import SessionError
    from tools.cmd_client import CommandClient

    if hold is not None and name != "jog":
        fail(f"--hold {hold:g} applies to jog only, not {name}", 2)
    try:
        args = json.loads(payload)
    except json.JSONDecodeError as error:
        fail(f"payload is not JSON: {error.msg} at char {error.pos}", 2)
    if not isinstance(args, dict):
        fail("payload must be a JSON object", 2)
    endpoints, settings = client_zenoh(connect, zenoh_config)
    try:
        with CommandClient(
            robot, endpoints, key_file or default_key_path(), timeout, settings
        ) as client:
            if hold is None:
                reply = client.send(name, args, timeout)
            else:
                reply = client.hold_jog(args, hold, timeout)
    except (AuthError, ValueError) as error:
        fail(str(error), 2)
    except (NoGatewayError, SessionError) as error:
        fail(str(error), 1)
    typer.echo(json.dumps(reply))
    raise typer.Exit(0 if reply.get("ok") else 1)


@daemon_app.command("replay")
def replay_cmd(
    file: Annotated[Path, typer.Argument(help="An MCAP file of `cdpr-gateway run`.")],
    png: Annotated[Path | None, typer.Option(help="Plot tensions, lengths, pose here.")] = None,
    as_json: JsonOpt = False,
) -> None:
    """Summary of a recorded run (also of a killed one); --png plots it."""
    from tools.replay import plot, summarize

    if not file.is_file():
        fail(f"{file}: no such file", 2)
    summary = summarize(file)
    if png is not None:
        plot(file, png)
        summary["png"] = str(png)
    if as_json:
        typer.echo(json.dumps(summary))
        return
    typer.echo(
        f"{file}: {summary['duration_s']:.2f} s, messages {summary['messages']}, "
        f"modes {' → '.join(summary['modes'])}"
    )
    for name in summary["tension_min_N"]:
        typer.echo(
            f"  {name}: tension {summary['tension_min_N'][name]:.1f} – "
            f"{summary['tension_max_N'][name]:.1f} N"
        )
    typer.echo(
        f"  max |pose command − estimate| {summary['max_command_estimate_gap_m'] * 1e3:.2f} mm"
    )
    for line in summary["injected"]:
        typer.echo(f"  injected: {line}")
    for line in summary["faults"]:
        typer.echo(f"  fault: {line}")
    for line in summary["warnings"]:
        typer.echo(f"  warning: {line}")


@daemon_app.command("monitor")
def monitor_cmd(
    robot: ClientRobotOpt = None,
    connect: ConnectOpt = None,
    zenoh_config: ZenohConfigOpt = None,
    duration: Annotated[float | None, typer.Option(help="Stop after this many s.")] = None,
) -> None:
    """Watch running gateways (read-only): mode, pose, tension bars, events, timing; keys
    1-9 and n switch between the live robots."""
    from gateway.telemetry.discovery import NoGatewayError
    from tools.monitor import run_monitor

    endpoints, settings = client_zenoh(connect, zenoh_config)
    try:
        run_monitor(robot, endpoints, duration, settings=settings)
    except (RuntimeError, ValueError, NoGatewayError) as error:
        fail(str(error), 1)


@daemon_app.command("sim")
def sim_cmd(
    profile: ProfileOpt,
    can: Annotated[
        list[str] | None,
        typer.Option("--can", help="Bus URL per profile bus, in order (default the profile's)."),
    ] = None,
    serve: Annotated[
        bool, typer.Option(help="Serve the virtual buses to other processes on this machine.")
    ] = False,
    serve_over: Annotated[
        str,
        typer.Option(
            help="How --serve offers them: unix (AF_UNIX seqpacket sockets, SocketCAN frame "
            "layout) or remote (python-can-remote websocket on 127.0.0.1)."
        ),
    ] = "unix",
    zenoh_listen: Annotated[
        list[str] | None, typer.Option(help="zenoh endpoint to listen on (tcp/127.0.0.1:PORT).")
    ] = None,
    zenoh_connect: Annotated[
        list[str] | None, typer.Option(help="zenoh endpoint to connect to.")
    ] = None,
    seed: EmulatorSeedOpt = SITE_SEED,
    duration: Annotated[float | None, typer.Option(help="Stop after this many s.")] = None,
    rate: Annotated[
        float | None, typer.Option(min=10, max=5000, help="Cycle rate, Hz (default the profile's).")
    ] = None,
    cpus: Annotated[
        str,
        typer.Option(
            "--cpus",
            help="Pin the emulator (all its threads) to these CPUs; auto: all but the last "
            "(the cycle's) when there are two or more; none.",
        ),
    ] = "auto",
    rt_priority: Annotated[
        str,
        typer.Option(
            "--rt-priority",
            help="Run the emulator (all its threads) SCHED_FIFO at this priority; auto (the "
            "default): 40, below the cycle's, when pinned and permitted; off.",
        ),
    ] = "auto",
) -> None:
    """Run the emulator in real time as its own process (faults over zenoh)."""
    import asyncio

    from gateway.profile.canplan import with_rate, with_urls
    from gateway.realtime import RealtimeError
    from gateway.telemetry.session import SessionError
    from tools import sim_cmd as sim

    robot = load_model(profile, calibrated=False).profile  # the robot as built, not as calibrated
    try:
        if can:
            robot = with_urls(robot, can)
        if rate is not None:
            robot = with_rate(robot, rate)
        asyncio.run(
            sim.run_sim(
                robot,
                seed,
                serve_over if serve else None,
                zenoh_listen or [],
                zenoh_connect or [],
                duration,
                say,
                *emulator_scheduling(cpus, rt_priority),
            )
        )
    except (ValueError, RealtimeError) as error:
        fail(str(error), 2)
    except SessionError as error:
        fail(str(error), 1)
