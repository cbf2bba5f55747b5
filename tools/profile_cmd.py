"""`cdpr-gateway profile check`: validate a profile and print what it describes."""

from __future__ import annotations

from typing import Any

import numpy as np

from gateway.model.kinematics import inverse_kinematics
from gateway.profile.loader import Issue, ProfileError, load_profile
from gateway.profile.sanity import home_sag_m, physical_issues
from gateway.robot import RobotModel


def check(path: str) -> tuple[dict[str, Any] | None, list[Issue]]:
    """Summary (None when unusable) and every issue, errors first."""
    try:
        robot = load_profile(path)
    except ProfileError as error:
        return None, error.issues
    model = RobotModel.from_profile(robot)
    issues = sorted(physical_issues(model), key=lambda i: i.severity != "error")
    return summary(model), issues


def summary(model: RobotModel) -> dict[str, Any]:
    robot = model.profile
    home = model.home_pose
    state = inverse_kinematics(model.geometry, home)
    td = model.distributor.solve(state.structure_matrix, model.external_wrench(home))
    sag = home_sag_m(model, td.tensions_N) if td.feasible else np.full(model.n_cables, np.nan)
    return {
        "name": robot.name,
        "motion_pattern": model.pattern.value,
        "dof": model.pattern.dof,
        "cables": model.n_cables,
        "mass_kg": model.mass_kg,
        "payload_kg": robot.workspace.payload_kg,
        "tension_limits_N": [float(model.t_min_N.min()), float(model.t_max_N.max())],
        "home_pose": home.tolist(),
        "home_lengths_m": state.lengths_m.round(6).tolist(),
        "home_tensions_N": None if not td.feasible else td.tensions_N.round(3).tolist(),
        "home_sag_m": [None if np.isnan(s) else round(float(s), 4) for s in sag],
        "cycle_rate_hz": robot.can.cycle_rate_hz,
        "buses": {
            bus.name: [c.name for c in robot.cables if c.can.bus == bus.name]
            for bus in robot.can.buses
        },
    }


def render(summary_: dict[str, Any] | None, issues: list[Issue]) -> str:
    lines = []
    if summary_ is not None:
        s = summary_
        lines += [
            f"{s['name']}: {s['motion_pattern']} ({s['dof']} DOF), {s['cables']} cables, "
            f"{s['mass_kg']:g} kg platform + {s['payload_kg']:g} kg payload",
            f"  tensions {s['tension_limits_N'][0]:g}–{s['tension_limits_N'][1]:g} N, "
            f"cycle {s['cycle_rate_hz']:g} Hz on {len(s['buses'])} bus(es): "
            + ", ".join(f"{b}={len(c)} cables" for b, c in s["buses"].items()),
            f"  home pose {s['home_pose']}",
            f"  home lengths m  {s['home_lengths_m']}",
            f"  home tensions N {s['home_tensions_N']} (min-norm)",
            f"  home sag m      {s['home_sag_m']} (catenary, at those tensions)",
        ]
    lines += [str(issue) for issue in issues]
    errors = sum(issue.severity == "error" for issue in issues)
    warnings = len(issues) - errors
    if errors:
        lines.append(f"INVALID ({errors} error(s), {warnings} warning(s))")
    else:
        lines.append(f"OK with {warnings} warning(s)" if warnings else "OK")
    return "\n".join(lines)
