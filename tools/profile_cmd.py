"""`cdpr-gateway profile check`: validate a profile and print what it describes."""

from __future__ import annotations

from typing import Any

import numpy as np

from gateway.model.clearance import CableClearance
from gateway.model.fusion import PoseFusion
from gateway.model.heldmode import admittance_gain_cap, mass_whitening, slowest_mode_hz
from gateway.model.holding import admittance_scope, held_coordinates, home_spread
from gateway.model.kinematics import inverse_kinematics
from gateway.profile.calibration import calibration_path, changes, load_calibrated
from gateway.profile.loader import Issue, ProfileError, load_profile
from gateway.profile.sanity import home_sag_m, physical_issues
from gateway.robot import RobotModel
from gateway.safety.limits import MonitorLimits


def check(path: str, calibration: str | None = None) -> tuple[dict[str, Any] | None, list[Issue]]:
    """Summary (None when unusable) and every issue, errors first; the calibration record
    (``calibration``, or the one beside the profile) merged, and what it changed shown."""
    try:
        robot = load_profile(path)
        merged, record = load_calibrated(path, robot, calibration)
    except ProfileError as error:
        return None, error.issues
    model = RobotModel.from_profile(merged)
    issues = sorted(physical_issues(model), key=lambda i: i.severity != "error")
    out = summary(model)
    if record is not None:
        out["calibration"] = {
            "file": str(calibration or calibration_path(path)),
            "created": record.created.isoformat(),
            "updated": record.updated.isoformat(),
            "changes": changes(robot, record),
            "retensions": len(record.creep),
            "cumulative_creep_m": record.creep[-1].cumulative_m if record.creep else None,
        }
    return out, issues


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
        "thresholds": thresholds(model, state.lengths_m, td.tensions_N if td.feasible else None),
        "holding": holding(model),
        "home_clearance": home_clearance(model),
    }


def home_clearance(model: RobotModel) -> dict[str, Any] | None:
    """The two cables nearest to touching at the home pose (None: no pair judged, the
    cables meet at a point mass)."""
    clearance = CableClearance(model)
    i, j, distance, needed = clearance.tightest(model.home_pose, np.ones(model.n_cables, bool))
    if i < 0:
        return None
    names = clearance.names
    return {
        "cables": [names[i], names[j]],
        "distance_mm": round(distance * 1e3, 1),
        "needed_mm": round(needed * 1e3, 1),
    }


def holding(model: RobotModel) -> dict[str, Any]:
    """What the admittance corrects and why (:mod:`gateway.model.holding`)."""
    spread = home_spread(model)
    held = held_coordinates(model, spread)
    home = model.home_pose
    every = np.ones(model.n_cables, dtype=bool)
    mode_hz = slowest_mode_hz(model, home, every, mass_whitening(model))
    stiffness = model.axial_stiffness_N / inverse_kinematics(model.geometry, home).lengths_m
    return {
        "admittance_scope": admittance_scope(model, held),
        "configured": model.profile.control.tension_feedback.scope,
        "gain_m_per_N_s": model.profile.control.tension_feedback.gain_m_per_N_s,
        "home_held_mode_hz": round(mode_hz, 2),
        "home_gain_cap_m_per_N_s": float(f"{admittance_gain_cap(mode_hz, stiffness):.3g}"),
        "length_held": [model.pattern.pose_names[i] for i in held],
        "held_by_lengths_mm": None
        if np.isinf(spread.by_lengths_m)
        else round(spread.by_lengths_m * 1e3, 2),
        "held_by_tensions_mm": round(spread.by_tensions_m * 1e3, 2),
        "estimate_from_tensions": list(PoseFusion.at_home(model, spread).axes(model)),
    }


def thresholds(
    model: RobotModel, lengths_m: np.ndarray, home_N: np.ndarray | None
) -> dict[str, Any]:
    """Each cable's monitor thresholds at the home pose and where they come from
    (:mod:`gateway.safety.limits`)."""
    limits = MonitorLimits.from_profile(model)
    t = home_N if home_N is not None else model.t_min_N
    band = limits.band_N(t, lengths_m)
    rows = {}
    for i, name in enumerate(limits.names):
        rows[name] = {
            "band_N": round(float(band[i]), 2),
            "capstan_N": round(float(limits.capstan_fraction[i] * t[i]), 2),
            "noise_N": round(float(limits.noise_band_N[i]), 2),
            "stiffness_N": round(float(limits.stiffness_band_N_m[i] / lengths_m[i]), 2),
            "length_error_m": float(limits.length_error_m[i]),
            "commanded_box_N": [
                round(float(model.t_min_N[i] + limits.headroom_N[i]), 2),
                round(float(model.t_max_N[i] - limits.headroom_N[i]), 2),
            ],
            "slack_below_N": round(float(limits.t_min_N[i] - limits.tension_margin_N[i]), 2),
            "over_above_N": round(float(limits.t_max_N[i] + limits.tension_margin_N[i]), 2),
            "snag_excess_N": round(float(limits.snag_threshold_N(t, lengths_m)[i]), 2),
            "loadcell_gap_N": round(float(limits.agreement_N(t)[i]), 2),
        }
    return {
        "at": "home pose, min-norm tensions",
        "band": "(e^{Σμθ} − 1)·t + 4σ_cell + EA·δL/L (stiffness only with N > dof)",
        "accepted_margin_N": limits.wfw_margin_warn_N,
        "cables": rows,
    }


def _holding_line(h: dict[str, Any]) -> str:
    lengths = h["held_by_lengths_mm"]
    by_lengths = "—" if lengths is None else f"{lengths:g} mm"
    corrects = {
        "full": "every tension",
        "internal": "the internal force",
        "position": "the internal force and the moments (its lengths hold the position, "
        "its tensions the orientation)",
        "split": "the internal force and the wrench but along "
        f"{', '.join(h['length_held'])}, which its lengths hold",
    }[h["admittance_scope"]]
    gain = (
        f"; its gain {h['gain_m_per_N_s']:g} m/(N·s) is capped to 2π·f/max(EA/l) by the "
        f"slowest held mode f (home: {h['home_held_mode_hz']:g} Hz, cap "
        f"{h['home_gain_cap_m_per_N_s']:g})"
    )
    if h["gain_m_per_N_s"] == 0:
        corrects = "nothing (tension_feedback.gain_m_per_N_s 0); it would correct " + corrects
        gain = ""
    fused = h["estimate_from_tensions"]
    estimate = (
        f"the lengths' FK, with {', '.join(fused)} from the tensions' equilibrium"
        if fused
        else "the lengths' FK (the tensions hold no direction tighter)"
    )
    return (
        f"  admittance corrects {corrects} ({h['configured']}): the anchor survey leaves the "
        f"platform's anchors {by_lengths} rms off held by its lengths alone, "
        f"{h['held_by_tensions_mm']:g} mm by its tensions alone{gain}\n"
        f"  pose estimate: {estimate}"
    )


def _clearance_line(c: dict[str, Any] | None) -> str:
    if c is None:
        return "  cable clearance: not judged (the cables meet at the platform point)"
    a, b = c["cables"]
    return (
        f"  cable clearance at home: {a} and {b} nearest, {c['distance_mm']:g} mm apart "
        f"(centre lines; {c['needed_mm']:g} mm needed)"
    )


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
            f"  thresholds at {s['thresholds']['at']}; band = {s['thresholds']['band']}; "
            f"accepted poses keep {s['thresholds']['accepted_margin_N']:g} N of margin",
            _holding_line(s["holding"]),
            _clearance_line(s["home_clearance"]),
            "    cable  band = capstan + noise + stiffness   commanded box   slack <  "
            "over >   snag excess >  cell gap >",
        ]
        for name, r in s["thresholds"]["cables"].items():
            lo, hi = r["commanded_box_N"]
            lines.append(
                f"    {name:6s} {r['band_N']:6.1f} = {r['capstan_N']:5.1f} + {r['noise_N']:4.1f} + "
                f"{r['stiffness_N']:6.1f} N   [{lo:g}, {hi:g}] N   {r['slack_below_N']:g} N  "
                f"{r['over_above_N']:g} N   {r['snag_excess_N']:.1f} N   "
                f"{r['loadcell_gap_N']:.1f} N"
            )
        cal = s.get("calibration")
        if cal is not None:
            lines.append(f"  calibration {cal['file']} (updated {cal['updated']}):")
            for name, row in cal["changes"].items():
                parts = [
                    f"{key} {v['profile']} → {v['calibrated']} ({v['shift_mm']:.2f} mm)"
                    for key, v in row.items()
                    if key != "load_cell"
                ]
                if "load_cell" in row:
                    cell = row["load_cell"]
                    parts.append(f"load cell offset {cell['offset_N']:g} N gain {cell['gain']:g}")
                lines.append(f"    {name:6s} " + "; ".join(parts))
            if cal["retensions"]:
                lines.append(
                    f"    {cal['retensions']} re-tension(s); creep since calibration (m) "
                    f"{cal['cumulative_creep_m']}"
                )
    lines += [str(issue) for issue in issues]
    errors = sum(issue.severity == "error" for issue in issues)
    warnings = len(issues) - errors
    if errors:
        lines.append(f"INVALID ({errors} error(s), {warnings} warning(s))")
    else:
        lines.append(f"OK with {warnings} warning(s)" if warnings else "OK")
    return "\n".join(lines)
