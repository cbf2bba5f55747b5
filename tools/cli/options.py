"""Options shared by several commands, and their parsing."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from gateway.profile.calibration import Calibration
from gateway.profile.calibration import load_calibrated as load_calibrated_profile
from gateway.profile.loader import ProfileError, load_profile
from gateway.profile.schema import Robot, ZenohSettings
from gateway.robot import RobotModel
from gateway.telemetry.endpoints import DEFAULT_ENDPOINT
from tools import kin as kin_cmd
from tools.cli.output import fail

ProfileOpt = Annotated[Path, typer.Option("--profile", "-p", help="Robot profile YAML.")]
PoseOpt = Annotated[
    str | None, typer.Option(help="Pose x,y,z,a,b,c (as many as the DOF); default the home pose.")
]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON object.")]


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
        help="Run the cycle's thread SCHED_FIFO at this priority (1-99); auto: 50 when it "
        "is pinned to a core of its own and permitted (run's default); off (bench's).",
    ),
]


def cpus_arg(text: str | None) -> list[int] | None:
    from gateway.realtime import RealtimeError, parse_cpus

    if text is None:
        return None
    try:
        return parse_cpus(text)
    except RealtimeError as error:
        fail(str(error), 2)


def _pinned(text: str, auto: Callable[[], list[int] | None]) -> list[int] | None:
    """A --cpus value: auto (``auto()``), none, or a CPU list."""
    if text == "auto":
        return auto()
    return None if text == "none" else cpus_arg(text)


def priority_arg(text: str, pinned: list[int] | None, default: int, who: str) -> int | None:
    """A --rt-priority of auto (``default`` when ``pinned`` and permitted; a fallback is
    said), off, or a value."""
    from gateway.realtime import RealtimeError, auto_priority, parse_priority

    if text == "auto":
        priority, note = auto_priority(pinned, default, who)
        if note:
            typer.echo(note)
        return priority
    if text == "off":
        return None
    try:
        return parse_priority(text)
    except RealtimeError as error:
        fail(str(error), 2)


def cycle_scheduling(cpus: str, rt_priority: str) -> tuple[list[int] | None, int | None]:
    """The cycle's --cpus/--rt-priority (auto, none/off or values); a fallback is said."""
    from gateway.realtime import DEFAULT_PRIORITY, auto_cpus

    pinned = _pinned(cpus, auto_cpus)
    return pinned, priority_arg(rt_priority, pinned, DEFAULT_PRIORITY, "the cycle")


def emulator_scheduling(cpus: str, rt_priority: str) -> tuple[list[int] | None, int | None]:
    """An emulator process's --cpus/--rt-priority: by default the cores the cycle leaves,
    SCHED_FIFO below the cycle's priority when permitted (it sleeps between frames: it
    answers the SYNCs at once and takes nothing from anyone when idle)."""
    from gateway.realtime import EMULATOR_PRIORITY, auto_emulator_cpus

    pinned = _pinned(cpus, auto_emulator_cpus)
    return pinned, priority_arg(rt_priority, pinned, EMULATOR_PRIORITY, "the emulator")


def load_calibrated(
    path: Path, calibration: Path | None = None
) -> tuple[Robot, Calibration | None]:
    """The profile merged with its calibration record (``calibration``, or the
    ``<profile>.calibration.yaml`` beside it when there is one); exit 1 on a bad file."""
    try:
        return load_calibrated_profile(path, load_profile(path), calibration)
    except ProfileError as error:
        fail(str(error), 1)
        raise  # unreachable, for the type checker


def load_model(path: Path, calibration: Path | None = None, calibrated: bool = True) -> RobotModel:
    """The profile's model, its calibration merged unless ``calibrated`` is False."""
    if not calibrated:
        try:
            return RobotModel.from_profile(load_profile(path))
        except ProfileError as error:
            fail(str(error), 1)
    return RobotModel.from_profile(load_calibrated(path, calibration)[0])


def pose_arg(model: RobotModel, text: str | None, flag: str = "--pose") -> np.ndarray:
    if text is None:
        return model.home_pose.copy()
    return kin_cmd.parse_vector(flag, text, model.pattern.pose_names)


SITE_SEED = 0
"""The hidden robot `run` embeds and `sim` serves unless told ``--seed``: `commission
--sim` commissions the same one by default, so the record it writes fits `make run`'s
robot (commissioned on seed 1 it moved IPAnema's anchors by another robot's survey errors)."""
EmulatorSeedOpt = Annotated[
    int, typer.Option("--seed", help="Emulator seed: its hidden robot (anchors, encoders, noise).")
]

ZenohConfigOpt = Annotated[
    Path | None,
    typer.Option(
        "--zenoh-config",
        help="zenoh's own JSON5 config (TLS, auth, endpoints): read first, flags go over it.",
    ),
]
ConnectOpt = Annotated[
    list[str] | None,
    typer.Option(help="zenoh endpoint to connect to, e.g. a router [tcp/127.0.0.1:7447]."),
]
ClientRobotOpt = Annotated[
    str | None, typer.Option(help="Robot name (default: the one live robot).")
]


def client_zenoh(
    connect: list[str] | None, config_file: Path | None
) -> tuple[list[str], ZenohSettings]:
    """A client's endpoints and settings: --connect, else the config file's, else the
    loopback default."""
    if config_file is not None and not config_file.is_file():
        fail(f"--zenoh-config: no file at {config_file}", 2)
    settings = ZenohSettings(config_file=config_file)
    if connect:
        return connect, settings
    return ([] if config_file is not None else [DEFAULT_ENDPOINT]), settings
