"""JSON payloads under ``cdpr/<robot>/`` (schema version 1). SI units; NaN is ``null``.

``state``  {version, robot, tick, time_s, mode, pose_command (dof), pose_velocity (dof),
           pose_estimate (dof), progress (0–1 of the current plan), compute_us, lateness_us}
``cables`` {version, robot, tick, time_s, cables: [{name, active, degraded,
           unstretched_command_m, tension_desired_N, tension_measured_N, residual_m}]}
``events`` {version, robot, time_s, kind (state | command | verdict), message,
           verdict: null | {rule, severity (ok | warn | fault), cable, values,
                            cause: null | the fault it is a consequence of}}
``diag/cycle`` {version, robot, ticks, overruns, dropped_records, missed_frames,
           dropped_telemetry, timing: {stage: {median_us, p99_us, max_us}} of the last
           2048 ticks}
``info`` (a queryable) {version, robot, rate_hz, pose_names, cables: [{name, t_min_N,
           t_max_N}]}
Command replies: ``{"ok": true, "result": {...}}`` or ``{"ok": false, "error": "..."}``.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from gateway.commands import Reply
from gateway.records import Event, TickRecord

VERSION = 1


def _floats(values: np.ndarray) -> list[float | None]:
    return [None if not math.isfinite(v) else v for v in values.tolist()]


def state(robot: str, r: TickRecord) -> dict[str, Any]:
    return {
        "version": VERSION,
        "robot": robot,
        "tick": r.index,
        "time_s": r.time_s,
        "mode": r.mode,
        "pose_command": _floats(r.pose_command),
        "pose_velocity": _floats(r.pose_velocity),
        "pose_estimate": _floats(r.pose_estimate),
        "progress": r.progress,
        "compute_us": round(r.compute_s * 1e6, 1),
        "lateness_us": round(r.lateness_s * 1e6, 1),
    }


def cables(robot: str, names: tuple[str, ...], r: TickRecord) -> dict[str, Any]:
    columns = (
        _floats(r.unstretched_command_m),
        _floats(r.tension_desired_N),
        _floats(r.tension_measured_N),
        _floats(r.residual_m),
    )
    return {
        "version": VERSION,
        "robot": robot,
        "tick": r.index,
        "time_s": r.time_s,
        "cables": [
            {
                "name": name,
                "active": bool(r.active[i]),
                "degraded": bool(r.degraded[i]),
                "unstretched_command_m": columns[0][i],
                "tension_desired_N": columns[1][i],
                "tension_measured_N": columns[2][i],
                "residual_m": columns[3][i],
            }
            for i, name in enumerate(names)
        ],
    }


def event(robot: str, e: Event) -> dict[str, Any]:
    v = e.verdict
    return {
        "version": VERSION,
        "robot": robot,
        "time_s": e.time_s,
        "kind": e.kind,
        "message": e.message,
        "verdict": None
        if v is None
        else {
            "rule": v.rule,
            "severity": v.severity.name.lower(),
            "cable": v.cable,
            "values": {k: (None if not math.isfinite(x) else x) for k, x in v.values.items()},
            "cause": v.cause,
        },
    }


def diagnostics(robot: str, diag: dict[str, Any], dropped_telemetry: int) -> dict[str, Any]:
    return {"version": VERSION, "robot": robot, **diag, "dropped_telemetry": dropped_telemetry}


def info(
    robot: str,
    rate_hz: float,
    pose_names: tuple[str, ...],
    names: tuple[str, ...],
    t_min_N: np.ndarray,
    t_max_N: np.ndarray,
) -> dict[str, Any]:
    return {
        "version": VERSION,
        "robot": robot,
        "rate_hz": rate_hz,
        "pose_names": list(pose_names),
        "cables": [
            {"name": n, "t_min_N": float(lo), "t_max_N": float(hi)}
            for n, lo, hi in zip(names, t_min_N, t_max_N, strict=True)
        ],
    }


def reply(r: Reply) -> dict[str, Any]:
    if r.ok:
        return {"ok": True, "result": r.result}
    return {"ok": False, "error": r.error}


def dumps(payload: dict[str, Any]) -> str:
    """JSON text; a non-finite number left anywhere is a bug, so it raises."""
    return json.dumps(payload, allow_nan=False)
