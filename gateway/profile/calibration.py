"""The calibration record beside a profile (DESIGN §8): ``<profile>.calibration.yaml``.

What commissioning found about the real robot, versioned and timestamped, merged over the
profile when it is loaded: the base anchors (and platform anchors) of a geometric
calibration, each load cell's offset and gain, and the creep history of re-tensioning. A
file for another robot, another cable set, a newer format or anchors implausibly far from
the profile's is refused with the field and the reason; the profile alone is then used
only if the caller chooses to.
"""

from __future__ import annotations

import math
from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import Field, ValidationError, field_validator

from gateway.profile.issues import Issue, ProfileError, pydantic_issues
from gateway.profile.schema import Positive, Robot, Strict

VERSION = 1
MAX_ANCHOR_SHIFT_M = 0.05
"""A calibrated anchor further than this from the profile's is a mismatched file (the
calibration corrects millimetres, it does not move winches)."""


class LoadCell(Strict):
    offset_N: float
    gain: Positive


class CreepEntry(Strict):
    """One re-tension: the creep of each cable since the last one, and the sum since the
    geometric calibration (m, + = the cable got longer)."""

    time: datetime
    creep_m: dict[str, float]
    cumulative_m: dict[str, float]


class Calibration(Strict):
    version: Literal[1] = VERSION
    robot: str
    created: datetime
    updated: datetime
    base_anchors_m: dict[str, list[float]] | None = None
    platform_anchors_m: dict[str, list[float]] | None = None
    anchor_std_m: Annotated[float, Field(ge=0, allow_inf_nan=False)] | None = None
    """The largest σ of a calibrated base-anchor coordinate (the fit's, gauge removed)."""
    platform_anchor_std_m: Annotated[float, Field(ge=0, allow_inf_nan=False)] | None = None
    loadcells: dict[str, LoadCell] | None = None
    creep: list[CreepEntry] = Field(default_factory=list)
    reports: dict[str, dict[str, Any]] = Field(default_factory=dict)
    """The summary of the last run of each procedure (residuals, condition, σ)."""

    @field_validator("base_anchors_m", "platform_anchors_m")
    @classmethod
    def _finite(cls, value: dict[str, list[float]] | None) -> dict[str, list[float]] | None:
        for name, xyz in (value or {}).items():
            if not all(math.isfinite(x) for x in xyz):
                raise ValueError(f"anchor of {name} is not finite: {xyz}")
        return value

    @classmethod
    def new(cls, robot: Robot) -> Calibration:
        now = datetime.now(UTC)
        return cls(robot=robot.name, created=now, updated=now)


def calibration_path(profile_path: str | Path) -> Path:
    """``profiles/ipanema1.yaml`` → ``profiles/ipanema1.calibration.yaml``."""
    path = Path(profile_path)
    return path.with_name(f"{path.stem}.calibration.yaml")


def read_calibration(path: str | Path, robot: Robot) -> Calibration:
    """Read and check a calibration for ``robot``; :class:`ProfileError` with every issue."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as error:
        raise ProfileError(str(path), [Issue("", f"cannot read file: {error.strerror}")]) from None
    except yaml.YAMLError as error:
        raise ProfileError(str(path), [Issue("", f"invalid YAML: {error}")]) from None
    if not isinstance(data, dict):
        raise ProfileError(str(path), [Issue("", "expected a mapping at the top level", data)])
    if data.get("version") not in (None, VERSION):
        raise ProfileError(
            str(path),
            [
                Issue(
                    "version",
                    f"unsupported calibration format (this gateway reads {VERSION})",
                    data.get("version"),
                )
            ],
        )
    try:
        calibration = Calibration.model_validate(data)
    except ValidationError as error:
        raise ProfileError(str(path), pydantic_issues(error)) from None
    issues = mismatches(calibration, robot)
    if issues:
        raise ProfileError(str(path), issues)
    return calibration


def mismatches(calibration: Calibration, robot: Robot) -> list[Issue]:
    """Why ``calibration`` does not belong to ``robot`` (empty: it does)."""
    issues = []
    if calibration.robot != robot.name:
        issues.append(
            Issue(
                "robot",
                f"calibration is for robot {calibration.robot!r}, the profile is {robot.name!r}",
                calibration.robot,
            )
        )
    cables = {c.name: c for c in robot.cables}
    dim = robot.platform.motion_pattern.dim
    for field, key in (
        ("base_anchors_m", "base_anchor_m"),
        ("platform_anchors_m", "platform_anchor_m"),
    ):
        for name, xyz in (getattr(calibration, field) or {}).items():
            where = f"{field}.{name}"
            if name not in cables:
                issues.append(
                    Issue(
                        where, f"no cable {name!r} in the profile (has {', '.join(cables)})", name
                    )
                )
                continue
            if len(xyz) != dim:
                issues.append(Issue(where, f"needs {dim} coordinates", xyz))
                continue
            shift = math.dist(xyz, getattr(cables[name], key))
            if shift > MAX_ANCHOR_SHIFT_M:
                issues.append(
                    Issue(
                        where,
                        f"{shift * 1e3:.1f} mm from the profile's anchor, "
                        f"more than {MAX_ANCHOR_SHIFT_M * 1e3:g} mm",
                        xyz,
                    )
                )
    for name in calibration.loadcells or {}:
        if name not in cables:
            issues.append(Issue(f"loadcells.{name}", f"no cable {name!r} in the profile", name))
    return issues


def apply(robot: Robot, calibration: Calibration) -> Robot:
    """The profile with the calibration merged over it (anchors, load cells). Calibrated
    anchors are known better than the survey: ``commissioning.anchor_survey_m`` (and the
    platform's) become the calibration's ±√3·σ where that is smaller (what pretension's
    locating and the admittance's scope weigh, :mod:`gateway.model.holding`)."""
    base = calibration.base_anchors_m or {}
    platform = calibration.platform_anchors_m or {}
    cells = calibration.loadcells or {}
    survey: dict[str, float] = {}
    c = robot.commissioning
    for field, known, std in (
        ("anchor_survey_m", base, calibration.anchor_std_m),
        ("platform_anchor_survey_m", platform, calibration.platform_anchor_std_m),
    ):
        if known and std is not None:
            survey[field] = min(getattr(c, field), math.sqrt(3.0) * std)
    cables = []
    for cable in robot.cables:
        update: dict[str, Any] = {}
        if cable.name in base:
            update["base_anchor_m"] = list(base[cable.name])
        if cable.name in platform:
            update["platform_anchor_m"] = list(platform[cable.name])
        if cable.name in cells:
            cell = cells[cable.name]
            update["winch"] = cable.winch.model_copy(
                update={"load_cell_offset_N": cell.offset_N, "load_cell_gain": cell.gain}
            )
        cables.append(cable.model_copy(update=update))
    commissioning = c.model_copy(update=survey)
    return robot.model_copy(update={"cables": cables, "commissioning": commissioning})


def changes(robot: Robot, calibration: Calibration) -> dict[str, Any]:
    """What merging ``calibration`` changes in ``robot``, per cable (for ``profile check``)."""
    out: dict[str, Any] = {}
    for cable in robot.cables:
        row: dict[str, Any] = {}
        for field, key in (
            ("base_anchors_m", "base_anchor_m"),
            ("platform_anchors_m", "platform_anchor_m"),
        ):
            new = (getattr(calibration, field) or {}).get(cable.name)
            if new is not None:
                old = getattr(cable, key)
                row[key] = {
                    "profile": old,
                    "calibrated": [round(x, 6) for x in new],
                    "shift_mm": round(math.dist(old, new) * 1e3, 3),
                }
        cell = (calibration.loadcells or {}).get(cable.name)
        if cell is not None:
            row["load_cell"] = {"offset_N": round(cell.offset_N, 3), "gain": round(cell.gain, 5)}
        if row:
            out[cable.name] = row
    return out


def write_calibration(calibration: Calibration, path: str | Path) -> Path:
    """Write the record (YAML, plain types), replacing the file atomically."""
    path = Path(path)
    data = calibration.model_dump(mode="json")
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(
        f"# calibration of {calibration.robot}, written by cdpr-gateway commission\n"
        + yaml.safe_dump(data, sort_keys=False),
        encoding="utf-8",
    )
    tmp.replace(path)
    return path


def load_calibrated(
    profile_path: str | Path, robot: Robot, calibration: str | Path | None
) -> tuple[Robot, Calibration | None]:
    """The profile merged with ``calibration`` (a path), or with the file beside the
    profile when there is one; a bad file raises :class:`ProfileError`."""
    path = Path(calibration) if calibration is not None else calibration_path(profile_path)
    if calibration is None and not path.is_file():
        return robot, None
    record = read_calibration(path, robot)
    return apply(robot, record), record
