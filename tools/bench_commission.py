"""`cdpr-gateway bench commission`: every procedure against the emulator in lockstep, its
wall and simulated time, and its result scored on the emulator's truth.

Held-out poses (seeded, drawn as the tour draws them) are visited three times: referenced at
the assumed home pose after pretension with the platform parked within ±5 mm of home (what
the gateway did before commissioning), homed from anywhere in the homing box on the
profile's geometry, and homed on the calibrated geometry at the next start; the true pose
error at each is the calibration's figure of merit.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gateway.profile.calibration import apply
from gateway.profile.schema import Robot
from gateway.robot import RobotModel
from simhw.faults import FAULT
from simhw.physics.truth import Truth
from simhw.tour import draw_targets
from tools.commission import Session, commission, update_record

LOADCELL_OFFSETS_N = (12.0, -8.0)
"""Injected into the first two cells for the load-cell calibration."""
CREEP_M_PER_H, CREEP_HOLD_S = 0.24, 15.0
"""1 mm of creep on every cable before re-tension."""


def _timing(session: Session) -> dict[str, Any]:
    return {"timings": session.timings, "verdicts": session.verdicts}


PLATFORM_DESIGN = {"poses": 40, "angle_rad": 0.15, "platform": True}
"""The calibration with the platform anchors: more poses, larger rotations."""


def bench_commission(
    robot: Robot, seed: int = 1, held_out: int = 50, platform: bool = False
) -> dict[str, Any]:
    """The figures of every procedure on ``robot`` (the profile as surveyed); ``platform``:
    the calibration identifies the platform anchors too (:data:`PLATFORM_DESIGN`)."""
    targets = draw_targets(robot, held_out, np.random.default_rng(seed + 1000), 0.05)
    out: dict[str, Any] = {"profile": robot.name, "rate_hz": robot.can.cycle_rate_hz}
    out["seed"], out["held_out_poses"] = seed, held_out
    if held_out:  # as before commissioning: parked within ±5 mm of home, taken to be there
        parked = Truth.draw(RobotModel.from_profile(robot), seed)
        baseline = commission(robot, "home", seed, home_first=False, held_out=targets, truth=parked)
        out["held_out_assumed_home"] = baseline.truth["held_out"]
    home = commission(robot, "home", seed, held_out=targets or None)
    out["home"] = {**_timing(home), "truth": home.truth}
    cal = commission(robot, "calibrate", seed, payload=PLATFORM_DESIGN if platform else None)
    out["calibrate"] = {
        **_timing(cal),
        "anchors": cal.truth["anchors"],
        "condition": cal.reports[-1]["condition"],
        "rest_poses": cal.reports[-1]["rest_poses"],
        "residual_rms_m": cal.reports[-1]["residual_rms_m"],
    }
    calibrated = apply(robot, update_record(None, robot, cal.reports[-1]))
    again = commission(calibrated, "home", seed, surveyed=robot, held_out=targets or None)
    out["home_calibrated"] = {**_timing(again), "truth": again.truth}
    names = [c.name for c in robot.cables]
    injected = dict(zip(names, LOADCELL_OFFSETS_N, strict=False))
    faults = [
        FAULT.validate_python({"kind": "loadcell_offset", "cable": c, "offset_N": v})
        for c, v in injected.items()
    ]
    cells = commission(calibrated, "loadcells", seed, faults=faults, surveyed=robot)
    found = cells.reports[-1]["offset_N"]
    out["loadcells"] = {
        **_timing(cells),
        "offset_error_N": max(abs(found[c] - injected.get(c, 0.0)) for c in names),
        "bad": cells.reports[-1]["bad"],
    }
    creep = commission(
        calibrated,
        "retension",
        seed,
        creep_m_per_h=CREEP_M_PER_H,
        creep_hold_s=CREEP_HOLD_S,
        surveyed=robot,
    )
    measured = np.array(list(creep.reports[-1]["creep_m"].values()))
    true = CREEP_M_PER_H * CREEP_HOLD_S / 3600.0
    out["retension"] = {
        **_timing(creep),
        "true_creep_m": true,
        "creep_error_m": float(np.max(np.abs(measured - true))),
        "truth": creep.truth["after_retension"],
    }
    return out
