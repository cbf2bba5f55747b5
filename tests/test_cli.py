"""The `cdpr-gateway` command line: the JSON contract of DESIGN §2 and clear usage errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from gateway.model.kinematics import inverse_kinematics
from tests.conftest import PROFILES, model_of
from tests.test_statics_examples import hand_tensions
from tools.cli import app

IPANEMA = str(PROFILES / "ipanema1.yaml")
PLANAR = str(PROFILES / "planar-2.yaml")
runner = CliRunner()


def run_json(*args: str, code: int = 0) -> dict:
    result = runner.invoke(app, [*args, "--json"])
    assert result.exit_code == code, result.output
    return json.loads(result.stdout)


def test_ik_then_fk_round_trip() -> None:
    pose = "0.2,-0.1,1.1,0.03,-0.02,0.05"
    ik = run_json("kin", "ik", "--profile", IPANEMA, "--pose", pose)
    assert len(ik["lengths"]) == 8 and ik["cables"][0] == "w1"
    assert np.array(ik["structure_matrix"]).shape == (6, 8)
    lengths = ",".join(repr(v) for v in ik["lengths"])
    fk = run_json("kin", "fk", "--profile", IPANEMA, "--lengths", lengths)
    assert fk["converged"] is True and fk["iterations"] >= 1
    np.testing.assert_allclose(fk["pose"], [0.2, -0.1, 1.1, 0.03, -0.02, 0.05], atol=1e-9)
    assert max(abs(r) for r in fk["residuals_m"]) < 1e-9


def test_fk_that_does_not_converge_exits_1_with_the_reason() -> None:
    fk = run_json("kin", "fk", "--profile", IPANEMA, "--lengths", "2,2,2,2,2,2,2,3", code=1)
    assert fk["converged"] is False and fk["reason"]


def test_td_example_a_matches_the_hand_solution() -> None:
    td = run_json("kin", "td", "--profile", PLANAR, "--pose", "0.3,0")
    assert td["feasible"] is True
    np.testing.assert_allclose(td["tensions"], hand_tensions(0.3, 0.0), atol=1e-6)
    assert td["margin_N"] == pytest.approx(min(hand_tensions(0.3, 0.0)) - 5.0, abs=1e-6)


def test_td_without_gravity_and_with_a_wrench() -> None:
    # No gravity, push 9.81 N down: the same tensions as the 1 kg mass under gravity.
    td = run_json(
        "kin", "td", "--profile", PLANAR, "--pose", "0.3,0", "--no-gravity", "--wrench", "0,-9.81"
    )
    np.testing.assert_allclose(td["tensions"], hand_tensions(0.3, 0.0), atol=1e-6)
    assert td["wrench"] == [0.0, -9.81]


def test_td_infeasible_is_reported_not_clipped() -> None:
    td = run_json("kin", "td", "--profile", PLANAR, "--pose", "0.9,0")
    assert td["feasible"] is False
    assert td["tensions"] == [None, None] and td["margin_N"] is None


def test_td_methods_exclusion_and_targets() -> None:
    base = ["kin", "td", "--profile", IPANEMA, "--pose", "1.5,0.9,1.3,0,0,0"]
    cf = run_json(*base, "--method", "closed-form")
    mid = run_json(*base, "--target", "middle")
    alone = run_json(*base, "--target", "middle", "--method", "osqp")
    assert cf["method"] == "closed_form" and mid["method"] == "dual_newton"
    assert alone["method"] == "osqp"
    np.testing.assert_allclose(alone["tensions"], mid["tensions"], atol=1e-5)
    broken = run_json(*base, "--exclude", "w5")
    assert broken["feasible"] is True and broken["tensions"][4] == 0.0


@pytest.mark.parametrize(
    "args, message",
    [
        (
            ["kin", "ik", "--profile", IPANEMA, "--pose", "0,0,1"],
            "--pose: expected 6 numbers [x, y, z, a, b, c], got 3",
        ),
        (
            ["kin", "ik", "--profile", IPANEMA, "--pose", "0,zero,1,0,0,0"],
            "--pose: expected comma-separated numbers, got '0,zero,1,0,0,0'",
        ),
        (
            ["kin", "td", "--profile", PLANAR, "--wrench", "1,2,3"],
            "--wrench: expected 2 numbers [fx, fy], got 3",
        ),
        (["kin", "td", "--profile", IPANEMA, "--exclude", "w9"], "--exclude: no cable 'w9'"),
        (
            ["kin", "td", "--profile", IPANEMA, "--method", "simplex"],
            "--method: expected qp, osqp or closed-form, got 'simplex'",
        ),
        (
            ["kin", "fk", "--profile", IPANEMA, "--lengths", "1,2,3"],
            "--lengths: expected 8 numbers, got 3",
        ),
        (["kin", "wfw", "--profile", IPANEMA, "--grid", "q=0:1:3"], "--grid: unknown axis 'q'"),
        (["kin", "wfw", "--profile", IPANEMA, "--grid", "x=1:0:3"], "needs MIN < MAX"),
        (["kin", "wfw", "--profile", IPANEMA, "--png", "x.png"], "--png: needs --grid"),
        (["cmd", "move_to", "{}", "--hold", "2"], "--hold 2 applies to jog only, not move_to"),
    ],
)
def test_usage_errors_name_the_flag(args: list[str], message: str) -> None:
    result = runner.invoke(app, args)
    assert result.exit_code == 2
    assert message in result.stderr


def test_bad_profile_exits_1(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\n")
    result = runner.invoke(app, ["kin", "ik", "--profile", str(bad)])
    assert result.exit_code == 1
    assert "platform: required field missing" in result.stderr


def test_profile_check_json_and_exit_codes(tmp_path: Path) -> None:
    good = run_json("profile", "check", str(PROFILES / "skycam-4.yaml"))
    assert good["valid"] is True and good["summary"]["cables"] == 4
    assert {i["severity"] for i in good["issues"]} == {"warning"}
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nplatform: {motion_pattern: 2T, mass_kg: -1}\n")
    out = run_json("profile", "check", str(bad), code=1)
    assert out["valid"] is False
    assert {i["path"] for i in out["issues"]} >= {"platform.mass_kg", "tension_limits_N"}


def test_wfw_point_and_map_against_the_hand_solution(tmp_path: Path) -> None:
    point = run_json("kin", "wfw", "--profile", IPANEMA)
    assert point["feasible"] is True and point["wrench_vertices"] == 128
    png = tmp_path / "wfw.png"
    out = run_json(
        "kin", "wfw", "--profile", PLANAR, "--grid", "x=-0.9:0.9:19,y=-1:0.8:19", "--png", str(png)
    )
    # Example A oracle: a point is feasible iff both hand tensions lie in [5, 100] N
    expected = sum(
        all(5.0 <= t <= 100.0 for t in hand_tensions(x, y))
        for x in np.linspace(-0.9, 0.9, 19)
        for y in np.linspace(-1.0, 0.8, 19)
    )
    assert out["points"] == 361 and out["feasible_points"] == expected
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bench_model_prints_the_metric_shape() -> None:
    out = run_json("bench", "model", "--profile", IPANEMA, "--samples", "200")
    assert set(out) == {"ik", "fk", "td", "td_osqp", "td_closed_form"}
    for stats in out.values():
        assert set(stats) == {"median_us", "p99_us", "max_us"}
        assert 0 < stats["median_us"] <= stats["p99_us"] <= stats["max_us"]


def test_bench_peer_times_a_peer_that_computes_what_the_project_does() -> None:
    """The peer tick is a real one: its IK, LM FK and OSQP distribution give the project's
    lengths, pose and tensions (to OSQP's 1e-7), so the ratios compare equal work."""
    from tools.bench import model_path
    from tools.bench_peer import PeerTick

    model = model_of("ipanema1")
    poses = model_path(model, 20, 3)
    peer = PeerTick(model, poses[0], poses[-1])
    for pose in poses[1:]:
        lengths, unit, lever = peer.ik(pose)
        state = inverse_kinematics(model.geometry, pose)
        np.testing.assert_allclose(lengths, state.lengths_m, atol=1e-12)
        at = peer.structure_matrix(unit, lever)
        np.testing.assert_allclose(at, state.structure_matrix, atol=1e-12)
        np.testing.assert_allclose(peer.fk(lengths), pose, atol=1e-9)
        w = model.external_wrench(pose)
        exact = model.distributor.solve(state.structure_matrix, w).tensions_N
        np.testing.assert_allclose(peer.td(at, w), exact, atol=1e-4)
    out = run_json("bench", "peer", "--profile", IPANEMA, "--samples", "200")
    for stage in ("ik", "fk", "td", "trajectory", "tick"):
        assert 0 < out[stage]["median_us"] <= out[stage]["p99_us"]
    assert out["fk_error_m"] < 1e-9
    result = runner.invoke(app, ["bench", "peer", "--profile", PLANAR])
    assert result.exit_code == 2 and "6-DoF" in result.output


def test_commissioning_on_the_emulator_commissions_the_robot_make_run_embeds() -> None:
    """`run` embeds, `sim` serves and every `commission` verb (``--sim``) commissions the
    same hidden robot unless told ``--seed``: a record `commission calibrate` writes then
    fits the robot `make run` holds (on seed 1 against run's 0 it had corrected IPAnema's
    anchors by another robot's survey errors)."""
    import click
    import typer

    from tools.cli.options import SITE_SEED

    root = typer.main.get_command(app)
    context = click.Context(root)

    def seed_default(*path: str) -> object:
        command = root
        for name in path:
            command = command.get_command(context, name)
        return next(p.default for p in command.params if p.name == "seed")

    verbs = [("run",), ("sim",)] + [
        ("commission", verb) for verb in ("home", "calibrate", "loadcells", "retension")
    ]
    assert {verb: seed_default(*verb) for verb in verbs} == dict.fromkeys(verbs, SITE_SEED)
