"""The rate that fits this machine and the profile's buses, for `cdpr-gateway run`.

Before the daemon opens anything it rehearses its own tick on this machine, twice:

1. in lockstep on the embedded emulator (in-process buses), pretensioned and moving, for
   ``REHEARSAL_TICKS`` ticks (:func:`tools.bench_cycle.bench_cycle`): a quick lower bound
   that rules out the rates far too fast (by its median: its p99 swings with whatever
   else the machine does);
2. in real time at the highest rate left (:func:`tools.bench_realtime.measure_embedded`:
   the absolute-deadline ticker, the emulator in the same loop, enable, pretension and
   ``REALTIME_S`` of shuttling), and lower while it does not fit. On a real clock the same
   tick costs 1.5–2.5× its lockstep figure (caches and frequency after each sleep, the
   physics steps between SYNCs landing inside the exchange): the lockstep figure alone
   chose rates that then overran (compute p99 4.1 ms on a 4 ms period).

A rate fits when the tick's p99 leaves at least ``FREE_SHARE`` of the period free and every
bus carries its frames (:mod:`drivers.busload`). With the embedded emulator the tick is the
whole compute (the emulator answers inside it); against real drives it is the gateway's own
part (compute − exchange).
"""

from __future__ import annotations

import asyncio
import math
from dataclasses import dataclass

import numpy as np

from gateway.linkcheck import FREE_SHARE
from gateway.model.kinematics import inverse_kinematics
from gateway.profile.sanity import bus_issues
from gateway.profile.schema import Robot
from gateway.realtime import Scheduling
from gateway.robot import RobotModel
from gateway.safety.limits import MonitorLimits
from tools.bench_cycle import bench_cycle
from tools.bench_realtime import measure_embedded

REHEARSAL_TICKS = 300
"""Ticks rehearsed in lockstep (at least 0.5 s): enough for a p99 that is not the maximum."""
REALTIME_S = 1.5
"""Seconds of shuttling in the real-time rehearsal (after enable and pretension): at 100 Hz
150 ticks (p99 the second highest), at 500 Hz 750."""
RATES_HZ = (2000.0, 1000.0, 500.0, 400.0, 250.0, 200.0, 125.0, 100.0, 50.0, 25.0)
"""Rates tried below the profile's, highest first."""


INTERPOLATION_SHARE = 0.2
"""Share of the snag margin the drives' interpolation between setpoints may take."""


def interpolation_floor_hz(robot: Robot) -> float:
    """The lowest rate the robot's cables allow. A drive interpolates its CSP targets
    linearly between setpoints, so a cable accelerating at a lags its parabola by up to
    a·T²/8 mid-period: a tension error k·a·T²/8 (k = EA/l). Kept within
    :data:`INTERPOLATION_SHARE` of the snag margin: f ≥ √(k·a / (8·share·margin)), k the
    stiffest cable at home, a the move limits' linear acceleration plus the angular one at
    the farthest platform anchor. IPAnema (229 kN/m, 1.24 m/s²): 60 Hz — at 25 Hz (a
    loaded machine's rate fit) a tour ended in a false 90 N snag."""
    model = RobotModel.from_profile(robot)
    lengths = inverse_kinematics(model.geometry, model.home_pose).lengths_m
    stiffness = float(np.max(model.axial_stiffness_N / lengths))
    limits = robot.control.move_limits
    accel = limits.linear_acceleration_m_s2
    if model.pattern.rotates:
        radius = float(np.max(np.linalg.norm(model.geometry.platform_anchors_m, axis=1)))
        accel += radius * limits.angular_acceleration_rad_s2
    margin = float(np.min(MonitorLimits.from_profile(model).snag_margin_N))
    return math.sqrt(stiffness * accel / (8.0 * INTERPOLATION_SHARE * margin))


class RateError(ValueError):
    """The rate asked for does not fit (the message has the numbers)."""


@dataclass(frozen=True, slots=True)
class RateChoice:
    rate_hz: float
    why: str
    tick_p99_s: float | None = None
    """The tick's own p99 as rehearsed (the gateway's part against real drives); None when
    not rehearsed. The link check adds the link's round trip to it."""


def with_rate(robot: Robot, rate_hz: float) -> Robot:
    return robot.model_copy(update={"can": robot.can.model_copy(update={"cycle_rate_hz": rate_hz})})


def bus_refusal(robot: Robot) -> str | None:
    """Why the profile's buses cannot carry its rate, or None."""
    return "; ".join(issue.rule for issue in bus_issues(robot)) or None


def tick_cost_s(robot: Robot, embedded: bool, slowdown: float = 1.0) -> tuple[float, float]:
    """The CPU time (s) a period needs at the tick's median and p99, rehearsed in lockstep
    at the profile's rate, on a machine ``slowdown`` times slower than this one: the
    gateway's own part against real drives; with the embedded emulator the whole tick plus
    the mean of what else the process does per tick (the emulator's physics steps run
    between ticks, on the same thread). RuntimeError if the rehearsal did not reach ready
    or move (a fault)."""
    stats = bench_cycle(robot, max(0.5, REHEARSAL_TICKS / robot.can.cycle_rate_hz))
    if not embedded:
        gateway = stats["gateway_us"]
        return slowdown * gateway["median_us"] * 1e-6, slowdown * gateway["p99_us"] * 1e-6
    between = max(0.0, stats["wall_us_per_tick"] - stats["mean_compute_us"])
    compute = stats["compute"]
    return (
        slowdown * (compute["median_us"] + between) * 1e-6,
        slowdown * (compute["p99_us"] + between) * 1e-6,
    )


def realtime_p99_s(robot: Robot, embedded: bool, scheduling: Scheduling) -> float:
    """The tick's p99 (s) on a real clock at the profile's rate (the whole compute with the
    emulator embedded, else the gateway's own part); RuntimeError if the rehearsal did not
    reach ready, or faulted (the rate is then too fast for this machine to hold)."""
    rate = robot.can.cycle_rate_hz
    stats = asyncio.run(measure_embedded(robot, rate, REALTIME_S, 1, scheduling))
    if "stopped" in stats or stats["faults"]:
        why = stats.get("stopped") or "; ".join(stats["faults"])
        raise RuntimeError(f"the rehearsal faulted ({why[:200]})")
    return (stats["compute"] if embedded else stats["gateway_us"])["p99_us"] * 1e-6


def _share(p99: float, period: float) -> str:
    return f"{p99 * 1e6:.0f} µs of the {period * 1e6:.0f} µs period ({100 * p99 / period:.0f} %)"


def choose_rate(
    robot: Robot,
    requested_hz: float | None,
    embedded: bool,
    rehearse: bool = True,
    slowdown: float = 1.0,
    realtime: bool = False,
    scheduling: Scheduling = (None, None),
) -> RateChoice:
    """The requested rate if it fits (else RateError), or the highest of the profile's rate
    and :data:`RATES_HZ` below it that fits; without ``rehearse`` only the buses judge;
    ``slowdown`` K: for a machine K times slower (lockstep only: ``bench tour --slowdown``);
    ``realtime``: a rate whose lockstep median fits is rehearsed on a real clock, and kept
    if its p99 there fits (``scheduling``: the cycle thread's CPUs and priority, as the
    daemon will run it). The lockstep tick is rehearsed at the highest rate the buses
    carry and judges the rates below with the same figures (a lower bound there: more
    physics steps fall in each tick); a lower rate it passes is rehearsed once more there
    in lockstep (the robot must hold at it), or on a real clock with ``realtime``."""
    if realtime and slowdown != 1.0:
        raise ValueError("slowdown: a real-time rehearsal runs at this machine's own speed")
    floor = interpolation_floor_hz(robot)
    below = (
        f"below {floor:.0f} Hz the drives' linear interpolation leaves more than "
        f"{100 * INTERPOLATION_SHARE:.0f} % of the snag margin as tension error (k·a·T²/8)"
    )
    if requested_hz is not None:
        if requested_hz < floor:
            raise RateError(f"--rate {requested_hz:g}: {below}")
        candidates = [requested_hz]
    else:
        top = robot.can.cycle_rate_hz
        candidates = [r for r in (top, *(r for r in RATES_HZ if r < top)) if r >= floor]
    limit = f"limit {100 * (1 - FREE_SHARE):.0f} %"
    notes: list[str] = []
    cost: tuple[float, float] | None = None
    rehearsed_hz = 0.0
    for rate in candidates:
        at_rate = with_rate(robot, rate)
        buses = bus_refusal(at_rate)
        if buses is not None:
            if requested_hz is not None:
                raise RateError(f"--rate {rate:g}: {buses}")
            notes.append(f"{rate:g} Hz: buses do not fit")
            continue
        if not rehearse:
            return RateChoice(rate, "tick not rehearsed (--no-rate-check); buses fit")
        if cost is None:
            try:
                cost = tick_cost_s(at_rate, embedded, slowdown)
            except RuntimeError as error:  # the rehearsal did not reach ready or move
                raise RateError(f"the tick's rehearsal at {rate:g} Hz failed: {error}") from None
            rehearsed_hz = rate
            notes.append(f"rehearsed at {rate:g} Hz")
        median, p99 = cost
        period = 1.0 / rate
        budget = (1.0 - FREE_SHARE) * period
        if realtime:
            # the lockstep median is a lower bound the noise of a loaded machine does not
            # move much; its p99 is not (one rehearsal beside a busy process read 5 ms)
            verdict = f"{rate:g} Hz too fast (lockstep tick median {_share(median, period)})"
            if median <= budget:
                try:
                    held = realtime_p99_s(at_rate, embedded, scheduling)
                except RuntimeError as error:
                    verdict = f"{rate:g} Hz in real time: {error}"
                else:
                    if held <= budget:
                        return RateChoice(
                            rate,
                            f"real-time tick p99 {_share(held, period)}, {limit}; lockstep "
                            f"p99 {p99 * 1e6:.0f} µs; " + ", ".join(notes),
                            held,
                        )
                    verdict = f"{rate:g} Hz too fast in real time (tick p99 {_share(held, period)})"
        elif p99 > budget:
            verdict = f"{rate:g} Hz too fast (lockstep tick p99 {_share(p99, period)})"
        else:
            # judged by the p99 rehearsed at a higher rate: the robot must also hold at this
            # one (planar-2 at 25 Hz ended its rehearsal in a slack fault)
            try:
                if rate != rehearsed_hz:
                    tick_cost_s(at_rate, embedded, slowdown)
            except RuntimeError as error:
                verdict = f"{rate:g} Hz: the rehearsal there failed ({str(error)[:160]})"
            else:
                return RateChoice(
                    rate, f"tick p99 {_share(p99, period)}, {limit}; " + ", ".join(notes), p99
                )
        if requested_hz is not None:
            raise RateError(
                f"--rate {rate:g}: {verdict}; at most {100 * (1 - FREE_SHARE):.0f} % leaves "
                f"{100 * FREE_SHARE:.0f} % free: give a lower rate or none (the daemon then "
                f"picks one that fits)"
            )
        notes.append(verdict)
    raise RateError("no rate fits this machine: " + "; ".join([*notes, below]))
