"""The fault harness as a product: the shipped scenario library meets its own expectations
on ipanema1 and cogiro (the fast subset; `make soak` runs the slow ones), scenario files are
refused with the field, line and reason, and the campaign's statistics are those of a hand
calculation."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from gateway.profile.loader import load_profile
from simhw.campaign import run_campaign, wilson
from simhw.faults import CATCHES, FAULT, ScenarioError, catalogue
from simhw.harness import run_case
from simhw.scenario import library, load_scenario, parse_scenario
from tests.conftest import PROFILES
from tools.cli import app
from tools.rate_fit import with_rate

ROBOTS = {
    # ipanema1 at a quarter of its 1 kHz: the same physics, a quarter of the ticks
    "ipanema1": with_rate(load_profile(PROFILES / "ipanema1.yaml"), 250.0),
    "cogiro": load_profile(PROFILES / "cogiro.yaml"),
}
FAST = [p for p in library() if not load_scenario(p).scenario.slow]
SLOW = [p for p in library() if load_scenario(p).scenario.slow]


@pytest.mark.parametrize("profile", sorted(ROBOTS))
@pytest.mark.parametrize("path", FAST, ids=[p.stem for p in FAST])
def test_the_shipped_scenario_meets_its_expectations(path: Path, profile: str) -> None:
    robot = ROBOTS[profile]
    cases = load_scenario(path).cases(robot)
    assert cases, f"{path.name} does not apply to {profile}"
    failed = {}
    for case in cases:
        outcome = run_case(robot, case, seed=1)
        if not outcome.passed:
            failed[case.label] = outcome.failures
    assert not failed, json.dumps(failed, indent=1)


@pytest.mark.long
@pytest.mark.parametrize("profile", sorted(ROBOTS))
@pytest.mark.parametrize("path", SLOW, ids=[p.stem for p in SLOW])
def test_the_slow_scenarios_meet_their_expectations(path: Path, profile: str) -> None:
    test_the_shipped_scenario_meets_its_expectations(path, profile)


def test_every_fault_kind_is_in_the_library() -> None:
    """The library covers every kind the emulator injects (one file per failure mode)."""
    kinds = {f.kind for p in library() for f in load_scenario(p).scenario.faults}
    assert kinds == set(CATCHES), set(CATCHES) - kinds


def _bad(tmp_path: Path, text: str) -> str:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path).cases(ROBOTS["ipanema1"])
    return str(caught.value)


def test_an_unknown_kind_is_refused_with_its_line(tmp_path: Path) -> None:
    text = _bad(
        tmp_path,
        "name: x\nexpect:\n  reaction: none\nfaults:\n  - {kind: cable_melt, cable: w1}\n",
    )
    assert "faults[0] (line 5)" in text and "'cable_melt'" in text, text


def test_a_target_the_robot_lacks_is_refused(tmp_path: Path) -> None:
    text = _bad(
        tmp_path,
        "name: x\nfaults:\n  - {kind: cable_break, cable: '#9'}\n"
        "expect:\n  detect: [{rule: break, within_ms: 30}]\n  reaction: fault\n",
    )
    assert "faults[0].cable (line 3): no such place on ipanema1 [value: '#9']" in text, text
    text = _bad(
        tmp_path,
        "name: x\nfaults:\n  - {kind: frame_drop, bus: can7}\n"
        "expect:\n  detect: [{rule: feedback_missing, within_ms: 30}]\n  reaction: fault\n",
    )
    assert "bus 'can7' does not exist (have fd0, fd1, fd2, fd3)" in text, text


def test_a_fault_after_the_end_of_the_run_is_refused(tmp_path: Path) -> None:
    text = _bad(
        tmp_path,
        "name: x\nduration_s: 1.0\nfaults:\n  - {kind: cable_break, cable: w1, at_s: 1.5}\n"
        "expect:\n  detect: [{rule: break, within_ms: 30}]\n  reaction: fault\n",
    )
    assert "faults[0].at_s: 1.5 s is not before the run's end (duration_s 1.0 s)" in text, text


@pytest.mark.parametrize(
    ("expect", "says"),
    [
        ("  reaction: none\n  detect: [{rule: break, within_ms: 30}]", "contradicts detect"),
        ("  reaction: fault\n  detect: [{rule: brake, within_ms: 30}]", "not a verdict rule"),
        (
            "  reaction: fault\n  detect: [{rule: break, within_ms: 30}]\n  allow: [break]",
            "also under detect",
        ),
        ("  reaction: load_shed\n  detect: [{rule: slip, within_ms: 30}]", "needs a 'break'"),
        ("  reaction: fault\n  detect: [{rule: break, within_ms: 0}]", "greater than 0"),
    ],
)
def test_contradictory_expectations_are_refused(tmp_path: Path, expect: str, says: str) -> None:
    text = _bad(
        tmp_path, f"name: x\nfaults:\n  - {{kind: cable_break, cable: w1}}\nexpect:\n{expect}\n"
    )
    assert says in text and "(line " in text, text


def test_a_failed_expectation_exits_1_naming_it(tmp_path: Path) -> None:
    """A break on room-4x4x3 expected as a slip within 1 ms: exit 1, and the lines say which
    expectation failed."""
    path = tmp_path / "wrong.yaml"
    path.write_text(
        "name: wrong\nduration_s: 1.0\nfaults:\n  - {kind: cable_break, cable: c1, at_s: 0.2}\n"
        "expect:\n  detect: [{rule: slip, cable: c1, within_ms: 1}]\n  reaction: fault\n"
    )
    result = CliRunner().invoke(
        app, ["faults", "run", str(path), "--profile", str(PROFILES / "room-4x4x3.yaml")]
    )
    assert result.exit_code == 1, result.output
    assert "detect slip c1: not raised" in result.output
    assert re.search(r"unexpected verdict at [\d.]+ ms: break c1: load cell", result.output)


def test_faults_list_names_every_kind_with_its_rules() -> None:
    result = CliRunner().invoke(app, ["faults", "list", "--json"])
    assert result.exit_code == 0
    kinds = {k["kind"]: k for k in json.loads(result.stdout)}
    assert set(kinds) == set(CATCHES) == {k["kind"] for k in catalogue()}
    slip = {p["name"]: p for p in kinds["slip"]["parameters"]}["amount_m"]
    assert slip["unit"] == "m" and slip["min"] == 0 and slip["min_exclusive"]
    assert slip["max"] == 1.0 and slip["required"]
    assert kinds["snag"]["caught_by"] == ["snag", "wfw_exit"] and kinds["snag"]["target"] is None
    FAULT.validate_python({"kind": "slip", "cable": "w1", "amount_m": 0.01})


def test_a_fault_free_scenario_is_scored_from_its_start() -> None:
    """No fault: every verdict is a false alarm, the deviation counts from the start."""
    scenario = parse_scenario({"name": "quiet", "duration_s": 1.0, "expect": {"reaction": "none"}})
    (case,) = scenario.cases(ROBOTS["cogiro"])
    outcome = run_case(ROBOTS["cogiro"], case)
    assert outcome.passed and outcome.verdicts == [] and outcome.peak_tension_N > 0


def test_wilson_intervals_are_those_of_the_formula() -> None:
    """0 of 10: upper bound z²/(n + z²) = 3.8416/13.8416 = 0.27754; 5 of 10:
    0.5 ± 1.96·√(0.025 + 0.009604)/1.38416 = 0.5 ± 0.26341."""
    assert wilson(0, 10) == pytest.approx((0.0, 0.277540), abs=1e-6)
    low, high = wilson(5, 10)
    assert low == pytest.approx(0.236590, abs=1e-6) and high == pytest.approx(0.763410, abs=1e-6)


def test_a_small_campaign_has_no_false_alarm_and_finds_its_faults() -> None:
    """12 runs on room-4x4x3 (seed 5): the fault-free ones are silent, the faulty ones found."""
    robot = load_profile(PROFILES / "room-4x4x3.yaml")
    summary = run_campaign(robot, runs=12, seed=5).summary()
    assert summary["false_alarm_rate"]["k"] == 0, summary["false_alarms"]
    assert summary["fault_free_runs"] >= 1 and summary["fault_runs"] >= 1
    assert summary["detection_rate"]["k"] == summary["fault_runs"], summary["missed"]


def test_a_start_pose_must_fit_the_robot(tmp_path: Path) -> None:
    text = _bad(
        tmp_path,
        "name: x\nstart: {state: holding, pose: [0.1, 0.2, 1.0]}\nexpect:\n  reaction: none\n",
    )
    assert "start.pose (line 2): expected 6 numbers (ipanema1)" in text, text
    text = _bad(
        tmp_path,
        "name: x\nstart: {state: holding, pose: [0, 0, 1, 0, 0, 0], toward: [0, 0, 0]}\n"
        "expect:\n  reaction: none\n",
    )
    assert "needs the move's target: toward or pose" in text, text


def test_the_readme_example_is_a_valid_scenario() -> None:
    """The one full example of the format (README "Fault scenarios") parses and resolves."""
    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    block = readme.split("## Fault scenarios", 1)[1].split("```yaml\n", 1)[1].split("```", 1)[0]
    scenario = parse_scenario(yaml.safe_load(block), "README", block)
    (case,) = scenario.cases(ROBOTS["cogiro"])
    assert [d.key for d in case.detect] == ["break c1", "slip c2", "snag|slack"]
    assert case.expect.max_deviation_m == 0.3
