"""Stalls of the loop's thread (a collection, a page fault, another process on the core)
stall the gateway and the embedded emulator together; the physics then catches up and the
late tick goes out. In lockstep with :meth:`gateway.clock.LockstepLoop.stall`: 25 ms stalls
every 0.5 s — 5 % of the ticks at 200 Hz missed — during moves and homing raise no verdict,
and a real snag during them is still found; IPAnema at 1 kHz rides out 15 ms stalls in
moves at full speed (the drives extrapolate for ``can.extrapolation_s``, a time: ten
periods of 1 ms had held every drum at once mid-move, and a 13 ms stall had left four
cables slack and four at 300–1100 N)."""

from __future__ import annotations

import asyncio
from dataclasses import dataclass

import numpy as np
import pytest

from gateway.clock import SeededOverruns, run_lockstep
from gateway.profile.canplan import with_rate
from gateway.profile.loader import load_profile
from gateway.profile.schema import Robot
from gateway.records import Event, TickRecord
from gateway.safety.verdict import Severity, Verdict
from gateway.state import PROCEDURES, Mode
from gateway.supervision import CONSEQUENCES
from simhw.faults import FAULT
from simhw.lockstep import Rig, on_inproc_buses, ready_cycle
from simhw.tour import Margins, draw_targets
from tools.commission import run_procedure

ROOM = with_rate(load_profile("profiles/room-4x4x3.yaml"), 200)
IPANEMA = with_rate(load_profile("profiles/ipanema1.yaml"), 1000)
COGIRO = with_rate(load_profile("profiles/cogiro.yaml"), 200)
IPANEMA_PERIOD_S = 1 / IPANEMA.can.cycle_rate_hz


@dataclass
class Stalled:
    verdicts: list[str]
    """Every verdict but the overruns."""
    overruns: int
    mode: Mode
    slack_margin_N: float
    """The least tension above the slack threshold (ready or moving)."""


def stalls_during(
    what: str,
    snag: bool = False,
    profile: Robot = ROOM,
    stall_s: float = 0.025,
    moves: int = 6,
    every_s: float = 0.5,
) -> Stalled:
    """A ready ``profile`` stalled for ``stall_s`` about every ``every_s`` (the phase to
    the tick grid stepped by 0.137 ms each time) while it homes or makes ``moves``
    accepted moves across the workspace at the profile's velocity."""
    robot = on_inproc_buses(profile)
    targets = [t.tolist() for t in draw_targets(profile, moves, np.random.default_rng(2), 0.05)]

    async def main() -> Stalled:
        rig = await Rig.start(robot, seed=3, start_up=False)
        try:
            cycle, task = await ready_cycle(rig)
            loop = asyncio.get_running_loop()
            done = False

            margins = Margins(cycle)

            async def stall() -> None:
                k = 0
                while not done:
                    await asyncio.sleep(every_s + 1.37e-4 * (k % 7))
                    loop.stall(stall_s)
                    k += 1

            staller = asyncio.create_task(stall())
            moved = 0
            try:
                if snag:
                    rig.emulator.inject(
                        FAULT.validate_python(
                            {"kind": "snag", "force_N": [0.0, 0.0, -150.0], "at_s": 1.0}
                        )
                    )
                if what == "home":
                    await run_procedure(cycle, "home")
                for target in targets if what == "moves" else ():
                    reply = await cycle.command("move_to", {"pose": target})
                    if not reply.ok:  # refused with its reason (the path leaves the WFW)
                        continue
                    moved += 1
                    while cycle.mode in (Mode.PLANNING, Mode.MOVING):
                        await asyncio.sleep(0.05)
                        margins.drain()
                    if cycle.mode is not Mode.HOLDING:
                        break
                await asyncio.sleep(0.5)
                margins.drain()
            finally:
                done = True
                await staller
                cycle.request_stop()
                await task
        finally:
            rig.close()
        said = [e.message for e in cycle.events if e.verdict is not None]
        assert what != "moves" or snag or moved >= 3
        verdicts = [m for m in said if not m.startswith("overrun")]
        return Stalled(verdicts, cycle.overruns, cycle.mode, margins.slack)

    return run_lockstep(main())


@pytest.mark.parametrize("what", ["moves", "home"])
def test_stalls_raise_no_verdict(what: str) -> None:
    run = stalls_during(what)
    assert run.overruns >= 4
    assert run.verdicts == []
    assert run.mode in (Mode.HOLDING, Mode.READY)
    assert run.mode not in PROCEDURES


def test_ipanema_at_1khz_rides_out_stalls_longer_than_ten_periods() -> None:
    run = stalls_during("moves", profile=IPANEMA, stall_s=0.015, moves=4)
    assert run.overruns >= 4
    assert run.verdicts == []
    assert run.mode is Mode.HOLDING


@pytest.mark.parametrize(
    ("profile", "stall_s", "margin_N"), [(IPANEMA, 0.0015, 15.0), (COGIRO, 0.009, 100.0)]
)
def test_short_stalls_every_tenth_of_a_second_leave_the_tensions_alone(
    profile: Robot, stall_s: float, margin_N: float
) -> None:
    """Stalls of one and a half periods (a SYNC more than a period late, with its counter:
    the drives keep it on their grid; re-locked to its arrival, the segments ran 1.1 ms
    behind then 0.6 ms ahead and ipanema1 rang into a false slack, −19 N) and CoGiRo's
    9 ms at 200 Hz (a false snag, then, a drum and a motor reading 9 ms apart taken for a
    bad encoder): no verdict, and the slack margin stays that of a tour without stalls
    (22 N on ipanema1, 140 N on CoGiRo)."""
    run = stalls_during("moves", profile=profile, stall_s=stall_s, moves=3, every_s=0.1)
    assert run.overruns >= 10
    assert run.verdicts == []
    assert run.mode is Mode.HOLDING
    assert run.slack_margin_N > margin_N


def test_a_real_snag_during_stalls_is_found() -> None:
    run = stalls_during("moves", snag=True)
    assert run.mode is Mode.FAULT
    assert any(v.startswith("snag") for v in run.verdicts), run.verdicts


def test_a_sync_sent_after_the_next_deadline_keeps_the_drives_on_their_ramp() -> None:
    """A tick that ran as the latest deadline passed (up to a period late) and spent its
    catch-up past the next deadline: its SYNC leaves 1.3 periods late, the next tick's
    0.3 late. Each SYNC's counter names the deadline its tick was for, so the drive keeps
    both on its grid and its CSP target ramps on at the commanded rate through them (the
    servo target's rate on every physics step). Numbered by the clock they took the slots
    one ahead: the drive paused a period (rate 0), then re-locked to the next one as
    early and raced (IPAnema's w6: 53 → 26 N, a false slack)."""
    from drivers.driver import Setpoints
    from simhw.physics import kernel as kn

    robot = on_inproc_buses(IPANEMA)
    rate = 0.2  # axis 0's position units (drum radians) per second, ~1 cm/s of cable

    async def main() -> tuple[list[float], list[float]]:
        loop = asyncio.get_running_loop()
        rig = await Rig.start(robot, seed=3)
        try:
            hold = await rig.enable_holding()
            period, axes = rig.period_s, rig.emulator.plant.axes
            start = loop.time()
            rates, grid = [], []
            for k in range(40):
                deadline = start + k * period
                late = {20: 1.3 * period, 21: 0.3 * period}.get(k, 0.0)
                await asyncio.sleep(max(0.0, deadline + late - loop.time()))
                position = hold.position.copy()
                position[0] += rate * k * period
                await rig.driver.exchange(
                    Setpoints(position, hold.torque_ff_Nm), loop.time() + 0.9 * period, deadline
                )
                grid.append(rig.emulator.winch_nodes[0].sync_time_s - deadline)
                await asyncio.sleep(max(0.0, deadline + 0.95 * period - loop.time()))
                rates.append(float(axes[kn.TARGET_RATE, 0]))
            return rates, grid
        finally:
            rig.close()

    rates, grid = run_lockstep(main())
    steady = np.median(rates[3:])  # the motor's rate: × the gear
    assert steady > 0
    np.testing.assert_allclose(rates[3:], steady, rtol=0.02)  # a count, the lock's 0.5 %
    np.testing.assert_allclose(grid, grid[0], atol=0.05 * IPANEMA_PERIOD_S)  # not a period


class _Burst:
    """Tick costs: 0.3 of a period, or while ``on`` U(1.5, 4) periods (seeded): every tick
    overruns, one to four deadlines skipped back to back (a core taken by other work)."""

    def __init__(self, period_s: float, seed: int) -> None:
        self.period_s, self.on = period_s, False
        self._rng = np.random.default_rng(seed)

    def __call__(self, gateway_s: float) -> float:
        return (self._rng.uniform(1.5, 4.0) if self.on else 0.3) * self.period_s


def worst_gap_N(records: asyncio.Queue[TickRecord | Event], after_s: float = -np.inf) -> float:
    """The largest |load cell − distribution| (N) of the queued tick records after
    ``after_s``."""
    worst = 0.0
    while not records.empty():
        record = records.get_nowait()
        if isinstance(record, TickRecord) and record.time_s > after_s:
            gap = np.abs(record.tension_measured_N - record.tension_desired_N).max()
            worst = max(worst, float(gap))
    return worst


@dataclass
class Burst:
    worst_N: float
    """The largest |load cell − distribution| from the burst on."""
    verdicts: list[Verdict]
    """Every verdict but the overruns."""
    mode: Mode
    overruns: int


def burst_during(moving: bool, seed: int, burst_s: float) -> Burst:
    """IPAnema at 500 Hz ready (or cruising at 0.5 m/s mid-move), then every tick of
    ``burst_s`` 1.5–4 periods long (seeded), then 1 s more."""
    robot = on_inproc_buses(with_rate(IPANEMA, 500))

    async def main() -> Burst:
        loop = asyncio.get_running_loop()
        burst = _Burst(1 / 500, seed)
        rig = await Rig.start(robot, seed=3, start_up=False)
        try:
            cycle, task = await ready_cycle(rig, charge=burst)
            records = cycle.subscribe(100_000)
            if moving:
                target = [0.6, 0.0, 1.0, 0.0, 0.0, 0.0]
                assert (await cycle.command("move_to", {"pose": target})).ok
                await asyncio.sleep(0.8)  # cruising at the move limit
            else:
                await asyncio.sleep(0.3)
            before = cycle.overruns
            start = loop.time()
            burst.on = True
            await asyncio.sleep(burst_s)
            burst.on = False
            await asyncio.sleep(1.0)
            cycle.request_stop()
            await task
        finally:
            rig.close()
        worst = worst_gap_N(records, start)
        said = [e.verdict for e in cycle.events if e.verdict is not None]
        verdicts = [v for v in said if v.rule != "overrun"]
        return Burst(worst, verdicts, cycle.mode, cycle.overruns - before)

    return run_lockstep(main())


@pytest.mark.parametrize(
    ("moving", "seed"), [(False, 1), (True, 1), (True, 2), (True, 5), (True, 7)]
)
def test_a_tenth_of_a_second_of_overruns_back_to_back_leaves_the_tensions_alone(
    moving: bool, seed: int
) -> None:
    """IPAnema at 500 Hz, every tick of 0.1 s overrunning by 1–4 deadlines (seeded
    patterns), at rest and at 0.5 m/s mid-move: no verdict, and the load cells stay within
    3 N of the distribution at rest (the drives' lines modelled as they run, rounding
    included: :mod:`gateway.interpolation`) and within the band of a move without overruns
    (5.5 N) mid-move. Resumed from the command that was never sent, and taking the run-on
    back within a period, each gap set up a larger one: 1.5 → 150 N at rest, a fault
    within 0.1 s. Mid-move, patterns 2, 5 and 7 then ended in a snag (0.8–2.1 kN) while a
    tick that started late inside its slot sent its SYNC late (:data:`gateway.ticker.
    SYNC_SLACK`): the drives' SYNC lock moved their line ~10 µs, which each gap multiplied
    by m − 1."""
    run = burst_during(moving, seed, 0.1)
    assert run.overruns >= 10
    assert run.verdicts == []
    assert run.mode is Mode.HOLDING if moving else run.mode is Mode.READY
    assert run.worst_N < (8.0 if moving else 3.0)


def test_back_to_back_overruns_past_what_the_drives_ride_out_are_named_as_the_cause() -> None:
    """0.4 s of every tick 1.5–4 periods long mid-move: each gap multiplies where the
    drives' targets may be by m − 1 (:mod:`gateway.overload`), and the cables ring to kN.
    The fault is the overload's, with the numbers, and every tension verdict after it is
    its consequence — not "snag w7: an external load" with a cascade after it."""
    run = burst_during(True, 1, 0.4)
    assert run.mode is Mode.FAULT
    faults = [v for v in run.verdicts if v.severity is Severity.FAULT]
    cause = faults[0]
    assert cause.rule == "overload" and "back-to-back missed deadlines" in cause.message
    assert len(faults) > 1
    assert all(v.cause == "overload" for v in faults[1:] if v.rule in CONSEQUENCES)


def test_a_jog_stopped_by_the_guard_through_stalls_rests_inside_and_jogs_back() -> None:
    """IPAnema's yaw jogged at 0.3 rad/s with renewals while the loop stalls 12 ms every
    37 ms: after a stall the drives have run on (``can.extrapolation_s``) before the guard
    can stop the jog, so the guard looks that far ahead; the platform rests inside the
    accepted workspace (a guard looking one tick ahead rested past the contour in real
    time, where the jog back was stopped at once), and the jog back is taken. No verdict."""
    robot = on_inproc_buses(load_profile("profiles/ipanema1.yaml"))

    async def main() -> tuple[str | None, bool, float, list[str]]:
        rig = await Rig.start(robot, seed=3, start_up=False)
        try:
            cycle, task = await ready_cycle(rig)
            loop = asyncio.get_running_loop()
            jog = {"axis": "c", "velocity": 0.3}
            for k in range(40):
                if not (await cycle.command("jog", jog)).ok:
                    break
                await asyncio.sleep(0.037 + 1.1e-4 * (k % 5))
                loop.stall(0.012)
            while cycle.mode is not Mode.HOLDING:
                await asyncio.sleep(cycle.period_s)
            rest = cycle.pose_cmd.position.copy()
            outside = cycle.motion.why_not(rest, cycle.active)
            back = await cycle.command("jog", {"axis": "c", "velocity": -0.3})
            await asyncio.sleep(0.2)
            moved = rest[5] - cycle.pose_cmd.position[5]
            cycle.request_stop()
            await task
        finally:
            rig.close()
        said = [e.message for e in cycle.events if e.verdict is not None]
        assert any("jog would leave" in e.message for e in cycle.events)
        return outside, back.ok, moved, [m for m in said if not m.startswith("overrun")]

    outside, back, moved, verdicts = run_lockstep(main())
    assert outside is None and back and moved > 0.005, (outside, back, moved)
    assert verdicts == []


def test_a_machine_skipping_a_deadline_every_tick_enables_and_pretensions() -> None:
    """IPAnema at 1 kHz with every tick 1.3 periods long from start-up on (half the rate
    held): while the drives are off nothing runs on, so the command holds where the
    lengths were read, and enabling starts the drives there. Resumed from the lines of
    targets that were never followed (the model's zeros), every tick commanded the drums
    6 mm off as they were enabled (900 N) and pretension never settled."""
    robot = on_inproc_buses(IPANEMA)

    async def main() -> tuple[Mode, float, list[str], float]:
        rig = await Rig.start(robot, seed=1, start_up=False)
        charge = SeededOverruns(IPANEMA_PERIOD_S, 1.0, longest=1, base=0.3)
        try:
            cycle, task = await ready_cycle(rig, charge=charge)
            records = cycle.subscribe(100_000)
            await asyncio.sleep(0.3)
            cycle.request_stop()
            await task
        finally:
            rig.close()
        worst = worst_gap_N(records)
        said = [e.message for e in cycle.events if e.verdict is not None]
        skipped = cycle.overruns / cycle.ticker.count
        return cycle.mode, worst, [m for m in said if not m.startswith("overrun")], skipped

    mode, worst, verdicts, skipped = run_lockstep(main())
    assert skipped > 0.99  # every tick
    assert mode is Mode.READY and verdicts == []
    assert worst < 5.0
