"""Pose → cable commands → drive setpoints (DESIGN §3.5).

In pose mode each cable is commanded as an unstretched length
L0 = l(pose)/(1 + t_d/EA) + offset − creep + admittance, the offset fixed when pose mode is
entered so that the switch is bumpless (it absorbs what homing got wrong). The drives get
the drum angle of L0, the torque feed-forward τ = r·t_d/g_capstan(v) + J·a/r, and the
level-wind position of that drum angle.
"""

from __future__ import annotations

import numpy as np

from drivers.driver import Setpoints
from gateway.estimate import Estimator
from gateway.model.cable import unstretched_length_m
from gateway.poseframe import PoseFrame
from gateway.trajectory import Sample


class CableSetpoints:
    """The pose-mode length law and the drive setpoints it makes."""

    def __init__(self, estimator: Estimator, frame: PoseFrame, period_s: float) -> None:
        n = estimator.n
        self.estimator = estimator
        self.w = estimator.winch
        self.frame = frame
        self.period_s = period_s
        self.offset_m = np.zeros(n)
        self.creep_offset_m = np.zeros(n)
        """Compensation the re-tension tool sets (m, subtracted from L0)."""
        self._planned_m: np.ndarray | None = None
        """Last L0 command without the admittance (None: pose mode just entered)."""
        self._planned_rate = np.zeros(n)
        self.command_s = -np.inf
        """The time the last pose → cable command was made for."""

    def unstretched_for(self, pose: np.ndarray, tension_N: np.ndarray) -> np.ndarray:
        """L0 (N,) of cables at ``pose`` carrying ``tension_N``: l/(1 + t/EA)."""
        lengths = self.frame.state(pose).lengths_m
        return unstretched_length_m(lengths, tension_N, self.w.axial_stiffness_N)

    def planned_at(self, pose: np.ndarray, desired_N: np.ndarray) -> np.ndarray:
        """L0 (N,) the plan asks for at ``pose``: l/(1 + t/EA) + offset − creep."""
        return self.unstretched_for(pose, desired_N) + self.offset_m - self.creep_offset_m

    def take_over(self, cable_m: np.ndarray, pose: np.ndarray, desired_N: np.ndarray) -> None:
        """Enter pose mode bumplessly: the offset makes the law give ``cable_m`` (N,) at
        ``pose``."""
        self._planned_m, self._planned_rate = None, np.zeros_like(cable_m)
        self.offset_m = np.zeros_like(cable_m)
        self.offset_m = cable_m - self.unstretched_for(pose, desired_N)

    def resume(self, pose: np.ndarray, desired_N: np.ndarray, held: bool) -> None:
        """After missed deadlines the planned lengths restart from ``pose`` (at rest if the
        drives ``held``)."""
        if self._planned_m is not None:
            self._planned_m = self.planned_at(pose, desired_N)
            if held:
                self._planned_rate = np.zeros_like(self._planned_rate)

    def from_pose(
        self,
        pose: np.ndarray,
        command_s: float,
        previous: Sample,
        desired_N: np.ndarray,
        admittance_m: np.ndarray,
        active: np.ndarray,
    ) -> Sample:
        """The L0 command (N,) for ``pose`` at ``command_s`` and its rate (finite
        differences); the acceleration (torque feed-forward, torque view) from the planned
        part only — the admittance's own steps are a correction the servo smooths, and their
        second difference, ~2 m/s² per 50 µm step at 200 Hz, would put ~20 N of
        rotor-inertia noise on the views."""
        planned = self.planned_at(pose, desired_N)
        # a dropped cable follows the pose at zero tension (its desired tension is 0): if it
        # was taken for broken but is intact — slack in a fast move looks the same for two
        # ticks — it must not turn into a tether when the platform moves on without it
        target = planned + np.where(active, admittance_m, 0.0)
        # over the time between the two commands: a period, less what a late SYNC's
        # catch-up already took of it
        dt = command_s - self.command_s
        if not dt > 1e-6:
            dt = self.period_s
        self.command_s = command_s
        rate = (target - previous.position) / dt
        planned_rate = (
            np.zeros_like(planned) if self._planned_m is None else (planned - self._planned_m) / dt
        )
        # a step of the distribution (a break's redistribution moves L0 by ~1 mm in a
        # tick: 1,000 m/s² at 1 kHz) asks the rotor only what a servo can give
        limit = self.w.accel_limit_m_s2
        accel = np.where(
            active, ((planned_rate - self._planned_rate) / dt).clip(-limit, limit), 0.0
        )
        self._planned_m, self._planned_rate = planned, planned_rate
        return Sample(target, rate, accel)

    def write(self, sp: Setpoints, cmd: Sample, desired_N: np.ndarray, active: np.ndarray) -> None:
        """Drum angles, torque feed-forward and level-wind positions into ``sp`` for the
        next SYNC (winches first, then their level winds)."""
        ref = self.estimator.ref
        assert ref is not None
        n, w = desired_N.size, self.w
        drum = self.estimator.motor_angle_for(cmd.position)
        t_winch = desired_N / w.capstan_gain(cmd.velocity)
        sp.position[:n] = drum
        sp.torque_ff_Nm[:n] = np.where(active, w.winch_torque_Nm(t_winch, cmd.acceleration), 0.0)
        sp.position[n:] = ref.level_wind_m + w.level_wind_m(drum, ref.motor_rad)
        sp.torque_ff_Nm[n:] = 0.0
