"""Profiles: the shipped ones are valid, minimal ones load, and every malformed file is
refused with an error that names the YAML path, the value and the rule."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest

from gateway.profile.loader import ProfileError, load_profile
from gateway.profile.sanity import physical_issues
from gateway.robot import RobotModel
from tests.conftest import PROFILES

MINIMAL = """\
name: mini
platform:
  motion_pattern: 3R3T
  mass_kg: 10.0
  com_m: [0.0, 0.0, 0.0]
gravity_m_s2: [0.0, 0.0, -9.81]
tension_limits_N: [10.0, 1000.0]
cables:
  - {name: c1, base_anchor_m: [-2.0, -1.5, 2.0], platform_anchor_m: [-0.1, -0.15, 0.1]}
  - {name: c2, base_anchor_m: [2.0, -1.5, 2.0], platform_anchor_m: [0.1, -0.15, 0.1]}
  - {name: c3, base_anchor_m: [2.0, 1.5, 2.0], platform_anchor_m: [0.1, 0.15, 0.1]}
  - {name: c4, base_anchor_m: [-2.0, 1.5, 2.0], platform_anchor_m: [-0.1, 0.15, 0.1]}
  - {name: c5, base_anchor_m: [-2.0, -1.5, 0.0], platform_anchor_m: [-0.1, -0.15, -0.1]}
  - {name: c6, base_anchor_m: [2.0, -1.5, 0.0], platform_anchor_m: [0.1, -0.15, -0.1]}
  - {name: c7, base_anchor_m: [2.0, 1.5, 0.0], platform_anchor_m: [0.1, 0.15, -0.1]}
  - {name: c8, base_anchor_m: [-2.0, 1.5, 0.0], platform_anchor_m: [-0.1, 0.15, -0.1]}
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "profile.yaml"
    path.write_text(text)
    return path


def replace(old: str, new: str) -> str:
    assert old in MINIMAL
    return MINIMAL.replace(old, new)


@pytest.mark.parametrize("name", sorted(p.stem for p in PROFILES.glob("*.yaml")))
def test_shipped_profiles_are_valid(name: str) -> None:
    model = RobotModel.from_profile(load_profile(PROFILES / f"{name}.yaml"))
    errors = [i for i in physical_issues(model) if i.severity == "error"]
    assert errors == []


def test_minimal_profile_loads_with_defaults(tmp_path: Path) -> None:
    robot = load_profile(write(tmp_path, MINIMAL))
    assert robot.workspace.home_pose == [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]  # anchor centroid
    assert [c.can.node_id for c in robot.cables] == list(range(1, 9))
    assert [c.can.level_wind_node_id for c in robot.cables] == list(range(9, 17))
    assert all(c.can.bus == "can0" for c in robot.cables)
    assert robot.cables[0].tension_limits_N == [10.0, 1000.0]
    assert physical_issues(RobotModel.from_profile(robot)) == []


def test_angle_bounds_default_to_half_a_radian_about_home(tmp_path: Path) -> None:
    robot = load_profile(
        write(tmp_path, MINIMAL + "workspace: {home_pose: [0, 0, 1, 0, 0.1, 0]}\n")
    )
    assert robot.workspace.angle_bounds_rad == [[-0.5, 0.5], [-0.4, 0.6], [-0.5, 0.5]]


def test_minimal_planar_profile_defaults_gravity_in_the_plane(tmp_path: Path) -> None:
    text = textwrap.dedent("""\
        name: p
        platform: {motion_pattern: 2T, mass_kg: 1.0}
        tension_limits_N: [1.0, 50.0]
        cables:
          - {name: l, base_anchor_m: [-1.0, 1.0], platform_anchor_m: [0.0, 0.0]}
          - {name: r, base_anchor_m: [1.0, 1.0], platform_anchor_m: [0.0, 0.0]}
        """)
    robot = load_profile(write(tmp_path, text))
    assert robot.gravity_m_s2 == [0.0, -9.81]
    assert robot.platform.com_m == [0.0, 0.0]


def test_winch_defaults_merge_under_per_cable_overrides(tmp_path: Path) -> None:
    text = MINIMAL.replace(
        "cables:\n",
        "winch_defaults:\n  drum_radius_m: 0.06\n  material: {diameter_m: 0.005}\ncables:\n",
    ).replace(
        "platform_anchor_m: [0.1, -0.15, 0.1]}",
        "platform_anchor_m: [0.1, -0.15, 0.1],\n     winch: {material: {kind: steel}, "
        "gear_ratio: 12.0}, tension_limits_N: [20.0, 900.0]}",
    )
    robot = load_profile(write(tmp_path, text))
    c1, c2 = robot.cables[0].winch, robot.cables[1].winch
    assert (c1.drum_radius_m, c1.material.diameter_m, c1.material.kind, c1.gear_ratio) == (
        0.06,
        0.005,
        "hmpe",
        10.0,
    )
    assert (c2.drum_radius_m, c2.material.diameter_m, c2.material.kind, c2.gear_ratio) == (
        0.06,
        0.005,
        "steel",
        12.0,
    )
    model = RobotModel.from_profile(robot)
    assert model.t_min_N[1] == 20.0 and model.t_max_N[1] == 900.0 and model.t_max_N[0] == 1000.0


BAD = [
    # (what, profile text, expected error text)
    (
        "anchor size",
        replace("platform_anchor_m: [0.1, 0.15, -0.1]}", "platform_anchor_m: [0.1, 0.15]}"),
        "cables[6].platform_anchor_m (line 15): expected 3 numbers, got 2",
    ),
    ("unknown key", MINIMAL + "cabels: []\n", "cabels (line 17): unknown key"),
    (
        "unknown nested key",
        replace("  mass_kg: 10.0\n", "  mass_kg: 10.0\n  colour: red\n"),
        "platform.colour (line 5): unknown key",
    ),
    (
        "negative radius",
        MINIMAL + "winch_defaults: {drum_radius_m: -0.05}\n",
        "winch_defaults.drum_radius_m (line 17): Input should be greater than 0 [value: -0.05]",
    ),
    (
        "limits reversed",
        replace("[10.0, 1000.0]", "[300.0, 10.0]"),
        "tension_limits_N (line 7): expected 0 ≤ t_min < t_max [value: [300.0, 10.0]]",
    ),
    (
        "limits count",
        replace("[10.0, 1000.0]", "[10.0, 100.0, 1000.0]"),
        "tension_limits_N (line 7): expected 2 numbers [min, max], got 3",
    ),
    (
        "motion pattern",
        replace("3R3T", "4T"),
        "platform.motion_pattern (line 3): Input should be '2T', '3T', '1R2T' or '3R3T' "
        "[value: '4T']",
    ),
    ("missing name", replace("name: mini\n", ""), "error: name: required field missing"),
    (
        "zero mass",
        replace("mass_kg: 10.0", "mass_kg: 0"),
        "platform.mass_kg (line 4): Input should be greater than 0 [value: 0]",
    ),
    (
        "duplicate cable",
        replace("{name: c2,", "{name: c1,"),
        "cables[1].name (line 10): duplicate of cables[0] [value: 'c1']",
    ),
    (
        "unknown bus",
        replace(
            "platform_anchor_m: [-0.1, 0.15, -0.1]}",
            "platform_anchor_m: [-0.1, 0.15, -0.1], can: {bus: can7}}",
        ),
        "cables[7].can.bus (line 16): no such bus (have ['can0']) [value: 'can7']",
    ),
    (
        "duplicate node",
        replace(
            "platform_anchor_m: [-0.1, 0.15, -0.1]}",
            "platform_anchor_m: [-0.1, 0.15, -0.1], can: {node_id: 3}}",
        ),
        "cables[7].can.node_id (line 16): node 3 on bus can0 already used by cables[2].can.node_id",
    ),
    (
        "node id range",
        replace(
            "platform_anchor_m: [-0.1, 0.15, -0.1]}",
            "platform_anchor_m: [-0.1, 0.15, -0.1], can: {node_id: 200}}",
        ),
        "cables[7].can.node_id (line 16): Input should be less than or equal to 127 [value: 200]",
    ),
    (
        "home pose size",
        MINIMAL + "workspace: {home_pose: [0, 0, 1]}\n",
        "workspace.home_pose (line 17): expected 6 numbers, got 3",
    ),
    (
        "gravity size",
        replace("[0.0, 0.0, -9.81]", "[0.0, -9.81]"),
        "gravity_m_s2 (line 6): expected 3 numbers, got 2",
    ),
    ("invalid yaml", replace("  - {name: c3,", "  - {name: c3,,"), "invalid YAML"),
    ("not a mapping", "- just\n- a list\n", "<root>: expected a mapping at the top level"),
    (
        "anchor not a number",
        replace("[2.0, 1.5, 0.0]", "[2.0, one, 0.0]"),
        "cables[6].base_anchor_m[1] (line 15): Input should be a valid number",
    ),
    (
        "too few cables",
        "\n".join(MINIMAL.splitlines()[:12]) + "\n",
        "cables (line 8): a 3R3T platform needs at least 6 cables, got 4",
    ),
    (
        "point-mass inertia",
        replace("3R3T", "3T").replace("com_m: [0.0, 0.0, 0.0]", "inertia_kg_m2: [1, 1, 1]"),
        "platform.inertia_kg_m2 (line 5): a 3T point mass has no inertia",
    ),
    (
        "bad override",
        replace(
            "platform_anchor_m: [0.1, 0.15, 0.1]}",
            "platform_anchor_m: [0.1, 0.15, 0.1], winch: {material: {kind: nylon}}}",
        ),
        "cables[2].winch.material.kind (line 11): Input should be 'hmpe', 'steel', 'aramid', "
        "'polyester' or 'other' [value: 'nylon']",
    ),
    (
        "moments on a point mass",
        replace("3R3T", "3T").replace("com_m: [0.0, 0.0, 0.0]", "com_m: [0, 0, 0]")
        + "workspace: {moment_range_Nm: [1, 1, 1]}\n",
        "workspace.moment_range_Nm (line 17): a 3T point mass takes no moments",
    ),
    (
        "rate out of range",
        MINIMAL + "can: {cycle_rate_hz: -5}\n",
        "can.cycle_rate_hz (line 17): Input should be greater than 0 [value: -5]",
    ),
    (
        "feedback latency",
        MINIMAL + "can: {feedback_latency_ticks: 2}\n",
        "can.feedback_latency_ticks (line 17): Input should be 0 or 1 [value: 2]",
    ),
    (
        "feedback latency on odrive",
        MINIMAL + "can: {protocol: odrive, feedback_latency_ticks: 1}\n",
        "feedback_latency_ticks: 1 needs protocol cia402",
    ),
    (
        "extrapolation on odrive",
        MINIMAL + "can: {protocol: odrive, extrapolation_s: 0.05}\n",
        "extrapolation_s: 0.05 s with protocol odrive: an ODrive holds its last input position",
    ),
    (
        "angle bounds count",
        MINIMAL + "workspace: {angle_bounds_rad: [[-0.3, 0.3], [-0.3, 0.3]]}\n",
        "workspace.angle_bounds_rad (line 17): expected 3 [min, max] pairs, got 2",
    ),
    (
        "home outside the angle bounds",
        MINIMAL
        + "workspace: {home_pose: [0, 0, 1, 0, 0, 0.4], "
        + "angle_bounds_rad: [[-0.3, 0.3], [-0.3, 0.3], [-0.3, 0.3]]}\n",
        "workspace.angle_bounds_rad[2] (line 17): the home pose's 0.4 must be inside [min, max]",
    ),
]


def test_an_odrive_profile_holds_its_drives_between_inputs(tmp_path: Path) -> None:
    """Left out, extrapolation_s is 0 for ODrive (it holds its last input_pos) and 50 ms
    for CiA 402 drives (they run their CSP target on)."""
    odrive = load_profile(write(tmp_path, MINIMAL + "can: {protocol: odrive}\n"))
    assert odrive.can.extrapolation_s == 0.0
    assert load_profile(write(tmp_path, MINIMAL)).can.extrapolation_s == 0.05


@pytest.mark.parametrize("what, text, expected", BAD, ids=[b[0] for b in BAD])
def test_malformed_profiles_are_refused_with_path_value_and_rule(
    tmp_path: Path, what: str, text: str, expected: str
) -> None:
    with pytest.raises(ProfileError) as caught:
        load_profile(write(tmp_path, text))
    assert expected in str(caught.value), str(caught.value)


def test_missing_file_is_reported(tmp_path: Path) -> None:
    with pytest.raises(ProfileError, match="cannot read file: No such file or directory"):
        load_profile(tmp_path / "nope.yaml")


def _physical(tmp_path: Path, text: str) -> list[str]:
    return [
        str(i)
        for i in physical_issues(RobotModel.from_profile(load_profile(write(tmp_path, text))))
    ]


def test_coincident_base_anchors_are_an_error(tmp_path: Path) -> None:
    issues = _physical(tmp_path, replace("[2.0, -1.5, 2.0]", "[-2.0, -1.5, 2.0]"))
    assert any(
        "error: cables[1].base_anchor_m: coincides with cables[0].base_anchor_m" in i
        for i in issues
    ), issues


def test_infeasible_home_pose_is_an_error(tmp_path: Path) -> None:
    # 10 kg at 10–20 N on eight cables: the upper four cannot lift 98 N against the lower four
    issues = _physical(tmp_path, replace("[10.0, 1000.0]", "[10.0, 20.0]"))
    assert any(i.startswith("error: workspace.home_pose: not wrench-feasible") for i in issues)


def test_t_max_at_the_breaking_load_is_an_error_and_a_low_safety_factor_a_warning(
    tmp_path: Path,
) -> None:
    broken = _physical(tmp_path, MINIMAL + "winch_defaults: {material: {breaking_load_N: 900}}\n")
    assert any("t_max 1000 N is not below the breaking load 900 N" in i for i in broken)
    weak = _physical(tmp_path, MINIMAL + "winch_defaults: {material: {breaking_load_N: 2500}}\n")
    assert any(i.startswith("warning:") and "safety factor 2.50 below 3" in i for i in weak)


def test_bend_ratio_warning_is_material_specific(tmp_path: Path) -> None:
    # D/d = 2·0.05/0.005 = 20: fine for HMPE (≥ 10), too tight for steel (≥ 25).
    hmpe = MINIMAL + "winch_defaults: {material: {diameter_m: 0.005}}\n"
    steel = MINIMAL + "winch_defaults: {material: {diameter_m: 0.005, kind: steel}}\n"
    assert not any("D/d" in i for i in _physical(tmp_path, hmpe))
    assert any(
        "warning: cables[0].winch.drum_radius_m: D/d = 20.0 below 25 for steel" in i
        for i in _physical(tmp_path, steel)
    )


def test_sag_warning_on_the_skycam(tmp_path: Path) -> None:
    model = RobotModel.from_profile(load_profile(PROFILES / "skycam-4.yaml"))
    sag = [i for i in physical_issues(model) if "sag matters" in i.rule]
    assert len(sag) == 4 and all(i.severity == "warning" for i in sag)
    # 5 mm at 720 kg/m³ over 73.65 m = 1.041 kg vs 3.5 kg
    mass = 720 * np.pi * 0.0025**2 * 73.6546
    assert f"{mass:.3g} kg" in sag[0].rule


def test_load_cell_range_warning(tmp_path: Path) -> None:
    issues = _physical(tmp_path, MINIMAL + "winch_defaults: {load_cell_range_N: 500}\n")
    assert any("load_cell_range_N: below t_max 1000 N" in i for i in issues)


def test_a_rate_the_bus_cannot_carry_is_an_error(tmp_path: Path) -> None:
    # 8 winches + 8 level-winds on one classical 1 Mbit/s bus: SYNC 65 + 8·3·135 + 8·(115 +
    # 135) + 2 slow 125 = 5555 µs worst case.
    issues = _physical(tmp_path, MINIMAL + "can: {cycle_rate_hz: 250}\n")
    assert any(
        i.startswith(
            "error: can.buses[0]: bus can0 does not fit: 43 frames take 5555 µs worst "
            "case of the 4000 µs period at 250 Hz (139 % load, limit 70 %); max rate "
            "126 Hz"
        )
        for i in issues
    ), issues
    assert not any("can.buses" in i for i in _physical(tmp_path, MINIMAL))  # 100 Hz default fits


def test_profile_builds_its_driver_and_the_eds_is_checked(tmp_path: Path) -> None:
    import asyncio

    from drivers.bus import open_ports
    from drivers.cia402.master import Cia402Master
    from drivers.odrive.driver import OdriveDriver
    from gateway.profile.canplan import bus_list, drive_specs, make_driver

    robot = load_profile(PROFILES / "ipanema1.yaml")
    assert Path(robot.can.eds).is_file() and robot.can.eds.endswith("winch-drive.eds")
    specs = drive_specs(robot)
    assert [s.name for s in specs[:2]] == ["w1", "w2"] and specs[8].name == "w1.lw"
    assert specs[0].counts_per_unit == pytest.approx((1 << 20) * 10.0 / (2 * np.pi))

    async def build() -> tuple[type, type]:
        ports = open_ports(bus_list(robot))
        cia = type(make_driver(robot, ports))
        for port in ports.values():
            port.close()
        odrive = robot.model_copy(
            update={
                "can": robot.can.model_copy(
                    update={"protocol": "odrive", "buses": [robot.can.buses[0]]}
                )
            }
        )
        odrive = odrive.model_copy(
            update={
                "cables": [
                    c.model_copy(update={"can": c.can.model_copy(update={"bus": "fd0"})})
                    for c in robot.cables
                ]
            }
        )
        ports = open_ports(bus_list(odrive))
        od = type(make_driver(odrive, ports))
        for port in ports.values():
            port.close()
        return cia, od

    assert asyncio.run(build()) == (Cia402Master, OdriveDriver)
    with pytest.raises(ProfileError, match=r"can.eds .*no EDS file at .*missing.eds"):
        load_profile(write(tmp_path, MINIMAL + "can: {eds: missing.eds}\n"))


def test_odrive_topology_is_budgeted_and_node_ids_limited(tmp_path: Path) -> None:
    from gateway.profile.canplan import bus_budgets

    text = MINIMAL + "can: {protocol: odrive, cycle_rate_hz: 100}\n"
    robot = load_profile(write(tmp_path, text))
    (budget,) = bus_budgets(robot)
    # 16 axes × (Set_Input_Pos, encoder estimates, torques) + 1 heartbeat due (every 10th cycle)
    assert budget.frames == 16 * 3 + 2
    assert budget.time_per_cycle_s == pytest.approx(50 * 135e-6)
    too_high = MINIMAL.replace(
        "platform_anchor_m: [-0.1, 0.15, -0.1]}",
        "platform_anchor_m: [-0.1, 0.15, -0.1], can: {node_id: 70}}",
    )
    with pytest.raises(
        ProfileError,
        match=r"cables\[7\].can.node_id .*node id must be 1..63 "
        "for odrive",
    ):
        load_profile(write(tmp_path, too_high + "can: {protocol: odrive}\n"))
