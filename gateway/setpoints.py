"""Pose → cable commands → drive setpoints (DESIGN §3.5).

In pose mode each cable is commanded as an unstretched length
L0 = l(pose)/(1 + t_d/EA) + offset − creep + admittance, the offset fixed when pose mode is
entered so that the switch is bumpless (it absorbs what homing got wrong). The drives get
the drum angle of L0, the torque feed-forward τ = r·t_d/g_capstan(v) + J·a/r, and the
level-wind position of that drum angle.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from drivers.driver import Setpoints
from gateway.estimate import Estimator
from gateway.model.cable import capstan_gain, unstretched_length_m
from gateway.poseframe import PoseFrame
from gateway.trajectory import Sample


@njit(cache=True)
def command_rates(
    planned: np.ndarray,
    admittance_m: np.ndarray,
    active: np.ndarray,
    previous_m: np.ndarray,
    planned_last: np.ndarray,
    planned_rate_last: np.ndarray,
    has_last: bool,
    dt: float,
    accel_limit: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per cable (N,): the L0 target (the plan plus the admittance of an active cable),
    its rate since ``previous_m`` over ``dt``, the plan's own rate, and the plan's
    acceleration clipped at ``accel_limit`` (0 for a dropped cable)."""
    n = planned.shape[0]
    target, rate = np.empty(n), np.empty(n)
    planned_rate, accel = np.zeros(n), np.zeros(n)
    for i in range(n):
        target[i] = planned[i] + (admittance_m[i] if active[i] else 0.0)
        rate[i] = (target[i] - previous_m[i]) / dt
        if has_last:
            planned_rate[i] = (planned[i] - planned_last[i]) / dt
        if active[i]:
            a = (planned_rate[i] - planned_rate_last[i]) / dt
            accel[i] = min(max(a, -accel_limit[i]), accel_limit[i])
    return target, rate, planned_rate, accel


@njit(cache=True)
def drive_setpoints(
    position_m: np.ndarray,
    velocity_m_s: np.ndarray,
    accel_m_s2: np.ndarray,
    desired_N: np.ndarray,
    active: np.ndarray,
    constants: np.ndarray,
    reference: np.ndarray,
    level_wind_ref_m: np.ndarray,
    position_out: np.ndarray,
    torque_out: np.ndarray,
) -> None:
    """Into the setpoint arrays (M,), winches then level winds: the motor-side drum angle
    θ = θ_ref + (L0 − L0_ref)/ρ, the feed-forward τ = J·g/ρ·a − (t_d/g_capstan(v))·ρ/g
    (0 for a dropped cable), the carriage at its homing place + (θ − θ_ref)·p/2π.
    ``constants``/``reference``: :attr:`WinchConstants.packed`, :attr:`Reference.packed`."""
    n = position_m.shape[0]
    for i in range(n):
        drum = reference[2, i] + (position_m[i] - reference[0, i]) / constants[3, i]
        position_out[i] = drum
        t_winch = desired_N[i] / capstan_gain(velocity_m_s[i], constants[0, i])
        torque_out[i] = constants[1, i] * accel_m_s2[i] - t_winch * constants[2, i]
        if not active[i]:
            torque_out[i] = 0.0
        if n + i < position_out.shape[0]:
            position_out[n + i] = level_wind_ref_m[i] + (drum - reference[2, i]) * constants[5, i]
            torque_out[n + i] = 0.0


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
        # numba loads the compiled code on its first call: now, not in a tick
        zeros, mask = np.zeros(n), np.zeros(n, dtype=bool)
        command_rates(zeros, zeros, mask, zeros, zeros, zeros, False, period_s, zeros)
        out = np.zeros(2 * n)
        drive_setpoints(
            zeros,
            zeros,
            zeros,
            zeros,
            mask,
            self.w.packed,
            self.w.packed[:3],
            zeros,
            out,
            out.copy(),
        )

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

    def resume(
        self,
        at_pose: np.ndarray,
        next_pose: np.ndarray,
        drives_m: np.ndarray,
        desired_N: np.ndarray,
        acceleration: np.ndarray,
    ) -> tuple[Sample, np.ndarray]:
        """After missed deadlines: the drives ran on to the L0 ``drives_m`` (N,) while the
        pose's line ran to ``at_pose``, and the pose command goes on to ``next_pose``
        (dof,). The L0 command goes on from the drives by the law's own increment between
        the two poses (the lengths' and the pose's lines run at rates of different ticks
        through gaps back to back: their difference grew to 20 µm in 0.1 s of them at
        0.5 m/s, carried as a tension error); returns it (N,), with ``acceleration``, and
        what the drives are off the law at ``at_pose`` (N,), which the admittance takes."""
        law_at = self.planned_at(at_pose, desired_N)
        planned = self.planned_at(next_pose, desired_N)
        step = planned - law_at
        self._planned_m, self._planned_rate = planned, step / self.period_s
        return Sample(drives_m + step, step / self.period_s, acceleration), drives_m - law_at

    @property
    def planned_rate_m_s(self) -> np.ndarray:
        """(N,) the planned L0's rate of the last pose-mode command (m/s, no admittance)."""
        return self._planned_rate

    def lengths_of(self, drum_rad: np.ndarray) -> np.ndarray:
        """L0 (N,) of the winches' drum-angle setpoints (N,): the inverse of
        θ = θ_ref + (L0 − L0_ref)/ρ under today's reference."""
        ref = self.estimator.ref
        assert ref is not None
        return ref.packed[0] + (drum_rad - ref.packed[2]) * self.w.packed[3]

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
        # ticks — it must not turn into a tether when the platform moves on without it.
        # Rates over the time between the two commands: a period, less what a late SYNC's
        # catch-up already took of it. A step of the distribution (a break's redistribution
        # moves L0 by ~1 mm in a tick: 1,000 m/s² at 1 kHz) asks the rotor only what a
        # servo can give.
        dt = command_s - self.command_s
        if not dt > 1e-6:
            dt = self.period_s
        self.command_s = command_s
        last = self._planned_m
        target, rate, planned_rate, accel = command_rates(
            planned,
            admittance_m,
            active,
            previous.position,
            planned if last is None else last,
            self._planned_rate,
            last is not None,
            dt,
            self.w.accel_limit_m_s2,
        )
        self._planned_m, self._planned_rate = planned, planned_rate
        return Sample(target, rate, accel)

    def write(self, sp: Setpoints, cmd: Sample, desired_N: np.ndarray, active: np.ndarray) -> None:
        """Drum angles, torque feed-forward and level-wind positions into ``sp`` for the
        next SYNC (winches first, then their level winds)."""
        ref = self.estimator.ref
        assert ref is not None
        drive_setpoints(
            cmd.position,
            cmd.velocity,
            cmd.acceleration,
            desired_N,
            active,
            self.w.packed,
            ref.packed,
            ref.level_wind_m,
            sp.position,
            sp.torque_ff_Nm,
        )
