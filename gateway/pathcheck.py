"""The path check of a move (DESIGN §3): every tick pose of the planned ruckig path must be
wrench-feasible for the whole wrench set before the move starts.

A check is a pure function of the robot, the plan's start state, target and limits, and the
active cables, so it can run anywhere the robot can be rebuilt: :class:`PathChecker` runs it
in a worker process in real time (one QP per pose and payload case, ~0.2 ms each, would hold
a 1 kHz tick; the second core takes it) and inline under the lockstep loop, where CPU time
costs no simulated time and the answer stays deterministic. Both re-plan with ruckig from
the same inputs, which gives the same trajectory.
"""

from __future__ import annotations

import asyncio
import atexit
import math
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from gateway.model.clearance import CableClearance
from gateway.model.heldmode import mass_whitening, slowest_mode_hz
from gateway.model.kinematics import inverse_kinematics
from gateway.model.tension import QPDistributor
from gateway.model.workspace import FeasibilityResult, box_feasible
from gateway.profile.schema import Robot
from gateway.realtime import make_ordinary
from gateway.robot import RobotModel
from gateway.safety.limits import MonitorLimits
from gateway.trajectory import Limits, Plan, Planner, Sample, sample_times


@dataclass(frozen=True, slots=True)
class PathRequest:
    """A move to check: from ``start`` to ``target`` (dof,) under ``limits``, sampled every
    ``period_s``, on the ``active`` (N,) cables."""

    start: Sample
    target: np.ndarray
    limits: Limits
    period_s: float
    active: np.ndarray
    payload_kg: float = 0.0
    """The payload declared at the COM (the ``payload`` command)."""


@dataclass(frozen=True, slots=True)
class PathVerdict:
    """``checked`` poses were feasible; when ``feasible`` is False the first infeasible one
    is at ``time_s`` (from the start) of ``duration_s``, at ``pose`` (dof,), and the cables
    cannot balance ``wrench`` (dof,)."""

    feasible: bool
    checked: int
    duration_s: float
    time_s: float = float("nan")
    pose: np.ndarray | None = None
    wrench: np.ndarray | None = None
    why: str = ""
    limits: Limits | None = None
    """The limits of the plan judged: the request's, or gentler by ``scale`` where the
    inertial wrench of the faster plan did not fit."""
    scale: float = 1.0

    def refusal(self) -> str:
        assert self.pose is not None
        return (
            f"move_to: path leaves the accepted workspace at t = {self.time_s:.3f} s "
            f"of {self.duration_s:.3f} s, pose {np.round(self.pose, 4).tolist()}: {self.why}"
            + (
                ""
                if self.scale == 1.0
                else f" (with the inertial wrench at {100 * self.scale:g} %)"
            )
        )


@dataclass(frozen=True, slots=True)
class Standing:
    """A pose as a place to hold: why it is not accepted (None: it is), whether two cables
    touch there, and how far its tension margin (N; ∞ where the cables cannot balance the
    wrench set) and its slowest held mode (Hz) fall short of what a target keeps (0: not)."""

    why: str | None
    touching: bool
    margin_short_N: float
    mode_short_hz: float

    def no_worse_than(self, start: Standing) -> str | None:
        """None when a jog from ``start``, a rest outside the accepted workspace (a stop
        that ran past its contour), may go on to this pose: accepted, or no two cables
        touch here and neither shortfall is larger than ``start``'s; else why it stops."""
        if self.why is None or self.touching:
            return self.why
        if self.margin_short_N > start.margin_short_N:
            return f"{self.why} (more than the {start.margin_short_N:.1f} N short where it began)"
        if self.mode_short_hz > start.mode_short_hz:
            return f"{self.why} (more than the {start.mode_short_hz:.2f} Hz short where it began)"
        return None


class PoseChecker:
    """Is a pose in the accepted workspace: wrench-feasible for the robot's whole wrench set
    (and the inertial wrench of the plan there) within the commanded tension box
    [t_min + h, t_max − h], with at least the required margin (:mod:`gateway.safety.limits`)?
    ``kin td``/``kin wfw`` and the cycle judge with this one definition."""

    def __init__(self, model: RobotModel, limits: MonitorLimits | None = None) -> None:
        limits = limits or MonitorLimits.from_profile(model)
        self.model = model
        self.t_low_N = model.t_min_N + limits.headroom_N
        self.t_high_N = model.t_max_N - limits.headroom_N
        self.qp = QPDistributor(model.pattern.dof, self.t_low_N, self.t_high_N)
        self.required_margin_N = limits.wfw_margin_warn_N
        self.clearance = CableClearance(model)
        anchors = model.geometry.platform_anchors_m
        self._reach_m = float(np.linalg.norm(anchors, axis=1).max()) if anchors.size else 0.0
        """max |b_i| (m): how far a platform anchor is from the point the pose turns about."""
        ws = model.profile.workspace
        extra = []
        if ws.payload_kg > 0:
            extra.append(f"up to {ws.payload_kg:g} kg more (workspace.payload_kg)")
        if any(ws.force_range_N or ()) or any(ws.moment_range_Nm or ()):
            extra.append("the external wrench box (workspace.force_range_N, moment_range_Nm)")
        self._wrench_set_said = (
            f" (the wrench set: the {model.mass_kg:g} kg platform, {' and '.join(extra)})"
            if extra
            else ""
        )
        """Where a refused wrench comes from, for a user who asked for a pose that holds
        the platform alone."""
        every = np.ones(model.n_cables, dtype=bool)
        self.whitening = mass_whitening(model)
        """W (dof, dof) of the platform's mass (:func:`mass_whitening`)."""
        self.home_mode_hz = slowest_mode_hz(model, model.home_pose, every, self.whitening)
        self.min_mode_hz = self.home_mode_hz * math.sqrt(ws.min_held_stiffness)
        """A target's slowest held mode must be at least this (Hz)."""
        # the first check loads numba's kinematics and the plan's inertial wrench (after
        # an upgrade it compiles them: seconds) and sets the QP up, ~5 ms: here, while the
        # daemon starts, not in the tick that takes the first move_to (an overrun) or in
        # the first move's path check (its worker beside the cycle on two cores)
        self(model.home_pose, np.ones(model.n_cables, dtype=bool), np.zeros(model.pattern.dof))

    def __call__(
        self,
        pose: np.ndarray,
        active: np.ndarray,
        acceleration: np.ndarray | None = None,
        payload_kg: float = 0.0,
    ) -> FeasibilityResult:
        at = inverse_kinematics(self.model.geometry, pose).structure_matrix
        wrenches = self.model.wrench_set(pose, acceleration, payload_kg)
        return box_feasible(self.qp, at, wrenches, active)

    def why_not(self, result: FeasibilityResult, share: float = 1.0) -> str | None:
        """None when ``result`` is accepted with ``share`` of the required margin (a target:
        all of it; a pose on a path: :data:`PATH_MARGIN_SHARE`), else the reason."""
        if not result.feasible:
            return (
                f"the cables cannot balance wrench {np.round(result.worst_vertex, 2).tolist()} "
                f"within their commanded tension box{self._wrench_set_said}"
            )
        required = share * self.required_margin_N
        if result.margin_N < required:
            of = "" if share == 1.0 else f"{100 * share:g} % of "
            kept = math.floor(result.margin_N * 100.0) / 100.0  # 4.96 N is not "5.0 N below 5 N"
            return (
                f"tension margin {kept:.2f} N, below the required {required:g} N "
                f"({of}control.wfw_margin_warn_N) at wrench "
                f"{np.round(result.worst_vertex, 2).tolist()}"
            )
        return None

    def _leaving(self, edge: float | None, margin_N: float) -> float | None:
        """A path that starts below the margin a path keeps (where a jog's or an estop's
        stop left the platform, a tick's travel past the contour: room's yaw jog stopped at
        1.3 N where 2.2 N is kept, and every move back was refused at t = 0) goes on while
        its margin stays above ``edge``, the least it has kept so far less
        :data:`LEAVING_SLACK` of the required margin (the jerk-limited start's inertial
        wrench), until it reaches the margin. Returns the new ``edge`` (None at the start:
        from the start's margin), or None where the path falls under it."""
        slack = LEAVING_SLACK * self.required_margin_N
        if edge is None:
            return margin_N - slack
        if margin_N < edge:
            return None
        return max(edge, margin_N - slack)

    def why_not_target(
        self, pose: np.ndarray, active: np.ndarray, payload_kg: float = 0.0
    ) -> str | None:
        """None when ``pose`` (dof,) is accepted as a place to hold: no two cables touch
        (:mod:`gateway.model.clearance`), wrench-feasible with the whole margin, and held
        by the ``active`` cables' lengths no less stiffly than
        ``workspace.min_held_stiffness`` of home (:mod:`gateway.model.heldmode`)."""
        return self.standing(pose, active, payload_kg).why

    def standing(self, pose: np.ndarray, active: np.ndarray, payload_kg: float = 0.0) -> Standing:
        """How ``pose`` (dof,) stands as a place to hold (:meth:`why_not_target`'s rules),
        with the figures a jog back in compares (:meth:`Standing.no_worse_than`)."""
        touching = self.clearance.why_not(pose, active)
        result = self(pose, active, None, payload_kg)
        mode_hz = slowest_mode_hz(self.model, pose, active, self.whitening)
        why = touching or self.why_not(result)
        if why is None and mode_hz < self.min_mode_hz:
            share = self.model.profile.workspace.min_held_stiffness
            why = (
                f"its lengths hold the platform there with its slowest mode at {mode_hz:.2f} "
                f"Hz, below {self.min_mode_hz:.2f} Hz (workspace.min_held_stiffness {share:g} "
                f"of the home pose's {self.home_mode_hz:.2f} Hz): near a singularity of the "
                f"cable Jacobian, a move's end would set it swaying"
            )
        margin_N = result.margin_N if result.feasible else -math.inf
        return Standing(
            why,
            touching is not None,
            max(0.0, self.required_margin_N - margin_N),
            max(0.0, self.min_mode_hz - mode_hz),
        )

    def sweep(self, limits: Limits, period_s: float) -> int:
        """How many clearance samples a tick of a path under ``limits`` gets. Between two
        samples Δt apart a point of a cable moves at most s·Δt, s = ‖v‖ + Σ|ė_k|·max|b_i|
        (the platform anchors' speed bound at the limits: each Euler rate turns about a
        unit axis), so two centre lines that keep radii + ``cable_clearance_m`` at the
        samples come at most s·Δt closer between them (each drops at most s·Δt/2 towards
        the middle). Sampled so that s·Δt ≤ :data:`SWEEP_SHARE` of the clearance (the rest
        for vibration and the anchors' survey error), no two cables touch on the way: 3 a
        tick for CoGiRo at 200 Hz (s = 2.2 m/s, 10.8 mm a tick). A clearance of 0 has no
        allowance to spend: the tick poses alone are checked."""
        clearance = self.clearance.clearance_m
        if clearance <= 0.0 or not self.clearance.judged.any():
            return 1
        dim = self.model.pattern.dim
        v = np.abs(limits.velocity)
        speed = float(np.linalg.norm(v[:dim]) + v[dim:].sum() * self._reach_m)
        return max(1, math.ceil(speed * period_s / (SWEEP_SHARE * clearance) - 1e-9))

    def _touching(
        self, plan: Plan, t0: float, t1: float, sweep: int, active: np.ndarray
    ) -> tuple[float, Sample, str | None]:
        """The first of ``sweep`` evenly spaced times after ``t0`` up to ``t1`` where two
        ``active`` cables touch: (time, the plan's sample there, why); else (``t1``, its
        sample, None)."""
        for k in range(1, sweep):
            t = t0 + (t1 - t0) * k / sweep
            sample = plan.at(t)
            why = self.clearance.why_not(sample.position, active)
            if why is not None:
                return t, sample, why
        sample = plan.at(t1)
        return t1, sample, self.clearance.why_not(sample.position, active)

    def path(self, request: PathRequest, planner: Planner) -> PathVerdict:
        """Check every tick pose of the ruckig plan of ``request``: its cables clear each
        other, and it holds with its acceleration. Where a pose that holds at rest does not
        hold with the plan's inertial wrench (m·a, I·α + ω×Iω: a move that starts or ends
        near the edge of the workspace), the plan is made again with its inertial wrench
        scaled by each of :data:`SLOWER_SCALES` in turn (:meth:`Limits.gentler`); the
        verdict is the first plan that holds, or the refusal of the last one tried (or of a
        pose that does not hold even at rest, or where two cables touch)."""
        checked = 0
        for scale in (1.0, *SLOWER_SCALES):
            limits = request.limits.gentler(scale)
            plan = planner.to_position(request.start, request.target, limits, 0.0)
            times = sample_times(plan, request.period_s)
            sweep = self.sweep(limits, request.period_s)
            edge: float | None = None
            for k, t in enumerate(times):
                t, sample, touching = self._touching(
                    plan, times[k - 1] if k else t, t, sweep if k else 1, request.active
                )
                result: FeasibilityResult | None = None
                if touching is None:
                    result = self(
                        sample.position, request.active, sample.acceleration, request.payload_kg
                    )
                    why = self.why_not(result, PATH_MARGIN_SHARE)
                else:
                    why = touching
                if why is None:
                    edge = None
                    continue
                if result is not None and result.feasible and (k == 0 or edge is not None):
                    edge = self._leaving(edge, result.margin_N)
                    if edge is not None:
                        continue
                checked += k
                refusal = PathVerdict(
                    False,
                    checked,
                    plan.duration_s,
                    float(t),
                    sample.position,
                    None if result is None else result.worst_vertex,
                    why,
                    limits,
                    scale,
                )
                # no slower plan helps where two cables touch or the pose cannot hold
                if (
                    touching is not None
                    or self.why_not(
                        self(sample.position, request.active, None, request.payload_kg),
                        PATH_MARGIN_SHARE,
                    )
                    is not None
                ):
                    return refusal
                break
            else:
                return PathVerdict(
                    True, checked + int(times.size), plan.duration_s, limits=limits, scale=scale
                )
        return refusal


PATH_MARGIN_SHARE = 0.75
"""The share of the required WFW margin every pose of a path keeps; a target keeps all of
it. A target accepted on the margin's contour has poses beside it a hair under (SkyCam:
every move from [12.3, −0.1, 4.2], accepted at 5.0 N, was refused 15 ms in at 4.99 N,
at rest too: a held pose no move could leave). The band between is a hysteresis, inside
the WFW monitor's warning at half the margin."""

SWEEP_SHARE = 0.5
"""The share of ``workspace.cable_clearance_m`` that the cables' motion between two
clearance samples of a path may use (:meth:`PoseChecker.sweep`)."""

LEAVING_SLACK = 0.1
"""How far (a share of the required margin) a path that leaves the margin's contour from
below may dip under the least margin it has kept so far."""
SLOWER_SCALES = (0.5, 0.25, 0.1)
"""The inertial-wrench scales a path check tries after the profile's (or the command's)
limits (:meth:`PoseChecker.path`)."""

_worker: tuple[PoseChecker, Planner] | None = None
#: How much lower the worker's scheduling priority is than the daemon's (nice(2) steps).
WORKER_NICENESS = 10


def _start_worker(robot: Robot) -> None:
    global _worker
    # Ctrl-C reaches the whole process group: the parent decides how to stop, not the worker
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # background work: the cycle (and an emulator on the same cores) must not wait for it
    make_ordinary()
    os.nice(WORKER_NICENESS)
    parent = os.getppid()
    threading.Thread(target=_exit_with, args=(parent,), name="parent watch", daemon=True).start()
    model = RobotModel.from_profile(robot)
    _worker = (PoseChecker(model), Planner(model.pattern.dof))
    atexit.register(_drop_worker)


def _drop_worker() -> None:
    """Let the planner go before the interpreter tears ruckig's bindings down (a module
    global outlives them, and each of its objects is reported as leaked)."""
    global _worker
    _worker = None


def _exit_with(parent: int) -> None:
    """A SIGKILLed parent sends no sentinel: the worker leaves when it is re-parented."""
    while os.getppid() == parent:
        time.sleep(0.5)
    os._exit(0)


def _call_in_worker(fn: Callable[[PoseChecker, Any], Any], arg: Any) -> Any:
    assert _worker is not None, "worker not started"
    return fn(_worker[0], arg)


def _check_in_worker(request: PathRequest) -> PathVerdict:
    assert _worker is not None, "worker not started"
    checker, planner = _worker
    return checker.path(request, planner)


class PathChecker:
    """Runs path checks off the tick: ``submit()`` returns an asyncio future of the verdict.

    Inline at submit until :meth:`start_worker` (real time) starts one worker process
    (spawned: no inherited threads or sockets)."""

    def __init__(self, model: RobotModel, limits: MonitorLimits | None = None) -> None:
        self.inline = PoseChecker(model, limits)
        """Single poses (targets, jog stop points), the live WFW margin and the break
        fallback's QP."""
        self._planner = Planner(model.pattern.dof)
        self._pool: ProcessPoolExecutor | None = None

    def start_worker(self) -> None:
        """Start the worker and wait until it is up (imports done), before any motion."""
        if self._pool is None:
            self._pool = ProcessPoolExecutor(
                max_workers=1,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_start_worker,
                initargs=(self.inline.model.profile,),
            )
            self._pool.submit(int).result()

    def submit(self, request: PathRequest) -> asyncio.Future[PathVerdict]:
        loop = asyncio.get_running_loop()
        if self._pool is None:
            future: asyncio.Future[PathVerdict] = loop.create_future()
            future.set_result(self.inline.path(request, self._planner))
            return future
        submitted: Future[PathVerdict] = self._pool.submit(_check_in_worker, request)
        return asyncio.wrap_future(submitted, loop=loop)

    def run(self, fn: Callable[[PoseChecker, Any], Any], arg: Any) -> asyncio.Future[Any]:
        """fn(checker, arg) off the tick (a procedure's planning or fit): in the worker,
        or inline (lockstep: deterministic) before it is started; ``fn`` a module-level
        function and ``arg`` picklable."""
        loop = asyncio.get_running_loop()
        if self._pool is None:
            future: asyncio.Future[Any] = loop.create_future()
            try:
                future.set_result(fn(self.inline, arg))
            except Exception as error:  # the procedure reads it from the future
                future.set_exception(error)
            return future
        return asyncio.wrap_future(self._pool.submit(_call_in_worker, fn, arg), loop=loop)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
