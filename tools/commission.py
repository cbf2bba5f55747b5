"""`cdpr-gateway commission {home,calibrate,loadcells,retension}`: run a procedure against the
embedded emulator in lockstep (fast, deterministic), update the calibration record beside the
profile, and write the report (JSON, Markdown, PNG).

The session is what an integrator does on the real robot: enable, pretension, home (the pose
is unknown until then), then the procedure. The emulator starts (seeded) anywhere in the
profile's homing box; its truth is read only to score the result (``truth`` in the summary),
never by the gateway.
"""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

import numpy as np

from gateway.clock import run_lockstep
from gateway.cycle import Cycle
from gateway.model.identify import gauge_basis
from gateway.model.pose import pose_angle_error_rad, pose_frame, rotation_angle_rad
from gateway.profile.calibration import Calibration, CreepEntry, LoadCell
from gateway.profile.schema import Robot
from gateway.robot import RobotModel
from gateway.state import PROCEDURES, Mode
from simhw.emulator import Emulator
from simhw.faults import Creep, Fault, Payload
from simhw.lockstep import Rig, on_inproc_buses
from simhw.physics.truth import Truth
from simhw.tour import PAYLOAD_SETTLE_S, Margins, tour

PROCEDURE_NAMES = ("home", "calibrate", "loadcells", "retension")


class CommissionError(RuntimeError):
    """A procedure that was refused or failed (its reason)."""


@dataclass
class Session:
    """What one commissioning run did: reports in order, timings, truth scores."""

    robot: str
    reports: list[dict[str, Any]] = field(default_factory=list)
    timings: dict[str, dict[str, float]] = field(default_factory=dict)
    truth: dict[str, Any] = field(default_factory=dict)
    verdicts: list[str] = field(default_factory=list)


def emulator_truth(robot: Robot, seed: int) -> Truth:
    """The emulator's hidden robot: seeded anchor errors, and the platform resting anywhere
    in the profile's homing box."""
    box = robot.commissioning
    return Truth.draw(
        RobotModel.from_profile(robot),
        seed,
        pose_error_m=box.homing_box_m,
        angle_error_rad=box.homing_box_rad,
    )


async def run_procedure(
    cycle: Cycle,
    name: str,
    payload: dict[str, Any] | None = None,
    progress: Callable[[str], None] | None = None,
    timeout_s: float = 3600.0,
) -> dict[str, Any]:
    """Send ``name`` and wait until its procedure ends in ready; its report (empty for
    pretension, which has none), or CommissionError."""
    loop = asyncio.get_running_loop()
    seen = len(cycle.procedures.reports)
    events = cycle.subscribe(1 << 16)
    reply = await cycle.command(name, payload)
    if not reply.ok:
        raise CommissionError(reply.error)
    end = loop.time() + timeout_s
    while cycle.mode in PROCEDURES and loop.time() < end:
        await asyncio.sleep(0.1)
        while progress is not None and not events.empty():
            item = events.get_nowait()
            if getattr(item, "kind", None) == "progress":
                progress(item.message)
    if cycle.mode is not Mode.READY or (
        name != "pretension" and len(cycle.procedures.reports) == seen
    ):
        last = [e.message for e in list(cycle.events)[-4:]]
        raise CommissionError(f"{name} ended in {cycle.mode.value}: {'; '.join(last)}")
    return cycle.procedures.reports[-1] if len(cycle.procedures.reports) > seen else {}


def commission(
    robot: Robot,
    procedure: str,
    seed: int = 1,
    payload: dict[str, Any] | None = None,
    creep_m_per_h: float = 0.0,
    creep_hold_s: float = 0.0,
    progress: Callable[[str], None] | None = None,
    cumulative_creep_m: np.ndarray | None = None,
    truth: Truth | None = None,
    faults: Sequence[Fault] = (),
    surveyed: Robot | None = None,
    held_out: list[np.ndarray] | None = None,
    home_first: bool = True,
    carried_kg: float = 0.0,
) -> Session:
    """Lockstep session: enable, home (its first rest measurement pretensions), then
    ``procedure`` (home alone for ``home``). For
    ``retension``, ``creep_m_per_h`` > 0 makes every cable creep (the emulator's creep
    model) at that rate for ``creep_hold_s`` of holding first. ``carried_kg``: a payload
    hung at the COM before power-on and declared (`payload`) before enabling."""
    if procedure not in PROCEDURE_NAMES:
        raise ValueError(f"procedure {procedure!r}: one of {', '.join(PROCEDURE_NAMES)}")
    robot = on_inproc_buses(robot)
    session = Session(robot.name)

    async def main() -> Session:
        loop = asyncio.get_running_loop()
        hidden = truth if truth is not None else emulator_truth(surveyed or robot, seed)
        rig = await Rig.start(robot, seed=seed, start_up=False, truth=hidden)
        try:
            if carried_kg > 0.0:  # hung before power-on: the platform settles with it
                rig.emulator.inject(Payload(kind="payload", mass_kg=carried_kg))
                await asyncio.sleep(PAYLOAD_SETTLE_S)
            cycle = Cycle(RobotModel.from_profile(robot), rig.driver, rig.ports)
            if cumulative_creep_m is not None:
                cycle.procedures.cumulative_creep_m[:] = cumulative_creep_m
            await cycle.configure()
            cycle.carry(carried_kg)
            task = asyncio.create_task(cycle.run())
            try:
                await asyncio.sleep(0.1)
                reply = await cycle.command("enable")
                if not reply.ok:
                    raise CommissionError(reply.error)
                rig.emulator.inject_all(faults)
                await asyncio.sleep(0.1)
                session.truth["before"] = score(cycle, rig.emulator)
                steps = ["home"] if procedure == "home" else ["home", procedure]
                if not home_first:
                    steps = ["pretension", *steps[1:]]
                for name in steps:
                    if name == "retension" and creep_m_per_h > 0:
                        await creep_for(rig.emulator, creep_m_per_h, creep_hold_s)
                        session.truth["creep_m"] = creep_m_per_h * creep_hold_s / 3600.0
                    t0, w0 = loop.time(), time.perf_counter()
                    args = payload if name == procedure else None
                    report = await run_procedure(cycle, name, args, progress)
                    if report:
                        session.reports.append(report)
                    session.timings[name] = {
                        "simulated_s": round(loop.time() - t0, 3),
                        "wall_s": round(time.perf_counter() - w0, 3),
                    }
                    session.truth[f"after_{name}"] = score(cycle, rig.emulator)
                if held_out:
                    session.truth["held_out"] = await score_tour(rig, cycle, held_out)
                if procedure == "calibrate":
                    names = cycle.model.cable_names
                    session.truth["anchors"] = anchor_errors(
                        session.reports[-1], rig.emulator.truth, names
                    )
            finally:
                cycle.request_stop()
                await task
            session.verdicts = [e.message for e in cycle.events if e.verdict is not None]
        finally:
            rig.close()
        return session

    return run_lockstep(main())


async def creep_for(emulator: Emulator, rate_m_per_h: float, hold_s: float) -> None:
    """Every cable creeps at ``rate_m_per_h`` for ``hold_s`` (simulated), then stops."""
    for name in emulator.model.cable_names:
        emulator.inject(Creep(kind="creep", cable=name, rate_m_per_h=rate_m_per_h), 0.0, hold_s)
    await asyncio.sleep(hold_s + 0.1)


async def score_tour(rig: Rig, cycle: Cycle, targets: list[np.ndarray]) -> dict[str, Any]:
    """Move to each target and score where the platform truly ends up."""
    margins = Margins(cycle)
    moves = await tour(rig, cycle, targets, margins)
    done = [m for m in moves if m.done]
    position = [m.position_error_m for m in done]
    angle = [m.angle_error_rad for m in done]
    aligned = [
        aligned_error(
            rig.emulator.model, rig.emulator.truth, np.array(m.target), np.array(m.true_pose)
        )
        for m in done
    ]

    def stats(values: list[float]) -> dict[str, float] | None:
        return (
            {"median": float(np.median(values)), "max": float(np.max(values))} if values else None
        )

    return {
        "moves": len(targets),
        "done": len(position),
        "position_error_m": stats(position),
        "angle_error_rad": stats(angle),
        "aligned_position_error_m": stats([p for p, _ in aligned]),
        "aligned_angle_error_rad": stats([a for _, a in aligned]),
        "verdicts": margins.verdicts,
        "stopped": next((m.reason for m in moves if not m.done and m.accepted), None),
    }


def score(cycle: Cycle, emulator: Emulator) -> dict[str, Any]:
    """The gateway's pose estimate against the true pose (the emulator's truth): as it is,
    and ``aligned`` — without the rigid parts of the true anchor errors, which no length
    measurement can see (:func:`aligned_error`)."""
    pattern = cycle.model.pattern
    dim = pattern.dim
    estimate, true = cycle.estimator.pose, emulator.plant.pose
    error = estimate - true
    position, angle = aligned_error(emulator.model, emulator.truth, estimate, true)
    return {
        "position_error_m": float(np.linalg.norm(error[:dim])),
        "angle_error_rad": pose_angle_error_rad(pattern, estimate, true),
        "aligned_position_error_m": position,
        "aligned_angle_error_rad": angle,
    }


def rigid_fit(nominal: np.ndarray, true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R, d) minimising Σ|R·x_i + d − y_i|² for point sets (N, dim) (Kabsch, SVD)."""
    cx, cy = nominal.mean(axis=0), true.mean(axis=0)
    u, _, vt = np.linalg.svd((true - cy).T @ (nominal - cx))
    sign = np.ones(nominal.shape[1])
    sign[-1] = np.sign(np.linalg.det(u @ vt))
    rotation = u @ np.diag(sign) @ vt
    return rotation, cy - rotation @ cx


def aligned_error(
    model: RobotModel, truth: Truth, estimate: np.ndarray, true: np.ndarray
) -> tuple[float, float]:
    """Position (m) and rotation (rad) error of a pose estimate after removing the rigid
    parts of the true anchor errors: the world frame moved as the true base anchors are
    moved from the profile's (R_b, d_b), the platform frame as its anchors (R_p, d_p); the
    estimate's anchor i maps to R_b(p̂ + R̂b_i) + d_b, the truth's to p + R(R_p b_i + d_p)."""
    pattern = model.pattern
    r_b, d_b = rigid_fit(model.geometry.base_anchors_m, truth.geometry.base_anchors_m)
    dim = pattern.dim
    if pattern.rotates:
        r_p, d_p = rigid_fit(model.geometry.platform_anchors_m, truth.geometry.platform_anchors_m)
    else:
        r_p, d_p = np.eye(dim), np.zeros(dim)
    got, want = pose_frame(pattern, estimate), pose_frame(pattern, true)
    position = r_b @ got.position + d_b - want.position - want.rotation @ d_p
    residual = (want.rotation @ r_p).T @ r_b @ got.rotation
    return float(np.linalg.norm(position)), rotation_angle_rad(residual)


def anchor_errors(report: dict[str, Any], truth: Truth, names: tuple[str, ...]) -> dict:
    """RMS anchor error (m) of the calibrated and the nominal anchors against the truth,
    raw and with the rigid gauge removed (lengths cannot see it: DESIGN §8)."""
    true = truth.geometry.base_anchors_m
    nominal = np.array([report["nominal_base_anchors_m"][c] for c in names])
    basis = gauge_basis(nominal)
    out = {}
    for label in ("base_anchors_m", "nominal_base_anchors_m"):
        e = (np.array([report[label][c] for c in names]) - true).ravel()
        free = e - basis @ (basis.T @ e)
        key = "calibrated" if label == "base_anchors_m" else "nominal"
        out[key] = {
            "rms_m": float(np.sqrt(np.mean(e**2))),
            "rms_gauge_free_m": float(np.sqrt(np.mean(free**2))),
        }
    return out


def _largest(std_m: dict[str, list[float]]) -> float:
    """The largest σ of any anchor coordinate of a calibration report."""
    return max(max(xyz) for xyz in std_m.values())


def update_record(record: Calibration | None, robot: Robot, report: dict[str, Any]) -> Calibration:
    """The calibration record with ``report`` merged in (anchors, load cells composed with
    the ones in use, or a creep entry), version and timestamps kept."""
    record = record or Calibration.new(robot)
    now = datetime.now(UTC)
    update: dict[str, Any] = {"updated": now}
    kind = report["procedure"]
    if kind == "calibrate":
        update["base_anchors_m"] = report["base_anchors_m"]
        update["anchor_std_m"] = _largest(report["base_anchor_std_m"])
        update["platform_anchor_std_m"] = None
        if "platform_anchors_m" in report:
            update["platform_anchors_m"] = report["platform_anchors_m"]
            update["platform_anchor_std_m"] = _largest(report["platform_anchor_std_m"])
        update["creep"] = []  # the calibration is the new zero of creep
    elif kind == "loadcells":
        cells = {}
        for cable in robot.cables:
            w = cable.winch  # composed: m = g_old·(g_new·t + o_new) + o_old
            gain, offset = report["gain"][cable.name], report["offset_N"][cable.name]
            cells[cable.name] = LoadCell(
                offset_N=w.load_cell_offset_N + w.load_cell_gain * offset,
                gain=w.load_cell_gain * gain,
            )
        update["loadcells"] = cells
    elif kind == "retension":
        entry = CreepEntry(
            time=now, creep_m=report["creep_m"], cumulative_m=report["cumulative_creep_m"]
        )
        update["creep"] = [*record.creep, entry]
    summary = {k: v for k, v in report.items() if not isinstance(v, list)}
    update["reports"] = {**record.reports, kind: json.loads(json.dumps(summary))}
    return record.model_copy(update=update)


def cumulative_creep(record: Calibration | None, names: tuple[str, ...]) -> np.ndarray:
    """(N,) the creep since the calibration, from the record's last re-tension."""
    if record is None or not record.creep:
        return np.zeros(len(names))
    last = record.creep[-1].cumulative_m
    return np.array([last.get(c, 0.0) for c in names])
