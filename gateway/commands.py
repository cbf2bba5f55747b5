"""Command payloads (Python API now, zenoh JSON later): pydantic models, unknown keys and
non-finite numbers refused with the field named. What a payload means for the robot (pose
dimension, bounds, limits against the profile) is checked by the cycle."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

Positive = Annotated[float, Field(gt=0)]


class _Command(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class NoArguments(_Command):
    pass


class MoveTo(_Command):
    pose: list[float]
    """Target pose in the profile's motion pattern (DESIGN §2)."""
    max_velocity: Positive | None = None
    """m/s on each translation axis; default the profile's limit, never above it."""
    max_acceleration: Positive | None = None
    max_angular_velocity: Positive | None = None
    max_angular_acceleration: Positive | None = None


class Jog(_Command):
    """Jog one pose axis (``axis``: x, y, z, a, b, c as the pattern has them) or one cable
    (``cable``: its name) at ``velocity`` (m/s or rad/s; cable: pay-out positive) until
    stopped or not renewed within the profile's ``jog_timeout_s``."""

    axis: str | None = None
    cable: str | None = None
    velocity: float

    @model_validator(mode="after")
    def _one_target(self) -> Jog:
        if (self.axis is None) == (self.cable is None):
            raise ValueError("give exactly one of axis or cable")
        return self


class Calibrate(_Command):
    """Geometric self-calibration: ``poses`` rest poses (default the profile's
    ``commissioning.calibration_poses``) chosen inside the WFW (``seed``), within ±
    ``angle_rad`` of the home orientation; ``platform``: identify the platform anchors too."""

    poses: Annotated[int, Field(ge=1, le=500)] | None = None
    seed: Annotated[int, Field(ge=0)] = 0
    angle_rad: Annotated[float, Field(ge=0, le=1.0)] | None = None
    platform: bool = False


class LoadCells(_Command):
    """Load-cell calibration at ``poses`` rest poses (default ``commissioning.loadcell_poses``);
    ``gains``: each cell's gain too (needs poses whose tensions span the cells' range)."""

    poses: Annotated[int, Field(ge=1, le=500)] | None = None
    seed: Annotated[int, Field(ge=0)] = 0
    gains: bool = False


class Payload(_Command):
    """The payload now carried at the platform's COM (kg; 0: none), at most the profile's
    ``workspace.payload_kg``."""

    kg: Annotated[float, Field(ge=0, allow_inf_nan=False)]


MODELS: dict[str, type[_Command]] = {
    "enable": NoArguments,
    "disable": NoArguments,
    "pretension": NoArguments,
    "move_to": MoveTo,
    "jog": Jog,
    "hold": NoArguments,
    "stop": NoArguments,
    "estop": NoArguments,
    "reset": NoArguments,
    "home": NoArguments,
    "calibrate": Calibrate,
    "loadcells": LoadCells,
    "retension": NoArguments,
    "reload_calibration": NoArguments,
    "payload": Payload,
}


@dataclass(frozen=True, slots=True)
class Reply:
    ok: bool
    error: str = ""
    result: dict[str, Any] = field(default_factory=dict)


def parse(name: str, payload: dict[str, Any] | None) -> _Command | str:
    """The validated command, or the error text (field, value, rule)."""
    model = MODELS.get(name)
    if model is None:
        return f"unknown command {name!r} (known: {', '.join(MODELS)})"
    try:
        return model.model_validate(payload or {})
    except ValidationError as error:
        parts = []
        for e in error.errors():
            where = ".".join(str(x) for x in e["loc"]) or "payload"
            parts.append(f"{where}: {e['msg']} (got {e.get('input')!r})")
        return f"{name}: " + "; ".join(parts)
