"""The cycle's room for procedures (DESIGN §8): start the one asked for, step it every tick
with a :class:`~gateway.procedures.base.Context`, carry out what its step asks (cable
velocities, a hold pose, a move to a rest pose), publish its progress and report, and at
its end reference the lengths on what it found and take the pose over — or fault with its
reason. It knows the procedure interface, not any procedure's insides."""

from __future__ import annotations

import json
from collections import deque
from typing import TYPE_CHECKING, Any

import numpy as np

from drivers.protocol.cia402 import PowerState
from gateway.procedures.base import Context, Found, Outcome, Procedure, Progress
from gateway.safety.views import CableViews
from gateway.state import Mode

if TYPE_CHECKING:
    from gateway.handlers import Host


class ProcedureRunner:
    """The running procedure of one cycle and what procedures leave behind."""

    def __init__(self, host: Host) -> None:
        self.host = host
        self.active: Procedure | None = None
        self.held_pose: np.ndarray | None = None
        """Where a cable-mode procedure holds the platform (the distribution's pose)."""
        self.homed = False
        """The lengths are referenced on a found pose (homing), not the assumed home."""
        self.pose_known = False
        """The pose has been taken over since the lengths were referenced: the lengths
        place the platform, also after an estop's reset or a disable and enable (cable
        mode, the pose mode left)."""
        self.cumulative_creep_m = np.zeros(host.n)
        """(N,) creep since the geometric calibration (re-tension adds to it in place)."""
        self.reports: deque[dict[str, Any]] = deque(maxlen=16)
        """The reports of the last procedures, newest last."""
        self._still = False
        robot = host.model.profile
        self.limits = host.motion.pose_limits.scaled(robot.commissioning.speed_fraction)
        """Moves between rest poses: the commissioning share of the move limits."""
        self._progress: Progress | None = None
        self._then: Mode | None = None
        """The procedure's state once its cables are taut (it started from slack ones)."""

    def context(self, views: CableViews) -> Context:
        host = self.host
        fb, motion, winch = host.feedback, host.motion, host.estimator.winch
        assert fb is not None
        return Context(
            host.now,
            host.period_s,
            views.tension_N(host.degraded),
            host.tension.desired_N,
            views.tension_loadcell_N,
            winch.axial_stiffness_N / views.drum_length_m,
            host.active,
            motion.cable_limits.velocity,
            winch.length_per_rad_m * fb.drum_angle_rad[: host.n],
            views.drum_length_m,
            host.estimator.pose,
            motion.pose_cmd.position,
            self.distribution_pose(),
            motion.plan is None,
            self.homed,
            host.paths.run,
        )

    @property
    def still(self) -> bool:
        """The running procedure measures at rest: the lengths are held, no admittance."""
        return self.active is not None and self._still

    def distribution_pose(self) -> np.ndarray:
        """The commanded pose in pose mode; in cable mode where the procedure holds the
        platform, else the reference pose (until the pose is taken over, pretension holds
        the platform at the homing pose)."""
        motion = self.host.motion
        if motion.pose_mode:
            return motion.pose_cmd.position
        if self.held_pose is not None:
            return self.held_pose
        ref = self.host.estimator.ref
        assert ref is not None
        return ref.pose

    def start(self, procedure: Procedure, mode: Mode, why: str) -> str | None:
        """Run ``procedure`` (state ``mode``), or say why it cannot start."""
        host = self.host
        fb, views = host.feedback, host.views
        if fb is None or views is None:
            return "no cable views yet (the cycle has not ticked)"
        if not np.all(fb.state[: host.n][host.active] == PowerState.OPERATION_ENABLED):
            return "the winch drives are not all enabled yet"
        held, self.held_pose = self.held_pose, self._start_pose()
        refused = procedure.start(self.context(views))
        if refused is not None:
            self.held_pose = held
            return refused
        self.active, self._progress = procedure, None
        if not procedure.pose_mode:
            host.motion.pose_mode = False
        host.motion.plan = None
        slack = host.mode is Mode.ENABLED and mode is not Mode.PRETENSIONING
        self._then = mode if slack else None
        host.set_mode(Mode.PRETENSIONING if slack else mode, why)
        return None

    def _start_pose(self) -> np.ndarray | None:
        """Where a procedure starting now finds the platform: the commanded pose while it is
        held, the FK estimate once the pose is known, else None (the reference pose,
        :meth:`distribution_pose`). A cable-mode procedure distributes there: pretension
        after an estop's reset 0.3 m from home distributed at the reference pose, and its
        tension loop dragged the platform 9 cm towards it into a timeout fault."""
        motion = self.host.motion
        if motion.pose_mode:
            return motion.pose_cmd.position.copy()
        return self.host.estimator.pose.copy() if self.pose_known else None

    def step(self, views: CableViews, t_next: float) -> None:
        """Step the running procedure and carry out its step; at its end: done — the pose
        it found is referenced and taken over (cable mode) or held (pose mode); failed —
        fault with its message."""
        from gateway.handlers import fault_stop, take_pose_over

        host, procedure = self.host, self.active
        motion = host.motion
        assert procedure is not None
        if motion.pose_mode and motion.plan is not None and motion.plan.done(t_next):
            motion.plan = None
        step = procedure.step(self.context(views))
        self._still = step.still
        if step.goto is not None:
            motion.go_to(step.goto, self.limits)
        elif step.velocity_m_s is not None and not motion.pose_mode:
            motion.cable_velocity(step.velocity_m_s)
        if step.pose is not None:
            self.held_pose = step.pose
        if self._then is not None and step.taut:
            host.set_mode(self._then, f"{procedure.name}: every cable taut")
            self._then = None
        if step.progress is not None and step.progress != self._progress:
            self._progress = p = step.progress
            host.event("progress", f"{procedure.name}: step {p.step} of {p.of}: {p.what}")
        if step.outcome is Outcome.RUNNING:
            return
        self.active = None
        if step.report:
            self.reports.append(step.report)
            host.event("report", json.dumps(step.report))
        if step.outcome is Outcome.FAILED:
            fault_stop(host, step.message)
        elif step.found is not None:
            self._found(views, step.found)
            take_pose_over(host, views, step.message, step.found.pose)
        elif motion.pose_mode:
            motion.hold_here()
            host.set_mode(Mode.READY, step.message)
        else:
            take_pose_over(host, views, step.message)

    def _found(self, views: CableViews, found: Found) -> None:
        """Reference the lengths on what a procedure found, bumpless: the drives keep their
        setpoints, re-expressed on the new reference."""
        host = self.host
        fb, motion, estimator = host.feedback, host.motion, host.estimator
        assert fb is not None
        setpoint_rad = estimator.motor_angle_for(motion.cable_cmd.position)
        estimator.found(fb, found.pose, found.offsets_m)
        self.homed = found.homed
        motion.cable_cmd = motion.cable_cmd._replace(
            position=estimator.motor_unstretched_m(setpoint_rad)
        )
        if found.homed:  # located at rest: no motion, the trend carries on
            host.monitors.creep.restart()
