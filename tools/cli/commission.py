"""`cdpr-gateway commission {home,calibrate,loadcells,retension}`: commissioning against the
embedded emulator in lockstep (``--sim``) or a running daemon (``--connect``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from gateway.profile.calibration import calibration_path, write_calibration
from gateway.profile.canplan import with_rate
from tools.cli.options import (
    SITE_SEED,
    ConnectOpt,
    EmulatorSeedOpt,
    JsonOpt,
    ProfileOpt,
    load_calibrated,
    load_model,
)
from tools.cli.output import fail

commission_app = typer.Typer(
    no_args_is_help=True,
    help="Commissioning: homing, geometric and load-cell calibration, re-tension.",
)

SimOpt = Annotated[
    bool,
    typer.Option(
        "--sim", help="Against the embedded emulator in lockstep (default unless --connect)."
    ),
]
CalibrationOpt = Annotated[
    Path | None,
    typer.Option(help="Calibration record (default <profile>.calibration.yaml beside it)."),
]
ReportOpt = Annotated[Path, typer.Option(help="Directory for the report (JSON, Markdown, PNG).")]
RateOpt = Annotated[
    float | None,
    typer.Option(min=10, max=5000, help="--sim: cycle rate, Hz (default the profile's)."),
]
WriteOpt = Annotated[bool, typer.Option(help="Update the calibration record with the result.")]


def _run(
    procedure: str,
    sim: bool,
    rate: float | None,
    profile: Path,
    calibration: Path | None,
    seed: int,
    report: Path,
    write: bool,
    as_json: bool,
    connect: list[str] | None,
    payload: dict[str, Any] | None = None,
    creep_mm_per_h: float = 0.0,
    creep_hold_s: float = 0.0,
) -> None:
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from tools.commission import CommissionError, commission, cumulative_creep, update_record
    from tools.commission_report import write_report

    if connect and sim:
        fail("--sim and --connect exclude each other", 2)
    if connect:
        from tools.commission_remote import commission_remote

        commission_fn = commission_remote
    else:
        commission_fn = None
    surveyed = load_model(profile, calibrated=False).profile
    if calibration is not None and not calibration.exists():
        robot, record = surveyed, None  # a new record
    else:
        robot, record = load_calibrated(profile, calibration)
    if rate is not None:
        robot, surveyed = with_rate(robot, rate), with_rate(surveyed, rate)
    console = Console(stderr=True, quiet=as_json)
    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.fields[what]}"),
        TimeElapsedColumn(),
        console=console,
        transient=True,
    ) as bar:
        task = bar.add_task(procedure, total=1, what="starting")

        def progress(message: str) -> None:
            name, _, rest = message.partition(": step ")
            k, _, tail = rest.partition(" of ")
            total, _, what = tail.partition(": ")
            if k.isdigit() and total.isdigit():
                bar.update(task, description=name, completed=int(k), total=int(total), what=what)

        try:
            if commission_fn is not None:
                session = commission_fn(robot, procedure, connect or [], payload, progress)
            else:
                session = commission(
                    robot,
                    procedure,
                    seed,
                    payload,
                    creep_mm_per_h / 1e3,
                    creep_hold_s,
                    progress,
                    cumulative_creep(record, tuple(c.name for c in robot.cables)),
                    surveyed=surveyed,
                )
        except CommissionError as error:
            fail(f"{procedure}: {error}", 1)
    summary: dict[str, Any] = {
        "robot": session.robot,
        "procedure": procedure,
        "reports": session.reports,
        "timings": session.timings,
        "truth": session.truth,
        "verdicts": session.verdicts,
    }
    if write and procedure != "home":
        target = calibration or calibration_path(profile)
        updated = update_record(record, robot, session.reports[-1])
        summary["calibration_file"] = str(write_calibration(updated, target))
        if procedure == "calibrate":
            summary["wfw_map"] = str(_wfw_map(profile, target, report))
    written = write_report(summary, report, f"{session.robot}-{procedure}")
    summary["report_files"] = [str(p) for p in written]
    if as_json:
        typer.echo(json.dumps(summary))
        return
    for r in session.reports:
        typer.echo(_line(r))
    for key in ("calibration_file", "wfw_map"):
        if key in summary:
            typer.echo(f"{key.replace('_', ' ')}: {summary[key]}")
    typer.echo(f"report: {', '.join(summary['report_files'])}")
    for v in session.verdicts:
        typer.echo(f"verdict: {v}")


def _line(report: dict[str, Any]) -> str:
    kind = report["procedure"]
    if kind in ("home", "retension"):
        pose = np.round(report["pose"], 5).tolist()
        text = f"{kind}: pose {pose}, rms residual {report['residual_rms_m'] * 1e6:.1f} µm"
        if kind == "retension":
            creep = {c: round(v * 1e3, 3) for c, v in report["creep_m"].items()}
            text += f", creep (mm) {creep}" + "".join(f"\n  {x}" for x in report["inspect"])
        return text
    if kind == "calibrate":
        return (
            f"calibrate: {report['rest_poses']} rest poses, rms residual "
            f"{report['residual_before_rms_m'] * 1e3:.3f} → {report['residual_rms_m'] * 1e3:.4f}"
            f" mm, condition {report['condition']:.3g}"
        )
    offsets = {c: round(v, 2) for c, v in report["offset_N"].items()}
    return f"loadcells: offsets (N) {offsets}" + "".join(f"\n  bad: {b}" for b in report["bad"])


def _wfw_map(profile: Path, calibration: Path, directory: Path) -> Path:
    """The WFW map (x, y at the home height and orientation) of the calibrated geometry."""
    from gateway.robot import RobotModel
    from tools.workspace import GridAxis, feasibility_map, plot_slice

    robot, _ = load_calibrated(profile, calibration)
    model = RobotModel.from_profile(robot)
    bounds = robot.workspace.bounds_m
    axes = [
        GridAxis(i, model.pattern.pose_names[i], np.linspace(bounds[i][0], bounds[i][1], 25))
        for i in range(2)
    ]
    _, margin = feasibility_map(model, model.home_pose, axes)
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"{robot.name}-wfw.png"
    plot_slice(model, axes, margin, model.home_pose, path)
    return path


@commission_app.command("home")
def home_cmd(
    profile: ProfileOpt = Path("profiles/ipanema1.yaml"),
    sim: SimOpt = False,
    connect: ConnectOpt = None,
    seed: EmulatorSeedOpt = SITE_SEED,
    rate: RateOpt = None,
    calibration: CalibrationOpt = None,
    report: ReportOpt = Path("runs/commission"),
    as_json: JsonOpt = False,
) -> None:
    """Find the pose and every cable's length offset from tensioned excursions."""
    _run("home", sim, rate, profile, calibration, seed, report, False, as_json, connect)


@commission_app.command("calibrate")
def calibrate_cmd(
    profile: ProfileOpt = Path("profiles/ipanema1.yaml"),
    sim: SimOpt = False,
    connect: ConnectOpt = None,
    seed: EmulatorSeedOpt = SITE_SEED,
    rate: RateOpt = None,
    poses: Annotated[int | None, typer.Option(min=1, max=500, help="Rest poses.")] = None,
    pose_seed: Annotated[int, typer.Option(help="Seed of the pose choice.")] = 0,
    platform: Annotated[bool, typer.Option(help="Identify the platform anchors too.")] = False,
    angle: Annotated[
        float | None,
        typer.Option(
            min=0, max=1, help="± rad of the poses' orientations (default the profile's)."
        ),
    ] = None,
    calibration: CalibrationOpt = None,
    report: ReportOpt = Path("runs/commission"),
    write: WriteOpt = True,
    as_json: JsonOpt = False,
) -> None:
    """Geometric self-calibration: base anchors and length offsets from rest poses."""
    payload: dict[str, Any] = {"seed": pose_seed, "platform": platform}
    if poses is not None:
        payload["poses"] = poses
    if angle is not None:
        payload["angle_rad"] = angle
    _run(
        "calibrate", sim, rate, profile, calibration, seed, report, write, as_json, connect, payload
    )


@commission_app.command("loadcells")
def loadcells_cmd(
    profile: ProfileOpt = Path("profiles/ipanema1.yaml"),
    sim: SimOpt = False,
    connect: ConnectOpt = None,
    seed: EmulatorSeedOpt = SITE_SEED,
    rate: RateOpt = None,
    poses: Annotated[int | None, typer.Option(min=1, max=500, help="Rest poses.")] = None,
    gains: Annotated[bool, typer.Option(help="Identify each cell's gain too.")] = False,
    calibration: CalibrationOpt = None,
    report: ReportOpt = Path("runs/commission"),
    write: WriteOpt = True,
    as_json: JsonOpt = False,
) -> None:
    """Each load cell's offset (and gain) from static equilibrium at rest poses."""
    payload: dict[str, Any] = {"gains": gains}
    if poses is not None:
        payload["poses"] = poses
    _run(
        "loadcells", sim, rate, profile, calibration, seed, report, write, as_json, connect, payload
    )


@commission_app.command("retension")
def retension_cmd(
    profile: ProfileOpt = Path("profiles/ipanema1.yaml"),
    sim: SimOpt = False,
    connect: ConnectOpt = None,
    seed: EmulatorSeedOpt = SITE_SEED,
    rate: RateOpt = None,
    creep_mm_per_h: Annotated[
        float, typer.Option(min=0, max=1000, help="--sim: every cable creeps this fast first.")
    ] = 0.0,
    creep_hold_s: Annotated[
        float, typer.Option(min=0, max=3600, help="--sim: for this long (simulated).")
    ] = 0.0,
    calibration: CalibrationOpt = None,
    report: ReportOpt = Path("runs/commission"),
    write: WriteOpt = True,
    as_json: JsonOpt = False,
) -> None:
    """Measure each cable's creep, restore the pretension, log it in the record."""
    _run(
        "retension",
        sim,
        rate,
        profile,
        calibration,
        seed,
        report,
        write,
        as_json,
        connect,
        None,
        creep_mm_per_h,
        creep_hold_s,
    )
