"""The control cycle (DESIGN §3): one tick at the profile rate, wiring the model, the
monitors, the state machine, the trajectories and the drives.

Each tick: exchange with the drives → cable views and FK estimate → monitors
(:mod:`gateway.supervision`) → reactions of the state machine → trajectory step
(:mod:`gateway.motion`, a running :mod:`gateway.procedures` object) → tension distribution
(:mod:`gateway.distribution`) → setpoints (:mod:`gateway.setpoints`, sent with the next
tick's SYNC, so the trajectory is sampled one period ahead). Every cable is commanded as an
unstretched length L0: in cable mode (enabled, procedures, cable jog) from a per-cable
ruckig plan, in pose mode (ready, moving, jogging, holding) from the pose.

Commands are validated (:mod:`gateway.commands`), checked against the state
(:mod:`gateway.state`) and against the profile, and never raise into the cycle. Telemetry
leaves through bounded queues; a full queue drops (counted), the tick never waits.
"""

from __future__ import annotations

import asyncio
import gc
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np

from drivers.bus import BusPort
from drivers.driver import Feedback, Setpoints, WinchDriver, first_feedback
from gateway.clock import LockstepLoop, TickCharge
from gateway.commands import Reply, parse
from gateway.distribution import Distribution
from gateway.estimate import Estimator
from gateway.handlers import (
    HANDLERS,
    check_enabled,
    check_path,
    on_overrun,
    react,
    take_pose_over,
)
from gateway.interpolation import DriveInterpolation
from gateway.model.holding import home_spread
from gateway.motion import Motion
from gateway.overload import OverloadWatch
from gateway.pathcheck import PathChecker
from gateway.payloadcheck import PayloadCheck
from gateway.poseframe import PoseFrame
from gateway.procedures.pretension import Locating, Pretension
from gateway.procedures.runner import ProcedureRunner
from gateway.profile.canplan import answer_window_s
from gateway.profile.schema import Robot
from gateway.records import Event, Outbox, TickRecord, Timing
from gateway.robot import RobotModel
from gateway.safety.comms import CommsMonitor, missing_fault_ticks
from gateway.safety.limits import MonitorLimits
from gateway.safety.verdict import Verdict
from gateway.safety.views import CableViews
from gateway.setpoints import CableSetpoints
from gateway.state import AT_REST, HANGING, PROCEDURES, Mode, refusal
from gateway.supervision import Causes, MonitorSet, Watch
from gateway.ticker import Ticker
from gateway.trajectory import Plan, Sample

_DRIVES_OFF = frozenset({Mode.CONFIGURED, Mode.UNCONFIGURED, Mode.ESTOP})
"""States without a distribution: the desired tensions are the measured ones."""


class Cycle:
    """The gateway: ``await configure()``, then ``await run()`` (or ``step()`` per tick)."""

    def __init__(
        self,
        model: RobotModel,
        driver: WinchDriver,
        ports: dict[str, BusPort] | None = None,
        rate_hz: float | None = None,
        queue_size: int = 1024,
    ) -> None:
        self.model = model
        self.robot = robot = model.profile
        self.control = robot.control
        self.driver = driver
        self.ports = ports or {}
        self.rate_hz = rate_hz or robot.can.cycle_rate_hz
        self.period_s = 1.0 / self.rate_hz
        self.answer_window_s = answer_window_s(robot, self.period_s)
        self.overload = OverloadWatch(self.period_s, robot.control.overload_share)
        self.n = n = model.n_cables
        self.dof = model.pattern.dof
        self._no_acceleration = np.zeros(self.dof)
        """q̈ (dof,) outside pose mode (shared: never changed)."""
        self.comms = CommsMonitor(
            [s.name for s in driver.specs],
            missing_fault_ticks(robot.can.feedback_timeout_s, self.rate_hz),
        )
        self.payload_kg = 0.0
        """The payload declared at the COM (:meth:`carry`)."""
        self.interpolation = DriveInterpolation(
            self.period_s, robot.can.extrapolation_s, driver.position_counts[:n]
        )
        """Where the drives' targets run between SYNCs (the winches' drum angles)."""
        self._furnish(model)
        self.causes = Causes()
        self.mode = Mode.UNCONFIGURED
        self.mode_why = "not configured yet"
        """Why the robot entered its mode (the last transition's reason)."""
        self.active = np.ones(n, dtype=bool)
        self.degraded = np.zeros(n, dtype=bool)
        self.setpoints = Setpoints.zeros(len(driver.specs))
        self.feedback: Feedback | None = None
        self.views: CableViews | None = None
        """The last tick's cable views."""
        self.ticks = 0
        self.now = 0.0
        self.lateness_s = 0.0
        self.overruns = 0
        self.timing = Timing()
        self.outbox = Outbox(queue_size)
        self.procedures = ProcedureRunner(self)
        """The running procedure (pretension, commissioning) and what procedures left."""
        self.calibration_source: Callable[[], Robot] | None = None
        """Reads the profile merged with its calibration record again (reload_calibration);
        None: this cycle was not started from a profile file."""
        self.after_stop = Mode.HOLDING
        self.enabling: tuple[asyncio.Future[Reply], float] | None = None
        self.payload_check: PayloadCheck | None = None
        """The last ``payload`` declared at rest, until the tensions have told of it."""
        self._stop = asyncio.Event()
        self.ticker: Ticker | None = None
        """The running (or last) ticker: lateness and overruns of the deadlines."""

    def _furnish(self, model: RobotModel, paths: PathChecker | None = None) -> None:
        """The rooms that hold the robot's geometry and calibration: built here, and again
        by :meth:`recalibrate`."""
        self.model = model
        self.limits = MonitorLimits.from_profile(model)
        spread = home_spread(model)
        self.estimator = Estimator(model, spread)
        self.paths = paths if paths is not None else PathChecker(model, self.limits)
        model.load_compiled()
        frame = self.frame = PoseFrame(model)
        self.motion = Motion(model, self.limits, self.paths, self.period_s)
        self.tension = Distribution(
            model, self.control, self.paths.inline, frame, self.period_s, spread
        )
        self.lengths = CableSetpoints(self.estimator, frame, self.period_s)
        self.monitors = MonitorSet(
            self.limits, self.estimator, self.comms, self.control.creep_window_s, self.period_s
        )
        locating = Locating(
            model.profile.commissioning,
            model.pattern.dim,
            model.pattern.dof,
            lambda: self.payload_kg,
        )
        self.pretension = Pretension(
            self.control, self.limits.names, self._unexplained_lift, locating
        )
        frame.payload_kg = self.motion.payload_kg = self.payload_kg
        self._g = float(np.linalg.norm(model.gravity_m_s2))
        self._up = -model.gravity_m_s2 / self._g
        """(dim,) the unit vector against gravity, and |g| (m/s²)."""

    def _unexplained_lift(self, pose: np.ndarray, tension_N: np.ndarray) -> float:
        """Upward force (N) of Aᵀt + w_ext at ``pose``: what the tensions (N,) hold beyond
        the platform and the declared payload (w_ext at rest)."""
        frame = self.frame
        rest = np.zeros(self.dof)
        residual = frame.state(pose).structure_matrix @ tension_N + frame.wrench(pose, rest)
        return float(residual[: self.model.pattern.dim] @ self._up)

    def _check_payload(self, views: CableViews) -> None:
        """One tick at rest of :attr:`payload_check`; at its end the hint, if any."""
        check = self.payload_check
        assert check is not None
        pose = self.motion.pose_cmd.position  # held (mm, mrad from the platform): its IK is at hand
        tension = np.where(self.active, views.tension_N(self.degraded), 0.0)
        check.add(self._unexplained_lift(pose, tension))
        if not check.done(self.now):
            return
        self.payload_check = None
        at = self.frame.state(pose).structure_matrix
        upward = np.abs(self._up @ at[: self.model.pattern.dim])
        limits = self.limits
        said = check.message(upward, tension, limits.capstan_fraction, limits.noise_band_N, self._g)
        if said is not None:
            self.event("command", said)

    def carry(self, payload_kg: float) -> None:
        """From now on the platform carries ``payload_kg`` at its COM: the distribution
        (ramped to it), the targets and the paths account for its weight and inertia."""
        self.payload_kg = self.frame.payload_kg = self.motion.payload_kg = payload_kg
        self.tension.ramp_in()

    def recalibrate(self, model: RobotModel, paths: PathChecker) -> np.ndarray:
        """At rest: the robot as calibrated from now on (``model``: its geometry and load
        cells; ``paths`` checks on it, its worker started). The reference's unstretched
        lengths are the cables' own — no geometry in them — so they stay, and the drives
        keep their setpoints; the pose is found again by FK on the new geometry and taken
        over, bumpless (the length offsets absorb the difference). The pose found (dof,)."""
        old_estimator, old_motion, old_paths = self.estimator, self.motion, self.paths
        fb = self.feedback
        assert fb is not None and old_estimator.ref is not None
        self._furnish(model, paths)
        old_paths.close()
        estimator = self.estimator
        estimator.ref = old_estimator.ref
        estimator.pose = estimator._previous_pose = old_estimator.pose.copy()
        self.motion.cable_cmd, self.motion.cmd_s = old_motion.cable_cmd, old_motion.cmd_s
        still = np.zeros(self.n)
        views = self.views = estimator.views(
            fb, still, still, self.tension.desired_N, self.active, self.degraded
        )
        take_pose_over(self, views, "calibration reloaded")
        return estimator.pose.copy()

    @property
    def pose_cmd(self) -> Sample:
        return self.motion.pose_cmd

    @property
    def cable_cmd(self) -> Sample:
        return self.motion.cable_cmd

    @property
    def plan(self) -> Plan | None:
        return self.motion.plan

    @property
    def tension_desired_N(self) -> np.ndarray:
        return self.tension.desired_N

    # ---- life cycle -------------------------------------------------------------------

    async def configure(self, timeout_s: float = 5.0) -> None:
        """Set up the drives (SDO), read them once, and take the lengths at the home pose."""
        loop = asyncio.get_running_loop()
        realtime = not isinstance(loop, LockstepLoop)
        if realtime:  # its spawn takes ~1 s of CPU: before the drives answer SYNCs, not during
            await loop.run_in_executor(None, self.paths.start_worker)
        await self.driver.start_up(self.period_s, timeout_s)
        if realtime:
            gc.collect()
            gc.freeze()  # start-up objects never scanned again: no 20 ms full collections
        # one SYNC grid from the first exchange on: the drives lock to its phase
        ticker = self.ticker = Ticker(self.period_s)

        async def next_sync() -> float:
            return (await ticker.wait()).deadline_s

        fb, self.now = await first_feedback(
            self.driver, self.setpoints, self.n, next_sync, self.period_s, timeout_s
        )
        self.estimator.tare(fb)
        self.feedback = fb
        self.motion.cmd_s = self.now
        self.estimator.reference(fb, self.model.home_pose)
        self.motion.hold_cables(self.as_read(fb))
        self.tension.hold(fb.tension_N[: self.n], self.active)
        self._write_setpoints()
        self.set_mode(Mode.CONFIGURED, "drives configured, lengths referenced at the home pose")

    async def run(self, ticks: int | None = None, charge: TickCharge | None = None) -> None:
        """Tick on absolute deadlines until :meth:`request_stop` (or ``ticks`` ticks);
        ``charge`` (lockstep only) makes each tick take simulated time, as on a slower
        machine."""
        loop = asyncio.get_running_loop()
        if charge is not None and not isinstance(loop, LockstepLoop):
            raise ValueError("charge: simulated compute time needs the lockstep loop")
        ticker = self.ticker = self.ticker or Ticker(self.period_s)
        ticker.resume(loop.time())
        self._stop.clear()
        done = 0
        while not self._stop.is_set() and (ticks is None or done < ticks):
            tick = await ticker.wait()
            self.lateness_s = tick.lateness_s
            self.overload.gap(tick.deadline_s, tick.missed)
            if tick.missed:
                self.overruns += 1
                on_overrun(self, tick.missed)
            record = await self.step(tick.deadline_s)
            if charge is not None:
                await asyncio.sleep(charge(record.compute_s - self.timing.last("exchange")))
            done += 1

    def request_stop(self) -> None:
        self._stop.set()

    async def shutdown(self, timeout_s: float = 2.0) -> None:
        self.paths.close()
        await self.driver.shutdown(timeout_s)
        gc.unfreeze()  # what configure() froze may be collected again
        self.set_mode(Mode.UNCONFIGURED, "drives shut down")

    # ---- telemetry --------------------------------------------------------------------

    def subscribe(self, size: int | None = None) -> asyncio.Queue[TickRecord | Event]:
        return self.outbox.subscribe(size)

    @property
    def events(self) -> deque[Event]:
        return self.outbox.events

    @property
    def dropped_records(self) -> int:
        return self.outbox.dropped

    def event(self, kind: str, message: str, verdict: Verdict | None = None) -> None:
        self.outbox.publish(Event(self.now, kind, message, verdict))

    def set_mode(self, mode: Mode, why: str) -> None:
        if mode is not self.mode:
            self.event("state", f"{self.mode.value} → {mode.value}: {why}")
            if mode not in PROCEDURES:  # stopped, faulted or done: the procedure ends
                self.procedures.active = None
            self.mode, self.mode_why = mode, why

    # ---- the tick -----------------------------------------------------------------------

    async def step(self, deadline_s: float | None = None) -> TickRecord:
        """One tick; ``deadline_s`` is its start on the loop clock (default now)."""
        loop = asyncio.get_running_loop()
        self.now = now = loop.time() if deadline_s is None else deadline_s
        t0 = time.perf_counter()
        self._catch_up(now)
        answers = max(now + 0.9 * self.period_s, loop.time() + self.answer_window_s)
        fb = await self.driver.exchange(self.setpoints, answers, now)
        following = self.mode not in _DRIVES_OFF
        self.interpolation.sent(self.setpoints.position[: self.n], now, following)
        self.motion.sent(now, following)
        self.estimator.tare(fb)
        self.feedback = fb
        t1 = time.perf_counter()
        motion = self.motion
        cable = motion.cable_cmd
        views = self.views = self.estimator.track(
            fb,
            cable.acceleration,
            self.tension.desired_N,
            self.active,
            self.degraded,
            self.mode in HANGING,
            self.payload_kg,
            motion.pose_cmd.acceleration if motion.pose_mode else self._no_acceleration,
        )
        if self.payload_check is not None and self.mode in AT_REST:
            self._check_payload(views)
        t2 = time.perf_counter()
        react(self, self._monitor(fb, views))
        t3 = time.perf_counter()
        self._advance(now + self.period_s, views)
        t4 = time.perf_counter()
        self.distribute(views)
        t5 = time.perf_counter()
        if self.mode is Mode.CONFIGURED or self.mode is Mode.UNCONFIGURED:
            motion.hold_cables(self.as_read(fb))
        elif motion.pose_mode:
            motion.cable_cmd = self.lengths.from_pose(
                motion.pose_cmd.position,
                motion.cmd_s,
                motion.cable_cmd,
                self.tension.desired_N,
                self.tension.admittance_m,
                self.active,
            )
        self._write_setpoints()
        t6 = time.perf_counter()
        self.timing.add((t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t6 - t5, t6 - t0))
        self.ticks += 1
        plan = motion.plan
        record = TickRecord(
            self.ticks,
            now,
            self.mode.value,
            motion.pose_cmd.position.copy(),
            motion.pose_cmd.velocity.copy(),
            self.estimator.platform_pose.copy(),
            motion.cable_cmd.position.copy(),
            self.tension.desired_N.copy(),
            views.tension_loadcell_N.copy(),
            views.fk_residual_m.copy(),
            self.active.copy(),
            self.degraded.copy(),
            plan.progress(now) if plan is not None else 1.0,
            t6 - t0,
            self.lateness_s,
        )
        self.outbox.publish(record)
        return record

    def _catch_up(self, sync_s: float) -> None:
        """Resume after missed deadlines: the setpoints were made for ``motion.cmd_s``; this
        tick's SYNC is on the grid again at ``sync_s``. Meanwhile the drives ran their
        targets on at their last rate for up to ``can.extrapolation_s``, then held
        (:class:`gateway.interpolation.DriveInterpolation`); the motion resumes from
        there (:meth:`Motion.resume`) — a stale target would send the drives back (0.5
        m/s, 3 periods at 200 Hz: 7.5 mm, kN on MN/m-class cables) — and in pose mode the
        admittance takes what the run-on added to the lengths law. Drives that are off
        ran nothing on: the command holds where it is (resumed from the lines of targets
        never followed, every tick of a machine skipping one deadline a tick commanded
        IPAnema's drums 6 mm off as they were enabled: 900 N)."""
        motion = self.motion
        ahead = sync_s - motion.cmd_s
        if (
            ahead <= 1e-9
            or self.mode in _DRIVES_OFF
            or self.feedback is None
            or self.estimator.ref is None
        ):
            return
        held = self.interpolation.ran_out(sync_s)
        drives_m = self.lengths.lengths_of(self.interpolation.at(sync_s))
        at_pose = motion.resume(sync_s, held, drives_m)
        if motion.pose_mode:
            motion.cable_cmd, off_m = self.lengths.resume(
                at_pose,
                motion.pose_cmd.position,
                drives_m,
                self.tension.desired_N,
                motion.cable_cmd.acceleration,
            )
            self.tension.take_run_on(off_m, self.active)
        self.lengths.command_s = sync_s
        self._write_setpoints()

    def as_read(self, fb: Feedback) -> np.ndarray:
        """Unstretched lengths (N,) where the motor encoders say the drums are."""
        return self.estimator.motor_unstretched_m(fb.position[: self.n])

    # ---- monitors and reactions ---------------------------------------------------------

    def _monitor(self, fb: Feedback, views: CableViews) -> list[Verdict]:
        bus_events = [e for port in self.ports.values() for e in port.drain_events()]
        motion = self.motion
        watch = Watch(
            self.mode,
            motion.pose_mode,
            motion.jog_cable is not None,
            motion.still(self.now, self.lengths.planned_rate_m_s),
            self.tension.desired_N,
            self.tension.admittance_m,
            self.active,
            self.degraded,
            lambda: self.frame.parity(motion.pose_cmd.position, self.active),
            lambda: self.frame.jacobian(motion.pose_cmd.position),
        )
        return self.monitors.update(fb, views, self.driver.drain_events(), bus_events, watch)

    def begin_stop(self, why: str, then: Mode) -> None:
        """Come to rest (state stopping), then go to ``then``."""
        self.motion.stop()
        self.after_stop = then
        self.set_mode(Mode.STOPPING, why)

    # ---- trajectories ----------------------------------------------------------------------

    def _advance(self, t_next: float, views: CableViews) -> None:
        motion, mode = self.motion, self.mode
        if self.enabling is not None:
            check_enabled(self)
        if mode is Mode.PLANNING:
            check_path(self)
        if mode is Mode.JOGGING and self.now > motion.jog_until_s:
            self.begin_stop("jog not renewed (dead man)", Mode.HOLDING)
        motion.sample(t_next)
        if mode in PROCEDURES and self.procedures.active is not None:
            self.procedures.step(views, t_next)
            return
        if motion.pose_mode:
            if motion.plan is None:
                return
            if self.mode is Mode.JOGGING:
                why = motion.jog_guard(self.active)
                if why is not None:
                    self.begin_stop(f"jog would leave the accepted workspace: {why}", Mode.HOLDING)
            if motion.plan.done(t_next) and self.mode is not Mode.JOGGING:
                motion.plan = None
                if self.mode in (Mode.MOVING, Mode.STOPPING):
                    self.set_mode(self.after_stop, "motion done")
            return
        if motion.jog_cable is not None:
            why = motion.cable_jog_limit(views.tension_loadcell_N, self.active)
            if why is not None:
                self.begin_stop(why, Mode.HOLDING)
        plan = motion.cable_plan
        if plan is not None and plan.done(t_next) and self.mode is Mode.STOPPING:
            motion.cable_plan = None
            if self.after_stop is Mode.HOLDING:  # a cable jog from a known pose ended:
                # the lengths moved the platform; the pose is found again (bumpless)
                take_pose_over(self, views, "cable jog done")
            else:
                self.set_mode(self.after_stop, "motion done")

    # ---- tension distribution and setpoints -------------------------------------------

    def distribute(self, views: CableViews) -> None:
        """The desired tensions, then one admittance step (pose mode). Until the pose is
        taken over (pretension) the targets hold the platform at the homing pose: chasing
        the estimate while the cables still move let them rotate the platform away in real
        time (2.7° and cables at t_max, room at 200 Hz)."""
        motion, tension = self.motion, self.tension
        if self.mode in _DRIVES_OFF:
            tension.hold(views.tension_N(self.degraded), self.active)
            return
        if self.mode is Mode.ENABLED:
            tension.keep(self.active)
            return
        pose_mode = motion.pose_mode
        pose = self.procedures.distribution_pose()
        accel = motion.pose_cmd.acceleration if pose_mode else np.zeros(self.dof)
        sample = tension.update(self.now, pose, accel, self.active, pose_mode)
        if sample is not None:
            wfw = self.monitors.wfw
            react(self, wfw.update(self.now, sample.feasible, sample.margin_N, sample.reason))
        if pose_mode and not self.procedures.still:
            tension.admit(views.tension_N(self.degraded), self.active & ~self.degraded)

    def _write_setpoints(self) -> None:
        m = self.motion
        self.lengths.write(self.setpoints, m.cable_cmd, self.tension.feedforward_N, self.active)

    # ---- commands ---------------------------------------------------------------------

    async def command(self, name: str, payload: dict[str, Any] | None = None) -> Reply:
        """Validate and carry out one command; a move replies once its path is checked."""
        parsed = parse(name, payload)
        if isinstance(parsed, str):
            return self._reply(name, Reply(False, parsed))
        why = refusal(name, self.mode, self.mode_why)
        if why is not None:
            return self._reply(name, Reply(False, why))
        result = HANDLERS[name](self, parsed)
        if isinstance(result, asyncio.Future):
            return self._reply(name, await result)
        return self._reply(name, result)

    def _reply(self, name: str, reply: Reply) -> Reply:
        said = "ok" if reply.ok else reply.error
        self.event("command", said if said.startswith(f"{name}: ") else f"{name}: {said}")
        return reply

    # ---- read-outs -----------------------------------------------------------------------

    def diagnostics(self) -> dict[str, Any]:
        """Cycle timing and counters (for diag/cycle)."""
        return {
            "ticks": self.ticks,
            "overruns": self.overruns,
            "dropped_records": self.dropped_records,
            "missed_frames": self.monitors.comms.missed_frames,
            "timing": self.timing.stats_us(),
        }
