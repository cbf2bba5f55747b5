"""The calibration record beside a profile: written, read back, merged over the profile
(anchors, load cells), shown by `profile check`, and refused with the field and the reason
when it belongs to another robot or cable set, is of a newer format or moves an anchor."""

from __future__ import annotations

import json
import shutil
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from gateway.estimate import Estimator
from gateway.profile.calibration import (
    Calibration,
    LoadCell,
    apply,
    calibration_path,
    load_calibrated,
    read_calibration,
    write_calibration,
)
from gateway.profile.issues import ProfileError
from gateway.profile.loader import load_profile
from gateway.robot import RobotModel
from tools.cli.root import app
from tools.commission import cumulative_creep, update_record

PROFILE = Path("profiles/ipanema1.yaml")


@pytest.fixture
def robot():
    return load_profile(PROFILE)


def record_for(robot, shift_m: float = 0.002) -> Calibration:
    now = datetime(2026, 12, 18, 12, 0, tzinfo=UTC)
    anchors = {c.name: [x + shift_m for x in c.base_anchor_m] for c in robot.cables}
    return Calibration(
        robot=robot.name,
        created=now,
        updated=now,
        base_anchors_m=anchors,
        loadcells={"w3": LoadCell(offset_N=4.5, gain=1.02)},
    )


def test_round_trip_and_merge(tmp_path: Path, robot) -> None:
    path = write_calibration(record_for(robot), tmp_path / "ipanema1.calibration.yaml")
    record = read_calibration(path, robot)
    merged = apply(robot, record)
    assert merged.cables[0].base_anchor_m == pytest.approx(
        [x + 0.002 for x in robot.cables[0].base_anchor_m]
    )
    assert merged.cables[2].winch.load_cell_offset_N == 4.5
    assert merged.cables[2].winch.load_cell_gain == 1.02
    assert merged.cables[0].winch.load_cell_gain == 1.0
    model = RobotModel.from_profile(merged)
    assert np.allclose(
        model.geometry.base_anchors_m,
        RobotModel.from_profile(robot).geometry.base_anchors_m + 0.002,
    )


def test_calibrated_anchors_replace_the_survey_they_are_known_better_than(
    tmp_path: Path, robot
) -> None:
    """A geometric calibration with σ 0.24 mm on its worst base-anchor coordinate: the
    anchors are now known to ±√3·σ = 0.42 mm, not the survey's 3 mm (what pretension's
    locating weighs); the platform's keep their survey, not calibrated; a record without σ,
    or a σ looser than the survey, changes nothing."""
    record = record_for(robot).model_copy(update={"anchor_std_m": 2.4e-4})
    path = write_calibration(record, tmp_path / "ipanema1.calibration.yaml")
    merged = apply(robot, read_calibration(path, robot))
    assert merged.commissioning.anchor_survey_m == pytest.approx(np.sqrt(3) * 2.4e-4)
    survey = robot.commissioning
    assert merged.commissioning.platform_anchor_survey_m == survey.platform_anchor_survey_m
    assert apply(robot, record_for(robot)).commissioning == survey
    loose = record_for(robot).model_copy(update={"anchor_std_m": 0.01})
    assert apply(robot, loose).commissioning.anchor_survey_m == survey.anchor_survey_m


def test_the_file_beside_the_profile_is_found(tmp_path: Path, robot) -> None:
    profile = tmp_path / "ipanema1.yaml"
    shutil.copy(PROFILE, profile)
    shutil.copytree(PROFILE.parent / "eds", tmp_path / "eds")
    assert load_calibrated(profile, load_profile(profile), None)[1] is None
    write_calibration(record_for(robot), calibration_path(profile))
    merged, record = load_calibrated(profile, load_profile(profile), None)
    assert record is not None and merged.cables[1].base_anchor_m != robot.cables[1].base_anchor_m


def test_load_cell_tare_applies_in_the_estimator(robot) -> None:
    merged = apply(robot, record_for(robot))
    estimator = Estimator(RobotModel.from_profile(merged))
    tension = np.full(len(robot.cables), 106.5)

    class Fb:
        tension_N = tension

    estimator.tare(Fb())  # type: ignore[arg-type]
    assert tension[2] == pytest.approx((106.5 - 4.5) / 1.02)
    assert tension[0] == 106.5


@pytest.mark.parametrize(
    ("edit", "path", "reason"),
    [
        (lambda d: d.update(robot="cogiro"), "robot", "calibration is for robot 'cogiro'"),
        (lambda d: d["base_anchors_m"].update(w9=[0, 0, 0]), "base_anchors_m.w9", "no cable"),
        (lambda d: d["base_anchors_m"]["w1"].__setitem__(0, 5.0), "base_anchors_m.w1", "mm from"),
        (lambda d: d["base_anchors_m"].update(w2=[1.0, 2.0]), "base_anchors_m.w2", "3 coordinates"),
        (lambda d: d.update(version=2), "version", "unsupported calibration format"),
        (lambda d: d["loadcells"]["w3"].update(gain=0), "loadcells.w3.gain", "greater than 0"),
        (lambda d: d.update(extra=1), "extra", "unknown key"),
    ],
)
def test_bad_records_are_refused_with_the_field(tmp_path: Path, robot, edit, path, reason) -> None:
    data = record_for(robot).model_dump(mode="json")
    edit(data)
    file = tmp_path / "bad.calibration.yaml"
    file.write_text(yaml.safe_dump(data))
    with pytest.raises(ProfileError) as error:
        read_calibration(file, robot)
    assert any(i.path == path and reason in i.rule for i in error.value.issues), error.value


def test_profile_check_shows_the_calibration_and_run_refuses_a_bad_one(
    tmp_path: Path, robot
) -> None:
    file = write_calibration(record_for(robot), tmp_path / "c.calibration.yaml")
    runner = CliRunner()
    out = runner.invoke(
        app, ["profile", "check", str(PROFILE), "--calibration", str(file), "--json"]
    )
    assert out.exit_code == 0, out.output
    shown = json.loads(out.output)["summary"]["calibration"]
    assert shown["file"] == str(file)
    assert shown["changes"]["w1"]["base_anchor_m"]["shift_mm"] == pytest.approx(3.464, abs=1e-3)
    assert shown["changes"]["w3"]["load_cell"] == {"offset_N": 4.5, "gain": 1.02}
    data = record_for(robot).model_dump(mode="json") | {"robot": "cogiro"}
    file.write_text(yaml.safe_dump(data))
    out = runner.invoke(app, ["profile", "check", str(PROFILE), "--calibration", str(file)])
    assert out.exit_code == 1
    assert "calibration is for robot 'cogiro'" in out.output


def test_record_updates_compose_load_cells_and_log_creep(robot) -> None:
    merged = apply(robot, record_for(robot))
    names = tuple(c.name for c in robot.cables)
    cells = {
        "procedure": "loadcells",
        "offset_N": dict.fromkeys(names, 1.0),
        "gain": dict.fromkeys(names, 1.01),
        "offset_std_N": dict.fromkeys(names, 0.1),
    }
    updated = update_record(record_for(robot), merged, cells)
    # m = g_old·(g_new·t + o_new) + o_old
    assert updated.loadcells["w3"].offset_N == pytest.approx(4.5 + 1.02 * 1.0)
    assert updated.loadcells["w3"].gain == pytest.approx(1.02 * 1.01)
    assert updated.loadcells["w1"].offset_N == pytest.approx(1.0)
    creep = {
        "procedure": "retension",
        "creep_m": dict.fromkeys(names, 0.001),
        "cumulative_creep_m": dict.fromkeys(names, 0.003),
    }
    updated = update_record(updated, merged, creep)
    assert len(updated.creep) == 1
    assert cumulative_creep(updated, names) == pytest.approx(np.full(8, 0.003))
    assert updated.reports["retension"]["procedure"] == "retension"
