"""The rate that fits this machine and the profile's buses, for `cdpr-gateway run`.

Before the daemon opens anything it rehearses its own tick on this machine: the cycle in
lockstep on the embedded emulator (in-process buses), pretensioned and moving, for
``REHEARSAL_TICKS`` ticks (:func:`tools.bench_cycle.bench_cycle`). A rate fits when
the tick's p99 leaves at least ``FREE_SHARE`` of the period free and every bus carries its
frames (:mod:`drivers.busload`). With the embedded emulator the tick is the whole compute
(the emulator answers inside it) plus what the process does between ticks (the emulator's
physics, on the same thread); against real drives it is the gateway's own part (compute −
exchange).
"""

from __future__ import annotations

from dataclasses import dataclass

from gateway.profile.canplan import bus_budgets
from gateway.profile.schema import Robot
from tools.bench_cycle import bench_cycle

FREE_SHARE = 0.4
"""Share of the period that must stay free at the tick's p99."""
REHEARSAL_TICKS = 300
"""Ticks rehearsed (at least 0.5 s): enough for a p99 that is not the maximum."""
RATES_HZ = (2000.0, 1000.0, 500.0, 400.0, 250.0, 200.0, 125.0, 100.0, 50.0, 25.0)
"""Rates tried below the profile's, highest first."""


class RateError(ValueError):
    """The rate asked for does not fit (the message has the numbers)."""


@dataclass(frozen=True, slots=True)
class RateChoice:
    rate_hz: float
    why: str


def with_rate(robot: Robot, rate_hz: float) -> Robot:
    return robot.model_copy(update={"can": robot.can.model_copy(update={"cycle_rate_hz": rate_hz})})


def bus_refusal(robot: Robot) -> str | None:
    """Why the profile's buses cannot carry its rate, or None."""
    bad = [b for b in bus_budgets(robot) if not b.fits]
    if not bad:
        return None
    return "; ".join(f"bus {b.bus} {b.verdict()}" for b in bad)


def tick_p99_s(robot: Robot, embedded: bool, slowdown: float = 1.0) -> float:
    """The CPU time (s) a period needs at the tick's p99, rehearsed at the profile's rate,
    on a machine ``slowdown`` times slower than this one: the gateway's own part against
    real drives; with the embedded emulator the whole tick's p99 plus the mean of what
    else the process does per tick (the emulator's physics steps run between ticks, on the
    same thread)."""
    stats = bench_cycle(robot, max(0.5, REHEARSAL_TICKS / robot.can.cycle_rate_hz))
    if not embedded:
        return slowdown * stats["gateway_us"]["p99_us"] * 1e-6
    between = max(0.0, stats["wall_us_per_tick"] - stats["mean_compute_us"])
    return slowdown * (stats["compute"]["p99_us"] + between) * 1e-6


def choose_rate(
    robot: Robot,
    requested_hz: float | None,
    embedded: bool,
    rehearse: bool = True,
    slowdown: float = 1.0,
) -> RateChoice:
    """The requested rate if it fits (else RateError), or the highest of the profile's rate
    and :data:`RATES_HZ` below it that fits; without ``rehearse`` only the buses judge;
    ``slowdown`` K: for a machine K times slower (``bench tour --slowdown``). The tick is
    rehearsed once, at the highest rate the buses carry: its cost per tick hardly depends
    on the rate (the emulator's physics steps run between ticks), so the same p99 judges
    the rates below."""
    if requested_hz is not None:
        candidates = [requested_hz]
    else:
        top = robot.can.cycle_rate_hz
        candidates = [top, *(r for r in RATES_HZ if r < top)]
    notes: list[str] = []
    p99: float | None = None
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
        if p99 is None:
            try:
                p99 = tick_p99_s(at_rate, embedded, slowdown)
            except RuntimeError as error:  # the rehearsal did not reach ready or move
                raise RateError(f"the tick's rehearsal at {rate:g} Hz failed: {error}") from None
            notes.append(f"rehearsed at {rate:g} Hz")
        period = 1.0 / rate
        if p99 <= (1.0 - FREE_SHARE) * period:
            measured = (
                f"tick p99 {p99 * 1e6:.0f} µs of the {period * 1e6:.0f} µs period "
                f"({100 * p99 / period:.0f} %, limit {100 * (1 - FREE_SHARE):.0f} %)"
            )
            return RateChoice(rate, f"{measured}; " + ", ".join(notes))
        if requested_hz is not None:
            raise RateError(
                f"--rate {rate:g}: this machine's tick p99 is {p99 * 1e6:.0f} µs of the "
                f"{period * 1e6:.0f} µs period ({100 * p99 / period:.0f} %); at most "
                f"{100 * (1 - FREE_SHARE):.0f} % leaves {100 * FREE_SHARE:.0f} % free: give a "
                f"lower rate or none (the daemon then picks one that fits)"
            )
        notes.append(f"{rate:g} Hz too fast ({100 * p99 * rate:.0f} % of the period)")
    raise RateError("no rate fits this machine: " + "; ".join(notes))
