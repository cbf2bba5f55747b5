"""`cdpr-gateway kin ik|fk|td|wfw`: the model on the command line (DESIGN §2 JSON contract)."""

from __future__ import annotations

from typing import Any

import numpy as np

from gateway.model.forward import forward_kinematics
from gateway.model.kinematics import inverse_kinematics
from gateway.model.tension import closed_form_distribution
from gateway.pathcheck import PoseChecker
from gateway.robot import RobotModel
from tools.cli.output import UsageError


def parse_vector(
    flag: str, text: str, names: tuple[str, ...] | None = None, count: int | None = None
) -> np.ndarray:
    """'1,2,3' → array; the count must match ``names`` (or ``count``)."""
    try:
        values = [float(v) for v in text.replace(" ", "").split(",") if v != ""]
    except ValueError:
        raise UsageError(f"{flag}: expected comma-separated numbers, got {text!r}") from None
    want = len(names) if names is not None else count
    if want is not None and len(values) != want:
        label = f" [{', '.join(names)}]" if names else ""
        raise UsageError(f"{flag}: expected {want} numbers{label}, got {len(values)}")
    if not np.all(np.isfinite(values)):
        raise UsageError(f"{flag}: values must be finite, got {text!r}")
    return np.array(values)


def _floats(array: np.ndarray) -> list[float | None]:
    return [None if not np.isfinite(v) else float(v) for v in np.asarray(array, dtype=float)]


def _number(value: float) -> float | None:
    return None if not np.isfinite(value) else float(value)


def ik(model: RobotModel, pose: np.ndarray) -> dict[str, Any]:
    state = inverse_kinematics(model.geometry, pose)
    return {
        "cables": list(model.cable_names),
        "pose": _floats(pose),
        "lengths": _floats(state.lengths_m),
        "unit_vectors": [_floats(u) for u in state.unit_vectors],
        "structure_matrix": [_floats(row) for row in state.structure_matrix],
    }


def fk(model: RobotModel, lengths: np.ndarray, initial_pose: np.ndarray) -> dict[str, Any]:
    result = forward_kinematics(model.geometry, lengths, initial_pose)
    return {
        "cables": list(model.cable_names),
        "pose": _floats(result.pose),
        "lengths": _floats(lengths),
        "residuals_m": _floats(result.residuals_m),
        "iterations": result.iterations,
        "converged": result.converged,
        "reason": result.reason,
    }


def td(
    model: RobotModel,
    pose: np.ndarray,
    wrench: np.ndarray | None,
    gravity: bool,
    method: str,
    target: str,
    exclude: list[str],
) -> dict[str, Any]:
    active = np.ones(model.n_cables, dtype=bool)
    for name in exclude:
        if name not in model.cable_names:
            raise UsageError(f"--exclude: no cable {name!r} (have {', '.join(model.cable_names)})")
        active[model.cable_names.index(name)] = False
    state = inverse_kinematics(model.geometry, pose)
    w = model.external_wrench(pose, wrench, gravity)
    if method == "closed-form":
        result = closed_form_distribution(
            state.structure_matrix, w, model.t_min_N, model.t_max_N, active
        )
    else:
        t_ref = 0.5 * (model.t_min_N + model.t_max_N) if target == "middle" else None
        solve = model.distributor.osqp if method == "osqp" else model.distributor.solve
        result = solve(state.structure_matrix, w, t_ref, active)
    return {
        "cables": list(model.cable_names),
        "pose": _floats(pose),
        "lengths": _floats(state.lengths_m),
        "wrench": _floats(w),
        "tensions": _floats(result.tensions_N),
        "feasible": result.feasible,
        "margin_N": _number(result.margin_N),
        "method": result.method,
        "reason": result.reason,
        **accepted(model, pose, active),
    }


def accepted(model: RobotModel, pose: np.ndarray, active: np.ndarray) -> dict[str, Any]:
    """The daemon's verdict on ``pose`` as a move target (its one definition of the accepted
    workspace, :class:`gateway.pathcheck.PoseChecker`), with the box and margin it uses."""
    checker = PoseChecker(model)
    why = checker.why_not_target(pose, active)
    return {
        "accepted": why is None,
        "accepted_reason": why,
        "commanded_box_N": [_floats(checker.t_low_N), _floats(checker.t_high_N)],
        "required_margin_N": checker.required_margin_N,
    }


def wfw_point(model: RobotModel, pose: np.ndarray) -> dict[str, Any]:
    result = model.pose_feasible(pose)
    vertices = model.wrench_set(pose).vertices()
    return {
        "cables": list(model.cable_names),
        "pose": _floats(pose),
        "lengths": _floats(inverse_kinematics(model.geometry, pose).lengths_m),
        "feasible": result.feasible,
        "margin_N": _number(result.margin_N),
        "wrench_vertices": len(vertices),
        "worst_wrench": _floats(result.worst_vertex),
        **accepted(model, pose, np.ones(model.n_cables, dtype=bool)),
    }
