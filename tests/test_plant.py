"""The emulator's physics: statics against the model on the true geometry, energy without
damping, the k·Δl tension step, breaks, slip, level-wind stall and the capstan."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from gateway.model.kinematics import cable_state, inverse_kinematics
from gateway.model.pose import pose_frame
from gateway.robot import RobotModel
from simhw.physics import kernel as kn
from simhw.physics.plant import Plant, PlantParams
from simhw.physics.truth import Truth
from tests.conftest import model_of


def hold_targets(plant: Plant, unstretched: np.ndarray) -> np.ndarray:
    """Motor angles that give these unstretched lengths (drum on the pay-out side of the
    backlash, as under tension)."""
    rho = plant.length_per_rad()
    drum = plant.state.drum_rad + (unstretched - plant.state.unstretched_m) / rho
    return plant.gear * (drum - plant.params.backlash_rad / 2)


def test_statics_on_the_true_geometry() -> None:
    model = model_of("ipanema1")
    truth = Truth.draw(model, seed=11)
    plant = Plant(model, truth)
    target = model.home_pose + np.array([0.1, -0.05, 0.1, 0.01, 0.0, 0.0])
    frame = pose_frame(model.pattern, target)
    state = cable_state(truth.geometry, frame.position, frame.rotation)
    w = model.external_wrench(target)
    t_ref = model.t_min_N + 0.2 * (model.t_max_N - model.t_min_N)
    desired = model.distributor.solve(state.structure_matrix, w, t_ref_N=t_ref)
    assert desired.feasible
    ea = plant.modulus_ref * plant.area
    l0 = state.lengths_m / (1.0 + desired.tensions_N / ea)
    start = plant.state.motor_rad.copy()
    goal = hold_targets(plant, l0)
    ff = -desired.tensions_N * plant.length_per_rad() / plant.gear
    period = 0.002
    residuals, nominal_residuals = [], []
    for k in range(1, 2501):  # 1 s ramp, 3.8 s to settle, the last 0.2 s averaged
        a = min(1.0, k / 500)
        plant.command(start + a * (goal - start), a * ff, np.ones(8, bool), period)
        plant.step(period)
        if k > 2400:  # the residual wrench, without the sub-N ringing of the stiff modes
            true_at = cable_state(truth.geometry, plant.state.position, plant.state.rotation)
            gravity = model.external_wrench(plant.pose)
            residuals.append(true_at.structure_matrix @ plant.tension_N + gravity)
            nominal = inverse_kinematics(model.geometry, plant.pose).structure_matrix
            nominal_residuals.append(nominal @ plant.tension_N + gravity)
    np.testing.assert_allclose(plant.pose, target, atol=2e-4)
    np.testing.assert_allclose(plant.tension_N, desired.tensions_N, rtol=0.02, atol=2.0)
    residual = np.mean(residuals, axis=0)
    assert np.max(np.abs(residual)) < 2e-3 * np.max(np.abs(w))
    # the profile's (untrue) geometry does not balance the same tensions as well
    nominal_residual = np.mean(nominal_residuals, axis=0)
    assert np.max(np.abs(nominal_residual)) > 3 * np.max(np.abs(residual))


def energy(plant: Plant) -> float:
    s, model = plant.state, plant.model
    M = plant._platform_mass()
    kinetic = 0.5 * s.twist @ M @ s.twist
    cs = cable_state(plant.truth.geometry, s.position, s.rotation)
    stretch = cs.lengths_m - s.unstretched_m
    elastic = 0.5 * np.sum(np.where(stretch > 0, plant.stiffness() * stretch**2, 0.0))
    com = s.position + s.rotation @ model.com_m
    potential = -model.mass_kg * model.gravity_m_s2 @ com
    return float(kinetic + elastic + potential)


@pytest.mark.parametrize("name", ["ipanema1", "planar-2", "skycam-4"])
def test_energy_is_conserved_without_damping(name: str) -> None:
    params = PlantParams(
        cable_damping_ratio=0.0,
        platform_damping_N_s_m=0.0,
        platform_angular_damping_N_m_s=0.0,
        motor_friction_Nm=0.0,
    )
    plant = Plant(model_of(name), params=params)  # drives disabled: brakes hold the drums
    kick = np.zeros(plant.pattern.dof)
    kick[0] = 0.05
    if plant.pattern.dof == 6:
        kick[5] = 0.05
    plant.state.twist = kick
    e0 = energy(plant)
    energies = []
    for _ in range(300):
        plant.step(0.001)
        energies.append(energy(plant))
    swing = 0.5 * kick @ plant._platform_mass() @ kick
    assert max(abs(e - e0) for e in energies) < 0.01 * swing


def test_a_step_in_unstretched_length_changes_tension_by_k_dl() -> None:
    plant = Plant(model_of("ipanema1"))
    plant.step(1e-6)
    before = plant.tension_N.copy()
    k = plant.stiffness()[0]
    plant.faults.pending_slip_rad = np.zeros(8)
    plant.faults.pending_slip_rad[0] = 0.001 / plant.length_per_rad()[0]  # 1 mm paid out
    plant.step(1e-6)
    plant.step(1e-6)
    assert before[0] - plant.tension_N[0] == pytest.approx(k * 0.001, rel=0.01)
    # the slip turned the drum against the motor by the slipped amount
    assert plant.slip_total_rad[0] * plant.length_per_rad()[0] == pytest.approx(0.001)
    assert np.allclose(plant.state.motor_rad, 0.0)


def test_a_broken_cable_carries_nothing_and_the_platform_moves() -> None:
    plant = Plant(model_of("ipanema1"))
    plant.command(np.zeros(8), np.zeros(8), np.ones(8, bool), 0.002)
    for _ in range(100):
        plant.step(0.002)
    home = plant.pose.copy()
    plant.faults.broken[0] = True
    plant.step(0.002)
    assert plant.tension_N[0] == 0.0
    for _ in range(100):
        plant.step(0.002)
    assert np.linalg.norm(plant.pose[:3] - home[:3]) > 1e-3


def test_a_stalled_level_wind_makes_the_cable_ride_over_itself() -> None:
    plant = Plant(model_of("ipanema1"))
    rho0 = plant.length_per_rad()[0]
    plant.faults.level_wind_stalled[0] = True
    turn = 2 * math.pi * plant.gear[0]
    for k in range(1, 201):  # one drum turn paid out in 0.4 s
        plant.command(np.array([turn * k / 200] + [0.0] * 7), np.zeros(8), np.ones(8, bool), 0.002)
        plant.step(0.002)
    assert plant.faults.riding[0] and not plant.faults.riding[1]
    growth = plant.diameter[0] * math.sqrt(3) / 2
    assert plant.length_per_rad()[0] == pytest.approx(
        math.hypot(
            plant.drum_radius[0] + plant.diameter[0] / 2 + growth, plant.pitch[0] / (2 * math.pi)
        )
    )
    assert plant.length_per_rad()[0] > rho0


def test_capstan_friction_depends_on_the_direction() -> None:
    """The winch side holds T·e^{−sign(v)·μθ} once the cable slides (1 rad/s at the motor:
    ~5 mm/s of cable), T at rest; the motor torque of the friction always resists."""
    plant = Plant(model_of("ipanema1"))
    mu_theta = plant.mu_theta[0]
    assert mu_theta == pytest.approx(1.57 * 0.02)
    rho = plant.length_per_rad()
    for rate, ratio in ((1.0, math.exp(-mu_theta)), (-1.0, math.exp(mu_theta)), (0.0, 1.0)):
        winch, _, slope = kn._friction(0, rate, rho, plant.axes, plant._const, plant._scalars)
        assert winch / plant.tension_N[0] == pytest.approx(ratio, rel=1e-3)
        assert slope < 0.0


def test_a_csp_target_is_interpolated_then_extrapolated_for_a_late_sync() -> None:
    """The drive moves its target 0 → 0.01 rad over the 10 ms interpolation period, on at
    the same rate for 50 ms more (the default can.extrapolation_s: ten periods at this
    10 ms) while no new SYNC comes, then holds where that got it: the segment is a
    function of time, whatever the physics step."""
    plant = Plant(model_of("ipanema1"))
    assert plant.model.profile.can.extrapolation_s == 0.05
    only_0, zeros = np.arange(8) == 0, np.zeros(8)
    plant.command(zeros, zeros, only_0, 0.01, new=only_0)  # enabled, at rest at 0
    plant.command(zeros + 0.01, zeros, only_0, 0.01, new=only_0)
    seen = {}
    for k in range(1, 121):
        plant.step(0.001)
        seen[k] = (plant.target_motor_rad[0], plant.target_rate[0])
    assert seen[5] == pytest.approx((0.005, 1.0))
    assert seen[10] == pytest.approx((0.01, 1.0))
    assert seen[15] == pytest.approx((0.015, 1.0))  # the next SYNC is late: extrapolated
    assert seen[55] == pytest.approx((0.055, 1.0))
    assert seen[65] == pytest.approx((0.06, 0.0)) and seen[120] == seen[65]  # held


@pytest.mark.parametrize("run_on_s", [0.0, 0.02, 0.025])
def test_a_drive_extrapolates_as_long_as_the_profile_says(run_on_s: float) -> None:
    """can.extrapolation_s: 0 holds the target once its 10 ms period is over; 20 ms runs
    on at the segment's 1 rad/s for two more periods (to 0.03 rad), 25 ms for two and a
    half (a time, not a count of periods: to 0.035 rad), then holds."""
    model = model_of("ipanema1")
    robot = model.profile
    robot = robot.model_copy(
        update={"can": robot.can.model_copy(update={"extrapolation_s": run_on_s})}
    )
    plant = Plant(RobotModel.from_profile(robot))
    only_0, zeros = np.arange(8) == 0, np.zeros(8)
    plant.command(zeros, zeros, only_0, 0.01, new=only_0)
    plant.command(zeros + 0.01, zeros, only_0, 0.01, new=only_0)
    for _ in range(40):
        plant.step(0.001)
    held = 0.01 + 1.0 * run_on_s
    assert (plant.target_motor_rad[0], plant.target_rate[0]) == pytest.approx((held, 0.0))


@pytest.mark.parametrize(("name", "period"), [("cogiro", 0.005), ("ipanema1", 0.001)])
def test_a_held_winch_rests_without_chatter_in_its_friction_bands(name: str, period: float) -> None:
    """Near rest the capstan and the motor friction are dampers far stiffer than the servo
    (CoGiRo at 200 Hz: c·h/J ≈ 20 for T·μθ·(ρ/g)²/1 mm/s): stepped explicitly they rang in
    a limit cycle of ~1 mm/s of cable at a quarter of the rate, so a load cell at rest read
    the winch side ±2 % off the platform's tension (biasing pretension's located pose by
    2 mm). Held, a winch is still to a micrometre per second and the band is inert."""
    model = model_of(name)
    plant = Plant(model, Truth.exact(model))
    frame = pose_frame(model.pattern, model.home_pose)
    state = cable_state(model.geometry, frame.position, frame.rotation)
    desired = model.distributor.solve(
        state.structure_matrix, model.external_wrench(model.home_pose), t_ref_N=model.t_min_N * 2
    )
    ea = plant.modulus_ref * plant.area
    goal = hold_targets(plant, state.lengths_m / (1.0 + desired.tensions_N / ea))
    ff = -desired.tensions_N * plant.length_per_rad() / plant.gear
    cable_rate, ratio = [], []
    for k in range(int(3.0 / period)):  # 2 s to settle, the last second measured
        plant.command(goal, ff, np.ones(model.n_cables, bool), period)
        plant.step(period)
        if k * period >= 2.0:
            cable_rate.append(plant.motor_rate_mid * plant.length_per_rad() / plant.gear)
            ratio.append(plant.winch_tension_N / plant.tension_N)
    assert np.max(np.std(cable_rate, axis=0)) < 1e-5  # m/s
    np.testing.assert_allclose(np.mean(ratio, axis=0), 1.0, atol=1e-4)


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 100_000))
def test_the_platform_turns_by_its_rotation_vector(seed: int) -> None:
    """One substep's turn R ← exp([φ]×)·R of an orthonormal R is scipy's rotation of the
    vector φ applied to R (the re-orthonormalisation leaves an orthonormal product be)."""
    rng = np.random.default_rng(seed)
    start = Rotation.random(random_state=seed).as_matrix()
    phi = rng.normal(size=3) * rng.choice([1e-6, 1e-3, 0.05])
    turned = start.copy()
    kn._rotate(turned, phi)
    np.testing.assert_allclose(turned, Rotation.from_rotvec(phi).as_matrix() @ start, atol=1e-12)
