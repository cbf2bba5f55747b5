"""What places a held platform, its lengths or its tensions, and the admittance that follows
from it (gateway.model.holding, gateway.distribution.admit)."""

from __future__ import annotations

import asyncio
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from gateway.clock import run_lockstep
from gateway.distribution import admit
from gateway.model.holding import admittance_scope, home_spread
from gateway.model.kinematics import Geometry, inverse_kinematics
from gateway.model.restpose import equilibrium_jacobian, equilibrium_residual
from gateway.profile.loader import load_profile
from gateway.state import Mode
from simhw.lockstep import Rig, on_inproc_buses, ready_cycle
from tests.conftest import PROFILES, model_of
from tools.cli import app


@pytest.mark.parametrize(
    ("name", "scope"), [("ipanema1", "full"), ("room-4x4x3", "full"), ("cogiro", "internal")]
)
def test_the_anchor_survey_decides_what_the_tension_loop_corrects(name: str, scope: str) -> None:
    """IPAnema's lengths leave its roll to tens of mrad and its tensions fix it to ~1 mrad;
    CoGiRo's small platform balances the same tensions ±13 mrad away, where its lengths
    hold ±7 mrad: its admittance corrects the internal force only."""
    model = model_of(name)
    spread = home_spread(model)
    assert admittance_scope(model) == scope
    ratio = spread.by_tensions_m / spread.by_lengths_m
    assert ratio < 0.3 if scope == "full" else ratio > 1.5


def test_the_tension_held_spread_matches_equilibria_solved_on_drawn_anchors() -> None:
    """Oracle: 200 seeded robots within CoGiRo's survey (uniform ± a per coordinate); on
    each the pose where the home distribution balances, by Newton on Aᵀ(q)·t + w = 0. Their
    spread per coordinate matches the linear prediction within 20 %."""
    model = model_of("cogiro")
    c = model.profile.commissioning
    pose = model.home_pose
    at = inverse_kinematics(model.geometry, pose).structure_matrix
    t_ref = model.t_min_N + 0.1 * (model.t_max_N - model.t_min_N)
    t = model.distributor.solve(at, model.external_wrench(pose), t_ref_N=t_ref).tensions_N
    rng = np.random.default_rng(3)
    g = model.geometry
    moves = []
    for _ in range(200):
        true = Geometry(
            g.pattern,
            g.base_anchors_m + rng.uniform(-1, 1, g.base_anchors_m.shape) * c.anchor_survey_m,
            g.platform_anchors_m
            + rng.uniform(-1, 1, g.platform_anchors_m.shape) * c.platform_anchor_survey_m,
        )
        q = pose.copy()
        for _ in range(6):
            r = equilibrium_residual(model, q, t, 0.0, true)[0]
            q = q - np.linalg.solve(equilibrium_jacobian(model, q, t, 0.0), r)
        moves.append(q - pose)
    measured = np.std(moves, axis=0)
    np.testing.assert_allclose(measured, home_spread(model).by_tensions, rtol=0.2)


def test_an_internal_admittance_moves_the_platform_nowhere() -> None:
    """For seeded tension errors on CoGiRo at home: the internal admittance's tension
    change k·ΔL0 is balanced (Aᵀ·k·ΔL0 = 0) and is the full step's with its wrench part
    removed (the orthogonal projection onto null Aᵀ); a dropped cable keeps what it had.
    An admittance carried over from another pose is made internal here in one tick, with
    no error at all; the full admittance leaves it as it was."""
    model = model_of("cogiro")
    state = inverse_kinematics(model.geometry, model.home_pose)
    at, k = state.structure_matrix, model.axial_stiffness_N / state.lengths_m
    rng = np.random.default_rng(5)
    gain, n = 1e-6, model.n_cables
    for _ in range(20):
        error = rng.normal(0.0, 20.0, n)
        closed = np.ones(n, bool)
        closed[rng.integers(n)] = rng.random() < 0.5
        full, internal = np.zeros(n), np.zeros(n)
        for out, flag in ((full, False), (internal, True)):
            admit(out, error, np.zeros(n), closed, gain, 1.0, at, k, flag)
        np.testing.assert_allclose(full, np.where(closed, gain * error, 0.0))
        assert np.all(internal[~closed] == 0.0)
        a = at[:, closed]
        y = (k * full)[closed]
        projected = y - a.T @ np.linalg.lstsq(a.T, y, rcond=None)[0]
        np.testing.assert_allclose((k * internal)[closed], projected, atol=1e-12)
        assert np.max(np.abs(a @ (k * internal)[closed])) < 1e-9 * np.max(np.abs(y))
        carried = rng.normal(0.0, 1e-3, n)
        kept, made_internal = carried.copy(), carried.copy()
        admit(kept, np.zeros(n), np.zeros(n), closed, gain, 1.0, at, k, False)
        admit(made_internal, np.zeros(n), np.zeros(n), closed, gain, 1.0, at, k, True)
        np.testing.assert_array_equal(kept, carried)
        np.testing.assert_array_equal(made_internal[~closed], carried[~closed])
        balance = a @ (k * made_internal)[closed]
        assert np.max(np.abs(balance)) < 1e-9 * np.max(np.abs(k * carried))


def _held_orientation_errors(scope: str, target: list[float]) -> tuple[float, float]:
    """The largest orientation error (rad) 5 s and 60 s into holding at ``target``."""
    robot = load_profile(PROFILES / "cogiro.yaml")
    feedback = robot.control.tension_feedback.model_copy(update={"scope": scope})
    control = robot.control.model_copy(update={"tension_feedback": feedback})
    robot = on_inproc_buses(robot.model_copy(update={"control": control}))

    async def main() -> tuple[float, float]:
        rig = await Rig.start(robot, seed=1, start_up=False)
        try:
            cycle, task = await ready_cycle(rig)
            reply = await cycle.command("move_to", {"pose": target})
            assert reply.ok, reply.error
            while cycle.mode is Mode.MOVING:
                await asyncio.sleep(0.05)
            errors = []
            for wait_s in (5.0, 55.0):
                await asyncio.sleep(wait_s)
                assert cycle.mode is Mode.HOLDING
                errors.append(float(np.max(np.abs(rig.emulator.plant.pose - target)[3:])))
            cycle.request_stop()
            await task
            return errors[0], errors[1]
        finally:
            rig.close()

    return run_lockstep(main())


def test_cogiro_holds_its_orientation_on_its_lengths() -> None:
    """A target low in CoGiRo's workspace (seed 1 of the tour, 14.7 mrad off after 19 moves
    when every tension was driven to its distribution). Driving them all, the weak moment
    balance turns the platform on for a minute (τ ≈ 20 s: 2.4 → 6.7 mrad measured); with
    the internal loop it holds where its lengths put it (3.5 mrad, the anchor survey's)."""
    target = [1.9789, -2.5993, 2.004, -0.0079, 0.0165, -0.0044]
    soon, later = _held_orientation_errors("auto", target)
    assert later < 4e-3 and abs(later - soon) < 1e-4
    soon, later = _held_orientation_errors("full", target)
    assert later > soon + 3e-3


def test_profile_check_says_what_the_admittance_corrects_and_why() -> None:
    runner = CliRunner()
    out = runner.invoke(app, ["profile", "check", str(PROFILES / "cogiro.yaml"), "--json"])
    assert out.exit_code == 0, out.output
    said = json.loads(out.output)["summary"]["holding"]
    assert said["admittance_scope"] == "internal" and said["configured"] == "auto"
    assert said["held_by_lengths_mm"] < said["held_by_tensions_mm"]
    text = runner.invoke(app, ["profile", "check", str(PROFILES / "cogiro.yaml")]).output
    assert "admittance corrects the internal force (auto)" in text
