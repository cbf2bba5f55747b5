"""The emulator's hidden truth: the real robot differs from its profile by seeded errors.

The gateway only ever sees the profile; tests and calibration oracles read this record.
Anchor errors are uniform within ± ``anchor_error_m`` per coordinate (the profile's
``commissioning.anchor_survey_m``), encoder zero offsets uniform over a turn (an absolute
encoder is mounted at an arbitrary angle). At power-on the platform rests pretensioned near,
not at, the home pose (uniform within ± ``pose_error_m`` and ± ``angle_error_rad``: the
profile's parking tolerance); the cable lengths the gateway would assume from the profile's
home pose are therefore off by :meth:`simhw.physics.plant.Plant.length_offset_m`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gateway.model.kinematics import Geometry
from gateway.robot import RobotModel


@dataclass(frozen=True)
class Truth:
    """geometry: the true anchors; encoder offsets (N,) in rad at their shafts."""

    seed: int
    geometry: Geometry
    base_anchor_error_m: np.ndarray
    platform_anchor_error_m: np.ndarray
    motor_encoder_offset_rad: np.ndarray
    drum_encoder_offset_rad: np.ndarray
    initial_pose_error: np.ndarray
    """(dof,) where the platform rests at power-on, relative to the home pose."""

    @classmethod
    def draw(
        cls,
        model: RobotModel,
        seed: int,
        anchor_error_m: float | None = None,
        platform_error_m: float | None = None,
        pose_error_m: float | None = None,
        angle_error_rad: float | None = None,
    ) -> Truth:
        """A robot within the profile's tolerances (``commissioning``: the anchor survey
        and the parking pose) unless given."""
        c = model.profile.commissioning
        anchor_error_m = c.anchor_survey_m if anchor_error_m is None else anchor_error_m
        if platform_error_m is None:
            platform_error_m = c.platform_anchor_survey_m
        pose_error_m = c.parking_m if pose_error_m is None else pose_error_m
        angle_error_rad = c.parking_rad if angle_error_rad is None else angle_error_rad
        rng = np.random.default_rng(seed)
        geometry = model.geometry
        n, dim = geometry.base_anchors_m.shape
        base_err = rng.uniform(-anchor_error_m, anchor_error_m, size=(n, dim))
        platform_err = rng.uniform(-platform_error_m, platform_error_m, size=(n, dim))
        if not model.pattern.rotates:
            platform_err[:] = 0.0  # a point mass has one anchor point
        true = Geometry(
            model.pattern,
            geometry.base_anchors_m + base_err,
            geometry.platform_anchors_m + platform_err,
        )
        dof = model.pattern.dof
        pose_err = np.concatenate(
            (
                rng.uniform(-pose_error_m, pose_error_m, dim),
                rng.uniform(-angle_error_rad, angle_error_rad, dof - dim),
            )
        )
        return cls(
            seed=seed,
            geometry=true,
            base_anchor_error_m=base_err,
            platform_anchor_error_m=platform_err,
            motor_encoder_offset_rad=rng.uniform(0.0, 2 * math.pi, size=n),
            drum_encoder_offset_rad=rng.uniform(0.0, 2 * math.pi, size=n),
            initial_pose_error=pose_err,
        )

    @classmethod
    def exact(cls, model: RobotModel) -> Truth:
        """No errors at all: the robot is its profile (for physics tests)."""
        n, dim = model.geometry.base_anchors_m.shape
        zeros = np.zeros(n)
        return cls(
            0,
            model.geometry,
            np.zeros((n, dim)),
            np.zeros((n, dim)),
            zeros,
            zeros,
            np.zeros(model.pattern.dof),
        )
