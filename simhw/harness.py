"""The fault-injection harness: run a scenario case against the gateway on its emulator and
score it against the case's expectations, on the emulator's truth.

One run: configure, enable and pretension the robot (seeded emulator, anchor errors and
noise as they are), bring it to the case's start, apply the faults, tick for the scenario's
duration, then compare what happened with ``expect``: each verdict under ``detect`` raised
on its cable within its latency of the first fault; the reaction the cycle ended in; the true
platform deviation and the peak true tension within their bounds; and no verdict that is not
expected, allowed, or labelled a consequence of the detected cause. Latency is counted from
the instant the emulator applied the first fault to the tick whose monitors raised the
verdict (one clock: the loop's).
"""

from __future__ import annotations

import asyncio
import gc
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gateway.clock import TickCharge, run_lockstep
from gateway.cycle import Cycle
from gateway.model.kinematics import inverse_kinematics
from gateway.pathcheck import PoseChecker
from gateway.profile.schema import Robot
from gateway.recorder import Recorder
from gateway.records import Event
from gateway.robot import RobotModel
from gateway.state import Mode
from simhw.faults import Fault
from simhw.lockstep import READY_TIMEOUT_S, Rig, on_inproc_buses, run_to_ready
from simhw.scenario import WARN_RULES, Case

OPERATING = frozenset({Mode.READY, Mode.HOLDING, Mode.MOVING, Mode.PLANNING})


@dataclass
class Seen:
    """One verdict of the run."""

    rule: str
    cable: str | None
    severity: str
    message: str
    after_fault_ms: float | None
    """Time from the first fault to the verdict's tick (None: no fault yet)."""
    cause: str | None
    alike: tuple[str, ...] = ()
    """Cables the verdict cannot tell from its own (a creep in parity space)."""

    def names(self, cable: str) -> bool:
        return cable == self.cable or cable in self.alike


@dataclass
class Outcome:
    profile: str
    case: str
    seed: int
    rate_hz: float
    failures: list[str]
    """Why the case did not meet its expectations ([] when it did)."""
    verdicts: list[Seen]
    latency_ms: dict[str, float | None]
    """Per expected ``rule cable``: its first verdict's latency (None: not raised)."""
    reaction: str
    expected_reaction: str
    final_mode: str
    max_deviation_m: float
    peak_tension_N: float
    overruns: int
    ticks: int
    injected: list[dict[str, Any]] = field(default_factory=list)
    """Each fault as applied (loop time, on/off), for the record's ``/faults`` channel."""

    @property
    def passed(self) -> bool:
        return not self.failures

    def summary(self) -> dict[str, Any]:
        return asdict(self) | {"passed": self.passed}


@dataclass
class _Track:
    """Truth sampled every tick after the first fault."""

    since: float | None = None
    offset0: np.ndarray | None = None
    deviation_m: float = 0.0
    peak_N: float = 0.0
    pose_at_fault: np.ndarray | None = None


def run_case(
    robot: Robot,
    case: Case,
    seed: int = 1,
    charge: TickCharge | None = None,
    realtime: bool = False,
    record: Path | None = None,
) -> Outcome:
    """Run ``case`` on ``robot`` (its rate as given) in lockstep, or with ``realtime`` on a
    real clock with the emulator in this process; ``record``: an MCAP file of the run, from
    pretension on, with the injected faults on ``/faults`` beside the gateway's channels."""
    if realtime and charge is not None:
        raise ValueError("charge: simulated compute time needs the lockstep loop")
    robot = on_inproc_buses(robot)

    async def main() -> Outcome:
        rig = await Rig.start(robot, seed=seed, start_up=False, timed=not realtime)
        cycle = Cycle(RobotModel.from_profile(rig.robot), rig.driver, rig.ports)
        recorder = None if record is None else Recorder(record, robot.name)
        task = None
        try:
            await cycle.configure()
            if recorder is not None:
                recorder.start(cycle)
                rig.emulator.fault_observers.append(
                    lambda t, fault, on: recorder.put_payload(
                        "/faults", _fault_payload(t, fault, on)
                    )
                )
            task = await run_to_ready(cycle, READY_TIMEOUT_S, charge)
            gc.collect()
            gc.freeze()
            return await _run(rig, cycle, case, seed)
        finally:
            if task is not None:
                cycle.request_stop()
                await task
            if recorder is not None:
                recorder.close()
            rig.close()
            gc.unfreeze()

    return asyncio.run(main()) if realtime else run_lockstep(main())


async def _run(rig: Rig, cycle: Cycle, case: Case, seed: int) -> Outcome:
    s = case.scenario
    failures: list[str] = []
    before = len(cycle.events)
    model = cycle.model
    dim = model.pattern.dim
    if case.target is not None:
        target = case.target
        args = {"pose": target.tolist()}
        if s.start.max_velocity is not None:
            args["max_velocity"] = s.start.max_velocity
        reply = await cycle.command("move_to", args)
        if not reply.ok:
            failures.append(f"start: move_to {np.round(target, 4).tolist()} refused: {reply.error}")
        elif s.start.state == "holding":
            await _wait_moved(cycle, reply.result["duration_s"] + 5.0)
            if cycle.mode is not Mode.HOLDING:
                failures.append(f"start: the move ended in {cycle.mode.value}, not holding")
    emulator = rig.emulator
    emulator.inject_all(case.faults)
    track = _Track()
    plant = emulator.plant
    ticks = round(s.duration_s / cycle.period_s)
    for _ in range(ticks):
        await asyncio.sleep(cycle.period_s)
        if track.since is None:
            applied = [t for t, _, on in emulator.fault_log if on]
            if applied:
                track.since = applied[0]
            elif case.faults:
                continue
            else:  # a fault-free run is judged from its start
                track.since = cycle.now
            track.offset0 = plant.pose[:dim] - cycle.pose_cmd.position[:dim]
            track.pose_at_fault = cycle.pose_cmd.position.copy()
        offset = plant.pose[:dim] - cycle.pose_cmd.position[:dim]
        track.deviation_m = max(track.deviation_m, float(np.linalg.norm(offset - track.offset0)))
        track.peak_N = max(track.peak_N, float(plant.tension_N.max()))
    if len(cycle.events) == cycle.events.maxlen:
        failures.append(f"over {cycle.events.maxlen} events: the log lost some verdicts")
    events = list(cycle.events)[before:]
    seen = _verdicts(events, track.since, cycle.period_s)
    reaction = _reaction(cycle, events, seen)
    expected = case.expect.reaction
    if expected == "load_shed" and track.pose_at_fault is not None:
        expected = _shed_or_stop(model, track.pose_at_fault, case)
    latency = _score(case, seen, reaction, expected, track, failures)
    return Outcome(
        profile=cycle.robot.name,
        case=case.label,
        seed=seed,
        rate_hz=cycle.rate_hz,
        failures=failures,
        verdicts=seen,
        latency_ms=latency,
        reaction=reaction,
        expected_reaction=expected,
        final_mode=cycle.mode.value,
        max_deviation_m=round(track.deviation_m, 6),
        peak_tension_N=round(track.peak_N, 1),
        overruns=cycle.overruns,
        ticks=cycle.ticks,
        injected=[_fault_payload(t, f, on) for t, f, on in emulator.fault_log],
    )


def _fault_payload(time_s: float, fault: Fault, on: bool) -> dict[str, Any]:
    return {"time_s": time_s, "kind": fault.kind, "on": on, "fault": fault.model_dump()}


async def _wait_moved(cycle: Cycle, timeout_s: float) -> None:
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout_s
    while cycle.mode in (Mode.MOVING, Mode.PLANNING) and loop.time() < end:
        await asyncio.sleep(0.02)
    await asyncio.sleep(0.3)  # settle


def _verdicts(events: list[Event], since: float | None, period_s: float) -> list[Seen]:
    """The run's verdicts; a verdict of the tick during which the first fault was applied
    (stamped with the tick's start, up to a period before it) counts as 0 ms after it."""
    out = []
    for e in events:
        if e.verdict is None:
            continue
        v = e.verdict
        after = None
        if since is not None and v.time_s > since - period_s:
            after = round(max(v.time_s - since, 0.0) * 1e3, 2)
        alike = tuple(v.values.get("alike", ()))
        out.append(Seen(v.rule, v.cable, v.severity.name.lower(), e.message, after, v.cause, alike))
    return out


def _reaction(cycle: Cycle, events: list[Event], seen: list[Seen]) -> str:
    """What the cycle ended in (see :data:`simhw.scenario.Reaction`)."""
    if not cycle.active.all():
        shed = any(e.kind == "load_shed" for e in events)
        return "load_shed" if shed and cycle.mode is not Mode.ESTOP else "fault"
    if cycle.mode not in OPERATING:
        return "fault"
    if cycle.degraded.any():
        return "view_swapped"
    if any(v.rule in WARN_RULES for v in seen):
        return "warn"
    return "none"


def _shed_or_stop(model: RobotModel, pose: np.ndarray, case: Case) -> str:
    """``load_shed`` where the cables left after the break balance the platform's weight at
    ``pose`` within the commanded tension box [t_min + h, t_max − h] (the accepted
    workspace's own box, :class:`~gateway.pathcheck.PoseChecker`), else ``fault`` (a
    controlled stop)."""
    names = [c.name for c in model.profile.cables]
    active = np.ones(model.n_cables, dtype=bool)
    for d in case.detect:
        if "break" in d.rules and d.cable in names:
            active[names.index(d.cable)] = False
    at = inverse_kinematics(model.geometry, pose).structure_matrix
    rest = PoseChecker(model).qp.solve(at, model.external_wrench(pose), active=active)
    return "load_shed" if rest.feasible else "fault"


def _score(
    case: Case,
    seen: list[Seen],
    reaction: str,
    expected: str,
    track: _Track,
    failures: list[str],
) -> dict[str, float | None]:
    expect = case.expect
    latency: dict[str, float | None] = {}
    matched: set[int] = set()
    for d in case.detect:
        key = d.key
        hits = [
            k
            for k, v in enumerate(seen)
            if v.rule in d.rules
            and (d.cable is None or v.names(d.cable))
            and v.after_fault_ms is not None
        ]
        matched.update(hits)
        latency[key] = seen[hits[0]].after_fault_ms if hits else None
        if not hits:
            failures.append(f"detect {key}: not raised")
        elif seen[hits[0]].after_fault_ms > d.within_ms:
            failures.append(
                f"detect {key}: after {seen[hits[0]].after_fault_ms:.1f} ms "
                f"> within_ms {d.within_ms:g}"
            )
    causes = {r for d in case.detect for r in d.rules}
    for k, v in enumerate(seen):
        if k in matched or v.rule in expect.allow:
            continue
        if v.cause is not None and v.cause.split()[0] in causes:
            continue
        when = "before any fault" if v.after_fault_ms is None else f"at {v.after_fault_ms} ms"
        failures.append(f"unexpected verdict {when}: {v.message}")
    if reaction != expected:
        failures.append(f"reaction: ended in {reaction}, expected {expected}")
    if expect.max_deviation_m is not None and track.deviation_m > expect.max_deviation_m:
        failures.append(
            f"max_deviation_m: the platform deviated {track.deviation_m * 1e3:.2f} mm "
            f"> {expect.max_deviation_m * 1e3:g} mm"
        )
    if expect.max_tension_N is not None and track.peak_N > expect.max_tension_N:
        failures.append(
            f"max_tension_N: a true tension reached {track.peak_N:.0f} N "
            f"> {expect.max_tension_N:g} N"
        )
    return latency
