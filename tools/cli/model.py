"""Commands on a profile without a robot: `profile check`, `kin ik|fk|td|wfw`, `busload`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from tools import kin as kin_cmd
from tools import profile_cmd
from tools.cli.options import JsonOpt, PoseOpt, ProfileOpt, load_model, pose_arg
from tools.cli.output import UsageError, emit, fail, guard

profile_app = typer.Typer(no_args_is_help=True, help="Validate robot profiles.")
kin_app = typer.Typer(no_args_is_help=True, help="Kinematics and statics of a profile.")
busload_app = typer.Typer(help="CAN bus load: frame lengths, per-bus budget of a profile.")


@profile_app.command("check")
def profile_check(
    file: Path,
    calibration: Annotated[
        Path | None,
        typer.Option(help="Calibration record (default <profile>.calibration.yaml beside it)."),
    ] = None,
    as_json: JsonOpt = False,
) -> None:
    """Validate FILE (schema and physics) and its calibration record, and print a summary
    (what the calibration changed included); exit 1 if invalid."""
    summary, issues = profile_cmd.check(str(file), str(calibration) if calibration else None)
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


@kin_app.command("ik")
def kin_ik(profile: ProfileOpt, pose: PoseOpt = None, as_json: JsonOpt = False) -> None:
    """Cable lengths and structure matrix at a pose."""
    model = load_model(profile)
    guard(lambda: emit(kin_cmd.ik(model, pose_arg(model, pose)), as_json))


@kin_app.command("fk")
def kin_fk(
    profile: ProfileOpt,
    lengths: Annotated[str, typer.Option(help="Measured cable lengths l1,...,lN in m.")],
    pose: Annotated[str | None, typer.Option(help="Initial guess; default home.")] = None,
    as_json: JsonOpt = False,
) -> None:
    """Pose from cable lengths (Levenberg–Marquardt); exit 1 if it does not converge."""
    model = load_model(profile)
    out: dict[str, Any] = {}

    def run() -> None:
        values = kin_cmd.parse_vector("--lengths", lengths, count=model.n_cables)
        out.update(kin_cmd.fk(model, values, pose_arg(model, pose)))
        emit(out, as_json)

    guard(run)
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
    method: Annotated[
        str, typer.Option(help="qp (exact, OSQP fallback) | osqp (alone) | closed-form")
    ] = "qp",
    target: Annotated[str, typer.Option(help="min-norm | middle (QP objective)")] = "min-norm",
    exclude: Annotated[list[str] | None, typer.Option(help="Cable to leave out (repeat).")] = None,
    as_json: JsonOpt = False,
) -> None:
    """Tension distribution at a pose: min ‖t‖² s.t. A^T t + w = 0, t in the box."""
    model = load_model(profile)

    def run() -> None:
        if method not in ("qp", "osqp", "closed-form"):
            raise UsageError(f"--method: expected qp, osqp or closed-form, got {method!r}")
        if target not in ("min-norm", "middle"):
            raise UsageError(f"--target: expected min-norm or middle, got {target!r}")
        w = (
            None
            if wrench is None
            else kin_cmd.parse_vector("--wrench", wrench, model.pattern.wrench_names)
        )
        emit(
            kin_cmd.td(
                model, pose_arg(model, pose), w, not no_gravity, method, target, exclude or []
            ),
            as_json,
        )

    guard(run)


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

    model = load_model(profile)

    def run() -> None:
        base = pose_arg(model, pose)
        if grid is None:
            if png is not None:
                raise UsageError("--png: needs --grid")
            emit(kin_cmd.wfw_point(model, base), as_json)
            return
        axes = workspace.parse_grid(grid, model.pattern.pose_names)
        if png is not None and len(axes) != 2:
            raise UsageError("--png: needs a grid of exactly 2 axes")
        feasible, margin = workspace.feasibility_map(model, base, axes)
        if png is not None:
            workspace.plot_slice(model, axes, margin, base, png)
        emit(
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

    guard(run)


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
        fail("busload: give --profile P, or use `busload frame`", 2)
    report = busload_cmd.profile_report(load_model(profile).profile)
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
            raise UsageError("--brs: needs --data-bitrate")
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
        emit(report, as_json)

    guard(run)
