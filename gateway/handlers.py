"""What each command does (DESIGN §5), once its payload is valid (:mod:`gateway.commands`)
and its state accepts it (:mod:`gateway.state`), and what the state machine does on a
fault, a break and a found pose. A command handler returns the reply, or for a move the
future of the reply its path check will give; it never raises into the cycle.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from drivers.driver import Feedback, PowerTarget, WinchDriver
from drivers.protocol.cia402 import PowerState
from gateway.clock import LockstepLoop
from gateway.commands import Calibrate, Jog, LoadCells, MoveTo, Reply
from gateway.commands import Payload as PayloadCommand
from gateway.distribution import Distribution
from gateway.estimate import Estimator
from gateway.motion import Motion
from gateway.overload import OverloadWatch
from gateway.pathcheck import PathChecker
from gateway.payloadcheck import PayloadCheck
from gateway.procedures.base import Procedure
from gateway.procedures.calibrate import Calibrate as CalibrateProcedure
from gateway.procedures.calibrate import CalibrationRequest, plan_calibration
from gateway.procedures.calibrate import LoadCells as LoadCellsProcedure
from gateway.procedures.home import Home, Retension
from gateway.procedures.poses import Moves, PoseRequest
from gateway.procedures.runner import ProcedureRunner
from gateway.profile.issues import ProfileError
from gateway.profile.schema import Control, Robot
from gateway.robot import RobotModel
from gateway.safety.limits import MonitorLimits
from gateway.safety.verdict import Severity, Verdict
from gateway.safety.views import CableViews
from gateway.setpoints import CableSetpoints
from gateway.state import AT_REST, Mode
from gateway.supervision import CONSEQUENCES, Causes, MonitorSet, reaction


class Host(Protocol):
    """The part of the cycle a handler works on."""

    mode: Mode
    mode_why: str
    """Why the state was entered."""
    now: float
    n: int
    model: RobotModel
    control: Control
    limits: MonitorLimits
    driver: WinchDriver
    estimator: Estimator
    motion: Motion
    tension: Distribution
    lengths: CableSetpoints
    monitors: MonitorSet
    causes: Causes
    feedback: Feedback | None
    views: CableViews | None
    active: np.ndarray
    degraded: np.ndarray
    pretension: Procedure
    paths: PathChecker
    procedures: ProcedureRunner
    period_s: float
    payload_kg: float
    """Declared at the COM (the ``payload`` command)."""
    payload_check: PayloadCheck | None
    calibration_source: Callable[[], Robot] | None
    after_stop: Mode
    """The state a stop (state stopping) ends in."""
    overload: OverloadWatch
    enabling: tuple[asyncio.Future[Reply], float] | None
    """An ``enable`` waiting for the drives, and until when (loop time)."""

    def distribute(self, views: CableViews) -> None: ...

    def event(self, kind: str, message: str, verdict: Verdict | None = None) -> None: ...

    def set_mode(self, mode: Mode, why: str) -> None: ...

    def begin_stop(self, why: str, then: Mode) -> None: ...

    def recalibrate(self, model: RobotModel, paths: PathChecker) -> np.ndarray: ...

    def carry(self, payload_kg: float) -> None: ...

    def as_read(self, fb: Feedback) -> np.ndarray: ...


Result = Reply | asyncio.Future[Reply]


ENABLE_TIMEOUT_S = 5.0
"""Longest wait for the winch drives to report operation enabled after ``enable`` (a CiA 402
drive passes three states, each within the master's state timeout, 0.5 s)."""


def enable(host: Host, _: Any) -> Result:
    """Switch the drives on, holding the lengths as read; the reply comes once every active
    winch drive reports operation enabled (:func:`check_enabled`), so the next command
    (pretension) finds them on — answered at once, it was refused while they were still
    switching on."""
    assert host.feedback is not None
    host.motion.hold_cables(host.as_read(host.feedback))
    host.driver.request(PowerTarget.ENABLED)
    host.set_mode(Mode.ENABLED, "enable: drives switched on, holding the lengths as read")
    future: asyncio.Future[Reply] = asyncio.get_running_loop().create_future()
    host.enabling = (future, host.now + ENABLE_TIMEOUT_S)
    return future


def check_enabled(host: Host) -> None:
    """Answer a waiting ``enable``: once the active winch drives report operation enabled,
    or with the reason when the state left enabled first (a fault, an estop, disable) or
    the drives did not get there within :data:`ENABLE_TIMEOUT_S`."""
    assert host.enabling is not None
    future, until = host.enabling
    axes = np.flatnonzero(host.active).tolist()
    if host.driver.reached(PowerTarget.ENABLED, axes):
        reply = Reply(True)
    elif host.mode is not Mode.ENABLED:
        reply = Reply(False, f"enable: the state went to {host.mode.value} ({host.mode_why})")
    elif host.now > until:
        fb = host.feedback
        states = (
            ""
            if fb is None
            else ", ".join(
                f"{host.limits.names[k]} {PowerState(fb.state[k]).name}"
                for k in axes
                if fb.state[k] != PowerState.OPERATION_ENABLED
            )
        )
        reply = Reply(False, f"enable: drives not enabled within {ENABLE_TIMEOUT_S:g} s ({states})")
    else:
        return
    host.enabling = None
    if not future.done():
        future.set_result(reply)


def disable(host: Host, _: Any) -> Result:
    host.driver.request(PowerTarget.DISABLED)
    host.motion.pose_mode = False
    host.motion.plan = host.motion.cable_plan = None
    host.set_mode(Mode.CONFIGURED, "disable: drives off, brakes hold")
    return Reply(True)


def pretension(host: Host, _: Any) -> Result:
    why = host.procedures.start(
        host.pretension,
        Mode.PRETENSIONING,
        "pretension: taking every cable to its distribution",
    )
    return Reply(True) if why is None else Reply(False, f"pretension: {why}")


def home(host: Host, _: Any) -> Result:
    procedure = Home(host.model, host.control, host.model.profile.commissioning)
    return _started(host, procedure, Mode.HOMING, "home: tensioned excursions to find the pose")


def retension(host: Host, _: Any) -> Result:
    procedure = Retension(
        host.model,
        host.control,
        host.model.profile.commissioning,
        host.procedures.cumulative_creep_m,
    )
    return _started(
        host, procedure, Mode.RETENSIONING, "retension: measuring the creep of every cable"
    )


def calibrate(host: Host, cmd: Calibrate) -> Result:
    c = host.model.profile.commissioning
    count = cmd.poses if cmd.poses is not None else c.calibration_poses
    angle = cmd.angle_rad if cmd.angle_rad is not None else c.calibration_angle_rad
    request = CalibrationRequest(
        PoseRequest(
            host.motion.pose_cmd.position.copy(),
            count,
            angle,
            cmd.seed,
            platform=cmd.platform,
            moves=Moves(host.procedures.limits, host.period_s),
        ),
        platform=cmd.platform,
    )

    def make(route: np.ndarray) -> Procedure:
        return CalibrateProcedure(host.model, host.control, c, route, platform=cmd.platform)

    return _planned(host, request, make, "calibrate")


def loadcells(host: Host, cmd: LoadCells) -> Result:
    c = host.model.profile.commissioning
    count = cmd.poses if cmd.poses is not None else c.loadcell_poses
    request = CalibrationRequest(
        PoseRequest(
            host.motion.pose_cmd.position.copy(),
            count,
            c.calibration_angle_rad,
            cmd.seed,
            design=False,
            moves=Moves(host.procedures.limits, host.period_s),
        ),
        geometric=False,
    )

    def make(route: np.ndarray) -> Procedure:
        return LoadCellsProcedure(
            host.model, host.control, c, route, gains=cmd.gains, payload_kg=host.payload_kg
        )

    return _planned(host, request, make, "loadcells")


def reload_calibration(host: Host, _: Any) -> Result:
    """Read the profile and its calibration record again and take them over at rest; a bad
    record is refused (with its field) and nothing changes."""
    source = host.calibration_source
    if source is None:
        return Reply(False, "reload_calibration: this gateway was not started from a profile")
    try:
        robot = source()
    except ProfileError as error:
        return Reply(False, f"reload_calibration: {error}")
    if [c.name for c in robot.cables] != list(host.limits.names):
        return Reply(False, "reload_calibration: the profile's cables changed: restart")
    model = RobotModel.from_profile(robot)
    paths = PathChecker(model, MonitorLimits.from_profile(model))

    async def swap() -> Reply:
        loop = asyncio.get_running_loop()
        if not isinstance(loop, LockstepLoop):  # the worker's spawn: off the tick
            await loop.run_in_executor(None, paths.start_worker)
        if host.mode not in AT_REST:
            paths.close()
            return Reply(False, f"reload_calibration: the robot left rest ({host.mode.value})")
        pose = host.recalibrate(model, paths)
        return Reply(True, result={"pose": pose.round(6).tolist()})

    return asyncio.ensure_future(swap())


def payload(host: Host, cmd: PayloadCommand) -> Result:
    """The payload now at the COM: at most the profile's ``workspace.payload_kg``, and at
    rest only where the cables hold the platform with it; declared at rest, the tensions
    are then asked whether it hangs (:mod:`gateway.payloadcheck`)."""
    limit = host.model.profile.workspace.payload_kg
    if cmd.kg > limit:
        return Reply(
            False, f"payload: kg = {cmd.kg:g} above the profile's workspace.payload_kg {limit:g}"
        )
    if host.mode in AT_REST:
        inline = host.paths.inline
        pose = host.motion.pose_cmd.position
        why = inline.why_not(inline(pose, host.active, None, cmd.kg))
        if why is not None:
            return Reply(False, f"payload: {cmd.kg:g} kg at the pose held: {why}")
    before = host.motion.payload_kg
    host.carry(cmd.kg)
    if host.mode in AT_REST:  # the tensions say within WINDOW_S whether it hangs
        host.payload_check = PayloadCheck(cmd.kg, host.now)
    mass = host.model.mass_kg
    host.event(
        "command",
        f"payload: {before:g} → {cmd.kg:g} kg at the COM (platform {mass:g} kg, "
        f"{mass + cmd.kg:g} kg in all)",
    )
    return Reply(True, result={"payload_kg": cmd.kg, "mass_kg": mass + cmd.kg})


def _started(host: Host, procedure: Procedure, mode: Mode, why: str) -> Reply:
    refused = host.procedures.start(procedure, mode, why)
    return Reply(True) if refused is None else Reply(False, f"{procedure.name}: {refused}")


def _planned(
    host: Host,
    request: CalibrationRequest,
    make: Callable[[np.ndarray], Procedure],
    name: str,
) -> asyncio.Future[Reply]:
    """Plan the route off the tick, then start the tour (state calibrating); the reply says
    how many rest poses, or why not (a parameter the poses cannot identify, too few poses
    inside the WFW, the robot no longer at rest)."""
    planned = host.paths.run(plan_calibration, request)

    async def start() -> Reply:
        try:
            plan = await planned
        except Exception as error:  # the planner failed: refuse with its reason
            return Reply(False, f"{name}: planning failed: {error}")
        if plan.refused:
            return Reply(False, f"{name}: {plan.refused}")
        if host.mode not in AT_REST:
            return Reply(
                False,
                f"{name}: the robot left rest ({host.mode.value}) while the poses were planned",
            )
        reply = _started(
            host, make(plan.poses), Mode.CALIBRATING, f"{name}: {len(plan.poses)} rest poses"
        )
        if reply.ok:
            return Reply(
                True, result={"rest_poses": len(plan.poses), "poses": plan.poses.round(5).tolist()}
            )
        return reply

    return asyncio.ensure_future(start())


def _overloaded(host: Host, name: str) -> str | None:
    """Why a move may not start now: too many of the last ticks overran."""
    share = host.overload.share(host.now)
    return f"{name}: {host.overload.why(share)}" if host.overload.over(share) else None


def move_to(host: Host, cmd: MoveTo) -> Result:
    why = _overloaded(host, "move_to")
    if why is not None:
        return Reply(False, why)
    reply = host.motion.request_move(cmd, host.active)
    if isinstance(reply, str):
        return Reply(False, reply)
    target = np.asarray(cmd.pose, dtype=float).tolist()
    host.set_mode(Mode.PLANNING, f"move_to {target}: checking the path")
    return reply


def jog(host: Host, cmd: Jog) -> Result:
    """A pose or cable jog; a cable jog from a held pose distributes there while it runs
    (the reference pose's distribution put IPAnema's torque feed-forwards up to 290 N off
    the tensions held at y = 0.4 m, pitch −0.066: the drums gave way within 16 ms, a load
    cell disagreed and w5 went slack)."""
    motion = host.motion
    held = motion.pose_cmd.position.copy() if motion.pose_mode else None
    why = _overloaded(host, "jog") or motion.jog(cmd, host.now, host.control.jog_timeout_s)
    if why is not None:
        return Reply(False, why)
    if cmd.cable is not None and held is not None:
        host.procedures.held_pose = held
    host.set_mode(Mode.JOGGING, f"jog {cmd.axis or cmd.cable} at {cmd.velocity:g}")
    return Reply(True, result={"jog_timeout_s": host.control.jog_timeout_s})


def hold(host: Host, _: Any) -> Result:
    """Come to rest and hold; at rest, or coming to rest already (a guard's or an earlier
    stop), there is nothing more to do."""
    return Reply(True) if host.mode in AT_REST | {Mode.STOPPING} else stop(host, None)


def stop(host: Host, _: Any) -> Result:
    motion = host.motion
    motion.answer(Reply(False, "move_to: stopped before it started"))
    if host.mode is Mode.PLANNING:
        motion.stop()
        host.set_mode(Mode.HOLDING, "stop: move not started")
    else:
        # a cable jog or re-tension started from a known pose ends in one again (found
        # anew); an interrupted homing leaves the pose unknown (enabled: home again)
        known = motion.pose_mode or motion.jog_cable is not None or host.mode is Mode.RETENSIONING
        host.begin_stop("stop: coming to rest", Mode.HOLDING if known else Mode.ENABLED)
    return Reply(True)


def estop(host: Host, _: Any) -> Result:
    motion = host.motion
    motion.answer(Reply(False, "move_to: estop"))
    host.driver.request(PowerTarget.QUICK_STOP)
    motion.plan = motion.cable_plan = None
    motion.pose_mode = False
    motion.jog_cable = None
    # the quick stop of a moving platform swings it on its cables (ipanema1 at 0.9 m/s:
    # w8 slack, w4 +143 N): what the tension rules see until the reset is the estop's
    host.causes.open(Verdict("estop", Severity.OK, None, "operator estop", host.now))
    host.set_mode(Mode.ESTOP, "estop: drive quick stop")
    return Reply(True)


def reset(host: Host, _: Any) -> Result:
    assert host.feedback is not None and host.views is not None
    host.causes.clear()
    host.monitors.rearm(host.views, host.active)
    host.driver.request(PowerTarget.ENABLED, reset_faults=True)
    if host.motion.pose_mode and host.mode is Mode.FAULT:
        host.motion.hold_here()
        host.set_mode(Mode.HOLDING, "reset: faults cleared, holding")
    else:
        host.motion.hold_cables(host.as_read(host.feedback))
        host.set_mode(Mode.ENABLED, "reset: drives re-enabled, pretension again")
    names = host.limits.names
    active = [n for n, a in zip(names, host.active, strict=True) if a]
    return Reply(True, result={"active_cables": active})


# ---- reactions and transitions ------------------------------------------------------


def fault_stop(host: Host, why: str) -> None:
    """Come to rest (ruckig, the profile's limits) and hold, in state fault."""
    host.motion.answer(Reply(False, f"move aborted: {why}"))
    host.motion.stop()
    host.set_mode(Mode.FAULT, why)


def on_break(host: Host, i: int) -> None:
    """Drop cable i; hold on the rest if they balance the platform here, else go to the
    nearest pose where they do."""
    host.active[i] = False
    name = host.limits.names[i]
    motion = host.motion
    motion.answer(Reply(False, f"move aborted: cable {name} broke"))
    if not motion.pose_mode:
        fault_stop(host, f"cable {name} broke before the pose was known")
        return
    pose = motion.pose_cmd.position
    home = host.model.home_pose[: host.model.pattern.dim]
    refuge = host.tension.refuge(pose, host.active, home)
    if refuge.margin_here_N is not None:
        why = f"holding on {int(host.active.sum())} cables (margin {refuge.margin_here_N:.1f} N)"
        host.event("load_shed", f"{name} dropped: {why}")
        motion.stop()
    elif refuge.pose is None:
        host.monitors.breaks.unheld = True
        why = "no pose within 0.4 m is feasible on the rest; stopped"
        motion.stop()
    else:
        host.monitors.breaks.unheld = True
        motion.jog_cable = None
        motion.go_to(refuge.pose)
        why = (
            f"the rest cannot hold this pose; moving "
            f"{np.linalg.norm(refuge.pose - pose) * 1e3:.0f} mm to "
            f"{np.round(refuge.pose, 3).tolist()}"
        )
    host.set_mode(Mode.FAULT, f"cable {name} broke: {why}")


def take_pose_over(
    host: Host, views: CableViews, why: str, found: np.ndarray | None = None
) -> None:
    """Cable mode → pose mode at the estimate (the FK pose moved to the tensions'
    equilibrium where those hold the platform tighter: after a cable jog at the top of
    room's workspace the FK alone was 47 mrad off in pitch, where the distribution was
    infeasible), or at the pose a procedure ``found`` (dof,), bumpless: the desired
    tensions start from the measured ones and ease to the distribution, the length offsets
    absorb what the estimate got wrong; the encoders are armed. A distribution that faults
    there leaves the cycle in fault (it had gone on to ready)."""
    fk = host.estimator.fk
    if found is None and (fk is None or not fk.converged):
        fault_stop(host, f"pose estimate did not converge: {fk.reason if fk else 'none'}")
        return
    pose = host.estimator.platform_pose.copy() if found is None else found.copy()
    host.motion.enter_pose(pose)
    host.procedures.pose_known = True
    host.tension.admittance_m = np.zeros(host.n)
    # from the tensions the cables carry: the offsets absorb the geometry's error alone,
    # and the distribution eases in from there
    host.tension.ramp_in(views.tension_N(host.degraded), host.active)
    host.distribute(views)
    if host.mode is Mode.FAULT:
        return
    host.lengths.take_over(host.motion.cable_cmd.position, pose, host.tension.desired_N)
    host.monitors.encoders.arm(views)
    host.set_mode(Mode.PRETENSIONED, why)
    where = (
        f"pose found {np.round(pose, 4).tolist()}"
        if found is not None or fk is None
        else f"pose estimate {np.round(pose, 4).tolist()} (rms residual "
        f"{fk.rms_residual_m * 1e3:.2f} mm)"
    )
    host.set_mode(Mode.READY, where)


def react(host: Host, verdicts: list[Verdict]) -> None:
    """Report every verdict (with its cause), set disputed load cells aside, drop broken
    cables, and stop in fault on the first other fault."""
    if not verdicts:
        return
    unknown = host.overload.targets_unknown(host.now)
    if (
        unknown is not None
        and host.causes.cause is None
        and any(_tension_fault(v) for v in verdicts)
    ):
        # the drives ran on through back-to-back gaps: the tensions' excursion is its doing
        verdicts = [Verdict("overload", Severity.FAULT, None, unknown, host.now), *verdicts]
    act = reaction(verdicts, host.causes, host.limits.names)
    for v in act.reported:
        of = f" (consequence of {v.cause})" if v.cause is not None else ""
        host.event("verdict", f"{v.subject}: {v.message}{of}", v)
    host.degraded[act.degrade] = True
    for i in act.broken:
        on_break(host, i)
    fault = act.fault
    if fault is not None and host.mode not in (Mode.FAULT, Mode.ESTOP):
        host.causes.open(fault)
        host.monitors.breaks.upset(fault.time_s)
        fault_stop(host, f"{fault.subject}: {fault.message}")


def _tension_fault(v: Verdict) -> bool:
    """A fault of a rule that a run-on of the drives' targets can raise."""
    return v.severity is Severity.FAULT and v.rule in CONSEQUENCES


def on_overrun(host: Host, missed: int) -> None:
    """Missed deadlines (the next tick's :meth:`Cycle._catch_up` resumes the motion from where
    the drives are); policy hold also stops, and so does an overload (too many ticks of
    the last 0.5 s overran, :mod:`gateway.overload`)."""
    host.event("verdict", f"overrun: {missed} deadline(s) skipped")
    share = host.overload.overran(host.now, missed)
    if host.mode not in (Mode.MOVING, Mode.JOGGING):
        return
    if host.control.overrun_policy == "hold":
        host.begin_stop("overrun (policy hold)", Mode.HOLDING)
    elif host.overload.over(share):
        why = host.overload.why(share) + "; holding (restart `run` without --rate to fit it)"
        verdict = Verdict("overload", Severity.WARN, None, why, host.now)
        host.event("verdict", f"overload: {why}", verdict)
        host.begin_stop("overload: coming to rest", Mode.HOLDING)


def check_path(host: Host) -> None:
    """Start the move once its path check has answered (the check runs off the tick)."""
    reply = host.motion.path_answer()
    if reply is None:
        return
    if reply.ok:
        host.after_stop = Mode.HOLDING
        checked = reply.result["checked_poses"]
        scale = reply.result.get("inertial_scale")
        gentler = (
            ""
            if scale is None
            else f" (inertial wrench at {100 * scale:g} %: slower near the edge)"
        )
        host.set_mode(Mode.MOVING, f"path checked at {checked} poses{gentler}")
    else:
        host.set_mode(Mode.HOLDING, "move refused")
    host.motion.answer(reply)


HANDLERS: dict[str, Callable[[Host, Any], Result]] = {
    "enable": enable,
    "disable": disable,
    "pretension": pretension,
    "move_to": move_to,
    "jog": jog,
    "hold": hold,
    "stop": stop,
    "estop": estop,
    "reset": reset,
    "home": home,
    "calibrate": calibrate,
    "loadcells": loadcells,
    "retension": retension,
    "reload_calibration": reload_calibration,
    "payload": payload,
}
"""One handler per command of :data:`gateway.commands.MODELS`."""
