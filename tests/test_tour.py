"""Zero false verdicts in use: seeded tours of moves across the accepted workspace, in
lockstep, scored on the emulator's truth; and one definition of the accepted workspace for
the CLI and the daemon."""

from __future__ import annotations

import asyncio
import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from gateway.clock import SeededOverruns, run_lockstep
from gateway.pathcheck import PoseChecker
from gateway.profile.loader import load_profile
from gateway.robot import RobotModel
from gateway.safety.verdict import Severity, Verdict
from gateway.state import Mode
from gateway.supervision import CONSEQUENCES, Causes
from simhw import faults as F  # noqa: N812 - the fault types read as F.Snag
from simhw.lockstep import Rig, on_inproc_buses, ready_cycle
from simhw.tour import run_tour
from tests.conftest import PROFILES
from tools.cli import app
from tools.rate_fit import RateError, choose_rate, interpolation_floor_hz


@pytest.mark.parametrize(
    ("profile", "moves"), [("planar-2", 4), ("room-4x4x3", 3), ("ipanema1", 2), ("cogiro", 2)]
)
def test_a_tour_of_accepted_moves_raises_no_verdict(profile: str, moves: int) -> None:
    """Targets drawn (seed 1) over the whole accepted workspace, at the profile's velocity
    and half of it: every accepted move ends holding at its target, with no verdict at all
    (pretension included), and the tensions stay clear of the slack threshold."""
    result = run_tour(load_profile(PROFILES / f"{profile}.yaml"), moves=moves, seed=1)
    summary = result.summary()
    assert summary["verdicts"] == []
    # targets are drawn where the cycle accepts them; a path through poses it does not
    # accept is refused up front, with the pose and the reason
    assert summary["moves_accepted"] >= 1
    assert summary["moves_done"] == summary["moves_accepted"]
    for refusal in summary["refused"]:
        assert "path leaves the accepted workspace" in refusal["reason"], refusal
    assert summary["min_slack_margin_N"] > 0
    # the uncalibrated robot (seeded ±3 mm anchors, ±5 mm initial pose) ends within 3 cm
    assert summary["max_position_error_m"] < 0.03


@pytest.mark.parametrize("profile", ["room-4x4x3", "ipanema1"])
def test_a_tour_with_a_declared_payload_raises_no_verdict(profile: str) -> None:
    """The profile's full payload (10 kg, twice room's platform) hung at the COM from the
    start and declared (`payload`) before pretension: the distribution carries its weight
    and inertia, and every accepted move ends holding with no verdict. Undeclared, the
    same payload is an external load the cycle must not take for its own."""
    robot = load_profile(PROFILES / f"{profile}.yaml")
    summary = run_tour(robot, moves=3, seed=7, payload_kg=10.0).summary()
    assert summary["verdicts"] == []
    assert summary["moves_done"] == summary["moves_accepted"] >= 2
    assert summary["min_slack_margin_N"] > 0 and summary["min_snag_margin_N"] > 0


def test_the_payload_command_is_checked_and_said() -> None:
    """Above the profile's workspace.payload_kg it is refused naming field and limit; at
    rest it is refused where the cables cannot hold the platform with it; accepted, an
    event says the masses and the distribution carries it (ramped in)."""
    robot = on_inproc_buses(load_profile(PROFILES / "room-4x4x3.yaml"))

    async def main() -> tuple[str, str, dict, list[str], float]:
        rig = await Rig.start(robot, seed=1, start_up=False)
        try:
            cycle, task = await ready_cycle(rig)
            too_much = await cycle.command("payload", {"kg": 12.5})
            negative = await cycle.command("payload", {"kg": -1})
            before = float(cycle.tension.desired_N.sum())
            ok = await cycle.command("payload", {"kg": 10.0})
            await asyncio.sleep(1.0)
            after = float(cycle.tension.desired_N.sum())
            cycle.request_stop()
            await task
            said = [e.message for e in cycle.events if e.message.startswith("payload: 0 →")]
            return too_much.error, negative.error, ok.result, said, after - before
        finally:
            rig.close()

    too_much, negative, result, said, added = run_lockstep(main())
    assert too_much == "payload: kg = 12.5 above the profile's workspace.payload_kg 10"
    assert "kg" in negative and "greater than or equal to 0" in negative
    assert result == {"payload_kg": 10.0, "mass_kg": 15.0}
    assert said == ["payload: 0 → 10 kg at the COM (platform 5 kg, 15 kg in all)"]
    assert added > 98.1  # Σt grows by at least the payload's weight (cables are inclined)


def test_a_declared_payload_the_cables_do_not_hold_is_named() -> None:
    """Room at rest told of 1 kg that does not hang: within half a second the tensions'
    balance says the cables hold none of it (9.8 N against a ~5 N friction band), as a
    hint, not a verdict. Hung on the emulator's platform and declared again: no hint."""
    robot = on_inproc_buses(load_profile(PROFILES / "room-4x4x3.yaml"))

    async def main() -> tuple[list[str], list[str], list[Verdict]]:
        rig = await Rig.start(robot, seed=1, start_up=False)
        try:
            cycle, task = await ready_cycle(rig)
            assert (await cycle.command("payload", {"kg": 1.0})).ok
            await asyncio.sleep(1.0)
            missing = [e.message for e in cycle.events if "not hung yet" in e.message]
            rig.emulator.inject(F.Payload(kind="payload", mass_kg=1.0))
            await asyncio.sleep(2.0)
            assert (await cycle.command("payload", {"kg": 1.0})).ok
            await asyncio.sleep(1.0)
            hung = [e.message for e in cycle.events if "not hung yet" in e.message]
            cycle.request_stop()
            await task
            verdicts = [e.verdict for e in cycle.events if e.verdict is not None]
            return missing, hung, verdicts
        finally:
            rig.close()

    missing, hung, verdicts = run_lockstep(main())
    assert len(missing) == 1 and missing[0].startswith(
        "payload: the cables hold 0.0 kg beyond the platform at rest, not the 1 kg declared"
    )
    assert hung == missing  # the second declaration raised none
    assert verdicts == []


TOUR_PROFILES = ["ipanema1", "cogiro", "room-4x4x3", "skycam-4"]


@pytest.mark.long
@pytest.mark.parametrize("case", ["plain", "overruns", "payload"])
@pytest.mark.parametrize("profile", TOUR_PROFILES)
def test_twenty_moves_across_the_workspace_raise_no_verdict(profile: str, case: str) -> None:
    """The issue's tour (`make soak`): 20 seeded targets over the whole accepted workspace
    at the profile's velocity and half of it; plain, with 5 % of the ticks 1–3 periods
    late, and with the profile's payload declared (where it allows one)."""
    robot = load_profile(PROFILES / f"{profile}.yaml")
    charge = None
    payload = 0.0
    if case == "overruns":
        charge = SeededOverruns(1 / robot.can.cycle_rate_hz, 0.05, longest=3, seed=11)
    if case == "payload":
        if robot.workspace.payload_kg == 0:
            pytest.skip(f"{profile} allows no payload (workspace.payload_kg 0)")
        payload = robot.workspace.payload_kg
    summary = run_tour(robot, moves=20, seed=11, charge=charge, payload_kg=payload).summary()
    assert summary["verdicts"] == []
    assert summary["moves_done"] == summary["moves_accepted"] >= 15
    assert summary["min_snag_margin_N"] > 0
    # through overruns a light cable may touch the slack threshold for a tick or two
    # (room: 0.2 N below it), which the rule's persistence does not call slack
    assert summary["min_slack_margin_N"] > (-0.5 if case == "overruns" else 0.0)


@pytest.mark.long
@pytest.mark.parametrize(
    ("profile", "max_angle_rad"), [("cogiro", 0.5), ("ipanema1", 0.3), ("room-4x4x3", 0.1)]
)
def test_a_tour_turned_to_the_orientation_limits_raises_no_verdict(
    profile: str, max_angle_rad: float
) -> None:
    """Targets turned as far as the accepted workspace reaches: CoGiRo to its angle bounds
    (±0.5 rad; 73 % of its box accepted there), IPAnema to ±0.3 rad (0.3 %: its moments
    are weak beyond) and room to ±0.1 rad (1 %), 20 moves with 5 % of the ticks 1–3
    periods late: every accepted move done, no verdict (the path check refuses the rest,
    naming why)."""
    robot = load_profile(PROFILES / f"{profile}.yaml")
    charge = SeededOverruns(1 / robot.can.cycle_rate_hz, 0.05, longest=3, seed=11)
    result = run_tour(robot, moves=20, seed=301, charge=charge, max_angle_rad=max_angle_rad)
    summary = result.summary()
    assert summary["verdicts"] == []
    assert summary["moves_done"] == summary["moves_accepted"] >= 12
    turned = max(float(np.max(np.abs(np.array(m.target[3:])))) for m in result.moves)
    assert turned > 0.5 * max_angle_rad  # IPAnema: 0.18 rad; what it accepts turns less
    assert all(m.reason for m in result.moves if not m.accepted)


@pytest.mark.long
@pytest.mark.parametrize("profile", TOUR_PROFILES)
def test_every_pose_axis_jogged_both_ways_at_its_limit_rests_inside(profile: str) -> None:
    """Each pose axis jogged at its velocity limit, out and back across the workspace, a
    held key (renewals every 0.1 s, at most 2.5 s a way): each jog ends holding where the
    guard (or the released key) stopped it, inside the accepted workspace, and nothing is
    raised — the stop paths of the guard, judged every 4 ms at 1 kHz, swept."""
    robot = on_inproc_buses(load_profile(PROFILES / f"{profile}.yaml"))

    async def main() -> tuple[list[str], list[str]]:
        rig = await Rig.start(robot, seed=3, start_up=False)
        cycle, task = await ready_cycle(rig)
        outside = []
        try:
            limits = cycle.motion.pose_limits.velocity
            for k, axis in enumerate(cycle.model.pattern.pose_names):
                for sign in (1.0, -1.0):
                    jog = {"axis": axis, "velocity": sign * float(limits[k])}
                    for _ in range(25):
                        if not (await cycle.command("jog", jog)).ok:
                            break
                        await asyncio.sleep(0.1)
                        if cycle.mode is not Mode.JOGGING:
                            break
                    while cycle.mode in (Mode.JOGGING, Mode.STOPPING):
                        await asyncio.sleep(cycle.period_s)
                    assert cycle.mode is Mode.HOLDING, (axis, sign, cycle.mode)
                    why = cycle.motion.why_not(cycle.pose_cmd.position, cycle.active)
                    if why is not None:
                        outside.append(f"{axis} {sign:+g}: {why}")
        finally:
            cycle.request_stop()
            await task
            rig.close()
        return outside, [e.message for e in cycle.events if e.verdict is not None]

    outside, verdicts = run_lockstep(main())
    assert outside == [] and verdicts == [], (outside, verdicts)


def test_an_undeclared_payload_is_named_when_pretension_cannot_finish() -> None:
    """10 kg hung on room's 5 kg platform before power-on and not declared: no distribution
    for the platform alone matches the tensions, so pretension times out; its reason says
    what Aᵀt + w_ext leaves over — about 10 kg held upward — and what to do."""
    robot = on_inproc_buses(load_profile(PROFILES / "room-4x4x3.yaml"))

    async def main() -> str:
        rig = await Rig.start(robot, seed=7, start_up=False)
        try:
            rig.emulator.inject(F.Payload(kind="payload", mass_kg=10.0))
            await asyncio.sleep(1.0)
            with pytest.raises(RuntimeError) as error:
                await ready_cycle(rig, timeout_s=40.0)
            return str(error.value)
        finally:
            rig.close()

    said = run_lockstep(main())
    assert "pretension timed out after 20 s" in said
    hint = said.split("a payload of about ")[1]
    assert 9.0 < float(hint.split(" kg")[0]) < 11.0
    assert "not declared (`payload`)" in hint


def test_kin_td_and_the_daemon_judge_planar_2_alike() -> None:
    """Seed example A: `kin td` at (0.2, 0.3) is feasible (7.79 and 8.94 N by hand:
    t = A⁻ᵀ·(0, 9.81)) and the daemon's checker accepts it as a target; both state the
    commanded box and the margin they require."""
    runner = CliRunner()
    out = runner.invoke(
        app, ["kin", "td", "--profile", str(PROFILES / "planar-2.yaml"), "--pose=0.2,0.3", "--json"]
    )
    assert out.exit_code == 0, out.output
    td = json.loads(out.output)
    assert td["feasible"] and td["accepted"] and td["accepted_reason"] is None
    assert td["tensions"] == pytest.approx([7.7877, 8.9384], abs=1e-3)
    assert td["commanded_box_N"] == [[5.0, 5.0], [100.0, 100.0]]
    model = RobotModel.from_profile(load_profile(PROFILES / "planar-2.yaml"))
    checker = PoseChecker(model)
    for pose in ([0.2, 0.3], [-0.2, 0.4], [0.0, 0.5], [0.0, 0.0]):
        result = checker(np.array(pose), np.ones(2, bool))
        assert checker.why_not(result) is None, pose


def test_profile_check_prints_each_threshold_and_its_sources() -> None:
    """ipanema1's w1 at home by hand: stiffness 45e9·π·0.002²·1e-4 / 2.4671 m = 22.92 N,
    4σ = 2 N; slack below 30 − 2 N; the commanded floor keeps the band clear of it."""
    runner = CliRunner()
    out = runner.invoke(app, ["profile", "check", str(PROFILES / "ipanema1.yaml"), "--json"])
    assert out.exit_code == 0, out.output
    row = json.loads(out.output)["summary"]["thresholds"]["cables"]["w1"]
    assert row["length_error_m"] == 1e-4
    assert row["stiffness_N"] == pytest.approx(45e9 * np.pi * 0.002**2 * 1e-4 / 2.4671, abs=0.05)
    assert row["noise_N"] == 2.0 and row["slack_below_N"] == 28.0
    floor = row["commanded_box_N"][0]
    band_at_floor = math.expm1(0.02 * 1.57) * floor + row["noise_N"] + row["stiffness_N"]
    assert floor - row["slack_below_N"] >= band_at_floor - 0.02  # rounded to 0.01 N
    assert row["snag_excess_N"] > 50.0


@pytest.mark.parametrize(("profile", "moves"), [("room-4x4x3", 3), ("ipanema1", 2)])
def test_a_tour_through_overruns_raises_no_verdict(profile: str, moves: int) -> None:
    """5 % of the ticks cost 1–3 periods more (seeded, as on a loaded machine): the drives
    extrapolate through the missed deadlines, the late SYNCs carry commands run on to their
    time (the plan keeps its acceleration, so the distribution's inertial wrench and L0 go
    on without a step), and nothing trips — ipanema1 at its 1 kHz too, where a restarted
    acceleration put ±60–90 N on the torque view of a still cable."""
    robot = load_profile(PROFILES / f"{profile}.yaml")
    charge = SeededOverruns(1 / robot.can.cycle_rate_hz, 0.05, longest=3, seed=2)
    summary = run_tour(robot, moves=moves, seed=2, charge=charge).summary()
    assert summary["overrun_percent"] >= 3.0  # the overruns did happen
    assert summary["verdicts"] == []
    assert summary["moves_done"] == summary["moves_accepted"] >= 2


def test_a_tick_that_starts_late_still_hears_every_drive() -> None:
    """Every tick's work costs 0.37 periods besides the exchange (a machine a little too
    slow for 1 kHz): ticks start up to :data:`gateway.ticker.SYNC_SLACK` late, and one
    that would start later waits for the next deadline. The wait for the answers runs from
    the SYNC actually sent, not from the deadline, so no frame goes missing (the level
    winds' are the last on the wire: a window counted from the deadline lost them tick
    after tick until feedback_missing)."""
    robot = on_inproc_buses(load_profile(PROFILES / "ipanema1.yaml"))

    async def main() -> tuple[int, int, int, float]:
        rig = await Rig.start(robot, seed=1, start_up=False)
        charge = SeededOverruns(1 / robot.can.cycle_rate_hz, 0.0, base=0.37)
        try:
            cycle, task = await ready_cycle(rig, charge=charge)
            before = cycle.comms.missed_frames, cycle.overruns, cycle.ticker.count
            await asyncio.sleep(1.0)
            cycle.request_stop()
            await task
            verdicts = [e for e in cycle.events if e.verdict is not None]
            late_us = cycle.ticker.lateness_stats_us(since=before[2])["max_us"]
            return (
                cycle.comms.missed_frames - before[0],
                cycle.overruns - before[1],
                len(verdicts),
                late_us,
            )
        finally:
            rig.close()

    missed, overruns, verdicts, late_us = run_lockstep(main())
    assert overruns >= 100 and late_us > 20.0  # ticks did start late, and some waited
    assert missed == 0 and verdicts == 0


def test_a_machine_that_no_longer_holds_the_rate_refuses_moves_and_says_so() -> None:
    """40 % of the ticks cost 1–3 periods more (another process took the core) while the
    robot holds: more than 20 % of the last half second's ticks overrun, so a move is
    refused with the share, the rate and the limit — and nothing else is said (at rest
    the drives' run-on of the admittance step is taken as made, so the cables do not
    ring). Once the machine keeps up again the move is accepted and ends holding."""
    robot = on_inproc_buses(load_profile(PROFILES / "room-4x4x3.yaml"))
    period = 1 / robot.can.cycle_rate_hz

    class Load:
        def __init__(self) -> None:
            self.now: SeededOverruns | None = None

        def __call__(self, gateway_s: float) -> float:
            return 0.3 * period if self.now is None else self.now(gateway_s)

    async def main() -> tuple[list[Verdict], str, bool, Mode]:
        rig = await Rig.start(robot, seed=3, start_up=False)
        load = Load()
        try:
            cycle, task = await ready_cycle(rig, charge=load)
            target = cycle.pose_cmd.position.copy()
            target[0] += 0.3
            load.now = SeededOverruns(period, 0.4, longest=3, seed=5)
            await asyncio.sleep(1.0)
            refused = await cycle.command("move_to", {"pose": target.tolist()})
            load.now = None
            await asyncio.sleep(1.0)
            accepted = await cycle.command("move_to", {"pose": target.tolist()})
            await asyncio.sleep(3.0)
            cycle.request_stop()
            await task
            found = [e.verdict for e in cycle.events if e.verdict is not None]
            return found, refused.error, accepted.ok, cycle.mode
        finally:
            rig.close()

    found, refused, accepted, mode = run_lockstep(main())
    assert found == [], [v.message for v in found]
    assert refused.startswith("move_to: ") and "of the ticks of the last 0.5 s overran" in refused
    assert "control.overload_share 20 %" in refused and "does not hold 200 Hz" in refused
    assert accepted and mode is Mode.HOLDING


def test_a_real_snag_during_overruns_is_still_found() -> None:
    """A 300 N pull on the room platform in the middle of a move with 5 % overruns: the
    snag (or the over-tension it causes) is a fault within 0.1 s, the cycle stops, and the
    verdicts that follow are reported as its consequences."""
    robot = on_inproc_buses(load_profile(PROFILES / "room-4x4x3.yaml"))

    async def main() -> list[str]:
        rig = await Rig.start(robot, seed=3, start_up=False)
        charge = SeededOverruns(1 / robot.can.cycle_rate_hz, 0.05, longest=3, seed=3)
        try:
            cycle, task = await ready_cycle(rig, charge=charge)
            target = cycle.pose_cmd.position.copy()
            target[0] += 0.3
            assert (await cycle.command("move_to", {"pose": target.tolist()})).ok
            await asyncio.sleep(0.4)
            assert cycle.mode is Mode.MOVING
            injected = asyncio.get_running_loop().time()
            rig.emulator.inject(F.Snag(kind="snag", force_N=[0.0, 300.0, 0.0]))
            await asyncio.sleep(0.1)
            found = [
                e.verdict for e in cycle.events if e.verdict is not None and e.time_s >= injected
            ]
            assert cycle.mode is Mode.FAULT, [v.message for v in found]
            await asyncio.sleep(0.5)
            found = [
                e.verdict for e in cycle.events if e.verdict is not None and e.time_s >= injected
            ]
            cycle.request_stop()
            await task
            return found
        finally:
            rig.close()

    found = run_lockstep(main())
    first = found[0]
    assert first.rule in ("snag", "over_tension") and first.cause is None, found
    # what follows from it (the stop, the others slackening) is its consequence, named so
    cause = f"{first.rule} {first.cable}"
    for later in found[1:]:
        assert later.cause == cause or later.rule not in CONSEQUENCES, later


def test_run_refuses_a_rate_the_buses_cannot_carry_before_opening_anything() -> None:
    """cogiro's two 1 Mbit/s buses carry at most ~249 Hz (busload): --rate 500 is refused
    with the busload numbers, exit 2, embedded emulator or not."""
    runner = CliRunner()
    out = runner.invoke(
        app, ["run", "--profile", str(PROFILES / "cogiro.yaml"), "--rate", "500", "--no-record"]
    )
    assert out.exit_code == 2, out.output
    assert "--rate 500: bus can0 does not fit" in out.output and "max rate" in out.output


def test_the_rate_fit_measures_the_tick_and_says_why() -> None:
    """planar-2 at its 250 Hz: the rehearsal's p99 and the period are in the reason; the
    rate chosen is the profile's or one below it that leaves 40 % free."""
    robot = load_profile(PROFILES / "planar-2.yaml")
    choice = choose_rate(robot, None, embedded=True)
    assert choice.rate_hz <= 250.0
    assert "tick p99" in choice.why and "limit 60 %" in choice.why


@pytest.mark.realtime  # on a real clock: run alone, not beside other workers
def test_the_daemon_rate_fit_confirms_its_rate_on_a_real_clock() -> None:
    """`run`'s fit: a rate the lockstep tick passes is rehearsed in real time (enable,
    pretension, shuttling) and kept only if its real-time p99 leaves 40 % free; a rate
    asked for that does not fit is refused with the measured p99 and the period."""
    robot = load_profile(PROFILES / "planar-2.yaml")
    choice = choose_rate(robot, None, embedded=True, realtime=True)
    assert choice.rate_hz <= 250.0
    assert "real-time tick p99" in choice.why and "lockstep p99" in choice.why
    share = float(choice.why.split("period (")[1].split(" %")[0])
    assert share <= 60.0


@pytest.mark.realtime
def test_a_real_time_tour_schedules_its_cycle_as_run_does() -> None:
    """`bench tour --realtime` rehearses and tours with the cycle's thread on the CPUs and
    at the priority `run` gives it by default (without it, beside two busy processes,
    CoGiRo's and room's rehearsals overran 43–73 % of their ticks at every rate down to
    100 Hz, where the daemon held 200 Hz); `--cpus none --rt-priority off` tours
    unscheduled. Planar-2, 2 moves each: done, no verdict."""
    from tools.cli.options import cycle_scheduling

    tour = ["bench", "tour", "-p", str(PROFILES / "planar-2.yaml"), "--moves", "2"]
    for flags, expected in (
        ([], cycle_scheduling("auto", "auto")),
        (["--cpus", "none", "--rt-priority", "off"], (None, None)),
    ):
        out = CliRunner().invoke(app, [*tour, "--realtime", "--json", *flags])
        assert out.exit_code == 0, out.output
        summary = json.loads(out.output.strip().splitlines()[-1])
        cpus, priority = expected
        assert summary["scheduling"] == {"cpus": cpus, "rt_priority": priority}
        assert summary["moves_done"] == summary["moves_accepted"] > 0
        assert summary["verdicts"] == []


def test_a_tour_asked_for_more_than_the_accepted_workspace_holds_says_so_and_runs_nothing() -> None:
    """Room's accepted workspace at ±1 rad about home is empty (its cuboid layout balances
    little moment: ~2.7 % of its bounds box is accepted level, none at ±0.2 rad): `bench
    tour` exits 2 naming how many drawn poses were accepted — not a run with one "verdict"
    that no monitor gave."""
    out = CliRunner().invoke(
        app,
        [
            "bench",
            "tour",
            "-p",
            str(PROFILES / "room-4x4x3.yaml"),
            "--moves",
            "2",
            "--max-angle",
            "1.0",
            "--rate",
            "200",
            "--no-rate-check",
            "--json",
        ],
    )
    assert out.exit_code == 2, out.output
    assert "room-4x4x3: 0 of 2000 poses drawn in workspace.bounds_m and within ±1 rad" in (
        " ".join(out.output.split())
    )
    assert "fewer than the 2 moves asked for" in " ".join(out.output.split())


def test_a_rate_asked_for_that_the_tick_cannot_hold_is_refused_with_the_numbers() -> None:
    """On a machine 1000× slower (lockstep charges 1000× the tick), planar-2's 250 Hz, which
    its bus carries, is refused naming the measured p99, the period and the limit."""
    robot = load_profile(PROFILES / "planar-2.yaml")
    with pytest.raises(
        RateError,
        match=r"--rate 250: 250 Hz too fast \(lockstep tick p99 \d+ µs of the 4000 µs "
        r"period .*at most 60 %",
    ):
        choose_rate(robot, 250.0, embedded=True, slowdown=1000.0)


def test_no_rate_below_what_the_drives_interpolation_allows() -> None:
    """IPAnema by hand: k = 45 GPa·π·(2 mm)² / 2.4671 m = 229 kN/m at w1's home length (a
    4 mm rope), a = 1 m/s² + 0.239 m · 1 rad/s² (farthest anchor), margin 50 N: the drives'
    chord lags a·T²/8, so f ≥ √(k·a/(8·0.2·50)) = 60 Hz. Asked for 50 Hz: refused naming it; on a
    machine 1000× slower no rate down to 100 Hz fits, and none lower is tried."""
    robot = load_profile(PROFILES / "ipanema1.yaml")
    k = 45e9 * math.pi * 0.002**2 / 2.4671
    a = 1.0 + math.hypot(0.12, 0.18, 0.1) * 1.0
    assert interpolation_floor_hz(robot) == pytest.approx(math.sqrt(k * a / 80.0), rel=0.02)
    with pytest.raises(RateError, match=r"--rate 50: below 60 Hz the drives' linear"):
        choose_rate(robot, 50.0, embedded=True)
    with pytest.raises(RateError) as refused:
        choose_rate(robot, None, embedded=True, slowdown=1000.0)
    said = str(refused.value)
    assert "; 100 Hz too fast" in said and "; 50 Hz" not in said and "below 60 Hz" in said


def test_a_consequence_names_its_cause_and_a_second_real_fault_stays_a_fault() -> None:
    """Until the re-arm, what a stopped robot's monitors say of the rules a fault brings is
    its consequence; a break (confirmed by the torque view) is a fault of its own."""
    causes = Causes()
    snag = Verdict("snag", Severity.FAULT, "c2", "180 N above", 10.0)
    assert causes.label(snag).cause is None  # nothing open yet
    causes.open(snag)
    slack = causes.label(Verdict("slack", Severity.FAULT, "c5", "3 N", 10.2))
    assert slack.cause == "snag c2"
    broke = causes.label(Verdict("break", Severity.FAULT, "c7", "0 N, torque fell", 10.3))
    assert broke.cause is None  # the torque view confirmed it: a fault of its own
    late = causes.label(Verdict("slack", Severity.FAULT, "c5", "3 N", 71.5))
    assert late.cause == "snag c2"  # a minute later, still held after the snag
    causes.clear()
    assert causes.label(Verdict("slack", Severity.FAULT, "c5", "3 N", 10.2)).cause is None
