"""Each injected fault changes exactly what it should, seen through the gateway's master
(lockstep, ipanema1 held in place by its drives)."""

from __future__ import annotations

import asyncio
import math
from dataclasses import dataclass

import numpy as np
import pytest

from drivers.driver import DriveEvent, Feedback
from drivers.protocol.cia402 import PowerState
from gateway.clock import run_lockstep
from gateway.profile.loader import load_profile
from simhw import faults as F  # noqa: N812 - the fault types read as F.CableBreak
from simhw.emulator import Emulator
from simhw.lockstep import Rig, on_inproc_buses
from tests.conftest import PROFILES

ROBOT = load_profile(PROFILES / "ipanema1.yaml")


@dataclass
class Run:
    emulator: Emulator
    before: Feedback
    feedback: list[Feedback]
    events: list[DriveEvent]
    pose_before: np.ndarray
    unstretched_before: np.ndarray
    drum_before: np.ndarray
    bus_off: dict[str, int]


def run(faults: list, ticks: int = 250, seed: int = 2) -> Run:
    robot = on_inproc_buses(ROBOT)

    async def main() -> Run:
        rig = await Rig.start(robot, seed)
        try:
            await asyncio.sleep(0.3)
            hold = await rig.enable_holding()
            before = await rig.tick(hold)
            pose = rig.emulator.plant.pose.copy()
            unstretched = rig.emulator.plant.state.unstretched_m.copy()
            drum = rig.emulator.plant.state.drum_rad.copy()
            for fault in faults:
                rig.emulator.inject(fault)
            feedback = [await rig.tick(hold) for _ in range(ticks)]
            events = rig.driver.drain_events()
            offs = {name: port.counters.bus_off for name, port in rig.ports.items()}
            return Run(rig.emulator, before, feedback, events, pose, unstretched, drum, offs)
        finally:
            rig.close()

    return run_lockstep(main())


def test_break_drops_the_load_cell_and_the_platform_moves() -> None:
    r = run([F.CableBreak(kind="cable_break", cable="w1", at_s=0.01)])
    assert abs(r.feedback[-1].tension_N[0]) < 2.0 and r.before.tension_N[0] > 100
    assert r.emulator.plant.tension_N[0] == 0.0
    assert np.linalg.norm(r.emulator.plant.pose[:3] - r.pose_before[:3]) > 1e-3


def test_slip_makes_drum_and_motor_encoders_disagree_by_the_slipped_amount() -> None:
    r = run([F.Slip(kind="slip", cable="w2", amount_m=0.005, at_s=0.01)], ticks=60)
    rho = r.emulator.plant.length_per_rad()[1]
    before = r.before.drum_angle_rad[1] - r.before.position[1]
    after = r.feedback[-1].drum_angle_rad[1] - r.feedback[-1].position[1]
    assert after - before == pytest.approx(0.005 / rho, rel=0.01)


def test_creep_lengthens_the_cable_at_its_rate() -> None:
    r = run([F.Creep(kind="creep", cable="w3", rate_m_per_h=1.0)], ticks=360)
    plant = r.emulator.plant
    wound = plant.length_per_rad() * (plant.state.drum_rad - r.drum_before)  # servo motion
    grown = plant.state.unstretched_m - r.unstretched_before - wound
    assert grown[2] == pytest.approx(1.0 / 3600 * 0.36, rel=0.02)
    assert np.max(np.abs(np.delete(grown, 2))) < 0.05 * grown[2]


@pytest.mark.parametrize(
    "fault, check",
    [
        (
            F.LoadCellOffset(kind="loadcell_offset", cable="w1", offset_N=50.0),
            lambda before, after: after - before == pytest.approx(50.0, abs=2.0),
        ),
        (
            F.LoadCellDrift(kind="loadcell_drift", cable="w1", rate_N_per_s=100.0),
            lambda before, after: after - before == pytest.approx(25.0, abs=3.0),
        ),
        (F.LoadCellDead(kind="loadcell_dead", cable="w1"), lambda before, after: after == 0.0),
    ],
)
def test_load_cell_faults(fault, check) -> None:
    r = run([fault])
    assert check(r.before.tension_N[0], r.feedback[-1].tension_N[0])


def test_a_stuck_load_cell_ignores_a_real_tension_change() -> None:
    r = run(
        [
            F.LoadCellStuck(kind="loadcell_stuck", cable="w1"),
            F.Slip(kind="slip", cable="w1", amount_m=0.0005, at_s=0.02),
        ]
    )
    stuck = {round(fb.tension_N[0], 3) for fb in r.feedback}
    assert len(stuck) == 1
    assert abs(r.emulator.plant.winch_tension_N[0] - r.feedback[-1].tension_N[0]) > 20


def test_encoder_jump_and_stuck() -> None:
    r = run(
        [
            F.EncoderJump(kind="encoder_jump", cable="w1", encoder="motor", jump_rad=0.5),
            F.EncoderStuck(kind="encoder_stuck", cable="w2", encoder="drum"),
        ],
        ticks=30,
    )
    gear = ROBOT.cables[0].winch.gear_ratio
    assert r.feedback[-1].position[0] - r.before.position[0] == pytest.approx(0.5 / gear, abs=1e-3)
    assert len({fb.drum_angle_rad[1] for fb in r.feedback}) == 1


def test_level_wind_drift_makes_the_cable_ride() -> None:
    # 20 mm/s of belt slip for 0.25 s: 5 mm off the groove, more than half the 5 mm pitch
    r = run([F.LevelWindDrift(kind="level_wind_drift", cable="w5", rate_m_s=0.02)])
    riding = r.emulator.plant.faults.riding
    assert riding[4] and riding.sum() == 1


def test_over_temperature_trips_the_drive_with_emcy() -> None:
    r = run(
        [F.MotorOverTemperature(kind="motor_overtemp", cable="w6", temperature_C=130.0)], ticks=120
    )
    assert PowerState(r.feedback[-1].state[5]) is PowerState.FAULT
    emcy = [e for e in r.events if e.kind == "emcy" and e.axis == "w6"]
    assert emcy and "0x4310 drive temperature too high" in emcy[0].detail
    assert all(
        PowerState(s) is PowerState.OPERATION_ENABLED
        for k, s in enumerate(r.feedback[-1].state)
        if k != 5
    )


def test_drive_fault_on_a_level_wind_axis() -> None:
    r = run([F.DriveFault(kind="drive_fault", axis="w3.lw", error_code=0x5530)], ticks=120)
    assert PowerState(r.feedback[-1].state[8 + 2]) is PowerState.FAULT
    assert any(e.kind == "emcy" and e.axis == "w3.lw" and "0x5530" in e.detail for e in r.events)


def test_a_silent_node_is_lost_by_heartbeat_and_its_frames_are_missing() -> None:
    r = run([F.NodeSilent(kind="node_silent", axis="w4")], ticks=400)
    lost = [e for e in r.events if e.kind == "heartbeat_lost"]
    assert [e.axis for e in lost] == ["w4"]
    assert r.feedback[-1].missing_frames == 2 and not r.feedback[-1].fresh[3]


def test_frame_drop_for_a_while_then_recovery() -> None:
    r = run([F.FrameDrop(kind="frame_drop", bus="fd1", at_s=0.02, duration_s=0.05)], ticks=120)
    missing = [fb.missing_frames for fb in r.feedback]
    assert max(missing[25:65]) > 0 and missing[-1] == 0
    assert r.emulator.networks["fd1"].dropped > 0


def test_frame_delay_makes_frames_miss_their_tick() -> None:
    """Delayed by 0.5 ms, the later TPDOs of fd2 miss the 0.9 ms gathering deadline.

    They then arrive early in the next tick and pass for fresh: synchronous TPDOs carry no
    SYNC counter, so a steady delay shows only as the first missing frames (see the note
    on staleness in the closing note)."""
    r = run([F.FrameDelay(kind="frame_delay", bus="fd2", delay_s=0.0005)], ticks=20)
    assert r.feedback[0].missing_frames > 0


def test_bus_off_is_counted_by_the_gateway_and_the_bus_goes_quiet() -> None:
    r = run([F.BusOff(kind="bus_off", bus="fd3")], ticks=50)
    assert r.bus_off == {"fd0": 0, "fd1": 0, "fd2": 0, "fd3": 1}
    assert r.feedback[-1].missing_frames == 6  # 2 winches × 2 + 2 level-winds on fd3


def test_faults_need_a_started_emulator() -> None:
    emulator = Emulator(on_inproc_buses(ROBOT), seed=1)
    try:
        with pytest.raises(RuntimeError, match="start the emulator"):
            emulator.inject(F.CableBreak(kind="cable_break", cable="w1"))
    finally:
        emulator.stop()
    assert math.isfinite(emulator.plant.pose[0])
