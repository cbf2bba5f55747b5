"""The `cdpr-gateway` command line (typer: typed options, nested subcommands, help for free).

Exit codes: 0 success, 1 the answer is "no" (invalid profile, FK not converged),
2 bad usage (a flag value that does not fit the profile).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated, Any, NoReturn

import numpy as np
import typer

from gateway.profile.loader import ProfileError, load_profile
from gateway.robot import RobotModel
from tools import kin as kin_cmd
from tools import profile_cmd
from tools.bench import bench_model

app = typer.Typer(
    no_args_is_help=True,
    add_completion=False,
    help="Hardware-in-the-loop winch gateway for cable-driven parallel robots.",
)
profile_app = typer.Typer(no_args_is_help=True, help="Validate robot profiles.")
kin_app = typer.Typer(no_args_is_help=True, help="Kinematics and statics of a profile.")
bench_app = typer.Typer(no_args_is_help=True, help="Benchmarks (median/p99/max µs).")
app.add_typer(profile_app, name="profile")
app.add_typer(kin_app, name="kin")
busload_app = typer.Typer(help="CAN bus load: frame lengths, per-bus budget of a profile.")
app.add_typer(bench_app, name="bench")
app.add_typer(busload_app, name="busload")

ProfileOpt = Annotated[Path, typer.Option("--profile", "-p", help="Robot profile YAML.")]
PoseOpt = Annotated[
    str | None, typer.Option(help="Pose x,y,z,a,b,c (as many as the DOF); default the home pose.")
]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON object.")]


def _fail(message: str, code: int) -> NoReturn:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


def _model(path: Path) -> RobotModel:
    try:
        return RobotModel.from_profile(load_profile(path))
    except ProfileError as error:
        _fail(str(error), 1)
        raise  # unreachable, for the type checker


def _pose(model: RobotModel, text: str | None, flag: str = "--pose") -> np.ndarray:
    if text is None:
        return model.home_pose.copy()
    return kin_cmd.parse_vector(flag, text, model.pattern.pose_names)


def _emit(data: dict[str, Any], as_json: bool) -> None:
    if as_json:
        typer.echo(json.dumps(data))
        return
    for key, value in data.items():
        if isinstance(value, list) and value and isinstance(value[0], list):
            typer.echo(f"{key}:")
            for row in value:
                typer.echo(f"  {_row(row)}")
        elif isinstance(value, list) and value and isinstance(value[0], float | None):
            typer.echo(f"{key}: {_row(value)}")
        else:
            typer.echo(f"{key}: {value}")


def _row(values: list[float | None]) -> str:
    return "[" + ", ".join("null" if v is None else f"{v:.6g}" for v in values) + "]"


@profile_app.command("check")
def profile_check(file: Path, as_json: JsonOpt = False) -> None:
    """Validate FILE (schema and physics) and print a summary; exit 1 if invalid."""
    summary, issues = profile_cmd.check(str(file))
    errors = [i for i in issues if i.severity == "error"]
    if as_json:
        typer.echo(
            json.dumps(
                {
                    "valid": not errors,
                    "summary": summary,
                    "issues": [
                        {
                            "severity": i.severity,
                            "path": i.path,
                            "line": i.line,
                            "rule": i.rule,
                            "value": i.value,
                        }
                        for i in issues
                    ],
                },
                default=str,
            )
        )
    else:
        typer.echo(profile_cmd.render(summary, issues))
    if errors:
        raise typer.Exit(1)


def _guard(run: Any) -> None:
    try:
        run()
    except kin_cmd.UsageError as error:
        _fail(str(error), 2)


@kin_app.command("ik")
def kin_ik(profile: ProfileOpt, pose: PoseOpt = None, as_json: JsonOpt = False) -> None:
    """Cable lengths and structure matrix at a pose."""
    model = _model(profile)
    _guard(lambda: _emit(kin_cmd.ik(model, _pose(model, pose)), as_json))


@kin_app.command("fk")
def kin_fk(
    profile: ProfileOpt,
    lengths: Annotated[str, typer.Option(help="Measured cable lengths l1,...,lN in m.")],
    pose: Annotated[str | None, typer.Option(help="Initial guess; default home.")] = None,
    as_json: JsonOpt = False,
) -> None:
    """Pose from cable lengths (Levenberg–Marquardt); exit 1 if it does not converge."""
    model = _model(profile)
    out: dict[str, Any] = {}

    def run() -> None:
        values = kin_cmd.parse_vector("--lengths", lengths, count=model.n_cables)
        out.update(kin_cmd.fk(model, values, _pose(model, pose)))
        _emit(out, as_json)

    _guard(run)
    if not out.get("converged"):
        raise typer.Exit(1)


@kin_app.command("td")
def kin_td(
    profile: ProfileOpt,
    pose: PoseOpt = None,
    wrench: Annotated[
        str | None, typer.Option(help="Applied wrench (fx,fy,fz,mx,my,mz; as many as the DOF).")
    ] = None,
    no_gravity: Annotated[bool, typer.Option("--no-gravity")] = False,
    method: Annotated[str, typer.Option(help="osqp | closed-form")] = "osqp",
    target: Annotated[str, typer.Option(help="min-norm | middle (OSQP objective)")] = "min-norm",
    exclude: Annotated[list[str] | None, typer.Option(help="Cable to leave out (repeat).")] = None,
    as_json: JsonOpt = False,
) -> None:
    """Tension distribution at a pose: min ‖t‖² s.t. A^T t + w = 0, t in the box."""
    model = _model(profile)

    def run() -> None:
        if method not in ("osqp", "closed-form"):
            raise kin_cmd.UsageError(f"--method: expected osqp or closed-form, got {method!r}")
        if target not in ("min-norm", "middle"):
            raise kin_cmd.UsageError(f"--target: expected min-norm or middle, got {target!r}")
        w = (
            None
            if wrench is None
            else kin_cmd.parse_vector("--wrench", wrench, model.pattern.wrench_names)
        )
        _emit(
            kin_cmd.td(model, _pose(model, pose), w, not no_gravity, method, target, exclude or []),
            as_json,
        )

    _guard(run)


@kin_app.command("wfw")
def kin_wfw(
    profile: ProfileOpt,
    pose: PoseOpt = None,
    grid: Annotated[
        str | None,
        typer.Option(help="Map axes, e.g. x=-1:1:21,y=-1:1:21; the other coordinates from --pose."),
    ] = None,
    png: Annotated[Path | None, typer.Option(help="Plot a 2-axis slice to this PNG.")] = None,
    as_json: JsonOpt = False,
) -> None:
    """Wrench-feasible workspace: membership of a pose, or a map over a grid."""
    from tools import workspace

    model = _model(profile)

    def run() -> None:
        base = _pose(model, pose)
        if grid is None:
            if png is not None:
                raise kin_cmd.UsageError("--png: needs --grid")
            _emit(kin_cmd.wfw_point(model, base), as_json)
            return
        axes = workspace.parse_grid(grid, model.pattern.pose_names)
        if png is not None and len(axes) != 2:
            raise kin_cmd.UsageError("--png: needs a grid of exactly 2 axes")
        feasible, margin = workspace.feasibility_map(model, base, axes)
        if png is not None:
            workspace.plot_slice(model, axes, margin, base, png)
        _emit(
            {
                "pose": base.tolist(),
                "grid": {
                    a.name: [float(a.values[0]), float(a.values[-1]), int(a.values.size)]
                    for a in axes
                },
                "points": int(feasible.size),
                "feasible_points": int(feasible.sum()),
                "feasible_fraction": float(feasible.mean()),
                "min_margin_N": float(np.nanmin(margin)) if feasible.any() else None,
                "png": None if png is None else str(png),
            },
            as_json,
        )

    _guard(run)


@busload_app.callback(invoke_without_command=True)
def busload_profile(
    ctx: typer.Context,
    profile: Annotated[Path | None, typer.Option("--profile", "-p", help="Robot profile.")] = None,
    as_json: JsonOpt = False,
) -> None:
    """Frames per cycle, µs per cycle, load and max rate of every bus of a profile."""
    from tools import busload_cmd

    if ctx.invoked_subcommand is not None:
        return
    if profile is None:
        _fail("busload: give --profile P, or use `busload frame`", 2)
    report = busload_cmd.profile_report(_model(profile).profile)
    if as_json:
        typer.echo(json.dumps(report))
    else:
        typer.echo(busload_cmd.render_profile(report))
    if not report["fits"]:
        raise typer.Exit(1)


@busload_app.command("frame")
def busload_frame(
    arbitration_id: Annotated[str, typer.Option("--id", help="Identifier, e.g. 0x181.")],
    data: Annotated[str, typer.Option(help="Payload as hex, e.g. 0011223344556677.")] = "",
    ext: Annotated[bool, typer.Option("--ext", help="29-bit identifier.")] = False,
    fd: Annotated[bool, typer.Option("--fd", help="CAN FD frame.")] = False,
    brs: Annotated[bool, typer.Option("--brs", help="FD bit-rate switch.")] = False,
    rtr: Annotated[bool, typer.Option("--rtr", help="Remote frame (classical).")] = False,
    dlc: Annotated[int | None, typer.Option(help="Payload length if not from --data.")] = None,
    bitrate: Annotated[int, typer.Option(help="Nominal bit rate, bit/s.")] = 1_000_000,
    data_bitrate: Annotated[int | None, typer.Option(help="FD data-phase bit rate.")] = None,
    as_json: JsonOpt = False,
) -> None:
    """Exact stuffed length (incl. 3-bit IFS), worst case and time of one frame."""
    from tools import busload_cmd

    def run() -> None:
        if brs and data_bitrate is None:
            raise kin_cmd.UsageError("--brs: needs --data-bitrate")
        report = busload_cmd.frame_report(
            busload_cmd.parse_id(arbitration_id),
            busload_cmd.parse_data(data),
            ext,
            fd,
            brs,
            rtr,
            dlc,
            bitrate,
            data_bitrate,
        )
        _emit(report, as_json)

    _guard(run)


CpusOpt = Annotated[
    str,
    typer.Option(
        "--cpus",
        help="Pin the cycle's thread to these CPUs (e.g. 1 or 2-3); auto: the last CPU when "
        "there are two or more; none.",
    ),
]
RtPriorityOpt = Annotated[
    str,
    typer.Option(
        "--rt-priority",
        help="Run the cycle's thread SCHED_FIFO at this priority (1-99); auto: 50 when "
        "permitted; off (the default: a spinning SCHED_FIFO thread starves whatever else "
        "wakes on its core).",
    ),
]


def _cpus(text: str | None) -> list[int] | None:
    from gateway.realtime import RealtimeError, parse_cpus

    if text is None:
        return None
    try:
        return parse_cpus(text)
    except RealtimeError as error:
        _fail(str(error), 2)


def _cycle_scheduling(cpus: str, rt_priority: str) -> tuple[list[int] | None, int | None]:
    """The cycle's --cpus/--rt-priority (auto, none/off or values); a fallback is said."""
    from gateway.realtime import RealtimeError, auto_cpus, auto_priority, parse_priority

    pinned = auto_cpus() if cpus == "auto" else None if cpus == "none" else _cpus(cpus)
    if rt_priority == "auto":
        priority, note = auto_priority()
        if note:
            typer.echo(note)
        return pinned, priority
    if rt_priority == "off":
        return pinned, None
    try:
        return pinned, parse_priority(rt_priority)
    except RealtimeError as error:
        _fail(str(error), 2)


def _stats_line(s: dict[str, float]) -> str:
    return (
        f"median {s['median_us']:8.1f} µs   p99 {s['p99_us']:8.1f} µs   max {s['max_us']:8.1f} µs"
    )


@bench_app.command("model")
def bench_model_cmd(
    profile: ProfileOpt = Path("profiles/ipanema1.yaml"),
    samples: Annotated[int, typer.Option(min=100, max=1_000_000)] = 3000,
    seed: int = 1,
    as_json: JsonOpt = False,
) -> None:
    """Median/p99/max µs of IK+A, FK warm start, TD with OSQP and TD closed form."""
    results = bench_model(_model(profile), samples, seed)
    if as_json:
        typer.echo(json.dumps(results))
        return
    for name, s in results.items():
        typer.echo(f"{name:16s} {_stats_line(s)}")


@bench_app.command("can")
def bench_can_cmd(
    winches: Annotated[int, typer.Option(min=1, max=63)] = 8,
    ticks: Annotated[int, typer.Option(min=100)] = 2000,
    remote_frames: Annotated[int, typer.Option(min=100)] = 5000,
    as_json: JsonOpt = False,
) -> None:
    """µs per CiA 402 exchange (8 winches, responding peer) and remote frames/s."""
    from tools.bench_can import bench_can

    results = bench_can(winches, ticks, remote_frames)
    if as_json:
        typer.echo(json.dumps(results))
        return
    for bus in ("virtual", "inproc"):
        typer.echo(
            f"exchange, {winches} winches, {bus:8s} "
            f"{_stats_line(results[f'exchange_{bus}'])}   missing frames "
            f"{results['missing_frames'][bus]}"
        )
    typer.echo(f"remote client → served bus  {results['remote']['frames_per_s']:.0f} frames/s")


@bench_app.command("sim")
def bench_sim_cmd(
    profile: ProfileOpt = Path("profiles/ipanema1.yaml"),
    seconds: Annotated[float, typer.Option(min=0.1, max=600)] = 2.0,
    seed: int = 1,
    as_json: JsonOpt = False,
) -> None:
    """Simulated seconds per wall second: master + emulated drives + physics, lockstep."""
    from tools.bench_sim import bench_sim

    results = bench_sim(_model(profile).profile, seconds, seed)
    if as_json:
        typer.echo(json.dumps(results))
        return
    typer.echo(
        f"{results['cables']} cables, {results['nodes']} nodes at "
        f"{results['cycle_rate_hz']:g} Hz: {results['realtime_factor']:.2f}× real time "
        f"({results['wall_us_per_tick']:.0f} µs wall per tick, "
        f"{results['missing_frames']} missing frames)"
    )


@bench_app.command("cycle")
def bench_cycle_cmd(
    profile: ProfileOpt = Path("profiles/ipanema1.yaml"),
    seconds: Annotated[float, typer.Option(min=0.5, max=600)] = 4.0,
    seed: int = 1,
    as_json: JsonOpt = False,
) -> None:
    """Per-tick compute of the control cycle by stage, lockstep against the emulator."""
    from gateway.records import STAGES
    from tools.bench_cycle import bench_cycle

    results = bench_cycle(_model(profile).profile, seconds, seed)
    if as_json:
        typer.echo(json.dumps(results))
        return
    typer.echo(
        f"{results['cables']} cables at {results['cycle_rate_hz']:g} Hz, {results['ticks']} ticks"
    )
    for stage in (*STAGES, "compute"):
        typer.echo(f"  {stage:10s} {_stats_line(results[stage])}")
    typer.echo(f"  {'gateway':10s} {_stats_line(results['gateway_us'])}  (compute − exchange)")
    for fault in results["faults"]:
        typer.echo(f"  fault: {fault}")


@bench_app.command("tour")
def bench_tour_cmd(
    profile: ProfileOpt = Path("profiles/ipanema1.yaml"),
    moves: Annotated[int, typer.Option(min=1, max=10_000)] = 20,
    seed: int = 1,
    slowdown: Annotated[
        float | None,
        typer.Option(min=0.1, help="Charge each tick K× its measured compute (a slower machine)."),
    ] = None,
    rate: Annotated[
        float | None,
        typer.Option(
            min=10, max=5000, help="Cycle rate, Hz (default: the one `run` would choose here)."
        ),
    ] = None,
    realtime: Annotated[
        bool, typer.Option(help="On a real clock, the emulator embedded (as `make run`).")
    ] = False,
    max_angle: Annotated[float, typer.Option(min=0, max=1.0, help="± rad about home.")] = 0.05,
    rate_check: Annotated[
        bool, typer.Option(help="--no-rate-check: run at --rate even if it does not fit here.")
    ] = True,
    as_json: JsonOpt = False,
) -> None:
    """Random moves across the accepted workspace (lockstep unless --realtime): moves done,
    refusals, verdicts (0 on a fault-free robot), true pose error, tension margins to the
    monitors' thresholds, overruns."""
    from gateway.clock import Slowdown
    from simhw.tour import run_tour
    from tools.rate_fit import RateError, choose_rate, with_rate

    if realtime and slowdown is not None:
        _fail("--slowdown: a real-time tour runs at this machine's own speed", 2)
    robot = _model(profile).profile
    try:
        choice = choose_rate(
            robot, rate, embedded=True, rehearse=rate_check, slowdown=slowdown or 1.0
        )
    except RateError as error:
        _fail(str(error), 2)
    robot = with_rate(robot, choice.rate_hz)
    charge = Slowdown(slowdown) if slowdown is not None else None
    try:
        summary = run_tour(robot, moves, seed, charge, max_angle, realtime).summary()
    except RuntimeError as error:  # never reached ready
        summary = {"profile": robot.name, "moves_done": 0, "verdicts": [str(error)]}
    summary |= {"slowdown": slowdown, "realtime": realtime, "rate_why": choice.why}
    if as_json:
        typer.echo(json.dumps(summary))
    else:
        log = summary.pop("move_log", [])
        for m in log:
            state = "done" if m["done"] else ("refused" if not m["accepted"] else "FAILED")
            typer.echo(
                f"  {state:8s} {m['target']} at {m['max_velocity']:g} m/s  "
                f"error {m['position_error_m'] * 1e3:.2f} mm {m['angle_error_rad'] * 1e3:.2f} mrad"
                + (f"  {m['reason']}" if m["reason"] else "")
            )
        _emit(summary, False)
    if summary["verdicts"]:
        raise typer.Exit(1)


@bench_app.command("realtime")
def bench_realtime_cmd(
    profile: ProfileOpt = Path("profiles/ipanema1.yaml"),
    rate: Annotated[
        list[float] | None, typer.Option(help="Cycle rate, Hz (repeat; default 500 and 1000).")
    ] = None,
    seconds: Annotated[float, typer.Option(min=1, max=3600)] = 20.0,
    seed: int = 1,
    embedded: Annotated[
        bool, typer.Option(help="The emulator in this process (in-process buses), not its own.")
    ] = False,
    cpus: CpusOpt = "auto",
    rt_priority: RtPriorityOpt = "off",
    sim_cpus: Annotated[
        str | None, typer.Option("--sim-cpus", help="Pin the emulator process to these CPUs.")
    ] = None,
    sim_rt_priority: Annotated[
        int | None,
        typer.Option("--sim-rt-priority", help="Run the emulator process SCHED_FIFO."),
    ] = None,
    as_json: JsonOpt = False,
) -> None:
    """The cycle in real time against the emulator process: lateness, overruns, compute."""
    from gateway.realtime import RealtimeError, check_realtime
    from tools.bench_realtime import bench_realtime

    scheduling = _cycle_scheduling(cpus, rt_priority)
    sim_scheduling = (_cpus(sim_cpus), sim_rt_priority)
    try:
        check_realtime(*scheduling)
        check_realtime(*sim_scheduling)
    except RealtimeError as error:
        _fail(str(error), 2)
    results = bench_realtime(
        _model(profile).profile,
        str(profile),
        rate or [500.0, 1000.0],
        seconds,
        seed,
        embedded,
        scheduling,
        sim_scheduling,
    )
    if as_json:
        typer.echo(json.dumps(results))
        return
    for hz, r in results["rates"].items():
        typer.echo(
            f"{results['cables']} cables at {hz} Hz for {r['ticks']} ticks "
            f"({r.get('moves', 0)} moves): {r['overruns']} overruns ({r['overruns_per_min']}/min, "
            f"{r['overrun_percent']} % of deadlines); frames missing on "
            f"{r['ticks_with_missing_frames_percent']} % of ticks"
        )
        if "stopped" in r:
            typer.echo(f"  stopped early: {r['stopped']}")
        typer.echo(f"  {'lateness':10s} {_stats_line(r['lateness'])}")
        for stage in ("exchange", "compute", "gateway_us"):
            typer.echo(f"  {stage:10s} {_stats_line(r[stage])}")
        for fault in r["faults"]:
            typer.echo(f"  fault: {fault}")


@app.command("run")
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
    rate: Annotated[
        float | None, typer.Option(min=10, max=5000, help="Cycle rate, Hz (default the profile's).")
    ] = None,
    robot: Annotated[str | None, typer.Option(help="Robot name (default the profile's).")] = None,
    key_file: Annotated[
        Path | None, typer.Option(help="Command key (default ~/.config/cdpr-gateway/command.key).")
    ] = None,
    state_every: Annotated[int, typer.Option(min=1, help="Publish state every N ticks.")] = 1,
    cables_every: Annotated[int, typer.Option(min=1, help="Publish cables every N ticks.")] = 10,
    seed: Annotated[int, typer.Option(help="Embedded emulator seed.")] = 0,
    duration: Annotated[float | None, typer.Option(help="Stop after this many s.")] = None,
    record: Annotated[Path, typer.Option(help="Directory for the MCAP recording.")] = Path("runs"),
    no_record: Annotated[bool, typer.Option("--no-record", help="Do not record.")] = False,
    cpus: CpusOpt = "auto",
    rt_priority: RtPriorityOpt = "off",
    rate_check: Annotated[
        bool,
        typer.Option(
            help="Rehearse the tick and refuse (--rate) or lower the rate to leave 40 % free; "
            "--no-rate-check keeps the rate as given (the bus budget still binds it)."
        ),
    ] = True,
) -> None:
    """The gateway daemon: the cycle on zenoh (embedded emulator unless --can)."""
    import asyncio

    from gateway.daemon import DaemonOptions, DaemonStartError, serve
    from gateway.telemetry.session import DEFAULT_ENDPOINT
    from tools.rate_fit import RateError, choose_rate

    profile_robot = _model(profile).profile
    if robot is not None:
        profile_robot = profile_robot.model_copy(update={"name": robot})
    scheduling = _cycle_scheduling(cpus, rt_priority)
    if rate_check:
        typer.echo(f"measuring this machine's tick on {profile_robot.name} (rate fit) ...")
    try:
        choice = choose_rate(profile_robot, rate, embedded=not can, rehearse=rate_check)
    except RateError as error:
        _fail(str(error), 2)
    listen = (
        zenoh_listen if zenoh_listen is not None else ([] if zenoh_connect else [DEFAULT_ENDPOINT])
    )
    options = DaemonOptions(
        profile_robot,
        can or [],
        choice.rate_hz,
        listen,
        zenoh_connect or [],
        key_file,
        seed,
        state_every,
        cables_every,
        duration,
        None if no_record else record,
        *scheduling,
        rate_why=choice.why,
    )
    try:
        code = asyncio.run(serve(options, lambda line: (typer.echo(line), sys.stdout.flush())))
    except DaemonStartError as error:
        _fail(str(error), 1)
    raise typer.Exit(code)


@app.command("cmd")
def cmd_cmd(
    name: Annotated[str, typer.Argument(help="enable, pretension, move_to, jog, stop, ...")],
    payload: Annotated[
        str, typer.Argument(help="Arguments as JSON, e.g. '{\"pose\": [...]}'")
    ] = "{}",
    robot: Annotated[str, typer.Option(help="Robot name.")] = "ipanema1",
    connect: Annotated[
        list[str] | None, typer.Option(help="zenoh endpoint of the gateway [tcp/127.0.0.1:7447].")
    ] = None,
    key_file: Annotated[
        Path | None, typer.Option(help="Command key (default ~/.config/cdpr-gateway/command.key).")
    ] = None,
    timeout: Annotated[float, typer.Option(min=0.1, max=600)] = 30.0,
) -> None:
    """Send one authorized command; prints the reply JSON (exit 1 if refused)."""
    from gateway.telemetry.auth import AuthError, default_key_path
    from gateway.telemetry.session import DEFAULT_ENDPOINT
    from tools.cmd_client import send_command

    try:
        args = json.loads(payload)
    except json.JSONDecodeError as error:
        _fail(f"payload is not JSON: {error.msg} at char {error.pos}", 2)
    if not isinstance(args, dict):
        _fail("payload must be a JSON object", 2)
    try:
        reply = send_command(
            robot,
            name,
            args,
            connect or [DEFAULT_ENDPOINT],
            key_file or default_key_path(),
            timeout,
        )
    except (AuthError, ValueError) as error:
        _fail(str(error), 2)
    typer.echo(json.dumps(reply))
    raise typer.Exit(0 if reply.get("ok") else 1)


@app.command("replay")
def replay_cmd(
    file: Annotated[Path, typer.Argument(help="An MCAP file of `cdpr-gateway run`.")],
    png: Annotated[Path | None, typer.Option(help="Plot tensions, lengths, pose here.")] = None,
    as_json: JsonOpt = False,
) -> None:
    """Summary of a recorded run (also of a killed one); --png plots it."""
    from tools.replay import plot, summarize

    if not file.is_file():
        _fail(f"{file}: no such file", 2)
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
    for line in summary["faults"]:
        typer.echo(f"  fault: {line}")
    for line in summary["warnings"]:
        typer.echo(f"  warning: {line}")


@app.command("monitor")
def monitor_cmd(
    robot: Annotated[str, typer.Option(help="Robot name.")] = "ipanema1",
    connect: Annotated[
        list[str] | None, typer.Option(help="zenoh endpoint of the gateway [tcp/127.0.0.1:7447].")
    ] = None,
    duration: Annotated[float | None, typer.Option(help="Stop after this many s.")] = None,
) -> None:
    """Watch a running gateway (read-only): mode, pose, tension bars, events, timing."""
    from gateway.telemetry.session import DEFAULT_ENDPOINT
    from tools.monitor import run_monitor

    try:
        run_monitor(robot, connect or [DEFAULT_ENDPOINT], duration)
    except (RuntimeError, ValueError) as error:
        _fail(str(error), 1)


@bench_app.command("telemetry")
def bench_telemetry_cmd(
    ticks: Annotated[int, typer.Option(min=100, max=1_000_000)] = 5000,
    seconds: Annotated[float, typer.Option(min=0.5, max=60)] = 3.0,
    port: Annotated[int, typer.Option(help="Loopback port for the bench session.")] = 17499,
    as_json: JsonOpt = False,
) -> None:
    """Per-tick cost of publishing and recording; zenoh delivery; MCAP size."""
    from tools.bench_telemetry import bench_telemetry

    r = bench_telemetry(port, ticks, seconds)
    if as_json:
        typer.echo(json.dumps(r))
        return
    typer.echo(f"  {'publish':16s} {_stats_line(r['publish_us'])}  (state + cables, 8 cables)")
    typer.echo(f"  {'record enqueue':16s} {_stats_line(r['record_enqueue_us'])}")
    typer.echo(f"  record thread    {r['record_thread_us']} µs per tick (JSON + MCAP)")
    typer.echo(
        f"  zenoh delivered  {r['delivered_per_s']} state messages/s to a subscriber process "
        f"({r['delivered_fraction']:.1%} of {r['sent_flat_out']} put flat out)"
    )
    typer.echo(f"  MCAP             {r['mcap_MB_per_min']} MB/min at 1 kHz; {r['message_bytes']}")


@app.command("sim")
def sim_cmd(
    profile: ProfileOpt,
    can: Annotated[
        list[str] | None,
        typer.Option("--can", help="Bus URL per profile bus, in order (default the profile's)."),
    ] = None,
    serve: Annotated[bool, typer.Option(help="Serve the virtual buses on 127.0.0.1.")] = False,
    zenoh_listen: Annotated[
        list[str] | None, typer.Option(help="zenoh endpoint to listen on (tcp/127.0.0.1:PORT).")
    ] = None,
    zenoh_connect: Annotated[
        list[str] | None, typer.Option(help="zenoh endpoint to connect to.")
    ] = None,
    seed: int = 0,
    duration: Annotated[float | None, typer.Option(help="Stop after this many s.")] = None,
    rate: Annotated[
        float | None, typer.Option(min=10, max=5000, help="Cycle rate, Hz (default the profile's).")
    ] = None,
    cpus: Annotated[
        str | None, typer.Option("--cpus", help="Pin the emulator (all its threads) to these CPUs.")
    ] = None,
    rt_priority: Annotated[
        int | None,
        typer.Option("--rt-priority", help="Run the emulator (all its threads) SCHED_FIFO."),
    ] = None,
) -> None:
    """Run the emulator in real time as its own process (faults over zenoh)."""
    import asyncio

    from gateway.profile.canplan import with_rate, with_urls
    from gateway.realtime import RealtimeError
    from tools import sim_cmd as sim

    robot = _model(profile).profile
    try:
        if can:
            robot = with_urls(robot, can)
        if rate is not None:
            robot = with_rate(robot, rate)
        asyncio.run(
            sim.run_sim(
                robot,
                seed,
                serve,
                zenoh_listen or [],
                zenoh_connect or [],
                duration,
                lambda line: (typer.echo(line), sys.stdout.flush()),
                _cpus(cpus),
                rt_priority,
            )
        )
    except (ValueError, RealtimeError) as error:
        _fail(str(error), 2)


@bench_app.command("ticker")
def bench_ticker_cmd(
    rate: Annotated[float, typer.Option(min=10, max=5000)] = 1000.0,
    seconds: Annotated[float, typer.Option(min=0.5, max=600)] = 5.0,
    early_us: Annotated[
        float, typer.Option(min=0, max=5000, help="Wake from the loop this early.")
    ] = 1500.0,
    spin_us: Annotated[
        float, typer.Option(min=0, max=5000, help="Busy-spin the last µs (thread sleep before).")
    ] = 100.0,
    as_json: JsonOpt = False,
) -> None:
    """Real-time tick lateness (loop sleep, thread sleep, spin to each absolute deadline)."""
    import asyncio
    import gc

    from gateway.ticker import Ticker

    async def run() -> dict:
        ticker = Ticker(1.0 / rate, early_s=early_us * 1e-6, spin_s=spin_us * 1e-6)
        for _ in range(round(seconds * rate)):
            await ticker.wait()
        return {
            "lateness": ticker.lateness_stats_us(),
            "overruns": ticker.overruns,
            "missed_ticks": ticker.missed_total,
            "ticks": round(seconds * rate),
            "rate_hz": rate,
            "early_us": early_us,
            "spin_us": spin_us,
        }

    gc.collect()
    gc.freeze()
    results = asyncio.run(run())
    if as_json:
        typer.echo(json.dumps(results))
        return
    typer.echo(
        f"{rate:g} Hz, early {early_us:g} µs, spin {spin_us:g} µs: "
        f"lateness {_stats_line(results['lateness'])}"
        f"   overruns {results['overruns']} / {results['ticks']} ticks"
    )


can_app = typer.Typer(no_args_is_help=True, help="CAN helpers.")
app.add_typer(can_app, name="can")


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
        _fail(str(error), 1)
        return
    typer.echo(f"serving virtual:{channel} at {served.url}", err=False)
    sys.stdout.flush()
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    stop.wait()
    served.close()


def main() -> None:
    # one line at a time also into a pipe (a supervisor, a test reading the start line)
    sys.stdout.reconfigure(line_buffering=True)  # type: ignore[union-attr]
    app(prog_name="cdpr-gateway")


if __name__ == "__main__":
    sys.exit(main())
