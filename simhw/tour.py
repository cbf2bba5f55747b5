"""A tour of moves across the accepted workspace, scored against the emulator's truth.

What a user does after ``make run``: pretension, then move to poses all over the workspace
at the profile's velocities and at lower ones. Targets are drawn (seeded) uniformly in the
profile's ``workspace.bounds_m`` and within ±``max_angle_rad`` of the home orientation; the
cycle refuses what it cannot do (with its reason) and must carry out the rest without a
single verdict. Each move is scored on the truth: where the platform ends up against the
target, and how close the trusted tensions came to the slack and snag thresholds on the way.
"""

from __future__ import annotations

import asyncio
import gc
from dataclasses import asdict, dataclass, field

import numpy as np

from gateway.clock import TickCharge, run_lockstep
from gateway.cycle import Cycle
from gateway.model.pose import pose_angle_error_rad
from gateway.pathcheck import PoseChecker
from gateway.profile.schema import Robot
from gateway.realtime import Scheduling
from gateway.realtime import realtime as scheduled
from gateway.records import Event, TickRecord
from gateway.robot import RobotModel
from gateway.state import Mode
from simhw.faults import Payload
from simhw.lockstep import (
    READY_TIMEOUT_S,
    Rig,
    configured_cycle,
    on_inproc_buses,
    run_to_ready,
)

SETTLE_S = 0.3
"""Time held at each target before the truth is read (the tension loop settles)."""


PAYLOAD_SETTLE_S = 1.0
"""A payload hung before power-on: the platform sags and settles before the gateway
configures (else it would see the sag as an external load on the held lengths)."""


@dataclass
class MoveResult:
    target: list[float]
    max_velocity: float
    accepted: bool
    reason: str | None = None
    done: bool = False
    position_error_m: float = float("nan")
    angle_error_rad: float = float("nan")
    verdicts: list[str] = field(default_factory=list)
    true_pose: list[float] = field(default_factory=list)
    """Where the platform truly ended (the emulator's truth)."""
    estimate_position_error_m: float = float("nan")
    estimate_angle_error_rad: float = float("nan")
    """How far the cycle's own pose estimate (:attr:`Estimator.platform_pose`: what it
    publishes) is from the truth."""


@dataclass
class TourResult:
    profile: str
    rate_hz: float
    moves: list[MoveResult]
    verdicts: list[str]
    """Every verdict of the whole tour (pretension included): must be empty."""
    overruns: int
    ticks: int
    min_slack_margin_N: float
    """Smallest trusted tension above the slack threshold, over active cables and ticks."""
    min_snag_margin_N: float
    """Smallest distance of measured − desired tension below the snag threshold (margin +
    tracking band at the commanded lengths)."""

    def summary(self) -> dict:
        accepted = [m for m in self.moves if m.accepted]
        done = [m for m in accepted if m.done]
        return {
            "profile": self.profile,
            "rate_hz": self.rate_hz,
            "moves": len(self.moves),
            "moves_done": len(done),
            "moves_accepted": len(accepted),
            "refused": [
                {"target": m.target, "reason": m.reason} for m in self.moves if not m.accepted
            ],
            "verdicts": self.verdicts,
            "max_position_error_m": max((m.position_error_m for m in done), default=None),
            "max_angle_error_rad": max((m.angle_error_rad for m in done), default=None),
            "max_estimate_position_error_m": max(
                (m.estimate_position_error_m for m in done), default=None
            ),
            "max_estimate_angle_error_rad": max(
                (m.estimate_angle_error_rad for m in done), default=None
            ),
            "min_slack_margin_N": round(self.min_slack_margin_N, 2),
            "min_snag_margin_N": round(self.min_snag_margin_N, 2),
            "overruns": self.overruns,
            "ticks": self.ticks,
            "overrun_percent": round(100 * self.overruns / max(1, self.ticks), 2),
            "move_log": [asdict(m) for m in self.moves],
        }


class TooFewTargetsError(ValueError):
    """The accepted workspace within the asked angle range is too small to draw from."""


def draw_targets(
    robot: Robot, count: int, rng: np.random.Generator, max_angle_rad: float
) -> list[np.ndarray]:
    """``count`` poses (dof,) the cycle accepts as targets (its own checker: wrench-feasible
    for the whole wrench set, with the required margin): positions uniform in the workspace
    bounds, angles uniform within ±max_angle_rad of home and the angle bounds; candidates it
    would refuse are drawn again, up to 1000 draws a target (beyond that,
    :class:`TooFewTargetsError` says how many were accepted). Drawn before the cycle runs
    (thousands of checks would stall a real-time loop)."""
    model = RobotModel.from_profile(robot)
    checker = PoseChecker(model)
    everyone = np.ones(model.n_cables, dtype=bool)
    home = model.home_pose
    dim = model.pattern.dim
    bounds = np.array(robot.workspace.bounds_m, dtype=float)
    angles = np.array(robot.workspace.angle_bounds_rad, dtype=float).reshape(-1, 2)
    low = np.maximum(home[dim:] - max_angle_rad, angles[:, 0])
    high = np.minimum(home[dim:] + max_angle_rad, angles[:, 1])
    out: list[np.ndarray] = []
    draws = 1000 * count
    for _ in range(draws):
        pose = home.copy()
        pose[:dim] = rng.uniform(bounds[:, 0], bounds[:, 1])
        pose[dim:] = rng.uniform(low, high)
        if checker.why_not_target(pose, everyone) is None:
            out.append(pose)
            if len(out) == count:
                return out
    raise TooFewTargetsError(
        f"{robot.name}: {len(out)} of {draws} poses drawn in workspace.bounds_m and within "
        f"±{max_angle_rad:g} rad of home (and workspace.angle_bounds_rad) are accepted "
        f"targets, fewer than the {count} moves asked for (fewer moves or a smaller angle "
        "range; `kin wfw --grid` maps the accepted workspace)"
    )


class Margins:
    """Running minima of the tension margins from the cycle's tick records."""

    def __init__(self, cycle: Cycle) -> None:
        self.queue = cycle.subscribe(1 << 20)
        self.slack_floor_N = cycle.monitors.bounds.low_N
        self.limits = cycle.limits
        self.slack = self.snag = np.inf
        self.verdicts: list[str] = []

    def drain(self) -> None:
        while not self.queue.empty():
            item = self.queue.get_nowait()
            if isinstance(item, Event):
                if item.verdict is not None:
                    self.verdicts.append(item.message)
                continue
            self._take(item)

    def _take(self, r: TickRecord) -> None:
        if r.mode not in ("ready", "moving", "holding", "planning"):
            return
        use = r.active & np.isfinite(r.tension_measured_N)
        if not use.any():
            return
        t = r.tension_measured_N[use]
        self.slack = min(self.slack, float(np.min(t - self.slack_floor_N[use])))
        desired = r.tension_desired_N
        # the snag threshold at the commanded lengths (the cable lengths within mm)
        threshold = self.limits.snag_threshold_N(desired, r.unstretched_command_m)
        self.snag = min(
            self.snag, float(np.min((threshold - (r.tension_measured_N - desired))[use]))
        )


async def tour(
    rig: Rig, cycle: Cycle, targets: list[np.ndarray], margins: Margins, timeout_s: float = 10
) -> list[MoveResult]:
    """Move to each target in turn, alternately at the profile's velocity and at half of
    it; stop at the first move that does not end holding (within its planned duration +
    ``timeout_s``)."""
    loop = asyncio.get_running_loop()
    full = float(cycle.motion.pose_limits.velocity[0])
    pattern = cycle.model.pattern
    dim = pattern.dim
    results = []
    for k, target in enumerate(targets):
        velocity = full if k % 2 == 0 else full / 2
        first = len(margins.verdicts)
        move = MoveResult(target.round(4).tolist(), velocity, accepted=False)
        results.append(move)
        reply = await cycle.command("move_to", {"pose": target.tolist(), "max_velocity": velocity})
        margins.drain()
        if not reply.ok:
            move.reason = reply.error
            if cycle.mode not in (Mode.READY, Mode.HOLDING):
                break
            continue
        move.accepted = True
        end = loop.time() + reply.result["duration_s"] + timeout_s
        while cycle.mode is Mode.MOVING and loop.time() < end:
            await asyncio.sleep(0.02)
            margins.drain()
        await asyncio.sleep(SETTLE_S)
        margins.drain()
        true = rig.emulator.plant.pose
        move.true_pose = true.round(7).tolist()
        error = true - target
        move.position_error_m = round(float(np.linalg.norm(error[:dim])), 6)
        move.angle_error_rad = round(pose_angle_error_rad(pattern, true, target), 6)
        seen = cycle.estimator.platform_pose
        move.estimate_position_error_m = round(float(np.linalg.norm((seen - true)[:dim])), 6)
        move.estimate_angle_error_rad = round(pose_angle_error_rad(pattern, seen, true), 6)
        arrived = np.allclose(cycle.motion.pose_cmd.position, target, atol=1e-6)
        move.done = cycle.mode is Mode.HOLDING and arrived
        move.verdicts = margins.verdicts[first:]
        if not move.done:
            where = "" if arrived else " short of its target (stopped)"
            move.reason = f"ended in {cycle.mode.value}{where}"
            break
    return results


def run_tour(
    robot: Robot,
    moves: int = 20,
    seed: int = 1,
    charge: TickCharge | None = None,
    max_angle_rad: float = 0.05,
    realtime: bool = False,
    payload_kg: float = 0.0,
    scheduling: Scheduling = (None, None),
) -> TourResult:
    """Configure, enable, pretension and tour ``robot`` on its emulator: in lockstep, or
    with ``realtime`` on a real clock in this process (the emulator embedded, as in
    ``make run``, and the cycle's thread scheduled as ``run`` schedules it once configured:
    ``scheduling``); with ``payload_kg`` hung at the COM from the start and declared to the
    cycle before it pretensions (targets drawn for the robot with or without it)."""
    if realtime and charge is not None:
        raise ValueError("charge: simulated compute time needs the lockstep loop")
    robot = on_inproc_buses(robot)
    targets = draw_targets(robot, moves, np.random.default_rng(seed), max_angle_rad)

    async def main() -> TourResult:
        rig = await Rig.start(robot, seed=seed, start_up=False, timed=not realtime)
        try:
            if payload_kg > 0.0:  # hung before power-on: the platform settles with it
                rig.emulator.inject(Payload(kind="payload", mass_kg=payload_kg))
                await asyncio.sleep(PAYLOAD_SETTLE_S)
            cycle = await configured_cycle(rig)
            cycle.carry(payload_kg)
            with scheduled(*scheduling):  # after the path check's worker started, as `run`
                # on a real clock a loaded machine may take longer (its own timeout faults)
                ready_s = robot.control.pretension_timeout_s + 1.0 if realtime else READY_TIMEOUT_S
                task = await run_to_ready(cycle, ready_s, charge)
                gc.collect()
                gc.freeze()  # as the daemon does once configured: no full collections in a tick
                margins = Margins(cycle)
                margins.verdicts = [e.message for e in cycle.events if e.verdict is not None]
                try:
                    results = await tour(rig, cycle, targets, margins)
                finally:
                    cycle.request_stop()
                    await task
            margins.drain()
        finally:
            rig.close()
            gc.unfreeze()
        return TourResult(
            robot.name,
            cycle.rate_hz,
            results,
            margins.verdicts,
            cycle.overruns,
            cycle.ticks,
            margins.slack,
            margins.snag,
        )

    return asyncio.run(main()) if realtime else run_lockstep(main())
