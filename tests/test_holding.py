"""What places a held platform, its lengths or its tensions, and the admittance that follows
from it (gateway.model.holding, gateway.distribution.admit)."""

from __future__ import annotations

import asyncio
import json

import numpy as np
import pytest
from scipy.linalg import eigh
from typer.testing import CliRunner

from gateway.clock import run_lockstep
from gateway.distribution import admit
from gateway.model.holding import (
    admittance_scope,
    held_coordinates,
    held_rows,
    home_spread,
    length_held_directions,
)
from gateway.model.kinematics import Geometry, inverse_kinematics
from gateway.model.restpose import equilibrium_jacobian, equilibrium_residual
from gateway.profile.loader import load_profile
from gateway.robot import RobotModel
from gateway.state import Mode
from simhw.lockstep import Rig, on_inproc_buses, ready_cycle
from tests.conftest import PROFILES, held_mode_oracle_hz, model_of
from tools.cli import app
from tools.profile_cmd import holding


@pytest.mark.parametrize(
    ("name", "scope", "held"),
    [("ipanema1", "position", 3), ("room-4x4x3", "position", 3), ("cogiro", "internal", 6)],
)
def test_the_anchor_survey_and_the_sensors_decide_what_the_tension_loop_corrects(
    name: str, scope: str, held: int
) -> None:
    """Per pose direction: IPAnema's lengths hold its translations (a load cell's 0.5 N is
    millimetres of its weak force balance), its tensions its three rotations (its roll is
    tens of mrad by its lengths, ~1 mrad by its tensions): the admittance may exert moments
    but no net force; room the same; CoGiRo's small platform balances ±13 mrad away, its
    lengths hold all 6 directions. A direction is the tensions' where their σ along it is
    at least twice as tight (λ ≥ 4 of Σ_L·v = λ·Σ_T·v)."""
    model = model_of(name)
    spread = home_spread(model)
    coordinates = held_coordinates(model, spread)
    assert admittance_scope(model, coordinates) == scope
    directions = length_held_directions(spread)
    assert directions.shape[1] == len(coordinates) == held
    if scope == "position":
        assert holding(model)["length_held"] == ["x", "y", "z"]
    _, vectors = eigh(spread.lengths_covariance, spread.tensions_covariance)
    for v in vectors.T:
        along_l = v @ spread.lengths_covariance @ v
        along_t = v @ spread.tensions_covariance @ v
        held_here = np.any(np.abs(directions.T @ spread.tensions_covariance @ v) > 0.5)
        assert (along_l < 4.0 * along_t) == held_here


def test_a_calibrated_geometry_leaves_more_to_the_lengths() -> None:
    """IPAnema's anchors known to ±0.2 mm (a `calibrate` record's √3·σ): its lengths hold
    its translations and its yaw, its tensions its roll and pitch only (λ 20 and 144: its
    lengths leave them loose even then); `profile check` names them. At ±0.42 mm the yaw is
    still its tensions' (λ 8), at ±0.05 mm the pitch goes to its lengths too."""
    robot = load_profile(PROFILES / "ipanema1.yaml")
    c = robot.commissioning.model_copy(
        update={"anchor_survey_m": 2e-4, "platform_anchor_survey_m": 2e-4}
    )
    model = RobotModel.from_profile(robot.model_copy(update={"commissioning": c}))
    assert held_coordinates(model) == (0, 1, 2, 5)
    said = holding(model)
    assert said["admittance_scope"] == "split" and said["length_held"] == ["x", "y", "z", "c"]


def test_a_position_admittance_turns_the_platform_and_leaves_its_position_to_its_lengths() -> None:
    """Oracle: IPAnema's platform in equilibrium on its stiff cables (Newton on the full
    Aᵀ(q)·EA(l(q)/L0 − 1) + w = 0) before and after seeded admittance steps at home. The
    "position" steps exert no net force (Aᵀ·K·ΔL0 is a pure moment); the platform turns as
    under the full loop's steps (within 30 %) and moves < 0.5 % of what those move it (a
    pure moment moves it only by the stiffness's cross-coupling)."""
    model = model_of("ipanema1")
    pose = model.home_pose
    state = inverse_kinematics(model.geometry, pose)
    at, lengths = state.structure_matrix, state.lengths_m
    ea = model.axial_stiffness_N
    k = ea / lengths
    t_d = model.distributor.solve(
        at, model.external_wrench(pose), t_ref_N=model.reference_tensions_N
    ).tensions_N
    unstretched = lengths / (1.0 + t_d / ea)

    def residual(q: np.ndarray, l0: np.ndarray) -> np.ndarray:
        s = inverse_kinematics(model.geometry, q)
        return s.structure_matrix @ (ea * (s.lengths_m / l0 - 1.0)) + model.external_wrench(q)

    def equilibrium(l0: np.ndarray) -> np.ndarray:
        q = pose.copy()
        for _ in range(8):
            steps = np.eye(q.size) * 1e-7
            jac = np.column_stack(
                [(residual(q + e, l0) - residual(q - e, l0)) / 2e-7 for e in steps]
            )
            q = q - np.linalg.solve(jac, residual(q, l0))
        return q

    rest = equilibrium(unstretched)
    rng = np.random.default_rng(11)
    n, closed = model.n_cables, np.ones(model.n_cables, bool)
    for _ in range(3):
        error = rng.normal(0.0, 5.0, n)
        position, full = np.zeros(n), np.zeros(n)
        for out, held in ((position, (0, 1, 2)), (full, ())):
            admit(out, error, np.zeros(n), closed, 2e-7, 1.0, at, k, held_rows(6, held), 1.0)
        wrench = at @ (k * position)
        assert np.max(np.abs(wrench[:3])) < 1e-9 * np.max(np.abs(wrench[3:]))
        moved, moved_full = (
            equilibrium(unstretched + position) - rest,
            equilibrium(unstretched + full) - rest,
        )
        assert np.linalg.norm(moved[:3]) < 5e-3 * np.linalg.norm(moved_full[:3])
        np.testing.assert_allclose(
            moved[3:], moved_full[3:], rtol=0.3, atol=0.1 * np.abs(moved_full[3:]).max()
        )


def test_the_tension_held_spread_matches_equilibria_solved_on_drawn_anchors() -> None:
    """Oracle: 200 seeded robots within IPAnema's survey (uniform ± a per coordinate); on
    each the pose where the home distribution balances, by Newton on Aᵀ(q)·t + w = 0. Their
    spread per coordinate matches the linear prediction within 20 %. (CoGiRo's tensions
    hold its pose to only ~55 mm, where the linear prediction is no longer one.)"""
    model = model_of("ipanema1")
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
    no error at all (β = 1), or loses (1 − β) of its wrench per tick at a pace β < 1; the
    full admittance leaves it as it was."""
    model = model_of("cogiro")
    state = inverse_kinematics(model.geometry, model.home_pose)
    at, k = state.structure_matrix, model.axial_stiffness_N / state.lengths_m
    rng = np.random.default_rng(5)
    gain, n = 1e-6, model.n_cables
    NONE, ALL = np.zeros((0, 6)), np.eye(6)  # held_rows of the full and the internal loop
    for _ in range(20):
        error = rng.normal(0.0, 20.0, n)
        closed = np.ones(n, bool)
        closed[rng.integers(n)] = rng.random() < 0.5
        full, internal = np.zeros(n), np.zeros(n)
        for out, rows in ((full, NONE), (internal, ALL)):
            admit(out, error, np.zeros(n), closed, gain, 1.0, at, k, rows, 1.0)
        np.testing.assert_allclose(full, np.where(closed, gain * error, 0.0))
        assert np.all(internal[~closed] == 0.0)
        a = at[:, closed]
        y = (k * full)[closed]
        projected = y - a.T @ np.linalg.lstsq(a.T, y, rcond=None)[0]
        np.testing.assert_allclose((k * internal)[closed], projected, atol=1e-12)
        assert np.max(np.abs(a @ (k * internal)[closed])) < 1e-9 * np.max(np.abs(y))
        carried = rng.normal(0.0, 1e-3, n)
        kept, made_internal = carried.copy(), carried.copy()
        admit(kept, np.zeros(n), np.zeros(n), closed, gain, 1.0, at, k, NONE, 1.0)
        admit(made_internal, np.zeros(n), np.zeros(n), closed, gain, 1.0, at, k, ALL, 1.0)
        np.testing.assert_array_equal(kept, carried)
        np.testing.assert_array_equal(made_internal[~closed], carried[~closed])
        balance = a @ (k * made_internal)[closed]
        assert np.max(np.abs(balance)) < 1e-9 * np.max(np.abs(k * carried))
        # at the loop's own pace β, the carried wrench goes by (1 − β) per tick
        relaxed = carried.copy()
        admit(relaxed, np.zeros(n), np.zeros(n), closed, gain, 1.0, at, k, ALL, 0.25)
        np.testing.assert_allclose(
            a @ (k * relaxed)[closed], 0.75 * a @ (k * carried)[closed], rtol=1e-9, atol=1e-9
        )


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
    """A target high in CoGiRo's workspace (one of the tour's). Driving every tension to
    its distribution, the weak moment balance turns the platform on for a minute (3.8 →
    9.7 mrad from 5 s to 60 s; on the cable assignment before, a target low in the
    workspace went 2.4 → 6.7 mrad); with the internal loop it holds where its lengths put
    it (3.9 mrad, the anchor survey's)."""
    target = [-3.0868, -2.9291, 3.5367, 0.0361, 0.0377, -0.0028]
    soon, later = _held_orientation_errors("auto", target)
    assert later < 4.5e-3 and abs(later - soon) < 1e-4
    soon, later = _held_orientation_errors("full", target)
    assert later > soon + 3e-3


def test_profile_check_says_what_the_admittance_corrects_and_why() -> None:
    runner = CliRunner()
    out = runner.invoke(app, ["profile", "check", str(PROFILES / "cogiro.yaml"), "--json"])
    assert out.exit_code == 0, out.output
    said = json.loads(out.output)["summary"]["holding"]
    assert said["admittance_scope"] == "internal" and said["configured"] == "auto"
    assert said["held_by_lengths_mm"] < said["held_by_tensions_mm"]
    assert said["home_held_mode_hz"] == 7.84  # the gain's cap there: above the gain
    assert said["home_gain_cap_m_per_N_s"] > said["gain_m_per_N_s"] == 1e-4
    text = runner.invoke(app, ["profile", "check", str(PROFILES / "ipanema1.yaml")]).output
    assert (
        "admittance corrects the internal force and the moments (its lengths hold the "
        "position, its tensions the orientation) (auto)"
    ) in text
    text = runner.invoke(app, ["profile", "check", str(PROFILES / "skycam-4.yaml")]).output
    assert "admittance corrects nothing (tension_feedback.gain_m_per_N_s 0)" in text


def test_the_tension_loop_stays_slower_than_the_mode_its_lengths_hold_the_platform_in() -> None:
    """The admittance integrates the tension error into the lengths at a rate γ·k (rad/s)
    on a cable of stiffness k = EA/l. CoGiRo's γ = 1e-4 m/(N·s) is a 3.67 Hz loop on its
    stiffest cable at home, below its 7.84 Hz slowest held mode: the gain stays. At the
    pose its lengths hold at 0.85 Hz the gain comes down to γ = 2π·f/max(k) (hand
    calculation on the finite-difference oracle of the mode), sampled on a tick that is not
    the WFW margin's, and back up at home."""
    from gateway.distribution import GAIN_PERIOD_S, WFW_MARGIN_PERIOD_S, Distribution
    from gateway.pathcheck import PoseChecker
    from gateway.poseframe import PoseFrame

    model = model_of("cogiro")
    control = model.profile.control
    period = 0.005
    tension = Distribution(model, control, PoseChecker(model), PoseFrame(model), period)
    every, rest = np.ones(model.n_cables, bool), np.zeros(6)
    swaying = np.array([4.5745, -1.4403, 3.7312, -0.1211, 0.1301, 0.1381])
    profile_gain = control.tension_feedback.gain_m_per_N_s
    assert profile_gain == 1e-4

    def gain_after(pose: np.ndarray, start_s: float) -> float:
        for k in range(3):  # the margin's tick, then the gain's
            tension.update(start_s + k * period, pose, rest, every, True)
        return tension.gain_m_per_N_s

    assert gain_after(model.home_pose, 0.0) == profile_gain
    k_home = model.axial_stiffness_N / inverse_kinematics(model.geometry, model.home_pose).lengths_m
    assert profile_gain * k_home.max() / (2 * np.pi) == pytest.approx(3.67, abs=0.01)
    later = 2 * max(GAIN_PERIOD_S, WFW_MARGIN_PERIOD_S)
    k = model.axial_stiffness_N / inverse_kinematics(model.geometry, swaying).lengths_m
    expected = 2 * np.pi * held_mode_oracle_hz(model, swaying) / k.max()
    assert gain_after(swaying, later) == pytest.approx(expected, rel=1e-4)
    assert expected < profile_gain / 5
    assert gain_after(model.home_pose, 2 * later) == profile_gain
