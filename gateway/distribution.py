"""Desired cable tensions each tick (DESIGN §3.4): the distribution of the wrench acting
at the commanded pose, its live WFW margin, the ramp back after infeasible poses, and the
admittance that closes the tension loop on the lengths.

The distribution solves Aᵀt = −w_ext with t in the commanded box [t_min + h, t_max − h]
(min ‖t − t_ref‖, OSQP; or the closed form), w_ext = gravity + d'Alembert wrench at the
commanded acceleration. The admittance integrates the tension error into a length
correction, ΔL0 = γ·T·(t − t_d) per tick, clipped to ±limit_m — along the pose directions
whose lengths hold the platform nearer its target than its tensions, the error's
internal-force part only (:func:`admit`, :mod:`gateway.model.holding`): all of them on
CoGiRo, the position on IPAnema and room.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from gateway.model.heldmode import admittance_gain_cap, slowest_mode_at
from gateway.model.holding import HeldPoseSpread, held_coordinates, held_rows
from gateway.model.kinematics import CableState, cable_arrays
from gateway.model.linalg import cholesky_solve
from gateway.model.pose import pose_arrays
from gateway.model.statics import external_arrays, gravity_arrays
from gateway.model.tension import (
    WARM_ITERATIONS,
    TensionResult,
    box_margin,
    closed_form_distribution,
    dual_newton,
    unconstrained_multipliers,
)
from gateway.model.workspace import nearest_feasible_position
from gateway.pathcheck import PoseChecker
from gateway.poseframe import PoseFrame
from gateway.profile.schema import Control
from gateway.robot import RobotModel

WFW_MARGIN_PERIOD_S = 0.1
"""Time between evaluations of the WFW margin (a second QP, ~60 µs: every 10th tick put it
in the tick's p99); a warning, it changes over a move, not a tick; an infeasible
distribution is reported at once."""

GAIN_PERIOD_S = 0.05
"""Time between evaluations of the admittance gain's cap at the distributed pose (the held
platform's slowest mode, ~3 µs compiled; :func:`admittance_gain_cap`): at 0.5 m/s a move goes 25 mm
meanwhile, over which the mode changes by a few %; never on the margin's tick."""
TENSION_SLEW_S = 0.2
"""Time a distribution that comes back after infeasible poses takes at the least to cross
a cable's whole box."""
EASE_S = 0.1
"""Time constant of the ease from one distribution to the next when the wrench changes at
rest (a payload declared) or a pose is taken over from the tensions the cables carry: the
step Δt between them fades as (1 − T/τ)^k on top of each tick's distribution, so its
stretch term Δt·L/EA reaches L0 at Δt·L/(EA·τ) at most. Slewed in one
tick instead (2 N on the room's cables: 19 µm in 5 ms), the rotor's J·a put a load cell's
torque view 8 N off, to 0.98 of its agreement band."""
EASED_N = 0.01
"""An ease ends when no cable is this far from the distribution it goes to."""


@dataclass(frozen=True, slots=True)
class WfwSample:
    """What the WFW monitor is told: is the wrench distributable now, with what margin."""

    feasible: bool
    margin_N: float
    reason: str | None


@dataclass(frozen=True, slots=True)
class Refuge:
    """Where to hold after a break: ``pose`` (None: nowhere near), and the margin (N) when it
    is the pose the platform is at."""

    pose: np.ndarray | None
    margin_here_N: float | None


@njit(cache=True)
def stiffness_into(ea_N: np.ndarray, lengths_m: np.ndarray, out: np.ndarray) -> float:
    """The cables' axial stiffness k = EA/l (N,) (N/m) into ``out``; returns the largest."""
    largest = 0.0
    for i in range(out.shape[0]):
        out[i] = ea_N[i] / lengths_m[i]
        largest = max(largest, out[i])
    return largest


@njit(cache=True)
def distribute_at(
    base: np.ndarray,
    platform: np.ndarray,
    pose: np.ndarray,
    acceleration: np.ndarray,
    mass_kg: float,
    com_m: np.ndarray,
    gravity_m_s2: np.ndarray,
    inertia_kg_m2: np.ndarray,
    payload_kg: float,
    ea_N: np.ndarray,
    stiffness_N_m: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    ref: np.ndarray,
    lam: np.ndarray,
    warm: bool,
    t_min_N: np.ndarray,
    t_max_N: np.ndarray,
    active: np.ndarray,
) -> tuple:
    """A tick's distribution in one compiled call: IK and gravity at ``pose``
    (:func:`gateway.model.statics.pose_statics`), EA/l into ``stiffness_N_m`` (N,), the
    external wrench w = gravity + the platform's d'Alembert wrench at q̈ + the payload's
    m_p·(g − a) at the COM (:meth:`gateway.poseframe.PoseFrame.wrench`), and the dual Newton
    from λ (``lam`` (dof,), in place; filled first unless ``warm``) in the boxes ``lo``,
    ``hi`` about ``ref`` (:meth:`gateway.model.tension.QPDistributor.solve`). Returns the
    lengths, unit vectors, lever arms, Aᵀ, gravity wrench, w, t, the Newton steps, the
    status, the box margin (N) and the largest stiffness (N/m)."""
    dim, dof = base.shape[1], pose.shape[0]
    position, rotation = pose_arrays(pose, dim)
    lengths, unit, lever, at = cable_arrays(base, platform, position, rotation, dof)
    gravity = gravity_arrays(rotation, mass_kg, com_m, gravity_m_s2, dof)
    stiffest = stiffness_into(ea_N, lengths, stiffness_N_m)
    w = external_arrays(
        pose, acceleration, gravity, mass_kg, com_m, gravity_m_s2, inertia_kg_m2, payload_kg
    )
    if not warm:
        lam[:] = unconstrained_multipliers(at, w, ref)
    t, iterations, status = dual_newton(at, w, lo, hi, ref, lam, WARM_ITERATIONS)
    margin = box_margin(t, t_min_N, t_max_N, active) if status != 2 else 0.0
    return lengths, unit, lever, at, gravity, w, t, iterations, status, margin, stiffest


@njit(cache=True)
def admit(
    admittance_m: np.ndarray,
    measured_N: np.ndarray,
    desired_N: np.ndarray,
    closed: np.ndarray,
    gain_m_per_N: float,
    limit_m: float,
    structure: np.ndarray,
    stiffness_N_m: np.ndarray,
    held_rows: np.ndarray,
    relax: float,
) -> None:
    """One admittance step, ΔL0 = γ·(t − t_d) on each closed cable with a finite error, the
    sum clipped to ±limit (m). With ``held_rows`` E (m, dof; m = 0: every tension), the sum
    is kept off the wrenches E forbids: y = k·ΔL0 (the tension change if the platform
    stayed) is projected onto E·Aᵀy = 0 over the closed cables,
    y ← y − A·Eᵀ(E·AᵀA·Eᵀ)⁻¹E·Aᵀy, and ΔL0 = y/k — so the lengths do not push the platform
    along what its lengths hold, and the wrench part of the error there (the model's,
    anchors a survey off) stays (:func:`gateway.model.holding.held_rows`: the net force for
    "position"; E = I: Aᵀ·K·ΔL0 = 0, the internal force only). The sum, not the step: what
    was internal at the last target is not at the next (projecting the steps alone,
    CoGiRo's tour ended 7.4 mrad off a target held at 3.5 mrad when moved to directly).
    ``relax`` (0 … 1] of the forbidden part goes per tick, the tension loop's own pace
    γ·T·k: what a run-on through missed deadlines put there (:meth:`Distribution.
    take_run_on`) is taken back over tens of ms, not stepped out of the lengths (room's
    stiff cables rang to 330 N and slack), and at rest the part left, the forbidden
    tension error over k, holds the platform µm off (H⁻¹Aᵀ·e, H its stiff length-held
    stiffness). Where the closed cables cannot span the forbidden wrenches, no step.
    (N,) arrays, ``admittance_m`` in place; ``structure`` Aᵀ (dof, N) at the commanded
    pose, ``stiffness_N_m`` EA/l (N,)."""
    n, dof = admittance_m.shape[0], structure.shape[0]
    m = held_rows.shape[0]
    total = admittance_m.copy()
    for i in range(n):
        error = measured_N[i] - desired_N[i]
        if closed[i] and np.isfinite(error):
            total[i] += gain_m_per_N * error
    if m > 0:
        y = np.where(closed, total * stiffness_N_m, 0.0)
        gram, wrench = np.zeros((dof, dof)), np.zeros(dof)
        for a in range(dof):
            for i in range(n):
                if closed[i]:
                    wrench[a] += structure[a, i] * y[i]
                    for b in range(dof):
                        gram[a, b] += structure[a, i] * structure[b, i]
        side, rhs = np.zeros((dof, m)), np.zeros(m)  # side = gram·Eᵀ
        for a in range(dof):
            for j in range(m):
                for b in range(dof):
                    side[a, j] += gram[a, b] * held_rows[j, b]
        reduced = np.zeros((m, m))
        for j in range(m):
            for a in range(dof):
                rhs[j] += held_rows[j, a] * wrench[a]
                for c in range(m):
                    reduced[j, c] += held_rows[j, a] * side[a, c]
        x, ok = cholesky_solve(reduced, rhs)
        if not ok:
            return
        back = np.zeros(dof)
        for a in range(dof):
            for j in range(m):
                back[a] += relax * held_rows[j, a] * x[j]
        for i in range(n):
            if closed[i]:
                for a in range(dof):
                    y[i] -= structure[a, i] * back[a]
                total[i] = y[i] / stiffness_N_m[i]
    for i in range(n):
        admittance_m[i] = min(max(total[i], -limit_m), limit_m)


class Distribution:
    """The desired tensions (N,) and the admittance (N,) of the cycle."""

    def __init__(
        self,
        model: RobotModel,
        control: Control,
        checker: PoseChecker,
        frame: PoseFrame,
        period_s: float,
        spread: HeldPoseSpread | None = None,
    ) -> None:
        """``spread``: the holding spread at home, if at hand (:func:`gateway.model.
        holding.held_coordinates`)."""
        n = model.n_cables
        self.control = control
        self.frame = frame
        self.period_s = period_s
        self.t_low_N, self.t_high_N = checker.t_low_N, checker.t_high_N
        self.t_ref_N = model.reference_tensions_N
        self.qp = checker.qp
        """The commanded-box QP, set up once and shared with the target check: the
        distribution, its margin and the hold test after a break."""
        self.desired_N = np.zeros(n)
        self.result: TensionResult | None = None
        self.admittance_m = np.zeros(n)
        self._ea_N = model.axial_stiffness_N
        home = frame.state(model.home_pose)
        self._structure = home.structure_matrix
        """Aᵀ (dof, N) at the last distributed pose."""
        self._stiffness_N_m = np.empty(n)
        """EA/l (N,) there (N/m)."""
        self._scratch_N_m = np.empty(n)
        """EA/l (N,) of a pose where the projection does not weigh them."""
        self._stiffest_N_m = stiffness_into(self._ea_N, home.lengths_m, self._stiffness_N_m)
        """Its largest."""
        self.held_rows = held_rows(model.pattern.dof, held_coordinates(model, spread))
        """(m, dof) the wrenches the admittance may not exert (:func:`admit`)."""
        closed = np.zeros(n, bool)
        admit(
            self.admittance_m,
            self.desired_N,
            self.desired_N,
            closed,
            0.0,
            0.0,
            self._structure,
            self._stiffness_N_m,
            self.held_rows,
            1.0,
        )
        # numba loads the compiled code on its first call: now, not in a tick
        g, qp = model.geometry, self.qp
        distribute_at(
            g.base_anchors_m,
            g.platform_anchors_m,
            model.home_pose.copy(),
            np.zeros(model.pattern.dof),
            model.mass_kg,
            model.com_m,
            model.gravity_m_s2,
            model.inertia_kg_m2,
            0.0,
            self._ea_N,
            np.empty(n),
            *(b.copy() for b in qp.boxes),
            qp.mid_N.copy(),
            np.zeros(model.pattern.dof),
            False,
            qp.t_min_N,
            qp.t_max_N,
            np.ones(n, dtype=bool),
        )
        self._slew_N = (model.t_max_N - model.t_min_N) / TENSION_SLEW_S
        """(N,) the fastest the desired tensions change back from a held distribution."""
        self._slewing = False
        """The distribution was infeasible: ramp it back in."""
        self._easing = False
        """The wrench changed at rest: ease to the new distribution (:data:`EASE_S`)."""
        self._ease_offset: np.ndarray | None = None
        """(N,) what the desired tensions are still off the distribution by as they ease."""
        self._ff_offset: np.ndarray | None = None
        self.feedforward_N = self.desired_N
        """(N,) the tensions of the torque feed-forward τ = ρ·t/g: the desired ones, but
        while a take-over eases, the feed-forward of before eases to the distribution on
        its own (a step of it to the measured tensions the desired start at turns the
        servo's integral, which held the difference, into 70 N more on ipanema1's w2)."""
        self._ease_decay = max(0.0, 1.0 - self.period_s / EASE_S)
        self._margin_due_s = -np.inf
        self._whitening = checker.whitening
        self.gain_m_per_N_s = control.tension_feedback.gain_m_per_N_s
        """The admittance gain γ (m/(N·s)) at the distributed pose: the profile's
        ``tension_feedback.gain_m_per_N_s``, capped by the pose's slowest held mode."""
        self._gain_due_s = -np.inf

    def hold(self, measured_N: np.ndarray, active: np.ndarray) -> None:
        """Nothing to distribute (drives off, cable mode before the pose is known): the
        desired tensions are the measured ones."""
        self.desired_N = self.feedforward_N = np.where(active, np.nan_to_num(measured_N), 0.0)

    def keep(self, active: np.ndarray) -> None:
        """The drives hold the lengths without a distribution (enabled): the desired
        tensions, and so the torque feed-forward τ = ρ·t_d/g, stay those of the tick the
        drives took the load. A feed-forward that followed the measured tension would close
        a tension loop of unit gain through the link's delay (two ticks across processes):
        CoGiRo's ±20 N bounce at 200 Hz grew to a slack cable in 1.7 s."""
        self.desired_N = self.feedforward_N = np.where(active, self.feedforward_N, 0.0)

    def update(
        self,
        now_s: float,
        pose: np.ndarray,
        acceleration: np.ndarray,
        active: np.ndarray,
        sample_margin: bool,
    ) -> WfwSample | None:
        """Distribute the wrench at ``pose`` (dof,) and ``acceleration`` (dof,) over the
        ``active`` cables; with ``sample_margin`` (pose mode), a :class:`WfwSample` when the
        margin is due or the distribution is infeasible, and the admittance gain's cap when
        it is due."""
        if self.control.distribution == "closed_form":
            state = self.frame.state(pose)
            at = self._structure = state.structure_matrix
            if self.held_rows.shape[0]:  # what the projection weighs (full: unused)
                self._stiffest_N_m = stiffness_into(
                    self._ea_N, state.lengths_m, self._stiffness_N_m
                )
            w = self.frame.wrench(pose, acceleration)
            td = closed_form_distribution(at, w, self.t_low_N, self.t_high_N, active)
        else:
            at, w, td = self._distribute(pose, acceleration, active)
        self.result = td
        sample = None
        if sample_margin and (not td.feasible or now_s >= self._margin_due_s):
            self._margin_due_s = now_s + WFW_MARGIN_PERIOD_S
            margin = self.margin_N(at, w, active) if td.feasible else float("nan")
            sample = WfwSample(td.feasible, margin, td.reason)
        elif sample_margin and now_s >= self._gain_due_s:  # both in one tick: in the p99
            self._gain_due_s = now_s + GAIN_PERIOD_S
            stiffness = self._ea_N / self.frame.state(pose).lengths_m
            mode_hz = slowest_mode_at(at, stiffness, pose, active, self._whitening)
            self.gain_m_per_N_s = min(
                self.control.tension_feedback.gain_m_per_N_s,
                admittance_gain_cap(mode_hz, stiffness[active]),
            )
        if td.feasible and self._slewing:
            # a distribution that comes back after infeasible poses (on the way to the
            # pose the cables left after a break can hold) may be 100s of N from the one
            # held meanwhile: its stretch term Δt·L/EA (1.7 mm for 180 N on the room's
            # cables) stepped into the lengths in one tick rang them to t_max; it is
            # ramped in instead (a break's own redistribution is not: it holds the pose)
            step = self._slew_N * self.period_s
            ramped = np.clip(td.tensions_N, self.desired_N - step, self.desired_N + step)
            self._slewing = not np.array_equal(ramped, td.tensions_N)
            self.desired_N = ramped
        elif td.feasible and self._easing:
            # the step fades, the distribution of each tick's pose is followed as it is
            offset, ff_offset, decay = self._ease_offset, self._ff_offset, self._ease_decay
            if offset is None:
                offset = np.where(active, self.desired_N - td.tensions_N, 0.0)
                ff_offset = np.where(active, self.feedforward_N - td.tensions_N, 0.0)
            self._ease_offset, self._ff_offset = offset * decay, ff_offset * decay
            self._easing = bool(np.abs(self._ease_offset).max() >= EASED_N) or bool(
                np.abs(self._ff_offset).max() >= EASED_N
            )
            if self._easing:  # below the box only while it eases from below it
                self.desired_N = self._eased(td.tensions_N, self._ease_offset, active)
                self.feedforward_N = self._eased(td.tensions_N, self._ff_offset, active)
                return sample
            self._ease_offset = self._ff_offset = None
            self.desired_N = td.tensions_N
        elif td.feasible:
            self.desired_N = td.tensions_N
        else:  # best effort: the last feasible distribution, within the box of the active
            self._slewing = True
            self.desired_N = np.where(
                active, np.clip(self.desired_N, self.t_low_N, self.t_high_N), 0.0
            )
        self.feedforward_N = self.desired_N
        return sample

    def _distribute(
        self, pose: np.ndarray, acceleration: np.ndarray, active: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, TensionResult]:
        """Aᵀ (dof, N), w (dof,) and the QP's distribution at ``pose`` in one compiled call
        (:func:`distribute_at`); the pose frame takes its IK."""
        qp, frame, model = self.qp, self.frame, self.frame.model
        ref, lam, warm = qp.warm_start(self.t_ref_N, active)
        lo, hi = qp.boxes
        g = model.geometry
        held = self.held_rows.shape[0] > 0  # what the projection weighs (full: unused)
        stiffness = self._stiffness_N_m if held else self._scratch_N_m
        lengths, unit, lever, at, gravity, w, t, iterations, status, margin, stiffest = (
            distribute_at(
                g.base_anchors_m,
                g.platform_anchors_m,
                pose,
                acceleration,
                model.mass_kg,
                model.com_m,
                model.gravity_m_s2,
                model.inertia_kg_m2,
                frame.payload_kg,
                self._ea_N,
                stiffness,
                lo,
                hi,
                ref,
                lam,
                warm,
                qp.t_min_N,
                qp.t_max_N,
                qp.active,
            )
        )
        frame.take(pose, CableState(lengths, unit, lever, at), gravity)
        self._structure = at
        if held:
            self._stiffest_N_m = stiffest
        return at, w, qp.settle(ref, lam, t, iterations, status, margin, at, w)

    def _eased(self, tensions_N: np.ndarray, offset: np.ndarray, active: np.ndarray) -> np.ndarray:
        return np.where(active, np.clip(tensions_N + offset, 0.0, self.t_high_N), 0.0)

    def ramp_in(self, from_N: np.ndarray | None = None, active: np.ndarray | None = None) -> None:
        """Ease to the distribution instead of stepping the stretch term into the lengths:
        from the desired tensions of now (the wrench changed at rest: a payload declared),
        or from ``from_N`` (N,) on the ``active`` cables (the measured tensions where the
        cycle takes a pose over: a cable jog left internal forces the distribution does
        not have, 95 N on CoGiRo's c3 after 2 mm of c1, which the snag rule judged at
        once)."""
        if from_N is not None:  # the feed-forward eases from where it is
            self.desired_N = np.where(active, np.nan_to_num(from_N), 0.0)
        self._easing, self._ease_offset = True, None

    def margin_N(self, at: np.ndarray, w: np.ndarray, active: np.ndarray) -> float:
        """How far (N) the cables can stay from their commanded box while balancing the
        wrench acting now, w (dof,): the margin of the distribution aimed at the box middle,
        the path check's measure. An accepted path keeps that margin for its whole wrench
        set, of which w is one member, so no accepted move comes below it; one QP, not the
        set's. The running distribution's own margin says nothing: its min-norm optimum sits
        on the commanded floor by design."""
        qp = self.qp
        centre = qp.solve(at, w, t_ref_N=qp.mid_N, active=active)
        return centre.margin_N if centre.feasible else 0.0

    def refuge(self, pose: np.ndarray, active: np.ndarray, toward: np.ndarray) -> Refuge:
        """Where the ``active`` cables can hold the platform at rest after a break: here at
        ``pose`` (dof,) if they balance it, else the nearest such pose (searched toward
        ``toward``, (dim,)), else nowhere."""
        at = self.frame.state(pose).structure_matrix
        rest = np.zeros_like(pose)
        here = self.qp.solve(at, self.frame.wrench(pose, rest), active=active)
        if here.feasible:
            return Refuge(pose, here.margin_N)
        target = nearest_feasible_position(
            self.qp,
            self.frame.model.geometry,
            pose,
            lambda p: self.frame.wrench(p, rest),
            active,
            toward,
        )
        return Refuge(target, None)

    def admit(self, measured_N: np.ndarray, closed: np.ndarray) -> None:
        """One admittance step on the ``closed`` cables (N,) from the trusted tensions. No
        loop on the torque view: friction and the capstan band make it too coarse (a
        degraded cable keeps its correction)."""
        gain = self.gain_m_per_N_s
        if gain <= 0:
            return
        admit(
            self.admittance_m,
            measured_N,
            self.desired_N,
            closed,
            gain * self.period_s,
            self.control.tension_feedback.limit_m,
            self._structure,
            self._stiffness_N_m,
            self.held_rows,
            min(1.0, gain * self.period_s * self._stiffest_N_m),
        )

    def take_run_on(self, offset_m: np.ndarray, active: np.ndarray) -> None:
        """After missed deadlines: the drives' targets ran on to the lengths law plus
        ``offset_m`` (N,); the admittance of the ``active`` cables takes that as made, so
        the next L0 goes on from where the drives are and the tension loop takes it back
        at its own rate (not within a period: a reversal the next gap ran on again; with
        the admittance loop on stiff cables, 30 % overruns at rest rang room's cables to 0
        and 450 N)."""
        limit = self.control.tension_feedback.limit_m
        np.clip(np.where(active, offset_m, self.admittance_m), -limit, limit, out=self.admittance_m)
