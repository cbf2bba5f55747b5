"""Causes and their consequences (DESIGN §4: a cascade is reported as consequences of its
cause, not as new faults).

After a fault the redistribution and the stop move every cable: slack on the unloaded
ones, tension above the (stopping) distribution, the WFW margin, the load cell against a
torque view that carries the transient. Verdicts of those rules within ``window_s`` of
the fault are consequences of it: reported with their cause (the cycle is in fault
already, so they stop nothing; a load cell the transient disputes is still set aside).
Rules that a consequence cannot produce — a break the torque view confirms, slip and
encoder faults, layering, comms, drive faults — stay faults of their own, so a second real
fault is never hidden.

:class:`MonitorSet` runs the monitors the state arms; :func:`reaction` turns their verdicts
into what the state machine does.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from drivers.bus import BusEvent
from drivers.driver import DriveEvent, Feedback
from gateway.estimate import Estimator
from gateway.safety import kernels, nominal
from gateway.safety.breaks import BreakMonitor, confirm_ticks
from gateway.safety.comms import CommsMonitor
from gateway.safety.creep import CreepEstimator
from gateway.safety.limits import MonitorLimits
from gateway.safety.monitors import (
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
from gateway.state import AT_REST, POWERED, Mode

TENSIONED = frozenset(
    {
        Mode.PRETENSIONED,
        Mode.READY,
        Mode.PLANNING,
        Mode.MOVING,
        Mode.JOGGING,
        Mode.HOLDING,
        Mode.STOPPING,
        Mode.HOMING,
        Mode.CALIBRATING,
        Mode.RETENSIONING,
    }
)
"""States in which the cables are known to be tensioned (monitors of tension armed)."""

CONSEQUENCES = frozenset(
    {
        "slack",
        "over_tension",
        "snag",
        "wfw_exit",
        "wfw_margin",
        "loadcell_disagrees",
        "loadcell_saturated",
        "fk_residual",
        "feedback_missing",
        "heartbeat_lost",
        "drive_fault",
    }
)
"""Rules whose verdicts a fault's own redistribution and stop can raise — and a comms or
drive fault's: the nodes of a bus that went off stop answering, a drive's EMCY is followed
by its fault state."""


class Causes:
    """The open cause: the first fault since the last re-arm. Until the re-arm clears it,
    the robot is stopped or held on what is left, and the verdicts of the rules its own
    redistribution, sag and stop can raise (:data:`CONSEQUENCES`) are labelled its
    consequences — still reported and reacted to, never hidden."""

    def __init__(self) -> None:
        self.cause: Verdict | None = None
        self._said: set[tuple[str, str | None]] = set()
        self.repeated = 0
        """Consequences not reported again (their rule and cable already were)."""

    def open(self, verdict: Verdict) -> None:
        """``verdict`` is a fault the cycle reacts to: what follows may be its consequence
        (the first one stays the cause until :meth:`clear`)."""
        if self.cause is None:
            self.cause = verdict

    def clear(self) -> None:
        self.cause = None
        self._said.clear()

    def again(self, verdict: Verdict) -> bool:
        """``verdict`` (labelled) is a consequence whose rule and cable were reported since
        the cause opened: a held robot's monitors re-fire on the same slack or snag each
        time their persistence runs out, which says nothing new."""
        if verdict.cause is None:
            return False
        key = (verdict.rule, verdict.cable)
        if key in self._said:
            self.repeated += 1
            return True
        self._said.add(key)
        return False

    def label(self, verdict: Verdict) -> Verdict:
        """``verdict`` with its cause set when it is a consequence of the open cause."""
        cause = self.cause
        if cause is None or verdict.rule not in CONSEQUENCES or verdict is cause:
            return verdict
        return dataclasses.replace(verdict, cause=cause.subject)


@dataclass(slots=True)
class Watch:
    """What the cycle tells the monitors about itself this tick."""

    mode: Mode
    pose_mode: bool
    cable_jog: bool
    """A single cable is jogged (its tension is meant to leave the distribution)."""
    still: np.ndarray
    """(N,) cables the trajectory holds still (load cell vs torque view compared)."""
    desired_N: np.ndarray
    admittance_m: np.ndarray
    active: np.ndarray
    degraded: np.ndarray
    parity: Callable[[], np.ndarray]
    """P (N, N) at the commanded pose (asked for only when the creep monitor samples)."""
    jacobian: Callable[[], np.ndarray]
    """∂l/∂q (N, dof) at the commanded pose (asked for only to judge a break)."""


DISAGREEMENT_S = 0.01
"""A load cell is set aside for its torque view when they disagree this long (and at least
3 ticks): the torque view carries the drives' servo transients a few ms at a time — a
2 µm L0 kink after two missed deadlines on ipanema1 at 1 kHz (the re-planned distribution's
stretch term) is ~2.7 m/s² on the rotor and 30–120 N on the view for 3 ticks. No longer:
the tension loop acts on a dead cell's reading meanwhile (30 ms on CoGiRo's cables: a
snag elsewhere and 2.4 mm of deviation)."""


def disagreement_ticks(period_s: float) -> int:
    """:data:`DISAGREEMENT_S` in ticks of ``period_s``, at least 3."""
    return max(3, math.ceil(DISAGREEMENT_S / period_s - 1e-9))


class MonitorSet:
    """Every redundancy monitor of DESIGN §4, armed by the state (ros2_control's
    controller ``update()``: views in, verdicts out; what to do is :func:`reaction`'s)."""

    def __init__(
        self,
        limits: MonitorLimits,
        estimator: Estimator,
        comms: CommsMonitor,
        creep_window_s: float,
        period_s: float,
    ) -> None:
        self.limits = limits
        self.estimator = estimator
        self.comms = comms
        kernels.load(len(limits.names))
        nominal.load(len(limits.names))
        self.bounds = TensionBoundsMonitor(limits)
        self.snags = SnagMonitor(limits)
        self.breaks = BreakMonitor(limits, confirm_ticks=confirm_ticks(period_s))
        self.encoders = EncoderMonitor(limits)
        self.loadcells = LoadCellMonitor(limits, disagreement_ticks(period_s))
        self.level_winds = LevelWindMonitor(limits)
        self.residuals = FkResidualMonitor(limits)
        self.wfw = WfwMonitor(limits)
        self.creep = CreepEstimator(limits, creep_window_s)
        self._staged = (
            self.encoders,
            self.breaks,
            self.level_winds,
            self.loadcells,
            self.bounds,
            self.residuals,
            self.snags,
        )
        """The monitors in :mod:`gateway.safety.nominal`'s stage order."""
        constants = np.empty((nominal.ROWS, len(limits.names)))
        constants[nominal.SLIP] = limits.slip_m
        constants[nominal.LAYERING] = limits.level_wind_error_m
        constants[nominal.AGREEMENT] = limits.loadcell_torque_N
        constants[nominal.CAPSTAN] = limits.capstan_fraction
        constants[nominal.RANGE] = limits.loadcell_range_N
        constants[nominal.LOW] = self.bounds.low_N
        constants[nominal.HIGH] = self.bounds.high_N
        constants[nominal.RESIDUAL] = limits.fk_residual_m
        constants[nominal.SNAG_MARGIN] = limits.snag_margin_N
        self._constants = constants
        self._no_reference = np.zeros(len(limits.names))

    def update(
        self,
        fb: Feedback,
        views: CableViews,
        drive_events: list[DriveEvent],
        bus_events: list[BusEvent],
        watch: Watch,
    ) -> list[Verdict]:
        out = self.comms.update(fb, drive_events, bus_events)
        mode = watch.mode
        if mode not in POWERED:
            return out
        if not (mode in TENSIONED or (mode is Mode.FAULT and watch.pose_mode)):
            end = nominal.LOADCELLS
        elif watch.pose_mode and not watch.cable_jog:
            end = nominal.STAGES
        else:
            end = nominal.SNAGS
        stage = self._nominal(fb, views, watch, self._first_busy(end))
        if stage < end:
            out += self._judge(stage, fb, views, watch, end)
        if end <= nominal.LOADCELLS:
            return out
        if mode in AT_REST and self.creep.due(views.time_s):
            # creep e: t = k(l − L0_cmd − e), t_d = k(l − L0_cmd + adm) → e = Δt/k − adm
            degraded = watch.degraded | self.loadcells.degraded
            k = self.estimator.winch.axial_stiffness_N / views.drum_length_m
            error = (watch.desired_N - views.tension_N(degraded)) / k - watch.admittance_m
            out += self.creep.update(
                views.time_s, np.where(watch.active, error, 0.0), watch.parity()
            )
        elif mode not in AT_REST:
            self.creep.restart()
        return out

    def _first_busy(self, end: int) -> int:
        """The first stage (:mod:`gateway.safety.nominal`) whose monitor has a count
        running, a verdict standing or a candidate to judge (``end``: none before it)."""
        for stage, monitor in enumerate(self._staged[:end]):
            if monitor.busy:
                return stage
        return end

    def _nominal(self, fb: Feedback, views: CableViews, watch: Watch, end: int) -> int:
        """:func:`~gateway.safety.nominal.nominal_tick` of the stages before ``end``."""
        ref, n = self.estimator.ref, self.estimator.n
        assert ref is not None
        encoders, breaks, loadcells = self.encoders, self.breaks, self.loadcells
        t = views.tension_loadcell_N
        raw = views.loadcell_reading_N
        return nominal.nominal_tick(
            end,
            t,
            views.tension_torque_N,
            t if raw is None else raw,
            views.tension_desired_N,
            views.drum_length_m,
            views.motor_length_m,
            views.fk_residual_m,
            views.fresh,
            views.active,
            watch.still,
            fb.position[n:],
            fb.fresh[n:],
            fb.drum_angle_rad[:n],
            ref.level_wind_m,
            self.estimator.winch.level_wind_per_rad_m,
            ref.drum_rad,
            self._constants,
            self._no_reference if encoders.reference is None else encoders.reference,
            encoders.disagreeing,
            encoders.recent,
            encoders.head,
            breaks.floor_N,
            breaks.alpha,
            *breaks.baseline,
            loadcells.noisy,
            loadcells.count,
            loadcells.same,
            loadcells.last,
            loadcells.degraded,
            loadcells.persist,
            loadcells.stuck_ticks,
            loadcells.judging,
            loadcells.saturated,
            watch.degraded,
            breaks.pending,
        )

    def _judge(
        self, stage: int, fb: Feedback, views: CableViews, watch: Watch, end: int
    ) -> list[Verdict]:
        """The monitors' own updates from ``stage`` (the first that found something, or
        the first busy one) to ``end``."""
        out: list[Verdict] = []
        ref, w, n = self.estimator.ref, self.estimator.winch, self.estimator.n
        assert ref is not None
        if stage <= nominal.ENCODERS:
            out += self.encoders.update(views)
        if stage <= nominal.BREAKS:
            out += self.breaks.update(views, self.encoders.disagreeing, watch.jacobian)
        if stage <= nominal.LEVEL_WINDS:
            groove = (ref.level_wind_m, w.level_wind_per_rad_m, fb.drum_angle_rad[:n], ref.drum_rad)
            out += self.level_winds.update(fb.time_s, fb.position[n:], groove, fb.fresh[n:])
        if end <= nominal.LOADCELLS:
            return out
        # the load cells first: a reading it is judging (or just set aside) is no slack
        if stage < nominal.LOADCELLS or self.loadcells.busy:
            out += self.loadcells.update(views, watch.still)
        elif stage == nominal.LOADCELLS:  # its step ran in the kernel and found something
            out += self.loadcells.judge(views, True)
        degraded = watch.degraded | self.loadcells.degraded
        if stage <= nominal.BOUNDS:
            pending = self.breaks.pending | self.loadcells.judging
            out += self.bounds.update(views, degraded, pending)
        if stage <= nominal.RESIDUALS:
            out += self.residuals.update(views)
        if end > nominal.SNAGS:
            out += self.snags.update(views, degraded)
        return out

    def rearm(self, views: CableViews, active: np.ndarray) -> None:
        """After a reset: encoders referenced again, breaks known only for dropped cables."""
        self.comms.clear()
        self.encoders.arm(views)
        self.breaks.reset(~active)


@dataclass(slots=True)
class Reaction:
    """What the state machine does about one tick's verdicts."""

    reported: list[Verdict] = field(default_factory=list)
    """Every verdict, labelled with its cause where it is a consequence."""
    degrade: list[int] = field(default_factory=list)
    """Cables whose load cell is set aside (the torque view is trusted)."""
    broken: list[int] = field(default_factory=list)
    fault: Verdict | None = None
    """The first fault verdict that is no break (the cycle stops in fault)."""


def reaction(verdicts: list[Verdict], causes: Causes, names: list[str]) -> Reaction:
    """Verdicts → reaction. A tick's faults of rules that are no consequence (a break, a
    slip, a drive fault) come first: the first fault opens the cause (else the tick's
    first fault of a consequence rule, a snag, does), and what the same tick raised of
    :data:`CONSEQUENCES` after it (the slipped cable's own slack, the snag's other cables)
    is labelled its consequence; a consequence already reported (same rule and cable) is
    not again."""
    out = Reaction()
    for v in sorted(verdicts, key=_consequence_last):
        v = causes.label(v)
        if causes.again(v):
            continue
        out.reported.append(v)
        if v.rule == "loadcell_disagrees" and v.cable is not None:
            out.degrade.append(names.index(v.cable))
        if v.severity is Severity.FAULT and v.cause is None:
            causes.open(v)  # the first fault; a snag's own tick raises more of it
        if v.rule == "break" and v.cable is not None:
            out.broken.append(names.index(v.cable))
        elif v.severity is Severity.FAULT and out.fault is None:
            out.fault = v
    return out


def _consequence_last(v: Verdict) -> bool:
    return not (v.severity is Severity.FAULT and v.rule not in CONSEQUENCES)
