"""Fault injection: typed faults, timed scenarios from YAML, applied to a running emulator.

``emulator.inject(fault)`` (or a :class:`Scenario`) schedules each fault at ``at_s`` seconds
after the call, in the emulator's clock, and reverts it after ``duration_s`` when one is
given. Every fault names its target by the profile's names: a cable (``w3``), an axis
(``w3`` or ``w3.lw``), or a bus (``fd0``); a scenario naming something the robot does not
have is refused before anything runs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError


class _Fault(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    at_s: Annotated[float, Field(ge=0)] = 0.0
    duration_s: Annotated[float, Field(gt=0)] | None = None


class CableBreak(_Fault):
    kind: Literal["cable_break"]
    cable: str


class Slip(_Fault):
    kind: Literal["slip"]
    cable: str
    amount_m: Annotated[float, Field(gt=0, le=1.0)]


class Creep(_Fault):
    kind: Literal["creep"]
    cable: str
    rate_m_per_h: Annotated[float, Field(gt=0, le=1.0)]


class LoadCellOffset(_Fault):
    kind: Literal["loadcell_offset"]
    cable: str
    offset_N: float


class LoadCellDrift(_Fault):
    kind: Literal["loadcell_drift"]
    cable: str
    rate_N_per_s: float


class LoadCellStuck(_Fault):
    kind: Literal["loadcell_stuck"]
    cable: str


class LoadCellDead(_Fault):
    kind: Literal["loadcell_dead"]
    cable: str


class EncoderStuck(_Fault):
    kind: Literal["encoder_stuck"]
    cable: str
    encoder: Literal["motor", "drum"]


class EncoderJump(_Fault):
    kind: Literal["encoder_jump"]
    cable: str
    encoder: Literal["motor", "drum"]
    jump_rad: float


class LevelWindDrift(_Fault):
    kind: Literal["level_wind_drift"]
    cable: str
    rate_m_s: Annotated[float, Field(gt=-0.1, lt=0.1)]


class LevelWindStall(_Fault):
    kind: Literal["level_wind_stall"]
    cable: str


class Snag(_Fault):
    """An external force on the platform at its COM (N, world axes; as many as the
    translation axes): a snag on an obstacle, a person pulling, an unplanned payload."""

    kind: Literal["snag"]
    force_N: list[Annotated[float, Field(allow_inf_nan=False)]]


class MotorOverTemperature(_Fault):
    kind: Literal["motor_overtemp"]
    cable: str
    temperature_C: Annotated[float, Field(gt=-50, le=300)] = 130.0


class DriveFault(_Fault):
    kind: Literal["drive_fault"]
    axis: str
    error_code: Annotated[int, Field(ge=0x1000, le=0xFFFF)] = 0x5000


class NodeSilent(_Fault):
    kind: Literal["node_silent"]
    axis: str


class FrameDrop(_Fault):
    kind: Literal["frame_drop"]
    bus: str
    probability: Annotated[float, Field(gt=0, le=1)] = 1.0


class FrameDelay(_Fault):
    kind: Literal["frame_delay"]
    bus: str
    delay_s: Annotated[float, Field(gt=0, le=1.0)]


class BusOff(_Fault):
    kind: Literal["bus_off"]
    bus: str


Fault = Annotated[
    CableBreak
    | Slip
    | Creep
    | LoadCellOffset
    | LoadCellDrift
    | LoadCellStuck
    | LoadCellDead
    | EncoderStuck
    | EncoderJump
    | LevelWindDrift
    | LevelWindStall
    | Snag
    | MotorOverTemperature
    | DriveFault
    | NodeSilent
    | FrameDrop
    | FrameDelay
    | BusOff,
    Field(discriminator="kind"),
]
FAULT = TypeAdapter(Fault)


class Scenario(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    name: str = Field(min_length=1)
    faults: list[Fault] = Field(min_length=1)


class ScenarioError(ValueError):
    """A scenario that must not run; the message lists every problem with its path."""


def _format(error: ValidationError) -> str:
    lines = []
    for item in error.errors(include_url=False):
        loc = ".".join(str(p) for p in item["loc"])
        value = "" if item["type"] == "missing" else f" [value: {item.get('input')!r}]"
        lines.append(f"  {loc}: {item['msg']}{value}")
    return "\n".join(lines)


def parse_fault(data: object) -> Fault:
    try:
        return FAULT.validate_python(data)
    except ValidationError as error:
        raise ScenarioError("fault:\n" + _format(error)) from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a YAML scenario: ``{name, faults: [{kind, at_s, ...}, ...]}``."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as error:
        raise ScenarioError(f"{path}: cannot read: {error.strerror}") from None
    except yaml.YAMLError as error:
        raise ScenarioError(f"{path}: invalid YAML: {error}") from None
    try:
        return Scenario.model_validate(data)
    except ValidationError as error:
        raise ScenarioError(f"{path}:\n{_format(error)}") from None


def check_targets(fault: Fault, cables: list[str], axes: list[str], buses: list[str]) -> None:
    """Refuse a fault whose cable, axis or bus the robot does not have."""
    for field, known in (("cable", cables), ("axis", axes), ("bus", buses)):
        name = getattr(fault, field, None)
        if name is not None and name not in known:
            raise ScenarioError(
                f"{fault.kind}: {field} {name!r} does not exist (have {', '.join(known)})"
            )
