"""YAML → validated, fully resolved :class:`~gateway.profile.schema.Robot`.

Every error names the YAML path (and line), the offending value and the rule, e.g.
``cables[3].platform_anchor_m (line 42): expected 3 numbers, got 2``. Defaults that depend on
the motion pattern (gravity, COM, home pose, CAN node ids) are filled in here, so the rest of
the gateway never sees a ``None`` in them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml
from pydantic import ValidationError

from gateway.model.pose import MotionPattern
from gateway.profile.issues import (
    Issue,
    ProfileError,
    line_index,
    nearest_line,
    pydantic_issues,
)
from gateway.profile.schema import DEFAULT_ANGLE_BOUND_RAD, Cable, CableCan, Robot, ZenohSettings


def _expect_len(issues: list[Issue], path: str, value: list[Any] | None, n: int) -> None:
    if value is not None and len(value) != n:
        issues.append(Issue(path, f"expected {n} numbers, got {len(value)}", value))


def _check_limits(issues: list[Issue], path: str, limits: list[float] | None) -> None:
    if limits is None:
        return
    if len(limits) != 2:
        issues.append(Issue(path, f"expected 2 numbers [min, max], got {len(limits)}", limits))
    elif not 0.0 <= limits[0] < limits[1]:
        issues.append(Issue(path, "expected 0 ≤ t_min < t_max", limits))


def structural_issues(robot: Robot) -> list[Issue]:
    """Rules that pydantic field types cannot express: sizes by motion pattern, uniqueness,
    bus references."""
    pattern = robot.platform.motion_pattern
    dim, dof = pattern.dim, pattern.dof
    issues: list[Issue] = []
    _expect_len(issues, "platform.com_m", robot.platform.com_m, dim)
    _expect_len(issues, "gravity_m_s2", robot.gravity_m_s2, dim)
    inertia = robot.platform.inertia_kg_m2
    if inertia is not None:
        shape = np.shape(inertia)
        allowed = {MotionPattern.P3R3T: [(3,), (3, 3)], MotionPattern.P1R2T: [()]}
        if shape not in allowed.get(pattern, []):
            rule = {
                MotionPattern.P3R3T: "expected [Ixx, Iyy, Izz] or a 3×3 matrix",
                MotionPattern.P1R2T: "expected one number (Izz)",
            }.get(pattern, f"a {pattern.value} point mass has no inertia")
            issues.append(Issue("platform.inertia_kg_m2", rule, inertia))
    _check_limits(issues, "tension_limits_N", robot.tension_limits_N)
    if len(robot.cables) < dof:
        issues.append(
            Issue(
                "cables",
                f"a {pattern.value} platform needs at least {dof} cables, got {len(robot.cables)}",
            )
        )
    bus_names = [bus.name for bus in robot.can.buses]
    for i, bus in enumerate(robot.can.buses):
        if bus_names.index(bus.name) != i:
            issues.append(Issue(f"can.buses[{i}].name", "duplicate bus name", bus.name))
    seen_names: dict[str, int] = {}
    seen_nodes: dict[tuple[str, int], str] = {}
    for i, cable in enumerate(robot.cables):
        path = f"cables[{i}]"
        if cable.name in seen_names:
            issues.append(
                Issue(f"{path}.name", f"duplicate of cables[{seen_names[cable.name]}]", cable.name)
            )
        seen_names.setdefault(cable.name, i)
        _expect_len(issues, f"{path}.base_anchor_m", cable.base_anchor_m, dim)
        _expect_len(issues, f"{path}.platform_anchor_m", cable.platform_anchor_m, dim)
        _check_limits(issues, f"{path}.tension_limits_N", cable.tension_limits_N)
        placed = _placed_can(robot, cable, i)
        bus = placed.bus
        if cable.can.bus is not None and cable.can.bus not in bus_names:
            issues.append(
                Issue(f"{path}.can.bus", f"no such bus (have {bus_names})", cable.can.bus)
            )
        for key, node in (
            ("node_id", placed.node_id),
            ("level_wind_node_id", placed.level_wind_node_id),
        ):
            top = 63 if robot.can.protocol == "odrive" else 127
            if not 1 <= node <= top:
                issues.append(
                    Issue(
                        f"{path}.can.{key}",
                        f"node id must be 1..{top} for {robot.can.protocol}",
                        node,
                    )
                )
            owner = seen_nodes.setdefault((bus, node), f"{path}.can.{key}")
            if owner != f"{path}.can.{key}":
                issues.append(
                    Issue(
                        f"{path}.can.{key}",
                        f"node {node} on bus {bus} already used by {owner}",
                        node,
                    )
                )
    ws = robot.workspace
    _expect_len(issues, "workspace.home_pose", ws.home_pose, dof)
    _expect_len(issues, "workspace.force_range_N", ws.force_range_N, dim)
    n_moments = {MotionPattern.P3R3T: 3, MotionPattern.P1R2T: 1}.get(pattern, 0)
    if ws.moment_range_Nm is not None and n_moments == 0:
        issues.append(
            Issue(
                "workspace.moment_range_Nm",
                f"a {pattern.value} point mass takes no moments",
                ws.moment_range_Nm,
            )
        )
    else:
        _expect_len(issues, "workspace.moment_range_Nm", ws.moment_range_Nm, n_moments)
    _check_bounds(issues, "workspace.bounds_m", ws.bounds_m, dim, ws.home_pose, 0)
    _check_bounds(
        issues, "workspace.angle_bounds_rad", ws.angle_bounds_rad, dof - dim, ws.home_pose, dim
    )
    return issues


def _check_bounds(
    issues: list[Issue],
    path: str,
    bounds: list[list[float]] | None,
    count: int,
    home: list[float] | None,
    first: int,
) -> None:
    """``count`` [min, max] pairs with min < max, the home pose's coordinates ``first`` …
    inside them."""
    if bounds is None:
        return
    if len(bounds) != count:
        issues.append(Issue(path, f"expected {count} [min, max] pairs, got {len(bounds)}", bounds))
        return
    for k, pair in enumerate(bounds):
        if len(pair) != 2 or pair[0] >= pair[1]:
            issues.append(Issue(f"{path}[{k}]", "expected [min, max], min < max", pair))
        elif (
            home is not None and len(home) > first + k and not pair[0] <= home[first + k] <= pair[1]
        ):
            issues.append(
                Issue(
                    f"{path}[{k}]",
                    f"the home pose's {home[first + k]:g} must be inside [min, max]",
                    pair,
                )
            )


def _placed_can(robot: Robot, cable: Cable, i: int) -> CableCan:
    """The cable's CAN placement with defaults: first bus, node i+1, level-wind i+1+N."""
    n = len(robot.cables)
    return cable.can.model_copy(
        update={
            "bus": cable.can.bus or robot.can.buses[0].name,
            "node_id": cable.can.node_id or i + 1,
            "level_wind_node_id": cable.can.level_wind_node_id or i + 1 + n,
        }
    )


def _resolve(robot: Robot) -> Robot:
    """Fill the pattern-dependent defaults."""
    pattern = robot.platform.motion_pattern
    dim = pattern.dim
    gravity = robot.gravity_m_s2 or ([0.0, 0.0, -9.81] if dim == 3 else [0.0, -9.81])
    platform = robot.platform.model_copy(update={"com_m": robot.platform.com_m or [0.0] * dim})
    cables = [
        cable.model_copy(
            update={
                "tension_limits_N": cable.tension_limits_N or robot.tension_limits_N,
                "can": _placed_can(robot, cable, i),
            }
        )
        for i, cable in enumerate(robot.cables)
    ]
    anchors = np.array([c.base_anchor_m for c in robot.cables])
    ws = robot.workspace
    home = ws.home_pose
    if home is None:
        centroid = anchors.mean(axis=0).tolist()
        home = centroid + [0.0] * (pattern.dof - dim)
    bounds = ws.bounds_m or [
        [float(lo), float(hi)] for lo, hi in zip(anchors.min(0), anchors.max(0), strict=True)
    ]
    angle_bounds = ws.angle_bounds_rad or [
        [a - DEFAULT_ANGLE_BOUND_RAD, a + DEFAULT_ANGLE_BOUND_RAD] for a in home[dim:]
    ]
    n_moments = {MotionPattern.P3R3T: 3, MotionPattern.P1R2T: 1}.get(pattern, 0)
    workspace = ws.model_copy(
        update={
            "home_pose": home,
            "force_range_N": ws.force_range_N or [0.0] * dim,
            "moment_range_Nm": ws.moment_range_Nm or [0.0] * n_moments,
            "bounds_m": bounds,
            "angle_bounds_rad": angle_bounds,
        }
    )
    return robot.model_copy(
        update={
            "gravity_m_s2": gravity,
            "platform": platform,
            "cables": cables,
            "workspace": workspace,
        }
    )


def parse_profile(
    data: Any, source: str = "<profile>", text: str | None = None, base_dir: Path | None = None
) -> Robot:
    """Validate a profile mapping; raise :class:`ProfileError` listing every error.

    Relative file names in the profile (the EDS) are taken from ``base_dir``, by default the
    shipped profiles folder.
    """
    lines = line_index(text) if text is not None else {}
    if not isinstance(data, dict):
        raise ProfileError(source, [Issue("", "expected a mapping at the top level", data)])
    try:
        robot = Robot.model_validate(data)
    except ValidationError as error:
        issues = pydantic_issues(error)
    else:
        issues = structural_issues(robot)
        eds = _eds_path(robot, base_dir)
        if robot.can.protocol == "cia402" and not eds.is_file():
            issues.append(Issue("can.eds", f"no EDS file at {eds}", robot.can.eds))
        for where, path in _zenoh_files(robot.zenoh, base_dir):
            if not path.is_file():
                issues.append(Issue(where, f"no file at {path}", str(path)))
    if issues:
        located = [
            Issue(i.path, i.rule, i.value, i.severity, nearest_line(lines, i.path)) for i in issues
        ]
        raise ProfileError(source, located)
    resolved = _resolve(robot)
    can = resolved.can.model_copy(update={"eds": str(_eds_path(robot, base_dir))})
    return resolved.model_copy(update={"can": can, "zenoh": _zenoh_resolved(robot, base_dir)})


def _zenoh_files(settings: ZenohSettings, base_dir: Path | None) -> list[tuple[str, Path]]:
    """(profile path, file) of every file the zenoh section names, relative ones taken from
    the profile's folder."""
    base = base_dir or Path.cwd()
    out = []
    for section, model in (("tls", settings.tls), ("auth", settings.auth)):
        for key, value in (model.model_dump() if model is not None else {}).items():
            if isinstance(value, Path):
                out.append((f"zenoh.{section}.{key}", base / value))
    if settings.config_file is not None:
        out.append(("zenoh.config_file", base / settings.config_file))
    return out


def _zenoh_resolved(robot: Robot, base_dir: Path | None) -> ZenohSettings:
    settings = robot.zenoh
    update: dict[str, Any] = {}
    for where, path in _zenoh_files(settings, base_dir):
        parts = where.split(".")
        if len(parts) == 2:
            update[parts[1]] = path
        else:
            model = update.get(parts[1]) or getattr(settings, parts[1])
            update[parts[1]] = model.model_copy(update={parts[2]: path})
    return settings.model_copy(update=update)


#: The folder of the shipped profiles (holds eds/winch-drive.eds).
SHIPPED_PROFILES = Path(__file__).resolve().parents[2] / "profiles"


def _eds_path(robot: Robot, base_dir: Path | None) -> Path:
    path = Path(robot.can.eds)
    if path.is_absolute():
        return path
    local = (base_dir or SHIPPED_PROFILES) / path
    return local if local.is_file() or base_dir is None else SHIPPED_PROFILES / path


def load_profile(path: str | Path) -> Robot:
    """Read and validate a YAML profile file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise ProfileError(str(path), [Issue("", f"cannot read file: {error.strerror}")]) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        line = mark.line + 1 if mark is not None else None
        problem = getattr(error, "problem", None) or str(error)
        raise ProfileError(str(path), [Issue("", f"invalid YAML: {problem}", line=line)]) from None
    return parse_profile(data, str(path), text, path.resolve().parent)
