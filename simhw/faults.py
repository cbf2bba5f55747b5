"""Fault injection: the typed faults, applied to a running emulator.

``emulator.inject(fault)`` (or a scenario file, :mod:`simhw.scenario`) schedules each fault
at ``at_s`` seconds after the call, in the emulator's clock, and reverts it after
``duration_s`` when one is given. Every fault names its target by the profile's names: a
cable (``w3``), an axis (``w3`` or ``w3.lw``), or a bus (``fd0``); a fault naming something
the robot does not have is refused before anything runs."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError, model_validator


class _Fault(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    at_s: Annotated[float, Field(ge=0)] = 0.0
    duration_s: Annotated[float, Field(gt=0)] | None = None


class CableBreak(_Fault):
    """The cable parts: no tension from then on."""

    kind: Literal["cable_break"]
    cable: str


class Slip(_Fault):
    """The cable slips ``amount_m`` on its drum or capstan at once."""

    kind: Literal["slip"]
    cable: str
    amount_m: Annotated[float, Field(gt=0, le=1.0)]


class Creep(_Fault):
    """The cable's unstretched length grows at ``rate_m_per_h`` (fibre creep)."""

    kind: Literal["creep"]
    cable: str
    rate_m_per_h: Annotated[float, Field(gt=0, le=1.0)]


class LoadCellOffset(_Fault):
    """The load cell reads ``offset_N`` more than the tension."""

    kind: Literal["loadcell_offset"]
    cable: str
    offset_N: float


class LoadCellDrift(_Fault):
    """The load cell's reading drifts at ``rate_N_per_s``."""

    kind: Literal["loadcell_drift"]
    cable: str
    rate_N_per_s: float


class LoadCellStuck(_Fault):
    """The load cell keeps its last reading."""

    kind: Literal["loadcell_stuck"]
    cable: str


class LoadCellDead(_Fault):
    """The load cell reads 0."""

    kind: Literal["loadcell_dead"]
    cable: str


class EncoderStuck(_Fault):
    """The motor or drum encoder keeps its last count."""

    kind: Literal["encoder_stuck"]
    cable: str
    encoder: Literal["motor", "drum"]


class EncoderJump(_Fault):
    """The motor or drum encoder's count jumps by ``jump_rad`` (of its shaft)."""

    kind: Literal["encoder_jump"]
    cable: str
    encoder: Literal["motor", "drum"]
    jump_rad: float


class LevelWindDrift(_Fault):
    """The level-wind carriage drifts off its lead at ``rate_m_s``."""

    kind: Literal["level_wind_drift"]
    cable: str
    rate_m_s: Annotated[float, Field(gt=-0.1, lt=0.1)]


class LevelWindStall(_Fault):
    """The level-wind carriage stops while its drum winds (layering error)."""

    kind: Literal["level_wind_stall"]
    cable: str


class Payload(_Fault):
    """A payload hung at the platform's COM: its weight and its inertia (not a fault of
    the robot: what the gateway must be told of with ``payload``; untold, an external
    load)."""

    kind: Literal["payload"]
    mass_kg: Annotated[float, Field(gt=0, allow_inf_nan=False)] | None = None
    platform_masses: Annotated[float, Field(gt=0, allow_inf_nan=False)] | None = None
    """The mass in platform masses: portable across robots of any size."""

    @model_validator(mode="after")
    def _one_mass(self) -> Payload:
        if (self.mass_kg is None) == (self.platform_masses is None):
            raise ValueError("give exactly one of mass_kg and platform_masses")
        return self

    def mass(self, platform_kg: float) -> float:
        """The payload's mass (kg)."""
        return self.mass_kg if self.mass_kg is not None else self.platform_masses * platform_kg


class Snag(_Fault):
    """An external force on the platform at its COM (N, world axes; as many as the
    translation axes): a snag on an obstacle, a person pulling, an unplanned payload."""

    kind: Literal["snag"]
    force_N: list[Annotated[float, Field(allow_inf_nan=False)]] | None = None
    force_weights: list[Annotated[float, Field(allow_inf_nan=False)]] | None = None
    """The force in platform weights (m·|g| each): portable across robots of any size."""

    @model_validator(mode="after")
    def _one_force(self) -> Snag:
        if (self.force_N is None) == (self.force_weights is None):
            raise ValueError("give exactly one of force_N and force_weights")
        return self

    def force(self, mass_kg: float, gravity_m_s2: float) -> list[float]:
        """The force (N, world axes)."""
        if self.force_N is not None:
            return list(self.force_N)
        assert self.force_weights is not None
        return [w * mass_kg * gravity_m_s2 for w in self.force_weights]


class MotorOverTemperature(_Fault):
    """The winch motor is at ``temperature_C``; above 120 °C its drive faults (EMCY 0x4310)."""

    kind: Literal["motor_overtemp"]
    cable: str
    temperature_C: Annotated[float, Field(gt=-50, le=300)] = 130.0


class DriveFault(_Fault):
    """The axis' drive faults with ``error_code`` (EMCY)."""

    kind: Literal["drive_fault"]
    axis: str
    error_code: Annotated[int, Field(ge=0x1000, le=0xFFFF)] = 0x5000


class NodeSilent(_Fault):
    """The axis' node sends nothing (no PDO, heartbeat or EMCY)."""

    kind: Literal["node_silent"]
    axis: str


class FrameDrop(_Fault):
    """The bus loses each frame with ``probability``."""

    kind: Literal["frame_drop"]
    bus: str
    probability: Annotated[float, Field(gt=0, le=1)] = 1.0


class FrameDelay(_Fault):
    """The bus delivers every frame ``delay_s`` late."""

    kind: Literal["frame_delay"]
    bus: str
    delay_s: Annotated[float, Field(gt=0, le=1.0)]


class CableTemperature(_Fault):
    """The cables (or one) are at ``temperature_C``: their modulus follows E(T) (the
    profile's dE_dT, e.g. HMPE −0.3 GPa/K, −20 % between 0 and 40 °C outdoors)."""

    kind: Literal["cable_temperature"]
    temperature_C: Annotated[float, Field(ge=-40, le=80)]
    cable: str | None = None
    """None: every cable."""


class BusOff(_Fault):
    """The bus' controller goes bus-off: nothing is sent or received."""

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
    | Payload
    | MotorOverTemperature
    | DriveFault
    | NodeSilent
    | FrameDrop
    | FrameDelay
    | BusOff
    | CableTemperature,
    Field(discriminator="kind"),
]
FAULT = TypeAdapter(Fault)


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


def check_targets(fault: Fault, cables: list[str], axes: list[str], buses: list[str]) -> None:
    """Refuse a fault whose cable, axis or bus the robot does not have."""
    for field, known in (("cable", cables), ("axis", axes), ("bus", buses)):
        name = getattr(fault, field, None)
        if name is not None and name not in known:
            raise ScenarioError(
                f"{fault.kind}: {field} {name!r} does not exist (have {', '.join(known)})"
            )


CATCHES: dict[str, tuple[str, ...]] = {
    "cable_break": ("break",),
    "slip": ("slip",),
    "creep": ("creep",),
    "loadcell_offset": ("loadcell_disagrees",),
    "loadcell_drift": ("loadcell_disagrees",),
    "loadcell_stuck": ("loadcell_disagrees",),
    "loadcell_dead": ("loadcell_disagrees",),
    "encoder_stuck": ("encoder_disagreement",),
    "encoder_jump": ("encoder_disagreement", "slip"),
    "level_wind_drift": ("layering",),
    "level_wind_stall": ("layering",),
    "snag": ("snag", "wfw_exit"),
    "motor_overtemp": ("emcy",),
    "drive_fault": ("emcy", "drive_fault"),
    "node_silent": ("feedback_missing", "heartbeat_lost"),
    "frame_drop": ("feedback_missing",),
    "frame_delay": ("feedback_missing",),
    "bus_off": ("bus_off",),
    "cable_temperature": (),
    "payload": ("snag",),
}
"""The verdict rules meant to catch each fault kind (DESIGN §4's table). A drum-encoder
jump is an encoder fault; a motor-encoder jump moves the cable (the servo follows the false
reading) and is seen as a slip. A frame delay within the feedback timeout is a slow link
and is meant to raise nothing; so is a cable temperature within the profile's E(T) (the
tension loop compensates the modulus). An undeclared payload is an external load (snag)."""

_UNITS = {
    "_s": "s",
    "_m": "m",
    "_N": "N",
    "_C": "°C",
    "_rad": "rad",
    "_per_s": "/s",
    "_m_s": "m/s",
    "_m_per_h": "m/h",
    "_N_per_s": "N/s",
}
_TARGETS = ("cable", "axis", "bus")


def catalogue() -> list[dict[str, object]]:
    """Every fault kind: its target, parameters (type, unit, range, default), the rules
    meant to catch it and what it models."""
    out = []
    for model in Fault.__args__[0].__args__:  # the union's members
        schema = model.model_json_schema()
        kind = schema["properties"]["kind"]["const"]
        params = []
        for name, prop in schema["properties"].items():
            if name == "kind" or name in _TARGETS:
                continue
            prop = next((p for p in prop.get("anyOf", []) if p.get("type") != "null"), prop)
            unit = max(
                (u for suffix, u in _UNITS.items() if name.endswith(suffix)), key=len, default=""
            )
            low = prop.get("minimum", prop.get("exclusiveMinimum"))
            high = prop.get("maximum", prop.get("exclusiveMaximum"))
            params.append(
                {
                    "name": name,
                    "type": prop.get("type", "any"),
                    "unit": unit,
                    "min": low,
                    "min_exclusive": "exclusiveMinimum" in prop,
                    "max": high,
                    "max_exclusive": "exclusiveMaximum" in prop,
                    "enum": prop.get("enum"),
                    "default": schema["properties"][name].get("default"),
                    "required": name in schema.get("required", []),
                }
            )
        target = next((t for t in _TARGETS if t in schema["properties"]), None)
        doc = " ".join((model.__doc__ or "").replace("``", "").split())
        out.append(
            {
                "kind": kind,
                "target": target,
                "parameters": params,
                "caught_by": list(CATCHES[kind]),
                "about": doc,
            }
        )
    return out
