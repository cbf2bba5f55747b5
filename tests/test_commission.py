"""Commissioning procedures against the emulator in lockstep, scored on its hidden truth
(which the gateway never reads): homing from anywhere in the homing box, the geometric
calibration's anchors, load-cell offsets, re-tension after creep; and what is refused."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from gateway.clock import run_lockstep
from gateway.profile.calibration import Calibration, apply
from gateway.profile.canplan import with_rate
from gateway.profile.loader import load_profile
from gateway.robot import RobotModel
from gateway.state import Mode
from simhw.faults import FAULT
from simhw.lockstep import Rig, on_inproc_buses, ready_cycle
from simhw.physics.truth import Truth
from tools.commission import CommissionError, commission, run_procedure, update_record

FAST = {"settle_s": 0.4, "average_s": 0.3}
"""Shorter rest measurements than the profile's (the tests' time, not their accuracy)."""


def robot_for(name: str, rate: float, **commissioning):
    robot = with_rate(load_profile(f"profiles/{name}.yaml"), rate)
    c = robot.commissioning.model_copy(update={**FAST, **commissioning})
    return robot.model_copy(update={"commissioning": c})


def exact_truth(robot, seed: int) -> Truth:
    """The profile's geometry exactly, but the platform anywhere in the homing box and the
    encoders at unknown offsets: what homing alone must find."""
    box = robot.commissioning
    return Truth.draw(
        RobotModel.from_profile(robot),
        seed,
        anchor_error_m=0.0,
        platform_error_m=0.0,
        pose_error_m=box.homing_box_m,
        angle_error_rad=box.homing_box_rad,
    )


def test_home_finds_the_pose_from_anywhere_in_the_homing_box() -> None:
    robot = robot_for("ipanema1", 250)
    session = commission(robot, "home", seed=3, truth=exact_truth(robot, 3))
    before, after = session.truth["before"], session.truth["after_home"]
    assert before["position_error_m"] > 0.02  # the homing box is ±0.1 m, ±0.05 rad
    assert after["position_error_m"] < 1e-3
    assert after["angle_error_rad"] < 1e-3
    assert session.verdicts == []
    report = session.reports[-1]
    assert report["procedure"] == "home" and report["rest_poses"] == 14
    assert max(report["pose_std"].values()) < 1e-3


def test_calibrate_identifies_the_anchors_and_the_calibration_serves_the_next_start(
    tmp_path,
) -> None:
    """ipanema1 with the emulator's ±3 mm anchor errors: the anchors within 0.5 mm RMS of
    the truth (rigid gauge removed), then homing on the calibrated geometry at the next
    start finds the pose far better than on the profile's."""
    robot = robot_for("ipanema1", 250)
    session = commission(robot, "calibrate", seed=1, payload={"poses": 20})
    assert session.verdicts == []
    anchors = session.truth["anchors"]
    assert anchors["calibrated"]["rms_gauge_free_m"] < 5e-4
    assert anchors["calibrated"]["rms_gauge_free_m"] < 0.4 * anchors["nominal"]["rms_gauge_free_m"]
    record = update_record(None, robot, session.reports[-1])
    assert isinstance(record, Calibration) and record.base_anchors_m is not None
    calibrated = apply(robot, record)
    nominal = session.truth["after_home"]
    again = commission(calibrated, "home", seed=1, surveyed=robot)
    assert again.verdicts == []
    assert again.truth["after_home"]["position_error_m"] < 1e-3
    assert again.truth["after_home"]["position_error_m"] < nominal["position_error_m"]


@pytest.mark.parametrize("carried_kg", [0.0, 8.0])
def test_loadcells_find_the_injected_offsets(carried_kg: float) -> None:
    """With or without a declared payload (8 kg on the 15 kg platform: 78 N the cells
    would otherwise take for offsets). Averaged with the admittance still running, the
    drums crept at up to 0.6 mm/s, inside the routing's friction band, and the cells read
    up to 1.7 % off their cables: with the payload the offsets came out 2.3 N off (0.37 N
    rms of wrench residual); held still, at most 1.6 N (0.1–0.2 N rms)."""
    robot = robot_for("ipanema1", 250)
    offsets = {"w2": 12.0, "w5": -8.0}
    faults = [
        FAULT.validate_python({"kind": "loadcell_offset", "cable": c, "offset_N": v})
        for c, v in offsets.items()
    ]
    session = commission(
        robot,
        "loadcells",
        seed=2,
        payload={"poses": 12},
        truth=exact_truth(robot, 2),
        faults=faults,
        carried_kg=carried_kg,
    )
    assert session.verdicts == []
    report = session.reports[-1]
    assert report["payload_kg"] == carried_kg
    for cable in robot.cables:
        expected = offsets.get(cable.name, 0.0)
        assert report["offset_N"][cable.name] == pytest.approx(expected, abs=2.0), cable.name
    assert report["bad"] == []
    assert report["residual_rms_N"] < report["residual_before_rms_N"]


def test_retension_measures_the_creep_and_restores_the_pose() -> None:
    """Every cable creeps 1.0 mm (720 mm/h for 5 s: hours of fibre creep, shortened);
    re-tension measures it and references the lengths anew."""
    robot = robot_for("ipanema1", 250)
    session = commission(
        robot,
        "retension",
        seed=4,
        creep_m_per_h=0.72,
        creep_hold_s=5.0,
        truth=exact_truth(robot, 4),
    )
    report = session.reports[-1]
    creep = np.array(list(report["creep_m"].values()))
    assert creep == pytest.approx(np.full(8, 1e-3), abs=2e-4)
    assert report["cumulative_creep_m"] == report["creep_m"]
    assert report["inspect"] == []
    assert session.truth["after_retension"]["position_error_m"] < 1e-3
    # the creep itself is a real fault the creep monitor reports (warn); nothing else is
    assert all(v.startswith("creep") for v in session.verdicts), session.verdicts


def test_homing_a_robot_with_no_more_cables_than_coordinates_is_refused() -> None:
    robot = robot_for("planar-2", 250)
    with pytest.raises(CommissionError, match="2 cables cannot home 2 pose coordinates"):
        commission(robot, "home", seed=1)


def test_home_on_stiff_cables_far_from_home_raises_no_verdict() -> None:
    """room's 127 kN/m cables, the platform parked 0.1 m off home: legs planned on the
    profile's Jacobian at home pulled every cable 15–35 N off its desired and one slack
    (a false fault); the legs now slow down until the tension loop keeps up."""
    robot = robot_for("room-4x4x3", 200)
    session = commission(robot, "home", seed=1)
    assert session.truth["before"]["position_error_m"] > 0.05
    assert session.verdicts == []
    assert session.truth["after_home"]["position_error_m"] < 2e-3  # ±3 mm anchor errors too


def test_homing_where_the_lengths_cannot_fix_the_pose_is_refused_before_any_motion() -> None:
    """SkyCam's 60 m cables: ±3 cm excursions leave the offsets and a common pose shift
    trading off (condition ~1e15); the fit found a pose 1.5 m off and the first move
    faulted. Now the design is checked before the platform moves."""
    robot = robot_for("skycam-4", 200)
    with pytest.raises(CommissionError, match=r"offset is not identifiable.*excursion_m 0.03 m"):
        commission(robot, "home", seed=1)


def test_homing_whose_fit_knows_the_pose_no_better_than_the_box_references_nothing() -> None:
    """SkyCam with 1 m excursions: the design passes (condition 4e4), the fit converges to
    5.5 µm rms, and its pose was 0.74 m off in z at σ_z = 0.21 m; the result is refused
    (3σ against the ±0.1 m homing box) instead of referenced."""
    robot = robot_for("skycam-4", 200, excursion_m=1.0)
    with pytest.raises(CommissionError, match=r"z uncertain to ±0\.\d+ m \(3σ\), wider than"):
        commission(robot, "home", seed=1)


def test_procedures_refuse_bad_requests_and_stop_on_command() -> None:
    robot = on_inproc_buses(robot_for("ipanema1", 250))

    async def main() -> None:
        rig = await Rig.start(robot, seed=5, start_up=False)
        try:
            cycle, task = await ready_cycle(rig)
            try:
                never = await cycle.command("retension")
                assert not never.ok and "home first" in never.error
                few = await cycle.command("calibrate", {"poses": 5})
                assert not few.ok and "need at least 13 poses" in few.error
                bad = await cycle.command("calibrate", {"poses": 0})
                assert not bad.ok and "poses" in bad.error
                reply = await cycle.command("move_to", {"pose": [0.3, 0.2, 1.1, 0, 0, 0]})
                assert reply.ok
                moving = await cycle.command("home")
                assert not moving.ok and "home refused in state moving" in moving.error
                while cycle.mode is Mode.MOVING:
                    await asyncio.sleep(0.05)
                await run_procedure(cycle, "home")
                started = await cycle.command("calibrate", {"poses": 16})
                assert started.ok and started.result["rest_poses"] >= 16
                assert cycle.mode is Mode.CALIBRATING
                await asyncio.sleep(1.0)
                assert (await cycle.command("stop")).ok
                while cycle.mode is Mode.STOPPING:
                    await asyncio.sleep(0.05)
                assert cycle.mode is Mode.HOLDING
                assert cycle.procedures.active is None
            finally:
                cycle.request_stop()
                await task
        finally:
            rig.close()

    run_lockstep(main())


def test_the_aligned_pose_error_removes_exactly_the_rigid_parts_of_the_anchor_errors() -> None:
    """A true base moved rigidly (1 mrad about z, 2 mm along x) and a platform whose anchors
    are turned 2 mrad about x: the estimate the lengths give is off as it is, yet aligned
    it is exact."""
    from scipy.spatial.transform import Rotation

    from gateway.model.kinematics import Geometry
    from gateway.model.pose import pose_frame
    from tools.commission import aligned_error

    model = RobotModel.from_profile(load_profile("profiles/ipanema1.yaml"))
    g, n = model.geometry, model.n_cables
    r_b = Rotation.from_rotvec([0.0, 0.0, 1e-3]).as_matrix()
    d_b = np.array([2e-3, 0.0, 0.0])
    r_p = Rotation.from_rotvec([2e-3, 0.0, 0.0]).as_matrix()
    true_geometry = Geometry(
        g.pattern, g.base_anchors_m @ r_b.T + d_b, g.platform_anchors_m @ r_p.T
    )
    zeros = np.zeros((n, 3))
    truth = Truth(0, true_geometry, zeros, zeros, np.zeros(n), np.zeros(n), np.zeros(6))
    true_pose = np.array([0.2, -0.1, 1.1, 0.01, -0.02, 0.03])
    frame = pose_frame(g.pattern, true_pose)
    rotation = r_b.T @ frame.rotation @ r_p  # what the lengths see, in the profile's frames
    estimate = np.concatenate(
        (r_b.T @ (frame.position - d_b), Rotation.from_matrix(rotation).as_euler("XYZ"))
    )
    position, angle = aligned_error(model, truth, estimate, true_pose)
    assert position < 1e-12 and angle < 1e-9
    assert np.linalg.norm(estimate[:3] - true_pose[:3]) > 1e-3


@pytest.mark.long
@pytest.mark.parametrize(
    ("name", "rate", "within_m"), [("ipanema1", 250, 1e-3), ("cogiro", 200, 1e-3)]
)
def test_home_within_1_mm_and_1_mrad_for_20_seeds(name: str, rate: float, within_m: float) -> None:
    """ipanema1 within 1 mm / 1 mrad; cogiro (a 15 m frame, all anchors at the top) with
    its ±15 cm excursions within 0.20–0.90 mm (at ±10 cm it reached 1.23 mm)."""
    robot = robot_for(name, rate)
    for seed in range(1, 21):
        session = commission(robot, "home", seed=seed, truth=exact_truth(robot, seed))
        after = session.truth["after_home"]
        assert after["position_error_m"] < within_m, (seed, after)
        assert after["angle_error_rad"] < 1e-3, (seed, after)
        assert session.verdicts == [], (seed, session.verdicts)


@pytest.mark.long
def test_calibration_makes_held_out_poses_more_accurate() -> None:
    """ipanema1 with every hidden error of the emulator: 50 held-out moves, before (parked
    near home, taken to be there) and after calibrating the base and platform anchors and
    homing on them. The position error commissioning can reach (the rigid gauge removed) is
    at least 10× smaller (1.40 → 0.059 mm median: the lengths hold the position), the
    orientation error 2.5× (1.16 → 0.41 mrad: the tensions hold it, 0.3 s after arriving,
    through a loop kept below each pose's slowest held mode).
    The raw position error (1.93 → 0.64 mm) is what no length can see: the rigid part of
    the true base anchors' errors, the frame a survey of 8 anchors at ±3 mm defines to
    ±1 mm — after calibration it is that part and no more than the aligned error besides."""
    from gateway.model.pose import pose_frame
    from simhw.tour import draw_targets
    from tools.commission import rigid_fit

    robot = robot_for("ipanema1", 250)
    targets = draw_targets(robot, 50, np.random.default_rng(1001), 0.05)
    parked = Truth.draw(RobotModel.from_profile(robot), 1)
    before = commission(robot, "home", 1, home_first=False, held_out=targets, truth=parked)
    cal = commission(
        robot, "calibrate", 1, payload={"poses": 40, "angle_rad": 0.15, "platform": True}
    )
    calibrated = apply(robot, update_record(None, robot, cal.reports[-1]))
    after = commission(calibrated, "home", 1, surveyed=robot, held_out=targets)
    b, a = before.truth["held_out"], after.truth["held_out"]
    assert a["done"] == b["done"] == 50
    assert a["verdicts"] == [] and b["verdicts"] == []
    aligned = "aligned_position_error_m"
    assert a[aligned]["median"] < b[aligned]["median"] / 10
    assert a["aligned_angle_error_rad"]["median"] < b["aligned_angle_error_rad"]["median"] / 2.5
    # the gauge: where a calibration exact up to the frame leaves each target (raw)
    nominal = RobotModel.from_profile(robot).geometry
    r_b, d_b = rigid_fit(nominal.base_anchors_m, parked.geometry.base_anchors_m)
    _, d_p = rigid_fit(nominal.platform_anchors_m, parked.geometry.platform_anchors_m)
    frames = [pose_frame(nominal.pattern, q) for q in targets]
    gauge = [
        np.linalg.norm((r_b - np.eye(3)) @ f.position + d_b - f.rotation @ d_p) for f in frames
    ]
    assert a["position_error_m"]["median"] < np.median(gauge) + a[aligned]["median"]
    assert b["position_error_m"]["median"] > 2.5 * a["position_error_m"]["median"]


@pytest.mark.long
def test_cogiro_calibrates_its_platform_anchors_without_a_verdict() -> None:
    """CoGiRo's platform-anchor calibration (40 poses at ±0.15 rad) ended in a false snag
    at a rest pose its lengths hold at 1.65 Hz — its tension loop, 3.5 Hz on the stiffest
    cable, drove the sway (±89 N through zero) — and a leg came to 0.6 N of the tension box
    with its inertial wrench (a false WFW warning). With the loop kept below the held mode
    and the legs checked as the moves they are, it completes without a verdict, its anchors
    within 0.1 mm of the truth with the rigid gauge removed (1.55 mm surveyed)."""
    cal = commission(
        robot_for("cogiro", 200),
        "calibrate",
        1,
        payload={"poses": 40, "angle_rad": 0.15, "platform": True},
    )
    assert cal.verdicts == []
    anchors = cal.truth["anchors"]
    assert anchors["nominal"]["rms_gauge_free_m"] > 1e-3
    assert anchors["calibrated"]["rms_gauge_free_m"] < 1e-4


def test_reload_calibration_takes_a_record_over_at_rest(tmp_path) -> None:
    """Anchors all 2 mm along +x in the record: after reload_calibration the gateway finds
    the pose 2 mm along +x (lengths unchanged), ready, and moves on it without a verdict; a
    record for another robot is refused and changes nothing."""
    import yaml

    from gateway.profile.calibration import read_calibration, write_calibration

    robot = on_inproc_buses(robot_for("ipanema1", 250))
    shifted = {c.name: [c.base_anchor_m[0] + 0.002, *c.base_anchor_m[1:]] for c in robot.cables}
    record = Calibration.new(robot).model_copy(update={"base_anchors_m": shifted})
    path = write_calibration(record, tmp_path / "ipanema1.calibration.yaml")

    async def main() -> None:
        rig = await Rig.start(robot, seed=6, start_up=False)
        try:
            cycle, task = await ready_cycle(rig)
            try:
                assert not (await cycle.command("reload_calibration")).ok  # no source
                cycle.calibration_source = lambda: apply(robot, read_calibration(path, robot))
                before = cycle.estimator.pose.copy()
                reply = await cycle.command("reload_calibration")
                assert reply.ok, reply.error
                assert cycle.mode is Mode.READY
                moved = np.array(reply.result["pose"]) - before
                assert moved[0] == pytest.approx(0.002, abs=2e-4)
                assert np.abs(moved[1:3]).max() < 2e-4
                assert cycle.model.geometry.base_anchors_m[0, 0] == pytest.approx(
                    robot.cables[0].base_anchor_m[0] + 0.002
                )
                target = (cycle.estimator.pose + np.array([0.1, 0.05, 0.05, 0, 0, 0])).tolist()
                assert (await cycle.command("move_to", {"pose": target})).ok
                while cycle.mode is Mode.MOVING:
                    await asyncio.sleep(0.05)
                assert cycle.mode is Mode.HOLDING
                data = yaml.safe_load(path.read_text()) | {"robot": "cogiro"}
                path.write_text(yaml.safe_dump(data))
                bad = await cycle.command("reload_calibration")
                assert not bad.ok and "calibration is for robot 'cogiro'" in bad.error
                assert cycle.mode is Mode.HOLDING
                assert not [e for e in cycle.events if e.verdict is not None]
            finally:
                cycle.request_stop()
                await task
        finally:
            rig.close()

    run_lockstep(main())
