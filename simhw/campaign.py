"""A fault campaign: runs drawn at random (seeded) from declared ranges — the fault kind
(or none at all), its target, time and magnitude, the start (at rest, holding after a move,
during a move) and whether the machine overruns its deadlines meanwhile — each scored by
the harness: detection rate, false-alarm rate (with Wilson 95 % intervals) and the latency
distribution.

A run with a fault is *detected* when a verdict of a rule meant to catch its kind
(:data:`simhw.faults.CATCHES`) fires within the kind's bound, and *caught* when any verdict
does (the fault stopped the robot under another name); a fault-free run raises a
*false alarm* when it raises any verdict at all. Kinds a robot at rest cannot show (a stuck
encoder or load cell needs motion) are drawn only during moves.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gateway.clock import SeededOverruns
from gateway.pathcheck import PoseChecker
from gateway.profile.schema import Robot
from gateway.robot import RobotModel
from simhw.faults import CATCHES, FAULT
from simhw.harness import Outcome, run_case
from simhw.scenario import Case, Detect, Expect, Scenario, Start


@dataclass(frozen=True)
class KindRange:
    """How a kind is drawn: its parameters' ranges (uniform), its detection bound (ms),
    and whether it needs the robot moving to be observable."""

    params: dict[str, tuple[float, float] | tuple[str, ...]]
    within_ms: float
    moving: bool = False


RANGES: dict[str, KindRange] = {
    "cable_break": KindRange({}, 30),
    "slip": KindRange({"amount_m": (0.004, 0.03)}, 60),
    "loadcell_offset": KindRange({"offset_N": (50.0, 150.0)}, 100),
    "loadcell_dead": KindRange({}, 100),
    "loadcell_stuck": KindRange({}, 3500, moving=True),
    "encoder_stuck": KindRange({"encoder": ("drum",)}, 2500, moving=True),
    "encoder_jump": KindRange({"encoder": ("drum",), "jump_rad": (0.3, 1.0)}, 30),
    "level_wind_drift": KindRange({"rate_m_s": (0.002, 0.01)}, 2000),
    "snag": KindRange({"force_N": (250.0, 500.0)}, 100),
    "drive_fault": KindRange({}, 50),
    "node_silent": KindRange({}, 100),
    "frame_drop": KindRange({}, 100),
    "bus_off": KindRange({}, 50),
}
"""The kinds a campaign draws and their ranges (the shipped library covers the rest)."""

REACTIONS = {
    "cable_break": "load_shed",
    "loadcell_offset": "view_swapped",
    "loadcell_dead": "view_swapped",
    "loadcell_stuck": "view_swapped",
}
"""The reaction each drawn kind expects (the others: a fault stop)."""

NO_FAULT_SHARE = 0.25
OVERRUN_SHARE = 0.2
OVERRUN_FRACTION = 0.05
"""A fifth of the runs overrun 5 % of their ticks (1–3 periods each, seeded)."""


@dataclass
class Run:
    index: int
    kind: str | None
    case: Case
    overruns: bool
    outcome: Outcome | None = None

    @property
    def latency_ms(self) -> float | None:
        """The first verdict of a rule meant to catch the kind, within its bound."""
        o = self.outcome
        if o is None or self.kind is None:
            return None
        bound = RANGES[self.kind].within_ms
        hits = [
            v.after_fault_ms
            for v in o.verdicts
            if v.rule in CATCHES[self.kind]
            and v.after_fault_ms is not None
            and v.after_fault_ms <= bound
        ]
        return min(hits) if hits else None

    @property
    def detected(self) -> bool:
        return self.latency_ms is not None

    @property
    def caught(self) -> bool:
        """Some verdict, of any rule, followed the fault within its kind's bound (a fault
        named by another rule: e.g. a load-cell offset inside the torque view's band read
        as a snag)."""
        o = self.outcome
        if o is None or self.kind is None:
            return False
        bound = RANGES[self.kind].within_ms
        return any(v.after_fault_ms is not None and v.after_fault_ms <= bound for v in o.verdicts)

    @property
    def false_alarm(self) -> bool:
        return self.kind is None and self.outcome is not None and bool(self.outcome.verdicts)


@dataclass
class CampaignResult:
    profile: str
    seed: int
    runs: list[Run] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        faulty = [r for r in self.runs if r.kind is not None]
        clean = [r for r in self.runs if r.kind is None]
        latencies = np.array([r.latency_ms for r in faulty if r.latency_ms is not None])
        detected = sum(r.detected for r in faulty)
        alarms = sum(r.false_alarm for r in clean)
        by_kind: dict[str, dict[str, int]] = {}
        for r in faulty:
            k = by_kind.setdefault(
                str(r.kind), {"runs": 0, "detected": 0, "caught": 0, "passed": 0}
            )
            k["runs"] += 1
            k["detected"] += r.detected
            k["caught"] += r.caught
            k["passed"] += bool(r.outcome and r.outcome.passed)
        return {
            "profile": self.profile,
            "seed": self.seed,
            "runs": len(self.runs),
            "fault_runs": len(faulty),
            "fault_free_runs": len(clean),
            "with_overruns": sum(r.overruns for r in self.runs),
            "detection_rate": _rate(detected, len(faulty)),
            "caught_rate": _rate(sum(r.caught for r in faulty), len(faulty)),
            "false_alarm_rate": _rate(alarms, len(clean)),
            "expectations_met": _rate(
                sum(bool(r.outcome and r.outcome.passed) for r in self.runs), len(self.runs)
            ),
            "latency_ms": _quantiles(latencies),
            "by_kind": by_kind,
            "missed": [_describe(r) for r in faulty if not r.detected],
            "false_alarms": [_describe(r) for r in clean if r.false_alarm],
        }


def _describe(r: Run) -> dict[str, Any]:
    o = r.outcome
    return {
        "run": r.index,
        "case": r.case.label,
        "faults": [f.model_dump() for f in r.case.faults],
        "overruns": r.overruns,
        "failures": o.failures if o else [],
    }


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a proportion k/n (Wilson 1927), 95 % for z = 1.96."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


def _rate(k: int, n: int) -> dict[str, Any]:
    low, high = wilson(k, n)
    return {"k": k, "n": n, "rate": k / n if n else None, "ci95": [round(low, 4), round(high, 4)]}


def _quantiles(x: np.ndarray) -> dict[str, float | None]:
    if x.size == 0:
        return {"p50": None, "p90": None, "p99": None, "max": None}
    q = np.percentile(x, [50, 90, 99])
    return {"p50": float(q[0]), "p90": float(q[1]), "p99": float(q[2]), "max": float(x.max())}


def draw(robot: Robot, index: int, rng: np.random.Generator, checker: PoseChecker) -> Run:
    """One run: no fault (a quarter) or a kind of :data:`RANGES` on a random target, at a
    random time in 0.1–0.5 s of a 1.5 s run, from a random start: at home, or a move toward
    a pose the robot accepts as a target (``checker``: the cycle's own definition, cables
    clear of each other and held stiffly enough too), drawn again until it does."""
    cables = [c.name for c in robot.cables]
    buses = [b.name for b in robot.can.buses]
    dim = robot.platform.motion_pattern.dim
    kind = None if rng.random() < NO_FAULT_SHARE else str(rng.choice(sorted(RANGES)))
    spec = RANGES[kind] if kind else None
    states = ["moving"] if spec and spec.moving else ["ready", "holding", "moving"]
    state = str(rng.choice(states))
    start = Start()
    everyone = np.ones(len(cables), dtype=bool)
    for _ in range(1000 if state != "ready" else 0):
        start = Start(state=state, toward=rng.uniform(-0.4, 0.4, 3).round(3).tolist())  # type: ignore[arg-type]
        target = start.target(robot)
        assert target is not None
        if checker.why_not_target(target, everyone) is None:
            break
    at = round(float(rng.uniform(0.1, 0.5)), 3)
    faults, detect = [], []
    if kind is not None and spec is not None:
        fault: dict[str, Any] = {"kind": kind, "at_s": at}
        if kind in ("frame_drop", "bus_off"):
            fault["bus"] = str(rng.choice(buses))
        elif kind in ("drive_fault", "node_silent"):
            fault["axis"] = str(rng.choice(cables))
        elif kind != "snag":
            fault["cable"] = str(rng.choice(cables))
        for name, span in spec.params.items():
            if isinstance(span[0], str):
                fault[name] = str(rng.choice(span))
            elif name == "force_N":
                direction = rng.normal(size=dim)
                fault[name] = (
                    (direction / np.linalg.norm(direction) * rng.uniform(*span)).round(1).tolist()
                )
            else:
                fault[name] = round(float(rng.uniform(*span)), 4)
        faults.append(FAULT.validate_python(fault))
        first, *others = CATCHES[kind]
        detect = [Detect(rule=first, within_ms=spec.within_ms)]
        expect = Expect(detect=detect, reaction=REACTIONS.get(kind, "fault"), allow=others)
    else:
        expect = Expect(reaction="none")
    scenario = Scenario(
        name=f"campaign-{index}", duration_s=1.5, start=start, faults=faults, expect=expect
    )
    case = Case(scenario, scenario.name, faults, detect, expect, start.target(robot))
    return Run(index, kind, case, overruns=bool(rng.random() < OVERRUN_SHARE))


def run_campaign(
    robot: Robot,
    runs: int,
    seed: int,
    progress: Callable[[Run], None] | None = None,
) -> CampaignResult:
    rng = np.random.default_rng(seed)
    result = CampaignResult(robot.name, seed)
    period = 1.0 / robot.can.cycle_rate_hz
    checker = PoseChecker(RobotModel.from_profile(robot))
    for k in range(runs):
        run = draw(robot, k, rng, checker)
        charge = (
            SeededOverruns(period, OVERRUN_FRACTION, seed=seed * 100_003 + k)
            if run.overruns
            else None
        )
        run.outcome = run_case(robot, run.case, seed=seed + k, charge=charge)
        result.runs.append(run)
        if progress is not None:
            progress(run)
    return result
