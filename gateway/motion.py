"""The commanded motion (DESIGN §3.3): ruckig plans and the command samples they give, in
pose space (moves, pose jogs, stops in pose mode) or in cable space (pretension,
procedures, cable jogs, stops before the pose is known).

Every command sample is for ``cmd_s``, the SYNC it goes out with (the last tick's time +
one period): a plan that continues from it starts there, or it would jump a period.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass

import numpy as np

from gateway.commands import Jog, MoveTo, Reply
from gateway.interpolation import DriveInterpolation
from gateway.model.heldmode import payout_sensitivity
from gateway.pathcheck import PathChecker, PathRequest, PathVerdict, Standing
from gateway.profile.schema import Robot
from gateway.robot import RobotModel
from gateway.safety.kernels import settled
from gateway.safety.limits import MonitorLimits
from gateway.trajectory import Limits, Plan, Planner, Sample, hold_plan

STILL_M_S = 0.005
"""A cable (m/s) or pose axis (m/s, rad/s) commanded slower than this is still (load cell
vs torque compared)."""
SENSED_M = 1e-4
"""Travel of a jogged cable (m) from which the tensions' change per metre so far is taken
as a second sensitivity beside the elastic model's (0.1 mm: ~20 N on IPAnema's cables,
well above the load cells' noise)."""
SETTLE_S = 0.05
"""A cable counts as moving this long after its command last did: the drive's servo
transient (rotor inertia J·a and the friction's sign on the torque view) outlasts the
command's own change by a few time constants of a ~30 Hz CSP loop (ζ 0.9: 4/(ζω) = 24 ms)."""
JOG_GUARD_PERIOD_S = 0.004
"""How often the pose jog's guard judges its rest pose (s; every tick at 250 Hz and below):
the judgement (a ruckig stop, the wrench set's QPs, the held stiffness) took IPAnema's
jogging tick at 1 kHz to 315 µs median, twice a moving one. Judged every k-th tick, it
looks k − 1 ticks further ahead, so the stop it calls still begins in time."""


def _ahead(at: np.ndarray, sent: Sample, held: bool, period_s: float) -> Sample:
    """The command one period ahead of where the drives are, ``at``, at the rate and
    acceleration that went out in ``sent``; ``held``: at ``at``, at rest."""
    if held:
        rest = np.zeros_like(at)
        return Sample(at.copy(), rest, rest.copy())
    return Sample(at + sent.velocity * period_s, sent.velocity, sent.acceleration)


@dataclass
class _PendingMove:
    request: PathRequest
    verdict: asyncio.Future[PathVerdict]
    reply: asyncio.Future[Reply]


class Motion:
    """Plans, command samples, the move whose path is being checked and the jog state."""

    def __init__(
        self, model: RobotModel, limits: MonitorLimits, paths: PathChecker, period_s: float
    ) -> None:
        self.model = model
        self.paths = paths
        self.period_s = period_s
        self._unchecked_s = period_s + model.profile.can.extrapolation_s
        """How far a jog runs on before a guard's stop begins: the next tick, or after a
        missed deadline as far as the drives run their targets on."""
        self._guard_ahead_s = (max(1, round(JOG_GUARD_PERIOD_S / period_s)) - 1) * period_s
        """How much later than on the next tick the pose jog's guard judges again (s)."""
        self._guard_due_s = -np.inf
        """The command time from which the guard judges again (a jog taken or renewed: now)."""
        self._pending: _PendingMove | None = None
        self.robot: Robot = model.profile
        self.limits = limits
        self.n = n = model.n_cables
        self.dof = dof = model.pattern.dof
        self.pose_limits = Limits.for_pose(model.pattern, self.robot.control.move_limits)
        self.payload_kg = 0.0
        """The payload declared at the COM: the targets and paths are checked with it."""
        winch = [c.winch.limits for c in self.robot.cables]
        self.cable_limits = Limits(
            np.array([x.velocity_m_s for x in winch]),
            np.array([x.acceleration_m_s2 for x in winch]),
            np.array([x.jerk_m_s3 for x in winch]),
        )
        ws = self.robot.workspace
        bounds = [*(ws.bounds_m or ()), *(ws.angle_bounds_rad or ())]
        self._bounds = np.array(bounds, dtype=float).reshape(-1, 2)
        """(dof, 2) [min, max] per pose coordinate that moves and jogs stay inside."""
        self.pose_planner, self.cable_planner = Planner(dof), Planner(n)
        self.pose_mode = False
        self.pose_cmd = Sample(model.home_pose.copy(), np.zeros(dof), np.zeros(dof))
        self.cable_cmd = Sample(np.zeros(n), np.zeros(n), np.zeros(n))
        self._sent = self.pose_cmd, self.cable_cmd
        """The command samples that went out with the last SYNC."""
        self._pose_line = DriveInterpolation(
            period_s, model.profile.can.extrapolation_s, np.zeros(dof)
        )
        """The pose the drives' lines run along between SYNCs."""
        self.plan: Plan | None = None
        self.cable_plan: Plan | None = None
        self.cmd_s = 0.0
        self.jog_cable: int | None = None
        self.jog_until_s = 0.0
        self._jog_start_N: np.ndarray | None = None
        """(N,) the load cells when the cable jog began (its first check)."""
        self._jog_sensitivity: np.ndarray | None = None
        """(N,) ∂t/∂L0 of the jogged cable (N/m) at the pose the cable jog began at."""
        self._jog_start_m = 0.0
        """The jogged cable's L0 command when the cable jog began (m)."""
        self._jog_key: tuple[str, int, float] = ("axis", 0, 0.0)
        """(kind "axis" or "cable", index, direction ±1) of the last jog taken."""
        self._jog_from: Standing | None = None
        """How the pose the running pose jog began at stands (judged at its first refused
        rest pose; None until then, after every stop and on entering pose mode)."""
        self._jog_blocked: tuple[tuple[str, int, float], str] | None = None
        """(jog key, why) of the jog a guard stopped last: the same jog again is refused
        until something else moved. Each cable-jog renewal went on from where it stopped,
        with its reference tensions anew (room's c6 fell 20 → 7 N over four); a held jog
        key's renewals restarted a pose jog at the workspace's edge, stopping it anew."""
        self._moving_until_s = np.full(n, -np.inf)
        """(N,) until when each cable counts as moving (its command moved within SETTLE_S)."""
        self._still = np.ones(n, dtype=bool)
        # numba loads the compiled code on its first call: now, not in a tick
        settled(np.zeros(n), False, STILL_M_S, 0.0, SETTLE_S, np.zeros(n), self._still.copy())

    # ---- modes ------------------------------------------------------------------------

    def hold_cables(self, lengths_m: np.ndarray) -> None:
        """Cable mode, at rest at ``lengths_m`` (N,) (the lengths as read)."""
        self.cable_cmd = Sample(lengths_m, np.zeros(self.n), np.zeros(self.n))
        self.plan = self.cable_plan = None
        self.pose_mode = False
        self.jog_cable = None

    def enter_pose(self, pose: np.ndarray) -> None:
        """Pose mode, at rest at ``pose`` (dof,)."""
        self.pose_cmd = Sample(pose, np.zeros(self.dof), np.zeros(self.dof))
        self.plan = self.cable_plan = self._jog_from = None
        self.pose_mode = True
        # the pose, not the drives, jumped: a catch-up before the next SYNC resumes here
        self._pose_line.restart(pose)
        self._sent = self.pose_cmd, self._sent[1]

    def cable_velocity(self, velocity_m_s: np.ndarray) -> None:
        """Cable mode, going to ``velocity_m_s`` (N,) within the cable limits."""
        self.pose_mode = False
        self.plan = None
        self.cable_plan = self.cable_planner.to_velocity(
            self.cable_cmd, velocity_m_s, self.cable_limits, self.cmd_s
        )

    def stop(self) -> None:
        """Come to rest within the profile's limits (ruckig, from the current sample)."""
        self.jog_cable = self._jog_from = None
        if self.pose_mode:
            self.plan = self.pose_planner.to_velocity(
                self.pose_cmd, np.zeros(self.dof), self.pose_limits, self.cmd_s
            )
        else:
            self.cable_plan = self.cable_planner.to_velocity(
                self.cable_cmd, np.zeros(self.n), self.cable_limits, self.cmd_s
            )

    def hold_here(self) -> None:
        """Pose mode: a plan that holds the commanded pose."""
        self.plan = hold_plan(self.pose_planner, self.pose_cmd.position, self.cmd_s)

    def go_to(self, target: np.ndarray, limits: Limits | None = None) -> None:
        self.plan = self.pose_planner.to_position(
            self.pose_cmd, target, limits or self.pose_limits, self.cmd_s
        )

    # ---- the tick ---------------------------------------------------------------------

    def sample(self, t_next: float) -> None:
        """The command samples for the SYNC at ``t_next``."""
        if self.pose_mode:
            if self.plan is not None:
                self.pose_cmd = self.plan.at(t_next)
        elif self.cable_plan is not None:
            self.cable_cmd = self.cable_plan.at(t_next)
        self.cmd_s = t_next

    def sent(self, sync_s: float, following: bool) -> None:
        """The command samples of now went out with the SYNC at ``sync_s`` (what
        :meth:`resume` starts from: a command made after them never reached the drives);
        ``following``: the drives are enabled."""
        self._pose_line.sent(self.pose_cmd.position, sync_s, following)
        self._sent = self.pose_cmd, self.cable_cmd

    def resume(self, sync_s: float, held: bool, drives_m: np.ndarray) -> np.ndarray:
        """Resume after missed deadlines: the drives ran the targets that went out last on
        along their lines, to the L0 ``drives_m`` (N,), and (``held``) stopped there;
        returns the pose (dof,) the pose's line is at then. The command goes on one period
        ahead of that state at the rate that went out (as every SYNC's target is; held: at
        it, at rest), the pose on its own line (:class:`DriveInterpolation`: the drives'
        line runs at the last segment's rate, T/2 behind the plan's, so a pose run on at
        the plan's own velocity drew ahead of the lengths) — not from the samples made
        after those, which the drives never had — and the running plan is planned again
        from it to its goal (ruckig, jerk-limited): the old plan resampled would ask for
        its curvature, ½·a·(m·T)², within one period (a kink that rings the platform on
        stiff cables). The plan keeps its acceleration (unless held): restarting from zero
        dropped the plan's inertial wrench m·a from the distribution at once, a step of the
        desired tensions and so of L0 (0.9 N, 3.8 µm on ipanema1 at 1 kHz), which the drum
        inertia turned into ±60–90 N on the torque view and a false load-cell
        disagreement."""
        pose, cable = self._sent
        at_pose = self._pose_line.at(sync_s)
        if self.pose_mode:
            holding = self.pose_cmd.position
            self.pose_cmd = _ahead(at_pose, pose, held, self.period_s)
            if self.plan is not None:
                self.plan = self.pose_planner.resume(self.plan, self.pose_cmd, sync_s)
            elif not np.array_equal(self.pose_cmd.position, holding):
                # a move that ended just before the gap: its last segment ran on past
                # the target, which is still where to hold (CoGiRo held 0.7 mm off it)
                self.plan = self.pose_planner.to_position(
                    self.pose_cmd, holding, self.pose_limits, sync_s
                )
        self.cable_cmd = _ahead(drives_m, cable, held, self.period_s)
        if not self.pose_mode and self.cable_plan is not None:
            self.cable_plan = self.cable_planner.resume(self.cable_plan, self.cable_cmd, sync_s)
        self.cmd_s = sync_s
        return at_pose

    def still(self, now_s: float, planned_rate_m_s: np.ndarray) -> np.ndarray:
        """(N,) cables whose command has held still for :data:`SETTLE_S` up to ``now_s``:
        there the load cell and the torque view must agree. In pose mode a cable moves
        while the pose does, or while its planned L0 does (``planned_rate_m_s`` (N,), m/s,
        without the admittance's small corrections): a distribution slewed back after
        infeasible poses moves L0 by its stretch term Δt·L/EA at rest, and the rotor's J·a
        puts tens of N on the torque view."""
        if self.pose_mode:
            pose_moving = max(map(abs, self.pose_cmd.velocity.tolist())) >= STILL_M_S
            rate = planned_rate_m_s
        else:
            pose_moving, rate = False, self.cable_cmd.velocity
        return settled(
            rate, pose_moving, STILL_M_S, now_s, SETTLE_S, self._moving_until_s, self._still
        )

    def rest_pose(self, ahead_s: float = 0.0) -> np.ndarray:
        """The pose (dof,) a stop would rest at, begun ``ahead_s`` later on the running
        plan (a jog still accelerating moves its rest pose by more than q̇·T a tick: its
        stopping distance grows too)."""
        return self._rest(self.pose_planner, self.plan, self.pose_cmd, self.pose_limits, ahead_s)

    def _rest(
        self, planner: Planner, plan: Plan | None, state: Sample, limits: Limits, ahead_s: float
    ) -> np.ndarray:
        """Where ``plan`` (from ``state`` now) comes to rest within ``limits`` if a stop
        begins ``ahead_s`` later."""
        if ahead_s > 0.0 and plan is not None:
            state = plan.at(self.cmd_s + ahead_s)
        stop = planner.to_velocity(state, np.zeros_like(state.position), limits, 0.0)
        return stop.at(stop.duration_s).position

    # ---- commands ---------------------------------------------------------------------

    def outside_bounds(self, pose: np.ndarray) -> str | None:
        """Which coordinate of ``pose`` (dof,) is outside ``workspace.bounds_m`` /
        ``angle_bounds_rad``, with its value and bound; None inside."""
        dim = self.model.pattern.dim
        names = self.model.pattern.pose_names
        for k, (lo, hi) in enumerate(self._bounds):
            if not lo <= pose[k] <= hi:
                field, unit = ("bounds_m", "m") if k < dim else ("angle_bounds_rad", "rad")
                return (
                    f"pose[{k}] ({names[k]}) = {pose[k]:.4g} {unit} outside workspace."
                    f"{field}[{k - (0 if k < dim else dim)}] [{lo:g}, {hi:g}] {unit}"
                )
        return None

    def jog_guard(self, active: np.ndarray) -> str | None:
        """Why a pose jog must stop now: a stop begun a tick later, or as late as a missed
        deadline lets the drives run on (``can.extrapolation_s``), would rest outside the
        bounds or outside the accepted workspace. Stopped a tick late, room's yaw rested at
        2.4 N of margin where 2.9 N is kept; looking one tick ahead, IPAnema's yaw at 0.3
        rad/s in real time rested past the contour after a stall, where the jog back was
        stopped at once. A jog that began at a rest outside goes on while its rest poses
        are no worse than that one (:meth:`Standing.no_worse_than`); the pose where it began
        is judged once, at its first refused rest. Judged every k-th tick
        (:data:`JOG_GUARD_PERIOD_S`), a stop it calls begins up to k − 1 ticks later than
        one called on the next tick could: its rest pose is taken that much further on."""
        if self.cmd_s < self._guard_due_s - 1e-9:
            return None
        self._guard_due_s = self.cmd_s + self.period_s + self._guard_ahead_s
        rest = self.rest_pose(self._unchecked_s + self._guard_ahead_s)
        here = self.pose_cmd.position
        out = self.outside_bounds(rest)
        if out is None or self._beyond(rest) <= self._beyond(here):
            checker = self.paths.inline
            standing = checker.standing(rest, active, self.payload_kg)
            out = standing.why
            if out is not None:
                if self._jog_from is None:  # the first refused rest of this jog: from where
                    self._jog_from = checker.standing(here, active, self.payload_kg)
                if self._jog_from.why is not None:  # it began outside: a jog back goes on
                    out = standing.no_worse_than(self._jog_from)
        return self._block(out)

    def _block(self, why: str | None) -> str | None:
        """``why`` a guard stops the running jog, remembered against its renewal."""
        if why is not None:
            self._jog_blocked = (self._jog_key, why)
        return why

    def _beyond(self, pose: np.ndarray) -> float:
        """Σ over coordinates of how far ``pose`` (dof,) is outside its bounds (m + rad)."""
        lo, hi = self._bounds[:, 0], self._bounds[:, 1]
        return float(np.sum(np.maximum(lo - pose, 0.0) + np.maximum(pose - hi, 0.0)))

    def why_not(self, pose: np.ndarray, active: np.ndarray) -> str | None:
        """Why ``pose`` (dof,) is outside the accepted workspace of the ``active`` cables
        (with the declared payload)."""
        return self.paths.inline.why_not_target(pose, active, self.payload_kg)

    def request_move(self, cmd: MoveTo, active: np.ndarray) -> asyncio.Future[Reply] | str:
        """Check ``cmd`` against the profile and its target against the accepted
        workspace, then submit its path check: the future of the reply it gets once the
        check answers (:meth:`path_answer`), or why it is refused now."""
        request = self._move_limits(cmd)
        if isinstance(request, str):
            return request
        target, limits = request
        why = self.why_not(target, active)
        if why is not None:
            return (
                f"move_to: target {np.round(target, 4).tolist()} is outside the "
                f"accepted workspace: {why}"
            )
        path = PathRequest(
            self.pose_cmd, target, limits, self.period_s, active.copy(), self.payload_kg
        )
        reply: asyncio.Future[Reply] = asyncio.get_running_loop().create_future()
        self._pending = _PendingMove(path, self.paths.submit(path), reply)
        self._jog_blocked = None
        return reply

    def path_answer(self) -> Reply | None:
        """None while the path check runs; then its reply (not yet sent): ok — the move is
        planned from the current sample — or the refusal."""
        pending = self._pending
        if pending is None or not pending.verdict.done():
            return None
        error = pending.verdict.exception()
        if error is not None:
            return Reply(False, f"move_to: path check failed: {error!r}")
        verdict = pending.verdict.result()
        if not verdict.feasible:
            return Reply(False, verdict.refusal())
        assert verdict.limits is not None
        self.go_to(pending.request.target, verdict.limits)
        result = {"duration_s": verdict.duration_s, "checked_poses": verdict.checked}
        if verdict.scale != 1.0:  # the faster plan's inertial wrench did not fit
            result["inertial_scale"] = verdict.scale
        return Reply(True, result=result)

    def answer(self, reply: Reply) -> None:
        """Send ``reply`` to the move waiting for one (its path check is abandoned)."""
        if self._pending is not None:
            self._pending.reply.set_result(reply)
            self._pending = None

    def _move_limits(self, cmd: MoveTo) -> tuple[np.ndarray, Limits] | str:
        """The target (dof,) and the limits of ``cmd`` (each a fraction of the profile's),
        or why it is refused."""
        target = np.asarray(cmd.pose, dtype=float)
        if target.size != self.dof:
            return (
                f"move_to: pose has {target.size} numbers, the {self.model.pattern.value} "
                f"pattern has {self.dof}"
            )
        out = self.outside_bounds(target)
        if out is not None:
            return f"move_to: {out}"
        full, dim = self.pose_limits, self.model.pattern.dim
        scale, scale_a = np.ones(self.dof), np.ones(self.dof)
        linear, angular = slice(0, dim), slice(dim, None)
        for name, value, axes, limit, out in (
            ("max_velocity", cmd.max_velocity, linear, full.velocity, scale),
            ("max_acceleration", cmd.max_acceleration, linear, full.acceleration, scale_a),
            ("max_angular_velocity", cmd.max_angular_velocity, angular, full.velocity, scale),
            (
                "max_angular_acceleration",
                cmd.max_angular_acceleration,
                angular,
                full.acceleration,
                scale_a,
            ),
        ):
            if value is None or limit[axes].size == 0:
                continue
            if value > limit[axes][0]:
                return f"move_to: {name} = {value:g} above the profile limit {limit[axes][0]:g}"
            out[axes] = value / limit[axes][0]
        return target, Limits(full.velocity * scale, full.acceleration * scale_a, full.jerk)

    def jog(self, cmd: Jog, now_s: float, timeout_s: float) -> str | None:
        """Start (or renew) the jog of ``cmd`` until ``now_s + timeout_s`` (dead man), or
        say why not."""
        if not np.isfinite(cmd.velocity):
            return "jog: velocity must be finite"
        names = self.limits.names
        if cmd.cable is not None:
            if cmd.cable not in names:
                return f"jog: unknown cable {cmd.cable!r} (have {', '.join(names)})"
            i = names.index(cmd.cable)
            if abs(cmd.velocity) > self.cable_limits.velocity[i]:
                return (
                    f"jog: velocity {cmd.velocity:g} m/s above the cable limit "
                    f"{self.cable_limits.velocity[i]:g} m/s"
                )
            why = self._blocked(("cable", i, float(np.sign(cmd.velocity))), cmd.cable)
            if why is not None:
                return why
            velocity = np.zeros(self.n)
            velocity[i] = cmd.velocity
            if self.jog_cable != i:  # a new jog (not a renewal): its tensions from now
                self._jog_start_N = None
            self.cable_velocity(velocity)
            self.jog_cable = i
        else:
            axes = list(self.model.pattern.pose_names)
            if cmd.axis not in axes:
                return f"jog: unknown axis {cmd.axis!r} (have {', '.join(axes)})"
            k = axes.index(cmd.axis)
            if abs(cmd.velocity) > self.pose_limits.velocity[k]:
                return (
                    f"jog: velocity {cmd.velocity:g} above the profile limit "
                    f"{self.pose_limits.velocity[k]:g} on axis {cmd.axis}"
                )
            if not self.pose_mode:
                return "jog: pose jog needs a known pose (pretension first)"
            why = self._blocked(("axis", k, float(np.sign(cmd.velocity))), f"axis {cmd.axis}")
            if why is not None:
                return why
            velocity = np.zeros(self.dof)
            velocity[k] = cmd.velocity
            self.jog_cable = None
            self.plan = self.pose_planner.to_velocity(
                self.pose_cmd, velocity, self.pose_limits, self.cmd_s
            )
            self._guard_due_s = -np.inf  # a new plan: judged on the next tick
        self.jog_until_s = now_s + timeout_s
        return None

    def _blocked(self, key: tuple[str, int, float], label: str) -> str | None:
        """Why the jog of ``key`` is refused (a guard stopped this one), or None: then it
        is the jog taken."""
        if self._jog_blocked is not None and self._jog_blocked[0] == key:
            positive = key[2] > 0
            way = (
                ("paying out" if positive else "reeling in")
                if key[0] == "cable"
                else ("positive" if positive else "negative")
            )
            return f"jog: {label} {way} was stopped: {self._jog_blocked[1]}; jog it back or move"
        self._jog_key, self._jog_blocked = key, None
        return None

    def cable_jog_limit(self, tension_N: np.ndarray, active: np.ndarray) -> str | None:
        """Why the cable jog must stop: an active cable's load cell (N,) near the limit its
        tension moves to. On a redundant robot one cable's length moves every tension (the
        platform settles where the others balance it): room's c8 fell from 21 N to slack
        while c1 paid out 2 mm. Each tension is taken to where a stop begun as late as the
        pose jog's guard looks (a tick, or the drives' run-on after a missed deadline)
        would leave it, by the held platform's payout sensitivity
        (:func:`gateway.model.heldmode.payout_sensitivity`, at the pose the jog began at):
        watching only how far the tensions had gone, a 5 cm/s jog stopped with 55 N left
        on IPAnema's w6 and went on to 15 N, slack. And every cable towards where its
        tension went since the jog began, once that is more than its monitor margin (what
        the elastic model lacks; noise does not stop a jog)."""
        i = self.jog_cable
        assert i is not None
        length_m = self.cable_cmd.position[i]
        if self._jog_start_N is None:
            self._jog_start_N, self._jog_start_m = tension_N.copy(), length_m
            self._jog_sensitivity = payout_sensitivity(
                self.model, self.pose_cmd.position, tension_N, active, i, self.payload_kg
            )
        t_min, t_max, band = self.model.t_min_N, self.model.t_max_N, self.limits.tension_margin_N
        margin = 2 * band + 0.02 * (t_max - t_min)
        went = tension_N - self._jog_start_N
        change = went.copy()
        v = self.cable_cmd.velocity[i]
        change[i] = -np.sign(v) * np.inf if v else 0.0  # paid out: its tension falls
        falling = active & (change < -band) & (tension_N < t_min + margin)
        rising = active & (change > band) & (tension_N > t_max - margin)
        rest = self._rest(
            self.cable_planner,
            self.cable_plan,
            self.cable_cmd,
            self.cable_limits,
            self._unchecked_s,
        )
        ahead_m, traveled_m = rest[i] - length_m, length_m - self._jog_start_m
        seen = went / traveled_m if abs(traveled_m) >= SENSED_M else None
        low, high = tension_N.copy(), tension_N.copy()  # where a stop may leave them
        for per_m in (self._jog_sensitivity, seen):  # the model's, and as the jog went
            if per_m is not None:
                low = np.minimum(low, tension_N + per_m * ahead_m)
                high = np.maximum(high, tension_N + per_m * ahead_m)
        falling |= active & (low < t_min + margin)
        rising |= active & (high > t_max - margin)
        near = np.flatnonzero(falling | rising)
        if near.size == 0:
            return None
        j = int(near[0])
        at_rest = low[j] if falling[j] else high[j]
        parts = [f"{self.limits.names[j]} at {tension_N[j]:.1f} N"] if j != i else []
        if at_rest != tension_N[j]:
            parts.append(f"{at_rest:.1f} N at rest")
        said = f" ({', '.join(parts)})" if parts else ""
        return self._block(f"cable jog stopped at {tension_N[i]:.1f} N, near a limit{said}")
