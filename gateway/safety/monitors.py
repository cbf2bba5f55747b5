"""Redundancy monitors (DESIGN §4), each a small unit over :class:`CableViews`.

Stateless checks are functions; those that need history are classes with ``update``. All
return :class:`Verdict` records (only non-OK ones); what to do about them is the state
machine's decision. A view that is NaN (not available this tick) fails every limit
comparison, so it never raises a verdict by itself.
"""

from __future__ import annotations

import numpy as np

from gateway.safety.kernels import (
    beyond,
    encoder_gap,
    excess,
    groove_error,
    loadcell_step,
    outside,
    remember,
)
from gateway.safety.limits import MonitorLimits
from gateway.safety.verdict import Severity, Verdict
from gateway.safety.views import CableViews

_NONE = np.empty(0, dtype=np.intp)


class Persistent:
    """Raises a verdict once per cable when its condition holds ``persist`` ticks in a row;
    re-arms when the condition has cleared."""

    def __init__(self, n: int, persist: int) -> None:
        self.persist = persist
        self._count = np.zeros(n, dtype=int)
        self.raised = np.zeros(n, dtype=bool)
        self._clear = True

    @property
    def clear(self) -> bool:
        """No count running and nothing raised: a tick without the condition is a no-op."""
        return self._clear

    def update(self, condition: np.ndarray, count: int | None = None) -> np.ndarray:
        """Cables (indices) whose verdict is due this tick; ``count``: of ``condition``'s
        True entries, when the caller knows it."""
        if not (np.count_nonzero(condition) if count is None else count):  # the nominal tick
            if not self._clear:
                self._count[:] = 0
                self.raised[:] = False
                self._clear = True
            return _NONE
        self._clear = False
        self._count = (self._count + 1) * condition
        self.raised &= condition
        due = (self._count >= self.persist) & ~self.raised
        self.raised |= due
        return due.nonzero()[0]


class TensionBoundsMonitor:
    """Slack (t < t_min − margin) or over-tension (t > t_max + margin) on the trusted view
    (load cell, or the torque view where it is degraded); said once per cable until the
    tension is back inside; disputed load cells wait (:meth:`CableViews.judgeable`)."""

    def __init__(self, limits: MonitorLimits) -> None:
        self.limits = limits
        n = len(limits.names)
        # slack for two ticks: a dead load cell's first reading of 0.000 N is not yet a
        # repeat (:attr:`LoadCellMonitor.judging` masks it from the second on)
        self._slack, self._over = Persistent(n, 2), Persistent(n, 1)
        self.low_N = limits.t_min_N - limits.tension_margin_N
        self.high_N = limits.t_max_N + limits.tension_margin_N
        self._none = np.zeros(n, dtype=bool)
        self._slack_now, self._over_now = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
        """This tick's conditions (the kernel's output, read within the tick)."""

    @property
    def busy(self) -> bool:
        """A count runs or a verdict stands: a tick without either condition is not a
        no-op (:mod:`gateway.safety.nominal`)."""
        return not (self._slack.clear and self._over.clear)

    def update(
        self, views: CableViews, degraded: np.ndarray, pending: np.ndarray | None = None
    ) -> list[Verdict]:
        """``pending`` (N,): cables whose load cell just collapsed and that the break
        monitor judges within its confirmation ticks — a break or slack, not both."""
        limits = self.limits
        watch = views.judgeable(degraded, limits)  # first: it gives the trusted tension too
        t = views.tension_N(degraded)
        out = []
        slack, over = self._slack_now, self._over_now
        either = outside(
            t,
            watch,
            self.low_N,
            self.high_N,
            self._none if pending is None else pending,
            slack,
            over,
        )
        known = None if either else 0  # neither condition anywhere, or each counts its own
        for i in self._slack.update(slack, known):
            out.append(
                Verdict(
                    "slack",
                    Severity.FAULT,
                    limits.names[i],
                    f"{t[i]:.1f} N below t_min {limits.t_min_N[i]:g} N − "
                    f"{limits.tension_margin_N[i]:g} N",
                    views.time_s,
                    {"tension_N": float(t[i]), "t_min_N": float(limits.t_min_N[i])},
                )
            )
        for i in self._over.update(over, known):
            out.append(
                Verdict(
                    "over_tension",
                    Severity.FAULT,
                    limits.names[i],
                    f"{t[i]:.1f} N above t_max {limits.t_max_N[i]:g} N + "
                    f"{limits.tension_margin_N[i]:g} N",
                    views.time_s,
                    {"tension_N": float(t[i]), "t_max_N": float(limits.t_max_N[i])},
                )
            )
        return out


class SnagMonitor:
    """Trusted tension above the distribution's by more than the snag margin beyond the
    tension-tracking band (SkyCam-style extra-load cut-out,
    :meth:`MonitorLimits.snag_threshold_N`); said once per cable until it is back under
    the threshold; disputed load cells wait (:meth:`CableViews.judgeable`)."""

    def __init__(self, limits: MonitorLimits) -> None:
        self.limits = limits
        n = len(limits.names)
        self._over = Persistent(n, 1)
        self._above, self._now = np.zeros(n), np.zeros(n, dtype=bool)
        """This tick's excess (N) and cables past the margin (the kernel's output)."""

    @property
    def busy(self) -> bool:
        """A snag stands (until it clears, a tick without one is no no-op)."""
        return not self._over.clear

    def update(self, views: CableViews, degraded: np.ndarray) -> list[Verdict]:
        limits, desired = self.limits, views.tension_desired_N
        watch = views.judgeable(degraded, limits)
        above, over = self._above, self._now
        count = excess(views.tension_N(degraded), desired, watch, limits.snag_margin_N, above, over)
        if count:  # else the nominal tick: the band is not needed
            threshold = limits.snag_threshold_N(desired, views.drum_length_m)
            over &= above > threshold
            count = None  # the band took some back: Persistent counts what is left
        return [
            Verdict(
                "snag",
                Severity.FAULT,
                limits.names[i],
                f"{above[i]:.1f} N above the desired {desired[i]:.1f} N (threshold "
                f"{threshold[i]:.1f} N: margin {limits.snag_margin_N[i]:g} N + tracking band)",
                views.time_s,
                {"excess_N": float(above[i]), "threshold_N": float(threshold[i])},
            )
            for i in self._over.update(over, count)
        ]


STUCK_NOISE_FLOOR_N = 0.05
"""A load cell is judged stuck by repeated readings only where its stated noise
(``load_cell_noise_N``) is at least this: 50 counts of the TPDO's 1 mN, so that two honest
fresh readings agree to the count with odds of ~1/1000 and five in a row never."""


class LoadCellMonitor:
    """Load cell vs the torque-derived tension (beyond the routing's friction band,
    :meth:`MonitorLimits.agreement_N`): disagreeing for ``persist`` ticks → warn
    (degrade to the torque view); a reading repeated to the count for ``stuck_ticks`` fresh
    ticks → the same warn (stuck); saturated at its range → warn (once until it is back in
    range). The two views are compared only
    where the cable is still (``still``): in motion the torque view carries the drive's
    friction and servo transients."""

    def __init__(self, limits: MonitorLimits, persist: int = 3, stuck_ticks: int = 5) -> None:
        self.limits, self.persist, self.stuck_ticks = limits, persist, stuck_ticks
        n = len(limits.names)
        self.count = np.zeros(n, dtype=int)
        """(N,) ticks in a row each cell has disagreed with its torque view."""
        self.same = np.zeros(n, dtype=int)
        """(N,) fresh readings in a row each cell repeated its last one."""
        self.last = np.full(n, np.nan)
        self.saturated = np.zeros(n, dtype=bool)
        """(N,) this tick's fresh readings at the cell's range."""
        self._saturated = Persistent(n, 1)
        self.degraded = np.zeros(n, dtype=bool)
        self.noisy = limits.noise_band_N >= 4 * STUCK_NOISE_FLOOR_N
        """(N,) cells noisy enough to be judged stuck by a repeated reading."""
        self._all_still = np.ones(n, dtype=bool)
        self.judging = np.zeros(n, dtype=bool)
        """(N,) cells disagreeing with their torque view, or repeating their reading, but
        not yet for long enough (as of the last update): their slack is no verdict until
        judged."""

    @property
    def busy(self) -> bool:
        """A saturation stands (until it clears, a tick without one is no no-op)."""
        return not self._saturated.clear

    def update(self, views: CableViews, still: np.ndarray | None = None) -> list[Verdict]:
        # disagreement only where the cable is still: in motion the torque view carries
        # the drive's friction and servo transients; stuck in motion too, before the
        # repeated reading misleads the tension loop
        t = views.tension_loadcell_N
        limits = self.limits
        _, due = loadcell_step(
            t,
            views.tension_torque_N,
            t if views.loadcell_reading_N is None else views.loadcell_reading_N,
            views.tension_desired_N,
            views.fresh,
            self._all_still if still is None else still,
            limits.loadcell_torque_N,
            limits.capstan_fraction,
            limits.loadcell_range_N,
            self.noisy,
            self.count,
            self.same,
            self.last,
            self.degraded,
            self.persist,
            self.stuck_ticks,
            self.judging,
            self.saturated,
        )
        return self.judge(views, due)

    def judge(self, views: CableViews, due: bool) -> list[Verdict]:
        """The verdicts of a tick whose :func:`~gateway.safety.kernels.loadcell_step` ran
        (:attr:`saturated` and the counts are this tick's); ``due``: its second result."""
        t, tq = views.tension_loadcell_N, views.tension_torque_N
        out = self._verdicts(views, t, tq) if due else []
        for i in self._saturated.update(self.saturated):
            out.append(
                Verdict(
                    "loadcell_saturated",
                    Severity.WARN,
                    self.limits.names[i],
                    f"load cell at its {self.limits.loadcell_range_N[i]:g} N range",
                    views.time_s,
                    {"loadcell_N": float(t[i])},
                )
            )
        return out

    def _verdicts(self, views: CableViews, t: np.ndarray, tq: np.ndarray) -> list[Verdict]:
        """The disagreement and stuck verdicts that are due (each swaps to the torque view)."""
        out = []
        for i in ((self.count >= self.persist) & ~self.degraded).nonzero()[0]:
            out.append(
                self._swap(
                    i,
                    views.time_s,
                    f"load cell {t[i]:.1f} N vs torque estimate {tq[i]:.1f} N for "
                    f"{self.persist} ticks",
                    {"loadcell_N": float(t[i]), "torque_N": float(tq[i])},
                )
            )
        for i in ((self.same >= self.stuck_ticks) & ~self.degraded).nonzero()[0]:
            out.append(
                self._swap(
                    i,
                    views.time_s,
                    f"load cell stuck at {t[i]:.3f} N for {self.same[i]} fresh readings "
                    f"(its noise is {self.limits.noise_band_N[i] / 4:g} N rms)",
                    {"loadcell_N": float(t[i]), "stuck_readings": float(self.same[i])},
                )
            )
        return out

    def _swap(self, i: int, time_s: float, why: str, values: dict[str, float]) -> Verdict:
        self.degraded[i] = True
        return Verdict(
            "loadcell_disagrees",
            Severity.WARN,
            self.limits.names[i],
            f"{why}: using the torque estimate",
            time_s,
            values,
        )


class EncoderMonitor:
    """Drum encoder vs motor encoder (through the gear) as paid-out lengths, relative to
    their difference when armed. A disagreement of ``slip_m`` or more is a slip when the
    load cell shows a tension transient within ``window`` ticks around it (the cable jumped
    on the drum: its tension changes by EA·|d|/L or it goes slack — a transient is half of
    that, capped at the load-cell agreement, above the cell's noise), else an encoder
    fault. ``disagreeing`` marks such cables at once (for the
    break monitor); the verdict follows from the next tick on, when the transient is
    seen or the window ends, unless the encoders agree again first (readings of
    different ages)."""

    def __init__(self, limits: MonitorLimits, window: int = 3) -> None:
        self.limits, self.window = limits, window
        self.reference: np.ndarray | None = None
        """(N,) drum minus motor encoder length when armed (m); None: not armed yet."""
        n = len(limits.names)
        self.recent = np.full((window + 1, n), np.nan)
        """The load cells (N,) of the last ``window`` + 1 ticks, a ring: row ``head[0]``
        is the oldest (the next written)."""
        self.head = np.zeros(1, dtype=np.int64)
        self._pending: dict[int, tuple[int, float]] = {}
        self.disagreeing = np.zeros(n, dtype=bool)
        self.reported = np.zeros(n, dtype=bool)
        self._gap, self._new = np.zeros(n), np.zeros(n, dtype=bool)
        """This tick's encoder gap (m) and newly disagreeing cables (the kernel's output)."""

    @property
    def busy(self) -> bool:
        """Not armed, or a disagreement is being judged: a tick without a new one is no
        no-op."""
        return self.reference is None or bool(self._pending)

    def arm(self, views: CableViews) -> None:
        self.reference = views.drum_length_m - views.motor_length_m
        self.recent[:] = views.tension_loadcell_N
        self.head[0] = 0
        self._pending.clear()
        self.disagreeing[:] = False
        self.reported[:] = False

    def update(self, views: CableViews) -> list[Verdict]:
        if self.reference is None:
            self.arm(views)
            return []
        d, new = self._gap, self._new
        count = encoder_gap(
            views.drum_length_m,
            views.motor_length_m,
            self.reference,
            views.fresh,
            self.disagreeing,
            self.limits.slip_m,
            d,
            new,
        )
        t = views.tension_loadcell_N
        remember(self.recent, self.head, t)
        oldest = self.recent[self.head[0]]
        for i in new.nonzero()[0] if count else ():  # counts in the window, judged next tick
            self.disagreeing[i] = True
            self._pending[int(i)] = (1, float(oldest[i]))
        out = []
        if not self._pending:  # the nominal tick
            return out
        limits = self.limits
        for i, (age, before) in list(self._pending.items()):
            if new[i]:  # still apart on the next tick?
                continue
            if views.fresh[i] and abs(d[i]) < limits.slip_m[i]:
                # agreeing again: two readings of different ages (a TPDO from before a
                # stall of the master beside one from after it: CoGiRo at 0.5 m/s, 9 ms
                # apart, 4.5 mm), not a slip or a bad encoder, which stay apart
                del self._pending[i]
                self.disagreeing[i] = False
                continue
            change = float(np.nanmax(np.abs(self.recent[:, i] - before)))
            # a cable that really moved d changes by EA·|d|/L, or goes slack: half of
            # that (at most the load-cell agreement, at least the cell's noise) is a slip
            expected = min(
                abs(before), limits.axial_stiffness_N[i] * abs(d[i]) / views.drum_length_m[i]
            )
            needed = max(limits.noise_band_N[i], min(limits.loadcell_torque_N[i], 0.5 * expected))
            transient = change > needed
            if not transient and age + 1 < self.window:
                self._pending[i] = (age + 1, before)
                continue
            del self._pending[i]
            self.reported[i] = True
            rule = "slip" if transient else "encoder_disagreement"
            out.append(
                Verdict(
                    rule,
                    Severity.FAULT,
                    self.limits.names[i],
                    f"drum and motor encoders disagree by {d[i] * 1e3:.1f} mm "
                    f"(limit {self.limits.slip_m[i] * 1e3:g} mm), tension changed "
                    f"{change:.1f} N",
                    views.time_s,
                    {"slip_mm": float(d[i] * 1e3), "tension_change_N": change},
                )
            )
        return out


class LevelWindMonitor:
    """Layering: the carriage (its encoder) off the groove it should follow — drum turns ×
    pitch from the reference — by more than the limit (a fraction of the groove pitch) for
    ``persist`` ticks: the next turns would ride over the previous ones."""

    def __init__(self, limits: MonitorLimits, persist: int = 3) -> None:
        self.limits = limits
        n = len(limits.names)
        self._persist = Persistent(n, persist)
        self._error, self._over = np.zeros(n), np.zeros(n, dtype=bool)
        """This tick's groove error (m) and cables past the limit (the kernel's output)."""

    @property
    def busy(self) -> bool:
        """A count runs or a verdict stands."""
        return not self._persist.clear

    def update(
        self,
        time_s: float,
        carriage_m: np.ndarray,
        groove_m: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
        fresh: np.ndarray,
    ) -> list[Verdict]:
        """``carriage_m`` (N,) the carriages' encoders; ``groove_m``: where the groove is,
        (x_ref, p/2π, θ, θ_ref) (N,) each (:func:`~gateway.safety.kernels.groove_error`)."""
        error_m, over = self._error, self._over
        count = groove_error(
            carriage_m, *groove_m, fresh, self.limits.level_wind_error_m, error_m, over
        )
        return [
            Verdict(
                "layering",
                Severity.FAULT,
                self.limits.names[i],
                f"level-wind {error_m[i] * 1e3:+.2f} mm off its groove (limit "
                f"{self.limits.level_wind_error_m[i] * 1e3:g} mm): stop winding",
                time_s,
                {"error_mm": float(error_m[i] * 1e3)},
            )
            for i in self._persist.update(over, count)
        ]


class FkResidualMonitor:
    """The lengths disagree with every pose: an FK residual above the limit for
    ``persist`` ticks (a calibration, creep or layering error on that cable) → warn."""

    def __init__(self, limits: MonitorLimits, persist: int = 10) -> None:
        self.limits = limits
        self._persist = Persistent(len(limits.names), persist)
        self._over = np.zeros(len(limits.names), dtype=bool)
        """This tick's cables past the limit (the kernel's output)."""

    @property
    def busy(self) -> bool:
        """A count runs or a verdict stands."""
        return not self._persist.clear

    def update(self, views: CableViews) -> list[Verdict]:
        r, over = views.fk_residual_m, self._over
        count = beyond(r, views.active, self.limits.fk_residual_m, over)
        return [
            Verdict(
                "fk_residual",
                Severity.WARN,
                self.limits.names[i],
                f"length residual {r[i] * 1e3:+.2f} mm "
                f"(limit {self.limits.fk_residual_m[i] * 1e3:g} mm)",
                views.time_s,
                {"residual_mm": float(r[i] * 1e3)},
            )
            for i in self._persist.update(over, count)
        ]


class WfwMonitor:
    """The distribution's distance to the tension box: infeasible → fault (the pose left
    the WFW; said once until it is feasible again); closer than half ``wfw_margin_warn_N``
    (a target keeps all of it, every pose of an accepted path three quarters:
    :data:`gateway.pathcheck.PATH_MARGIN_SHARE`) → warn once until it is 2× back."""

    def __init__(self, limits: MonitorLimits) -> None:
        self.limits = limits
        self._warned = False
        self._outside = False

    def update(self, time_s: float, feasible: bool, margin_N: float, reason: str) -> list[Verdict]:
        if not feasible:
            if self._outside:
                return []
            self._outside = True
            return [
                Verdict(
                    "wfw_exit", Severity.FAULT, None, f"distribution infeasible: {reason}", time_s
                )
            ]
        self._outside = False
        warn = 0.5 * self.limits.wfw_margin_warn_N
        if margin_N < warn and not self._warned:
            self._warned = True
            return [
                Verdict(
                    "wfw_margin",
                    Severity.WARN,
                    None,
                    f"tension margin {margin_N:.1f} N below {warn:g} N",
                    time_s,
                    {"margin_N": margin_N},
                )
            ]
        if margin_N >= 2 * warn:
            self._warned = False
        return []
