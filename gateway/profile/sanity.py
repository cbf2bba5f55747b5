"""Physical sanity of a validated profile: the checks an integrator does by hand.

Errors make the profile unusable (no motion starts); warnings are printed by
``cdpr-gateway profile check`` and kept in the summary.

* anchors: base anchors distinct (≥ 1 mm apart), no cable of zero length at the home pose;
* tension boxes: t_max below the breaking load (error), safety factor ≥ 3 (warning);
  load cell range ≥ t_max (warning);
* home pose wrench-feasible for the profile's wrench set (error), and no two cables
  touching there (error; :mod:`gateway.model.clearance`);
* bending: D/d ≥ 10 for HMPE/aramid/polyester fibre, ≥ 25 for steel (warning; D the drum
  diameter, d the cable diameter — fibre-rope and wire-rope practice, cf. ISO 4308 / DNV);
* sag: cable mass at the home pose > 5 % of the platform mass (warning: straight-line
  kinematics under-estimates lengths, see :func:`gateway.model.cable.catenary_sag_m`);
* bus load: the worst-case frames of one cycle must fit ``can.max_bus_share`` of the period
  on every bus (error, with the numbers; :mod:`drivers.busload`).

``cdpr-gateway run`` refuses a profile with an error among the first (:func:`robot_issues`);
the bus load it judges at the rate it runs at (:mod:`tools.rate_fit`).
"""

from __future__ import annotations

import numpy as np

from gateway.model.cable import catenary_sag_m, cross_section_m2
from gateway.model.clearance import CableClearance
from gateway.model.kinematics import inverse_kinematics
from gateway.profile.canplan import bus_budgets
from gateway.profile.issues import Issue
from gateway.profile.schema import Robot
from gateway.robot import RobotModel

MIN_ANCHOR_DISTANCE_M = 1e-3
MIN_SAFETY_FACTOR = 3.0
SAG_MASS_SHARE = 0.05
MIN_BEND_RATIO = {"steel": 25.0, "hmpe": 10.0, "aramid": 10.0, "polyester": 10.0, "other": 10.0}


def physical_issues(model: RobotModel) -> list[Issue]:
    """All physical findings, errors and warnings, for one robot at its profile's rate."""
    return robot_issues(model) + bus_issues(model.profile)


def bus_issues(robot: Robot) -> list[Issue]:
    """Every bus whose worst-case frames of one cycle do not fit its share at the
    profile's ``can.cycle_rate_hz`` (errors; ``run`` judges the rate it runs at instead)."""
    return [
        Issue(f"can.buses[{k}]", f"bus {budget.bus} {budget.verdict()}", robot.can.cycle_rate_hz)
        for k, budget in enumerate(bus_budgets(robot))
        if not budget.fits
    ]


def robot_issues(model: RobotModel) -> list[Issue]:
    """The findings on the robot itself (anchors, cables, winches, home pose), whatever
    the rate: an error here and ``run`` refuses the profile."""
    robot = model.profile
    issues: list[Issue] = []
    base = model.geometry.base_anchors_m
    distance = np.linalg.norm(base[:, None, :] - base[None, :, :], axis=-1)
    for i, j in zip(*np.nonzero(np.triu(distance < MIN_ANCHOR_DISTANCE_M, k=1)), strict=True):
        issues.append(
            Issue(
                f"cables[{j}].base_anchor_m",
                f"coincides with cables[{i}].base_anchor_m "
                f"(closer than {MIN_ANCHOR_DISTANCE_M * 1e3:g} mm)",
                base[j].tolist(),
            )
        )
    state = inverse_kinematics(model.geometry, model.home_pose)
    for i in np.flatnonzero(~(state.lengths_m >= MIN_ANCHOR_DISTANCE_M)):
        issues.append(
            Issue(f"cables[{i}]", "zero cable length at the home pose", robot.workspace.home_pose)
        )
    for i, cable in enumerate(robot.cables):
        path = f"cables[{i}]"
        winch, material = cable.winch, cable.winch.material
        t_max = model.t_max_N[i]
        if t_max >= material.breaking_load_N:
            issues.append(
                Issue(
                    f"{path}.tension_limits_N",
                    f"t_max {t_max:g} N is not below the "
                    f"breaking load {material.breaking_load_N:g} N",
                    t_max,
                )
            )
        elif t_max * MIN_SAFETY_FACTOR > material.breaking_load_N:
            issues.append(
                Issue(
                    f"{path}.tension_limits_N",
                    f"safety factor "
                    f"{material.breaking_load_N / t_max:.2f} below "
                    f"{MIN_SAFETY_FACTOR:g} (breaking load "
                    f"{material.breaking_load_N:g} N)",
                    t_max,
                    "warning",
                )
            )
        if winch.load_cell_range_N < t_max:
            issues.append(
                Issue(
                    f"{path}.winch.load_cell_range_N",
                    f"below t_max {t_max:g} N: the load cell saturates inside the tension box",
                    winch.load_cell_range_N,
                    "warning",
                )
            )
        ratio = 2.0 * winch.drum_radius_m / material.diameter_m
        need = MIN_BEND_RATIO[material.kind]
        if ratio < need:
            issues.append(
                Issue(
                    f"{path}.winch.drum_radius_m",
                    f"D/d = {ratio:.1f} below {need:g} for {material.kind} cable (bending fatigue)",
                    winch.drum_radius_m,
                    "warning",
                )
            )
        area = cross_section_m2(material.diameter_m)
        cable_mass = material.density_kg_m3 * area * state.lengths_m[i]
        if cable_mass > SAG_MASS_SHARE * model.mass_kg:
            issues.append(
                Issue(
                    path,
                    f"cable mass {cable_mass:.3g} kg at home is "
                    f"{100 * cable_mass / model.mass_kg:.0f} % of the platform mass "
                    f"(> {100 * SAG_MASS_SHARE:g} %): sag matters",
                    cable.name,
                    "warning",
                )
            )
    feasible = model.pose_feasible(model.home_pose)
    if not feasible.feasible:
        issues.append(
            Issue(
                "workspace.home_pose",
                "not wrench-feasible: no tensions within "
                f"the limits balance the wrench {np.round(feasible.worst_vertex, 3)}",
                robot.workspace.home_pose,
            )
        )
    touching = CableClearance(model).why_not(model.home_pose, np.ones(model.n_cables, bool))
    if touching is not None:
        issues.append(Issue("workspace.home_pose", touching, robot.workspace.home_pose))
    return issues


def home_sag_m(model: RobotModel, tensions_N: np.ndarray) -> np.ndarray:
    """Catenary mid-span sag (N,) of every cable at the home pose under ``tensions_N``."""
    state = inverse_kinematics(model.geometry, model.home_pose)
    g = float(np.linalg.norm(model.gravity_m_s2))
    spans = state.unit_vectors * state.lengths_m[:, None]
    sags = []
    for i, cable in enumerate(model.profile.cables):
        m = cable.winch.material
        weight = m.density_kg_m3 * cross_section_m2(m.diameter_m) * g
        sags.append(catenary_sag_m(float(tensions_N[i]), spans[i], weight))
    return np.array(sags)
