"""Fault scenarios with expectations: what is injected, from which start, and what the
gateway must do about it (the harness's file format, README "Fault scenarios").

A scenario names its targets by the profile's names (``w3``, ``w3.lw``, ``fd0``) or, to be
portable across robots, by place: ``"#3"`` is the profile's third cable (its axis, ``"#3.lw"``
its level-wind axis), ``"bus#1"`` its first bus. With ``for_each_cable: true`` it is one case
per cable, ``$cable`` standing for that cable and ``$next`` for the one after it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from gateway.profile.issues import Issue, line_index, nearest_line, pydantic_issues
from gateway.profile.schema import Robot
from simhw.faults import FAULT, Fault, ScenarioError, Snag, check_targets

FAULT_RULES = frozenset(
    {
        "break",
        "slip",
        "encoder_disagreement",
        "layering",
        "slack",
        "over_tension",
        "snag",
        "wfw_exit",
        "feedback_missing",
        "drive_fault",
        "heartbeat_lost",
        "emcy",
        "state_timeout",
        "nmt_state",
        "bus_off",
    }
)
"""Verdict rules of fault severity (the cycle stops or sheds the cable)."""
WARN_RULES = frozenset(
    {
        "creep",
        "loadcell_disagrees",
        "loadcell_saturated",
        "fk_residual",
        "wfw_margin",
        "bad_statusword",
        "setpoint_saturated",
        "setpoint_invalid",
        "send_failure",
        "reader_error",
        "error_frame",
        "overload",
    }
)
RULES = FAULT_RULES | WARN_RULES

Reaction = Literal["fault", "load_shed", "view_swapped", "warn", "none"]
"""What the cycle ends in: ``fault`` (stopped, fault state); ``load_shed`` (a broken cable
dropped and the rest holding where the WFW on them allows — else a controlled stop into
fault, decided per case from the profile's WFW); ``view_swapped`` (operating, a load cell
replaced by the torque view); ``warn`` (operating, warned); ``none`` (operating, nothing
said)."""

_Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


_Fraction = Annotated[float, Field(ge=-1, le=1)]
_Angle = Annotated[float, Field(ge=-0.5, le=0.5)]


class Start(_Strict):
    """Where the faults find the robot. ``ready``: at home after pretension. ``holding``:
    after a move and holding at its end. ``moving``: a move begun at time 0 (the faults'
    ``at_s`` count from there), at ``max_velocity`` (default the profile's). The move's
    target is portable across robots: ``toward`` [x, y, z] is the fraction of the way from
    home to the workspace bound on each axis (−1…1; z ignored in the plane), ``angles_rad``
    [rx, ry, rz] is added to home's orientation (only rz in the plane, none for a point
    mass)."""

    state: Literal["ready", "holding", "moving"] = "ready"
    pose: list[Annotated[float, Field(allow_inf_nan=False)]] | None = None
    """Or the target as a pose of one robot (DESIGN §2, as many numbers as its DOF)."""
    toward: Annotated[list[_Fraction], Field(min_length=3, max_length=3)] | None = None
    angles_rad: Annotated[list[_Angle], Field(min_length=3, max_length=3)] = [0.0, 0.0, 0.0]
    max_velocity: _Positive | None = None

    @model_validator(mode="after")
    def _target_needs_a_move(self) -> Start:
        given = (self.toward is not None) + (self.pose is not None)
        if self.state == "ready" and given:
            raise ValueError("a 'ready' start is at home; use state holding or moving")
        if self.state != "ready" and given != 1:
            raise ValueError(f"state {self.state!r} needs the move's target: toward or pose")
        return self

    def target(self, robot: Robot) -> np.ndarray | None:
        """The move's target pose (dof,) on ``robot``, or None for a ready start."""
        if self.pose is not None:
            return np.array(self.pose, dtype=float)
        if self.toward is None:
            return None
        pattern = robot.platform.motion_pattern
        dim = pattern.dim
        home = np.array(robot.workspace.home_pose, dtype=float)
        bounds = np.array(robot.workspace.bounds_m, dtype=float)
        f = np.array(self.toward[:dim])
        pose = home.copy()
        reach = np.where(f >= 0, bounds[:, 1] - home[:dim], home[:dim] - bounds[:, 0])
        pose[:dim] += f * reach
        rotations = pattern.dof - dim
        if rotations:
            pose[dim:] += self.angles_rad[3 - rotations :]
        return pose


class Detect(_Strict):
    """A verdict that must fire: its rule (or any of several, e.g. a pull caught as a snag
    or as the slack of the cable opposite), on which cable or axis (optional), and at most
    ``within_ms`` after the first fault is applied."""

    rule: str | list[str]
    cable: str | None = None
    within_ms: _Positive

    @property
    def rules(self) -> tuple[str, ...]:
        return (self.rule,) if isinstance(self.rule, str) else tuple(self.rule)

    @property
    def key(self) -> str:
        """How reports name it: ``break w3``, ``snag|slack``."""
        return f"{'|'.join(self.rules)} {self.cable or ''}".strip()

    @model_validator(mode="after")
    def _known_rule(self) -> Detect:
        for rule in self.rules:
            if rule not in RULES:
                raise ValueError(f"rule {rule!r} is not a verdict rule (have {sorted(RULES)})")
        if not self.rules:
            raise ValueError("rule: name at least one verdict rule")
        return self


class Expect(_Strict):
    detect: list[Detect] = []
    reaction: Reaction
    max_deviation_m: _Positive | None = None
    """Bound on the true platform's deviation from its commanded path since the first fault
    (the change of true − commanded position)."""
    max_tension_N: _Positive | None = None
    """Bound on the peak true cable tension after the first fault."""
    allow: list[str] = []
    """Rules that may fire besides the detected ones (any verdict labelled a consequence of
    the detected cause is allowed too)."""

    @model_validator(mode="after")
    def _consistent(self) -> Expect:
        for rule in self.allow:
            if rule not in RULES:
                raise ValueError(f"allow: {rule!r} is not a verdict rule")
        both = {r for d in self.detect for r in d.rules} & set(self.allow)
        if both:
            raise ValueError(f"allow: {sorted(both)} are also under detect")
        faults = [r for d in self.detect for r in d.rules if r in FAULT_RULES]
        if self.reaction in ("warn", "none", "view_swapped") and faults:
            raise ValueError(
                f"reaction {self.reaction!r} contradicts detect {faults}: "
                "those rules stop the cycle"
            )
        if self.reaction == "load_shed" and "break" not in {
            r for d in self.detect for r in d.rules
        }:
            raise ValueError("reaction 'load_shed' needs a 'break' under detect")
        if self.reaction == "none" and self.detect:
            raise ValueError("reaction 'none' contradicts a verdict under detect")
        if self.reaction in ("fault", "warn", "view_swapped") and not self.detect:
            raise ValueError(f"reaction {self.reaction!r} needs the verdict under detect")
        return self


class ProfileChanges(_Strict):
    """What differs on one profile: its faults (e.g. a larger pull for a heavier robot)
    and expectations (e.g. a suspended robot's larger swing)."""

    faults: list[Fault] | None = None
    max_deviation_m: _Positive | None = None
    max_tension_N: _Positive | None = None
    reaction: Reaction | None = None
    allow: list[str] | None = None


class Scenario(_Strict):
    name: str = Field(min_length=1)
    description: str = ""
    profiles: list[str] | None = None
    """The profiles the scenario is written for (None: any)."""
    min_redundancy: Annotated[int, Field(ge=0)] = 0
    """Cables beyond the degrees of freedom the robot needs (e.g. 1 for a load shed)."""
    for_each_cable: bool = False
    duration_s: _Positive = 2.0
    """Run time after the start (s)."""
    slow: bool = False
    """Long in simulated time (creep over minutes): run by ``make soak`` and the matrix,
    not by the fast subset in ``make test``."""
    start: Start = Start()
    faults: list[Fault] = []
    expect: Expect
    by_profile: dict[str, ProfileChanges] = {}

    @model_validator(mode="after")
    def _times(self) -> Scenario:
        everyone = [("faults", self.faults)] + [
            (f"by_profile.{name}.faults", c.faults or []) for name, c in self.by_profile.items()
        ]
        for path, fault in ((f"{p}[{i}]", f) for p, fs in everyone for i, f in enumerate(fs)):
            if fault.at_s >= self.duration_s:
                raise ValueError(
                    f"{path}.at_s: {fault.at_s} s is not before the run's end "
                    f"(duration_s {self.duration_s} s)"
                )
        if not self.faults and self.expect.detect:
            raise ValueError("expect.detect: a scenario without faults must detect nothing")
        for name in self.by_profile:
            try:
                self.expect_for(name)
            except ValueError as error:
                raise ValueError(f"by_profile.{name}: {error}") from None
        return self

    def expect_for(self, profile: str) -> Expect:
        """``expect`` with the changes for ``profile`` (checked like ``expect`` itself)."""
        changes = self.by_profile.get(profile)
        if changes is None:
            return self.expect
        data = self.expect.model_dump() | changes.model_dump(exclude_none=True, exclude={"faults"})
        return Expect.model_validate(data)

    def faults_for(self, profile: str) -> list[Fault]:
        changes = self.by_profile.get(profile)
        return self.faults if changes is None or changes.faults is None else changes.faults


@dataclass(frozen=True)
class Case:
    """A scenario made concrete for one robot (its targets resolved, one cable for
    ``for_each_cable``)."""

    scenario: Scenario
    label: str
    faults: list[Fault]
    detect: list[Detect]
    expect: Expect
    """The scenario's expectations for this robot (its ``by_profile`` changes applied);
    their detections with targets resolved are :attr:`detect`."""
    target: np.ndarray | None
    """(dof,) the start's move target, or None (ready at home)."""


@dataclass(frozen=True)
class ScenarioFile:
    scenario: Scenario
    source: str
    lines: dict[str, int]

    def cases(self, robot: Robot) -> list[Case]:
        """The cases this scenario runs on ``robot``; ScenarioError naming the file, the
        field, its line and the reason for a target the robot does not have, or a start
        pose or force of the wrong size; [] when the scenario is not meant for this robot."""
        s = self.scenario
        if s.profiles is not None and robot.name not in s.profiles:
            return []
        cables = [c.name for c in robot.cables]
        pattern = robot.platform.motion_pattern
        if len(cables) - pattern.dof < s.min_redundancy:
            return []
        problems: list[Issue] = []
        if s.start.pose is not None and len(s.start.pose) != pattern.dof:
            problems.append(
                Issue("start.pose", f"expected {pattern.dof} numbers ({robot.name})", s.start.pose)
            )
        choices = cables if s.for_each_cable else [None]
        out = []
        for k, cable in enumerate(choices):
            subs = (
                {} if cable is None else {"$cable": cable, "$next": cables[(k + 1) % len(cables)]}
            )
            faults = [
                self._resolve(f"faults[{i}]", f.model_dump(), robot, subs, problems)
                for i, f in enumerate(s.faults_for(robot.name))
            ]
            detect = [
                self._resolve(f"expect.detect[{i}]", d.model_dump(), robot, subs, problems)
                for i, d in enumerate(s.expect.detect)
            ]
            label = s.name if cable is None else f"{s.name}[{cable}]"
            if not problems:
                out.append(
                    Case(
                        s,
                        label,
                        [FAULT.validate_python(f) for f in faults],
                        [Detect.model_validate(d) for d in detect],
                        s.expect_for(robot.name),
                        s.start.target(robot),
                    )
                )
        for i, fault in enumerate(s.faults_for(robot.name)):
            force = (fault.force_N or fault.force_weights) if isinstance(fault, Snag) else None
            if force is not None and len(force) != pattern.dim:
                problems.append(
                    Issue(f"faults[{i}]", f"expected {pattern.dim} force components", force)
                )
        if problems:
            raise ScenarioError(self._report(problems, f"not for {robot.name}"))
        return out

    def _resolve(
        self,
        path: str,
        item: dict[str, Any],
        robot: Robot,
        subs: dict[str, str],
        problems: list[Issue],
    ) -> dict[str, Any]:
        cables = [c.name for c in robot.cables]
        axes = [*cables, *(f"{c}.lw" for c in cables)]
        buses = [b.name for b in robot.can.buses]
        for key in ("cable", "axis", "bus"):
            name = item.get(key)
            if not isinstance(name, str):
                continue
            resolved = _place(subs.get(name, name), cables, buses)
            if resolved is None:  # said once: the checks below would name it again
                problems.append(Issue(f"{path}.{key}", f"no such place on {robot.name}", name))
                return item
            item[key] = resolved
        kind = item.get("kind")
        if kind is not None:
            try:
                check_targets(FAULT.validate_python(item), cables, axes, buses)
            except ScenarioError as error:
                problems.append(Issue(path, str(error)))
        elif item.get("cable") is not None and item["cable"] not in axes:
            problems.append(Issue(f"{path}.cable", f"not a cable of {robot.name}", item["cable"]))
        return item

    def _report(self, issues: list[Issue], what: str) -> str:
        lines = [
            str(Issue(i.path, i.rule, i.value, line=nearest_line(self.lines, i.path)))
            for i in issues
        ]
        return f"{self.source}: {what}:\n" + "\n".join(f"  {line}" for line in lines)


_INDEX = re.compile(r"^(bus)?#(\d+)(\.lw)?$")


def _place(name: str, cables: list[str], buses: list[str]) -> str | None:
    """``#k`` → the k-th cable (``#k.lw`` its level wind), ``bus#k`` → the k-th bus; a
    name passes through (checked later against the robot)."""
    m = _INDEX.match(name)
    if m is None:
        return name
    k = int(m.group(2)) - 1
    names = buses if m.group(1) else cables
    if not 0 <= k < len(names) or (m.group(1) and m.group(3)):
        return None
    return names[k] + (m.group(3) or "")


def parse_scenario(data: object, source: str = "<scenario>", text: str = "") -> ScenarioFile:
    lines = line_index(text) if text else {}
    try:
        scenario = Scenario.model_validate(data)
    except ValidationError as error:
        issues = [
            Issue(i.path, i.rule, i.value, line=nearest_line(lines, i.path))
            for i in pydantic_issues(error)
        ]
        body = "\n".join(f"  {i}" for i in issues)
        raise ScenarioError(f"{source}: {len(issues)} error(s)\n{body}") from None
    return ScenarioFile(scenario, source, lines)


def load_scenario(path: str | Path) -> ScenarioFile:
    """Read and validate a YAML scenario; ScenarioError lists every problem with its path,
    line, value and rule."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
        data = yaml.safe_load(text)
    except OSError as error:
        raise ScenarioError(f"{path}: cannot read: {error.strerror}") from None
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f" (line {mark.line + 1})" if mark is not None else ""
        raise ScenarioError(f"{path}{where}: invalid YAML: {error}") from None
    return parse_scenario(data, str(path), text)


LIBRARY = Path(__file__).parent / "scenarios"
"""The shipped scenario library (one file per failure mode)."""


def library() -> list[Path]:
    return sorted(LIBRARY.glob("*.yaml"))
