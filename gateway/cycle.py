"""The control cycle (DESIGN §3): one tick at the profile rate, wiring the model, the
monitors, the state machine, the trajectories and the drives.

Each tick: exchange with the drives → cable views and FK estimate → monitors → reactions
of the state machine → trajectory step → tension distribution → setpoints (sent with the
next tick's SYNC, so the trajectory is sampled one period ahead). The cycle commands every
cable as an unstretched length L0, in one of two modes:

* cable mode (enabled, pretensioning, cable jog): L0 follows a per-cable ruckig plan;
* pose mode (ready, moving, jogging, holding): L0 = l(pose)/(1 + t/EA) + offset − creep
  − admittance, the offset fixed when pose mode is entered so that the switch is bumpless
  (it absorbs what homing got wrong).

Commands are validated (:mod:`gateway.commands`), checked against the state
(:mod:`gateway.state`) and against the profile, and never raise into the cycle. Telemetry
leaves through bounded queues; a full queue drops (counted), the tick never waits.
"""

from __future__ import annotations

import asyncio
import gc
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from drivers.bus import BusEvent, BusPort
from drivers.driver import Feedback, PowerTarget, Setpoints, StartupError, WinchDriver
from drivers.protocol.cia402 import PowerState
from gateway.clock import LockstepLoop, TickCharge
from gateway.commands import Jog, MoveTo, Reply, parse
from gateway.estimate import Estimator
from gateway.model.cable import unstretched_length_m
from gateway.model.forward import forward_kinematics
from gateway.model.kinematics import CableState, inverse_kinematics, length_jacobian
from gateway.model.statics import pose_statics
from gateway.model.tension import QPDistributor, TensionResult, closed_form_distribution
from gateway.model.workspace import nearest_feasible_position
from gateway.pathcheck import PathChecker, PathRequest, PathVerdict
from gateway.procedures.base import Context, Outcome, Procedure
from gateway.procedures.pretension import Pretension
from gateway.records import STAGES, Event, TickRecord, Timing
from gateway.robot import RobotModel
from gateway.safety.comms import CommsMonitor, missing_fault_ticks
from gateway.safety.creep import CreepEstimator
from gateway.safety.limits import MonitorLimits
from gateway.safety.monitors import (
    BreakMonitor,
    EncoderMonitor,
    FkResidualMonitor,
    LevelWindMonitor,
    LoadCellMonitor,
    SnagMonitor,
    TensionBoundsMonitor,
    WfwMonitor,
)
from gateway.safety.verdict import Severity, Verdict
from gateway.safety.views import CableViews
from gateway.state import AT_REST, POWERED, Mode, refusal
from gateway.supervision import Causes
from gateway.ticker import Ticker
from gateway.trajectory import Limits, Plan, Planner, Sample, hold_plan

#: States in which the cables are known to be tensioned (monitors of tension armed).
TENSIONED = frozenset(
    {
        Mode.PRETENSIONED,
        Mode.READY,
        Mode.PLANNING,
        Mode.MOVING,
        Mode.JOGGING,
        Mode.HOLDING,
        Mode.STOPPING,
    }
)
WFW_MARGIN_PERIOD_S = 0.1
"""Time between evaluations of the WFW margin (a second QP, ~60 µs: every 10th tick put it
in the tick's p99); a warning, it changes over a move, not a tick; an infeasible
distribution is reported at once."""
TENSION_SLEW_S = 0.2
"""Time a distribution that comes back after infeasible poses takes at the least to cross
a cable's whole box."""
STILL_M_S = 0.005
"""A cable (m/s) or pose axis (m/s, rad/s) commanded slower than this is still (load cell
vs torque compared)."""


@dataclass
class _PendingMove:
    request: PathRequest
    verdict: asyncio.Future[PathVerdict]
    reply: asyncio.Future[Reply]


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
        self.n = n = model.n_cables
        self.dof = model.pattern.dof
        self.limits = MonitorLimits.from_profile(model)
        self.estimator = Estimator(model)
        self.w = self.estimator.winch
        self.pose_limits = Limits.for_pose(model.pattern, self.control.move_limits)
        cable_limits = [c.winch.limits for c in robot.cables]
        self.cable_limits = Limits(
            np.array([x.velocity_m_s for x in cable_limits]),
            np.array([x.acceleration_m_s2 for x in cable_limits]),
            np.array([x.jerk_m_s3 for x in cable_limits]),
        )
        self.pose_planner, self.cable_planner = Planner(self.dof), Planner(n)
        self.paths = PathChecker(model, self.limits)
        self.t_low_N, self.t_high_N = self.paths.inline.t_low_N, self.paths.inline.t_high_N
        self._td = QPDistributor(self.dof, self.t_low_N, self.t_high_N)
        self._margin_due_s = -np.inf
        """When the WFW margin is next evaluated (loop time)."""
        _load_compiled_kinematics(model)
        self._checker = self.paths.inline.qp
        self.t_ref_N = model.t_min_N + 0.1 * (model.t_max_N - model.t_min_N)
        axis_names = [s.name for s in driver.specs]
        self.comms = CommsMonitor(
            axis_names, missing_fault_ticks(robot.can.feedback_timeout_s, self.rate_hz)
        )
        self.bounds = TensionBoundsMonitor(self.limits)
        self.snags = SnagMonitor(self.limits)
        self.breaks = BreakMonitor(self.limits)
        self.encoders = EncoderMonitor(self.limits)
        self.loadcells = LoadCellMonitor(self.limits)
        self.level_winds = LevelWindMonitor(self.limits)
        self.residuals = FkResidualMonitor(self.limits)
        self.wfw = WfwMonitor(self.limits)
        self.creep = CreepEstimator(self.limits, self.control.creep_window_s)
        self.causes = Causes()
        self.mode = Mode.UNCONFIGURED
        self.active = np.ones(n, dtype=bool)
        self.degraded = np.zeros(n, dtype=bool)
        self.offset_m = np.zeros(n)
        self.creep_offset_m = np.zeros(n)
        """Compensation the re-tension tool sets (m, added to the unstretched length)."""
        self.admittance_m = np.zeros(n)
        self.pose_mode = False
        self.pose_cmd = Sample(model.home_pose.copy(), np.zeros(self.dof), np.zeros(self.dof))
        self.cable_cmd = Sample(np.zeros(n), np.zeros(n), np.zeros(n))
        self.plan: Plan | None = None
        self.cable_plan: Plan | None = None
        self.tension_desired_N = np.zeros(n)
        self._tension_slew_N = (model.t_max_N - model.t_min_N) / TENSION_SLEW_S
        """(N,) the fastest the desired tensions change back from a held distribution."""
        self._slewing = False
        """The distribution was infeasible: ramp it back in."""
        self.td: TensionResult | None = None
        self.setpoints = Setpoints.zeros(len(driver.specs))
        self.feedback: Feedback | None = None
        self.views: CableViews | None = None
        """The last tick's cable views."""
        self.ticks = 0
        self.now = 0.0
        self.lateness_s = 0.0
        self.overruns = 0
        self.timing = Timing()
        self.events: deque[Event] = deque(maxlen=10_000)
        self._subscribers: list[asyncio.Queue[TickRecord | Event]] = []
        self.dropped_records = 0
        self.queue_size = queue_size
        self._pending: _PendingMove | None = None
        self._jog_until = 0.0
        self._jog_cable: int | None = None
        self.procedure: Procedure | None = None
        """The running commissioning procedure (stepped while pretensioning)."""
        self._pretension = Pretension(self.control, self.limits.names)
        self._after_stop = Mode.HOLDING
        self._stop = asyncio.Event()
        self._ik: tuple[bytes, CableState, np.ndarray] | None = None
        self._all_still, self._none_still = np.ones(n, dtype=bool), np.zeros(n, dtype=bool)
        self._all_still.flags.writeable = self._none_still.flags.writeable = False
        self._planned_m: np.ndarray | None = None
        """Last L0 command without the admittance (None: pose mode just entered)."""
        self._planned_rate = np.zeros(n)
        self._cable_cmd_s = -np.inf
        """The time (``_cmd_s``) the last pose → cable command was made for."""
        self.ticker: Ticker | None = None
        self._cmd_s = 0.0
        """The time the current pose/cable command samples are for (the last tick's
        t + period): a plan continuing from them starts there, or it jumps a period."""
        """The running (or last) ticker: lateness and overruns of the deadlines."""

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
        fb = await self._first_feedback(timeout_s)
        self._cmd_s = self.now
        self.estimator.reference(fb, self.model.home_pose)
        self.cable_cmd = Sample(self._as_read(fb), np.zeros(self.n), np.zeros(self.n))
        self.tension_desired_N = np.nan_to_num(fb.tension_N[: self.n])
        self._write_cable_setpoints(fb)
        self._set_mode(Mode.CONFIGURED, "drives configured, lengths referenced at the home pose")

    async def _first_feedback(self, timeout_s: float) -> Feedback:
        """Exchange (setpoints held) until every axis has reported its position and every
        winch its drum angle and tension; raises StartupError naming the silent ones."""
        loop = asyncio.get_running_loop()
        n, end = self.n, loop.time() + timeout_s
        while True:
            self.now = loop.time()
            fb = await self.driver.exchange(self.setpoints, self.now + 0.9 * self.period_s)
            self.feedback = fb
            seen = np.isfinite(fb.position)
            seen[:n] &= np.isfinite(fb.drum_angle_rad[:n]) & np.isfinite(fb.tension_N[:n])
            if seen.all():
                return fb
            if loop.time() > end:
                names = [s.name for s, ok in zip(self.driver.specs, seen, strict=True) if not ok]
                raise StartupError(
                    f"no feedback within {timeout_s:g} s from {', '.join(names)} after start-up"
                )
            await asyncio.sleep(self.period_s)

    async def run(self, ticks: int | None = None, charge: TickCharge | None = None) -> None:
        """Tick on absolute deadlines until :meth:`request_stop` (or ``ticks`` ticks);
        ``charge`` (lockstep only) makes each tick take simulated time, as on a slower
        machine."""
        if charge is not None and not isinstance(asyncio.get_running_loop(), LockstepLoop):
            raise ValueError("charge: simulated compute time needs the lockstep loop")
        self.ticker = ticker = Ticker(self.period_s)
        self._stop.clear()
        done = 0
        while not self._stop.is_set() and (ticks is None or done < ticks):
            tick = await ticker.wait()
            self.lateness_s = tick.lateness_s
            if tick.missed:
                self.overruns += 1
                self._on_overrun(tick.missed)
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
        self._set_mode(Mode.UNCONFIGURED, "drives shut down")

    # ---- telemetry --------------------------------------------------------------------

    def subscribe(self, size: int | None = None) -> asyncio.Queue[TickRecord | Event]:
        """A bounded queue of every tick record and event; when full, new items drop."""
        queue: asyncio.Queue[TickRecord | Event] = asyncio.Queue(size or self.queue_size)
        self._subscribers.append(queue)
        return queue

    def _publish(self, item: TickRecord | Event) -> None:
        for queue in self._subscribers:
            try:
                queue.put_nowait(item)
            except asyncio.QueueFull:
                self.dropped_records += 1

    def _event(self, kind: str, message: str, verdict: Verdict | None = None) -> None:
        event = Event(self.now, kind, message, verdict)
        self.events.append(event)
        self._publish(event)

    def _set_mode(self, mode: Mode, why: str) -> None:
        if mode is not self.mode:
            self._event("state", f"{self.mode.value} → {mode.value}: {why}")
            self.mode = mode

    # ---- the tick -----------------------------------------------------------------------

    async def step(self, deadline_s: float | None = None) -> TickRecord:
        """One tick; ``deadline_s`` is its start on the loop clock (default now)."""
        loop = asyncio.get_running_loop()
        self.now = now = loop.time() if deadline_s is None else deadline_s
        t0 = time.perf_counter()
        self._catch_up(now)
        fb = await self.driver.exchange(self.setpoints, now + 0.9 * self.period_s)
        self.feedback = fb
        t1 = time.perf_counter()
        n = self.n
        views = self.estimator.views(
            fb,
            self.cable_cmd.velocity,
            self.cable_cmd.acceleration,
            self.tension_desired_N,
            self.active,
            self.degraded,
        )
        self.views = views
        t2 = time.perf_counter()
        verdicts = self._monitor(fb, views)
        self._react(verdicts)
        t3 = time.perf_counter()
        self._advance(now + self.period_s, views)
        t4 = time.perf_counter()
        self._distribute(views)
        t5 = time.perf_counter()
        if self.mode is Mode.CONFIGURED or self.mode is Mode.UNCONFIGURED:
            self.cable_cmd = Sample(self._as_read(fb), np.zeros(n), np.zeros(n))
        elif self.pose_mode:
            self._pose_to_cables()
        self._write_cable_setpoints(fb)
        t6 = time.perf_counter()
        durations = dict(
            zip(STAGES, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t6 - t5), strict=False)
        )
        durations["compute"] = t6 - t0
        self.timing.add(durations)
        self.ticks += 1
        record = TickRecord(
            self.ticks,
            now,
            self.mode.value,
            self.pose_cmd.position.copy(),
            self.pose_cmd.velocity.copy(),
            self.estimator.pose.copy(),
            self.cable_cmd.position.copy(),
            self.tension_desired_N.copy(),
            views.tension_loadcell_N.copy(),
            views.fk_residual_m.copy(),
            self.active.copy(),
            self.degraded.copy(),
            self.plan.progress(now) if self.plan is not None else 1.0,
            t6 - t0,
            self.lateness_s,
        )
        self._publish(record)
        return record

    def _catch_up(self, sync_s: float) -> None:
        """Resume after missed deadlines. The setpoints were made for ``_cmd_s``, the SYNC
        they were meant to go with (a setpoint for time X goes out at X and is reached a
        period later); this tick's SYNC is on the grid again at ``sync_s`` (the drives
        re-lock to it; one late by less than a period they keep on their grid). Meanwhile
        the drives ran their targets on at their last rate for up to
        ``can.extrapolation_periods``, then held. The command starts from that state — run
        on at its rate, at rest if they held — and the running plan is planned again from
        it to its goal (ruckig, jerk-limited): a stale target would send the drives back
        (0.5 m/s, 3 periods at 200 Hz: 7.5 mm, kN on MN/m-class cables), and the old plan
        resampled would ask for its curvature, ½·a·(m·T)², within one period (a kink that
        rings the platform on stiff cables)."""
        ahead = sync_s - self._cmd_s
        if ahead <= 1e-9 or self.feedback is None or self.estimator.ref is None:
            return
        run_on = min(ahead, self.robot.can.extrapolation_periods * self.period_s)
        held = ahead > run_on + 1e-9
        cable = self.cable_cmd
        cable_rate = np.zeros(self.n) if held else cable.velocity
        if self.pose_mode:
            pose = self.pose_cmd
            velocity = np.zeros(self.dof) if held else pose.velocity
            self.pose_cmd = Sample(
                pose.position + pose.velocity * run_on, velocity, np.zeros(self.dof)
            )
            if self.plan is not None:
                self.plan = self.pose_planner.resume(self.plan, self.pose_cmd, sync_s)
            if self._planned_m is not None:
                self._planned_m = self._planned_at(self.pose_cmd.position)
                self._planned_rate = np.zeros(self.n) if held else self._planned_rate
        self.cable_cmd = Sample(
            cable.position + cable.velocity * run_on, cable_rate, np.zeros(self.n)
        )
        if not self.pose_mode and self.cable_plan is not None:
            self.cable_plan = self.cable_planner.resume(self.cable_plan, self.cable_cmd, sync_s)
        self._cmd_s = self._cable_cmd_s = sync_s
        self._write_cable_setpoints(self.feedback)

    def _as_read(self, fb: Feedback) -> np.ndarray:
        """Unstretched lengths (N,) where the motor encoders say the drums are."""
        return self.estimator.motor_unstretched_m(fb.position[: self.n])

    # ---- monitors and reactions ---------------------------------------------------------

    def _monitor(self, fb: Feedback, views: Any) -> list[Verdict]:
        drive_events = self.driver.drain_events()
        bus_events: list[BusEvent] = []
        for port in self.ports.values():
            while not port.events.empty():
                bus_events.append(port.events.get_nowait())
        out = self.comms.update(fb, drive_events, bus_events)
        if self.mode not in POWERED:
            return out
        out += self.encoders.update(views)
        out += self.breaks.update(views, exclude=self.encoders.disagreeing)
        ref = self.estimator.ref
        assert ref is not None
        n = self.n
        ideal = ref.level_wind_m + self.w.level_wind_m(fb.drum_angle_rad[:n], ref.drum_rad)
        out += self.level_winds.update(fb.time_s, fb.position[n:] - ideal, fb.fresh[n:])
        if self.mode in TENSIONED or (self.mode is Mode.FAULT and self.pose_mode):
            out += self.bounds.update(views, self.degraded)
            out += self.loadcells.update(views, self._still())
            out += self.residuals.update(views)
            if self.pose_mode and self._jog_cable is None:
                out += self.snags.update(views, self.degraded)
            if self.mode in AT_REST and self.creep.due(views.time_s):
                best = views.tension_N(self.degraded)
                # creep e: t = k(l − L0_cmd − e), t_d = k(l − L0_cmd + adm) → e = Δt/k − adm
                error = (self.tension_desired_N - best) / (
                    self.w.axial_stiffness_N / views.drum_length_m
                ) - self.admittance_m
                out += self.creep.update(
                    views.time_s, np.where(self.active, error, 0.0), self._parity()
                )
            elif self.mode not in AT_REST:
                self.creep.restart()
        return out

    def _still(self) -> np.ndarray:
        """(N,) cables the trajectory holds still (the admittance's small corrections
        do not count): there the load cell and the torque view must agree."""
        if self.pose_mode:
            moving = max(map(abs, self.pose_cmd.velocity.tolist())) >= STILL_M_S
            return self._none_still if moving else self._all_still
        return np.abs(self.cable_cmd.velocity) < STILL_M_S

    def _react(self, verdicts: list[Verdict]) -> None:
        fault: Verdict | None = None
        for v in verdicts:
            v = self.causes.label(v)
            of = f" (consequence of {v.cause})" if v.cause is not None else ""
            self._event("verdict", f"{v.rule} {v.cable or ''}: {v.message}{of}", v)
            if v.rule == "loadcell_disagrees" and v.cable is not None:
                self.degraded[self.limits.names.index(v.cable)] = True
            if v.rule == "break" and v.cable is not None:
                self.causes.open(v)
                self._on_break(self.limits.names.index(v.cable))
            elif v.severity is Severity.FAULT and fault is None:
                fault = v
        if fault is not None and self.mode not in (Mode.FAULT, Mode.ESTOP):
            self.causes.open(fault)
            self._fault_stop(f"{fault.rule} {fault.cable or ''}: {fault.message}")

    def _fault_stop(self, why: str) -> None:
        """Come to rest (ruckig, the profile's limits) and hold, in state fault."""
        self._resolve_pending(Reply(False, f"move aborted: {why}"))
        self._stop_plans()
        self._set_mode(Mode.FAULT, why)

    def _stop_plans(self) -> None:
        self._jog_cable = None
        if self.pose_mode:
            self.plan = self.pose_planner.to_velocity(
                self.pose_cmd, np.zeros(self.dof), self.pose_limits, self._cmd_s
            )
        else:
            self.cable_plan = self.cable_planner.to_velocity(
                self.cable_cmd, np.zeros(self.n), self.cable_limits, self._cmd_s
            )

    def _on_break(self, i: int) -> None:
        """Drop cable i; hold on the rest if they balance the platform here, else go to the
        nearest pose where they do."""
        self.active[i] = False
        name = self.limits.names[i]
        self._resolve_pending(Reply(False, f"move aborted: cable {name} broke"))
        if not self.pose_mode:
            self._fault_stop(f"cable {name} broke before the pose was known")
            return
        pose = self.pose_cmd.position
        at = self._cable_state(pose).structure_matrix
        here = self._checker.solve(at, self._wrench(pose, np.zeros(self.dof)), active=self.active)
        if here.feasible:
            self._stop_plans()
            self._set_mode(
                Mode.FAULT,
                f"cable {name} broke: holding on {int(self.active.sum())} cables "
                f"(margin {here.margin_N:.1f} N)",
            )
            return
        target = nearest_feasible_position(
            self._checker,
            self.model.geometry,
            pose,
            lambda p: self._wrench(p, np.zeros(self.dof)),
            self.active,
            self.model.home_pose[: self.model.pattern.dim],
        )
        self._jog_cable = None
        if target is None:
            self._stop_plans()
            self._set_mode(
                Mode.FAULT,
                f"cable {name} broke: no pose within 0.4 m is feasible on the rest; stopped",
            )
            return
        self.plan = self.pose_planner.to_position(
            self.pose_cmd, target, self.pose_limits, self._cmd_s
        )
        self._set_mode(
            Mode.FAULT,
            f"cable {name} broke: the rest cannot hold this pose; moving "
            f"{np.linalg.norm(target - pose) * 1e3:.0f} mm to {np.round(target, 3).tolist()}",
        )

    def _on_overrun(self, missed: int) -> None:
        """Missed deadlines (the next tick's :meth:`_catch_up` resumes the motion from where
        the drives are); policy hold also stops."""
        self._event("verdict", f"overrun: {missed} deadline(s) skipped")
        if self.control.overrun_policy == "hold" and self.mode in (Mode.MOVING, Mode.JOGGING):
            self._stop_plans()
            self._after_stop = Mode.HOLDING
            self._set_mode(Mode.STOPPING, "overrun (policy hold)")

    # ---- trajectories ----------------------------------------------------------------------

    def _advance(self, t_next: float, views: Any) -> None:
        mode = self.mode
        if mode is Mode.PLANNING:
            self._check_path()
        if mode is Mode.JOGGING and self.now > self._jog_until:
            self._stop_plans()
            self._after_stop = Mode.HOLDING
            self._set_mode(Mode.STOPPING, "jog not renewed (dead man)")
        if self.pose_mode:
            if self.plan is not None:
                self.pose_cmd = self.plan.at(t_next)
            self._cmd_s = t_next
            if self.plan is not None:
                if self.mode is Mode.JOGGING and not self._jog_stays_feasible():
                    self._stop_plans()
                    self._after_stop = Mode.HOLDING
                    self._set_mode(Mode.STOPPING, "jog would leave the WFW")
                if self.plan.done(t_next) and self.mode is not Mode.JOGGING:
                    self.plan = None
                    if self.mode in (Mode.MOVING, Mode.STOPPING):
                        self._set_mode(self._after_stop, "motion done")
            return
        if self.cable_plan is not None:
            self.cable_cmd = self.cable_plan.at(t_next)
        self._cmd_s = t_next
        if mode is Mode.PRETENSIONING:
            self._procedure_step(views)
        elif self._jog_cable is not None:
            self._cable_jog_guard(views)
        plan = self.cable_plan
        if plan is not None and plan.done(t_next) and self.mode is Mode.STOPPING:
            self.cable_plan = None
            self._set_mode(self._after_stop, "motion done")

    def _procedure_context(self, views: CableViews) -> Context:
        return Context(
            self.now,
            self.period_s,
            views.tension_N(self.degraded),
            self.tension_desired_N,
            self.w.axial_stiffness_N / views.drum_length_m,
            self.active,
            self.cable_limits.velocity,
        )

    def _procedure_step(self, views: CableViews) -> None:
        """Step the running procedure: its cable velocities through ruckig (within the
        cable limits), then its outcome — done: the pose is taken over; failed: fault."""
        procedure = self.procedure
        assert procedure is not None
        step = procedure.step(self._procedure_context(views))
        self.cable_plan = self.cable_planner.to_velocity(
            self.cable_cmd, step.velocity_m_s, self.cable_limits, self._cmd_s
        )
        if step.outcome is Outcome.DONE:
            self.procedure = None
            self._enter_pose_mode(views, step.message)
        elif step.outcome is Outcome.FAILED:
            self.procedure = None
            self._fault_stop(step.message)

    def _enter_pose_mode(self, views: CableViews, why: str) -> None:
        fk = self.estimator.fk
        if fk is None or not fk.converged:
            self._fault_stop(f"pose estimate did not converge: {fk.reason if fk else 'none'}")
            return
        pose = self.estimator.pose.copy()
        self.pose_cmd = Sample(pose, np.zeros(self.dof), np.zeros(self.dof))
        self.plan = None
        self.cable_plan = None
        self.pose_mode = True
        self._planned_m, self._planned_rate = None, np.zeros(self.n)
        self.offset_m = np.zeros(self.n)
        self.admittance_m = np.zeros(self.n)
        self._distribute(views)
        self.offset_m = self.cable_cmd.position - self._unstretched_for(
            pose, self.tension_desired_N
        )
        self.encoders.arm(views)
        self._set_mode(Mode.PRETENSIONED, why)
        self._set_mode(
            Mode.READY,
            f"pose estimate {np.round(pose, 4).tolist()} (rms residual "
            f"{fk.rms_residual_m * 1e3:.2f} mm)",
        )

    def _cable_jog_guard(self, views: Any) -> None:
        i = self._jog_cable
        assert i is not None
        t, v = views.tension_loadcell_N[i], self.cable_cmd.velocity[i]
        margin = 2 * self.limits.tension_margin_N[i] + 0.02 * (
            self.model.t_max_N[i] - self.model.t_min_N[i]
        )
        if (v < 0 and t > self.model.t_max_N[i] - margin) or (
            v > 0 and t < self.model.t_min_N[i] + margin
        ):
            self._stop_plans()
            self._after_stop = Mode.HOLDING if self.pose_mode else self.mode
            self._set_mode(Mode.STOPPING, f"cable jog stopped at {t:.1f} N, near its limit")

    def _jog_stays_feasible(self) -> bool:
        """The pose where an immediate stop would rest is inside the WFW."""
        stop = self.pose_planner.to_velocity(
            self.pose_cmd, np.zeros(self.dof), self.pose_limits, 0.0
        )
        rest = stop.at(stop.duration_s).position
        return self.paths.inline.why_not(self._pose_check(rest)) is None

    def _pose_check(self, pose: np.ndarray) -> Any:
        return self.paths.inline(pose, self.active)

    def _check_path(self) -> None:
        """Start the move once its path check has answered (the check runs off the tick)."""
        pending = self._pending
        assert pending is not None
        if not pending.verdict.done():
            return
        self._pending = None
        error = pending.verdict.exception()
        if error is not None:
            pending.reply.set_result(Reply(False, f"move_to: path check failed: {error!r}"))
            self._set_mode(Mode.HOLDING, "move refused")
            return
        verdict = pending.verdict.result()
        if not verdict.feasible:
            pending.reply.set_result(Reply(False, verdict.refusal()))
            self._set_mode(Mode.HOLDING, "move refused")
            return
        request = pending.request
        self.plan = self.pose_planner.to_position(
            self.pose_cmd, request.target, request.limits, self._cmd_s
        )
        self._after_stop = Mode.HOLDING
        self._set_mode(Mode.MOVING, f"path checked at {verdict.checked} poses")
        pending.reply.set_result(
            Reply(True, result={"duration_s": verdict.duration_s, "checked_poses": verdict.checked})
        )

    # ---- tension distribution and setpoints -------------------------------------------

    def _wrench(self, pose: np.ndarray, acceleration: np.ndarray) -> np.ndarray:
        """w_ext (dof,) = gravity + the platform's d'Alembert wrench at q̈ (no rotor terms)."""
        return self._at_pose(pose)[1] + self.model.inertial_wrench(pose, acceleration)

    def _distribute(self, views: Any) -> None:
        # until the pose is taken over (pretension) the targets hold the platform at the
        # homing pose; chasing the estimate while the cables still move let them rotate
        # the platform away in real time (2.7° and cables at t_max, room at 200 Hz)
        ref = self.estimator.ref
        assert ref is not None
        pose = self.pose_cmd.position if self.pose_mode else ref.pose
        accel = self.pose_cmd.acceleration if self.pose_mode else np.zeros(self.dof)
        if self.mode in (Mode.CONFIGURED, Mode.UNCONFIGURED, Mode.ENABLED, Mode.ESTOP):
            held = views.tension_N(self.degraded)
            self.tension_desired_N = np.where(self.active, np.nan_to_num(held), 0.0)
            return
        at = self._cable_state(pose).structure_matrix
        w = self._wrench(pose, accel)
        if self.control.distribution == "closed_form":
            td = closed_form_distribution(at, w, self.t_low_N, self.t_high_N, self.active)
        else:
            td = self._td.solve(at, w, t_ref_N=self.t_ref_N, active=self.active)
        self.td = td
        if self.pose_mode and (not td.feasible or self.now >= self._margin_due_s):
            self._margin_due_s = self.now + WFW_MARGIN_PERIOD_S
            margin = self._wfw_margin(at, w) if td.feasible else float("nan")
            self._react(self.wfw.update(self.now, td.feasible, margin, td.reason))
        if td.feasible and self._slewing:
            # a distribution that comes back after infeasible poses (on the way to the
            # pose the cables left after a break can hold) may be 100s of N from the one
            # held meanwhile: its stretch term Δt·L/EA (1.7 mm for 180 N on the room's
            # cables) stepped into the lengths in one tick rang them to t_max; it is
            # ramped in instead (a break's own redistribution is not: it holds the pose)
            step = self._tension_slew_N * self.period_s
            ramped = np.clip(
                td.tensions_N, self.tension_desired_N - step, self.tension_desired_N + step
            )
            self._slewing = not np.array_equal(ramped, td.tensions_N)
            self.tension_desired_N = ramped
        elif td.feasible:
            self.tension_desired_N = td.tensions_N
        else:
            self._slewing = (
                True  # best effort: the last feasible distribution, within the box of the active
            )
            self.tension_desired_N = np.where(
                self.active,
                np.clip(self.tension_desired_N, self.t_low_N, self.t_high_N),
                0.0,
            )
        gain = self.control.tension_feedback.gain_m_per_N_s
        if gain > 0 and self.pose_mode and self.mode is not Mode.ESTOP:
            error = views.tension_N(self.degraded) - self.tension_desired_N
            limit = self.control.tension_feedback.limit_m
            # no tension loop on the torque view: friction and the capstan band make it
            # too coarse to close the loop on (a degraded cable keeps its correction)
            closed = self.active & ~self.degraded & np.isfinite(error)
            step = np.where(closed, error, 0.0) * (gain * self.period_s)
            self.admittance_m = (self.admittance_m + step).clip(-limit, limit)

    def _cable_state(self, pose: np.ndarray) -> CableState:
        """IK at ``pose`` (dof,), kept for the tick: distribution and setpoints share it."""
        return self._at_pose(pose)[0]

    def _at_pose(self, pose: np.ndarray) -> tuple[CableState, np.ndarray]:
        """IK and the gravity wrench (dof,) at ``pose``, from one pose frame, kept while the
        pose stays."""
        cached = self._ik
        if cached is None or cached[0] != pose.tobytes():
            model = self.model
            ik, gravity = pose_statics(
                model.geometry, pose, model.mass_kg, model.com_m, model.gravity_m_s2
            )
            cached = self._ik = (pose.tobytes(), ik, gravity)
        return cached[1], cached[2]

    def _parity(self) -> np.ndarray:
        """P = I − J(JᵀJ)⁻¹Jᵀ (N, N) of the active cables at the commanded pose: the
        length errors no pose offset explains."""
        pose = self.pose_cmd.position
        jac = length_jacobian(self.model.geometry, pose, self._cable_state(pose))
        jac = jac * self.active[:, None]
        return np.diag(self.active.astype(float)) - jac @ np.linalg.pinv(jac)

    def _wfw_margin(self, at: np.ndarray, w: np.ndarray) -> float:
        """How far (N) the cables can stay from their commanded box while balancing the
        wrench acting now, w (dof,): the margin of the distribution aimed at the box middle,
        the path check's measure. An accepted path keeps that margin for its whole wrench
        set, of which w is one member, so no accepted move comes below it; one QP, not the
        set's. The running distribution's own margin says nothing: its min-norm optimum sits
        on the commanded floor by design."""
        qp = self._checker
        centre = qp.solve(at, w, t_ref_N=qp.mid_N, active=self.active)
        return centre.margin_N if centre.feasible else 0.0

    def _unstretched_for(self, pose: np.ndarray, tension_N: np.ndarray) -> np.ndarray:
        lengths = self._cable_state(pose).lengths_m
        return unstretched_length_m(lengths, tension_N, self.w.axial_stiffness_N)

    def _planned_at(self, pose: np.ndarray) -> np.ndarray:
        """L0 (N,) the plan asks for at ``pose``: l/(1 + t/EA) + offset − creep."""
        return (
            self._unstretched_for(pose, self.tension_desired_N)
            + self.offset_m
            - self.creep_offset_m
        )

    def _pose_to_cables(self) -> None:
        """L0 command (N,) and its rate (finite differences) from the pose; the acceleration
        (torque feed-forward, torque view) from the planned part only — the admittance's
        own steps are a correction the servo smooths, and their second difference, ~2 m/s²
        per 50 µm step at 200 Hz, would put ~20 N of rotor-inertia noise on the views."""
        planned = self._planned_at(self.pose_cmd.position)
        previous = self.cable_cmd
        # a dropped cable follows the pose at zero tension (its desired tension is 0): if it
        # was taken for broken but is intact — slack in a fast move looks the same for two
        # ticks — it must not turn into a tether when the platform moves on without it
        target = planned + np.where(self.active, self.admittance_m, 0.0)
        # over the time between the two commands: a period, less what a late SYNC's
        # catch-up already took of it
        dt = self._cmd_s - self._cable_cmd_s
        if not dt > 1e-6:
            dt = self.period_s
        self._cable_cmd_s = self._cmd_s
        rate = (target - previous.position) / dt
        planned_rate = (
            np.zeros(self.n) if self._planned_m is None else (planned - self._planned_m) / dt
        )
        accel = np.where(self.active, (planned_rate - self._planned_rate) / dt, 0.0)
        self._planned_m, self._planned_rate = planned, planned_rate
        self.cable_cmd = Sample(target, rate, accel)

    def _write_cable_setpoints(self, fb: Feedback) -> None:
        """Drum angles, torque feed-forward and level-wind positions for the next SYNC."""
        ref = self.estimator.ref
        assert ref is not None
        n, w, cmd = self.n, self.w, self.cable_cmd
        drum = self.estimator.motor_angle_for(cmd.position)
        t_winch = self.tension_desired_N / w.capstan_gain(cmd.velocity)
        torque = np.where(self.active, w.winch_torque_Nm(t_winch, cmd.acceleration), 0.0)
        sp = self.setpoints
        sp.position[:n] = drum
        sp.torque_ff_Nm[:n] = torque
        sp.position[n:] = ref.level_wind_m + w.level_wind_m(drum, ref.motor_rad)
        sp.torque_ff_Nm[n:] = 0.0

    # ---- commands ---------------------------------------------------------------------

    async def command(self, name: str, payload: dict[str, Any] | None = None) -> Reply:
        """Validate and carry out one command; a move replies once its path is checked."""
        parsed = parse(name, payload)
        if isinstance(parsed, str):
            return self._reply(name, Reply(False, parsed))
        why = refusal(name, self.mode)
        if why is not None:
            return self._reply(name, Reply(False, why))
        handler = getattr(self, f"_cmd_{name}")
        result = handler(parsed)
        if isinstance(result, asyncio.Future):
            return self._reply(name, await result)
        return self._reply(name, result)

    def _reply(self, name: str, reply: Reply) -> Reply:
        self._event("command", f"{name}: {'ok' if reply.ok else reply.error}")
        return reply

    def _resolve_pending(self, reply: Reply) -> None:
        if self._pending is not None:
            self._pending.reply.set_result(reply)
            self._pending = None

    def _cmd_enable(self, _: Any) -> Reply:
        assert self.feedback is not None
        self.cable_cmd = Sample(self._as_read(self.feedback), np.zeros(self.n), np.zeros(self.n))
        self.cable_plan = None
        self.pose_mode = False
        self.driver.request(PowerTarget.ENABLED)
        self._set_mode(Mode.ENABLED, "enable: drives switched on, holding the lengths as read")
        return Reply(True)

    def _cmd_disable(self, _: Any) -> Reply:
        self.driver.request(PowerTarget.DISABLED)
        self.pose_mode = False
        self.plan = self.cable_plan = None
        self._set_mode(Mode.CONFIGURED, "disable: drives off, brakes hold")
        return Reply(True)

    def _cmd_pretension(self, _: Any) -> Reply:
        fb = self.feedback
        assert fb is not None
        winches = fb.state[: self.n]
        if not np.all(winches[self.active] == PowerState.OPERATION_ENABLED):
            return Reply(False, "pretension: the winch drives are not all enabled yet")
        if self.views is None:
            return Reply(False, "pretension: no cable views yet (the cycle has not ticked)")
        why = self._pretension.start(self._procedure_context(self.views))
        if why is not None:
            return Reply(False, f"pretension: {why}")
        self.procedure = self._pretension
        self.pose_mode = False
        self.plan = None
        self._set_mode(Mode.PRETENSIONING, "pretension: taking every cable to its distribution")
        return Reply(True)

    def _cmd_move_to(self, cmd: MoveTo) -> Reply | asyncio.Future[Reply]:
        target = np.asarray(cmd.pose, dtype=float)
        if target.size != self.dof:
            return Reply(
                False,
                f"move_to: pose has {target.size} numbers, the {self.model.pattern.value} "
                f"pattern has {self.dof}",
            )
        bounds = self.robot.workspace.bounds_m
        if bounds is not None:
            for k, (lo, hi) in enumerate(bounds):
                if not lo <= target[k] <= hi:
                    return Reply(
                        False,
                        f"move_to: pose[{k}] = {target[k]:g} m outside the workspace bounds "
                        f"[{lo:g}, {hi:g}] m",
                    )
        limits = self.pose_limits
        dim = self.model.pattern.dim
        scale = np.ones(self.dof)
        scale_a = np.ones(self.dof)
        for name, value, axes, full, out in (
            ("max_velocity", cmd.max_velocity, slice(0, dim), limits.velocity, scale),
            ("max_acceleration", cmd.max_acceleration, slice(0, dim), limits.acceleration, scale_a),
            (
                "max_angular_velocity",
                cmd.max_angular_velocity,
                slice(dim, None),
                limits.velocity,
                scale,
            ),
            (
                "max_angular_acceleration",
                cmd.max_angular_acceleration,
                slice(dim, None),
                limits.acceleration,
                scale_a,
            ),
        ):
            if value is None or full[axes].size == 0:
                continue
            if value > full[axes][0]:
                return Reply(
                    False, f"move_to: {name} = {value:g} above the profile limit {full[axes][0]:g}"
                )
            out[axes] = value / full[axes][0]
        move_limits = Limits(limits.velocity * scale, limits.acceleration * scale_a, limits.jerk)
        why = self.paths.inline.why_not(self._pose_check(target))
        if why is not None:
            return Reply(
                False,
                f"move_to: target {np.round(target, 4).tolist()} is outside the "
                f"wrench-feasible workspace (as accepted): {why}",
            )
        request = PathRequest(self.pose_cmd, target, move_limits, self.period_s, self.active.copy())
        future: asyncio.Future[Reply] = asyncio.get_running_loop().create_future()
        self._pending = _PendingMove(request, self.paths.submit(request), future)
        self._set_mode(Mode.PLANNING, f"move_to {target.tolist()}: checking the path")
        return future

    def _cmd_jog(self, cmd: Jog) -> Reply:
        if not np.isfinite(cmd.velocity):
            return Reply(False, "jog: velocity must be finite")
        if cmd.cable is not None:
            if cmd.cable not in self.limits.names:
                return Reply(
                    False, f"jog: unknown cable {cmd.cable!r} (have {', '.join(self.limits.names)})"
                )
            i = self.limits.names.index(cmd.cable)
            if abs(cmd.velocity) > self.cable_limits.velocity[i]:
                return Reply(
                    False,
                    f"jog: velocity {cmd.velocity:g} m/s above the cable limit "
                    f"{self.cable_limits.velocity[i]:g} m/s",
                )
            velocity = np.zeros(self.n)
            velocity[i] = cmd.velocity
            self.pose_mode = False
            self.plan = None
            self._jog_cable = i
            self.cable_plan = self.cable_planner.to_velocity(
                self.cable_cmd, velocity, self.cable_limits, self._cmd_s
            )
        else:
            axes = list(self.model.pattern.pose_names)
            if cmd.axis not in axes:
                return Reply(False, f"jog: unknown axis {cmd.axis!r} (have {', '.join(axes)})")
            k = axes.index(cmd.axis)
            if abs(cmd.velocity) > self.pose_limits.velocity[k]:
                return Reply(
                    False,
                    f"jog: velocity {cmd.velocity:g} above the profile limit "
                    f"{self.pose_limits.velocity[k]:g} on axis {cmd.axis}",
                )
            if not self.pose_mode:
                return Reply(False, "jog: pose jog needs a known pose (pretension first)")
            velocity = np.zeros(self.dof)
            velocity[k] = cmd.velocity
            self._jog_cable = None
            self.plan = self.pose_planner.to_velocity(
                self.pose_cmd, velocity, self.pose_limits, self._cmd_s
            )
        self._jog_until = self.now + self.control.jog_timeout_s
        self._set_mode(Mode.JOGGING, f"jog {cmd.axis or cmd.cable} at {cmd.velocity:g}")
        return Reply(True)

    def _cmd_hold(self, _: Any) -> Reply:
        if self.mode in AT_REST:
            return Reply(True)
        return self._cmd_stop(None)

    def _cmd_stop(self, _: Any) -> Reply:
        self._resolve_pending(Reply(False, "move_to: stopped before it started"))
        self._stop_plans()
        if self.mode is Mode.PRETENSIONING:
            self._after_stop = Mode.ENABLED
        else:
            self._after_stop = Mode.HOLDING if self.pose_mode else Mode.ENABLED
        if self.mode is Mode.PLANNING:
            self._set_mode(Mode.HOLDING, "stop: move not started")
        else:
            self._set_mode(Mode.STOPPING, "stop: coming to rest")
        return Reply(True)

    def _cmd_estop(self, _: Any) -> Reply:
        self._resolve_pending(Reply(False, "move_to: estop"))
        self.driver.request(PowerTarget.QUICK_STOP)
        self.plan = self.cable_plan = None
        self.pose_mode = False
        self._jog_cable = None
        self._set_mode(Mode.ESTOP, "estop: drive quick stop")
        return Reply(True)

    def _cmd_reset(self, _: Any) -> Reply:
        assert self.feedback is not None
        self.comms.clear()
        self.causes.clear()
        assert self.views is not None
        self.encoders.arm(self.views)
        self.breaks = BreakMonitor(self.limits)
        self.breaks.broken = ~self.active
        self.driver.request(PowerTarget.ENABLED, reset_faults=True)
        if self.pose_mode and self.mode is Mode.FAULT:
            self.plan = hold_plan(self.pose_planner, self.pose_cmd.position, self._cmd_s)
            self._set_mode(Mode.HOLDING, "reset: faults cleared, holding")
        else:
            self.cable_cmd = Sample(
                self._as_read(self.feedback), np.zeros(self.n), np.zeros(self.n)
            )
            self.pose_mode = False
            self.cable_plan = None
            self._set_mode(Mode.ENABLED, "reset: drives re-enabled, pretension again")
        return Reply(
            True,
            result={
                "active_cables": [
                    n for n, a in zip(self.limits.names, self.active, strict=True) if a
                ]
            },
        )

    # ---- read-outs -----------------------------------------------------------------------

    def diagnostics(self) -> dict[str, Any]:
        """Cycle timing and counters (for diag/cycle)."""
        return {
            "ticks": self.ticks,
            "overruns": self.overruns,
            "dropped_records": self.dropped_records,
            "missed_frames": self.comms.missed_frames,
            "timing": self.timing.stats_us(),
        }


def _load_compiled_kinematics(model: RobotModel) -> None:
    """Call each compiled kinematics routine once: numba loads it from its cache on the
    first call (~5 ms each), which must not happen inside a real-time tick (the creep
    monitor's first parity projector stalled one 5.3 ms)."""
    home = model.home_pose
    state = inverse_kinematics(model.geometry, home)
    length_jacobian(model.geometry, home, state)
    forward_kinematics(model.geometry, state.lengths_m, home)
    pose_statics(model.geometry, home, model.mass_kg, model.com_m, model.gravity_m_s2)
