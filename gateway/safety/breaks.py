"""The break monitor (DESIGN §4): a cable that loses its load, confirmed by the second,
physical view (its motor's torque), told from a cable an external load slackened."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numba import njit

from gateway.safety.limits import MonitorLimits
from gateway.safety.verdict import Severity, Verdict
from gateway.safety.views import CableViews

EXTERNAL_RATIO = 2.0
"""Where the others cannot fix the platform's motion (N − 1 < dof; else
:data:`INTACT_FRACTION` judges): a break takes t_i off one cable: the others change by its
redistribution, of the order
of t_i (measured: 6 N after a 25 N cable, 51 N after a 308 N one). Others moving by more
than this times the lost tension (and by more than twice the load cells' noise band) is an
external load that also slackened the cable (a 300 N pull: 151 N after 52 N; on the 5 kg
room robot a 74 N pull: 17 N after 13 N... and 32 N after 12 N) — it is said as a snag on
the cable that moved most. So are two cables slackened in one tick: two breaks at once
are one load."""


INTACT_FRACTION = 0.5
"""A slackened cable whose intact tension at the pose the others report (see
:meth:`BreakMonitor.intact_tension_N`) is below this share of what it carried went slack with
the platform (an external load moved it toward the anchor): not a break."""
CONFIRM_S = 0.005
"""The torque view confirms a break within this (and at least 2 ticks): the drive's current
loop lets the motor's torque fall over milliseconds — at 1 kHz IPAnema's w7 had fallen
14 N of the 26 N needed after 2 ticks, 47 N after 4."""


def confirm_ticks(period_s: float) -> int:
    """:data:`CONFIRM_S` in ticks of ``period_s``, at least 2."""
    return max(2, math.ceil(CONFIRM_S / period_s - 1e-9))


WEAK_FRACTION = 0.8
WEAK_CONFIRM_TICKS = 8
"""A cable whose torque view's 4σ exceeds 0.8 of its load (a 12 N cable on a winch whose
torque view has 6 N rms) cannot show its break in one tick: the mean over up to 8 ticks
(noise / √8) can."""


class BreakMonitor:
    """Break: the load cell of a cable falls below ``floor`` from at least t_min/2, and the
    second, physical view agrees within ``confirm_ticks`` (:data:`WEAK_CONFIRM_TICKS` for
    a cable lighter than that view's noise): the tension its motor torque implies, averaged
    over the candidate's ticks, falls below its running mean by a quarter of the lost
    load, at least ``torque_fall_min_N`` and ``torque_sigmas`` standard deviations of that
    mean (the drum
    suddenly has nothing to hold; the torque view is noisy, ~6 N rms on the emulated room
    winches). How far the other cables moved (they take the load) is reported, not judged:
    a cable slackened by an upset (an overrun's transient, a redistribution) moves them as
    much. Within ``settle_s`` of a break the others' movement is not reported (its own
    redistribution). A load cell that reads ~0 while the torque view holds is a sensor
    fault (the load cell monitor's), and a cable the encoder monitor saw slip
    (``exclude``) went slack, not broken. The torque view's mean and variance are
    exponential averages over ~``baseline_ticks``, frozen for a cable while it is a
    candidate. A cable that goes slack within ``settle_s`` of a break is that break's
    consequence (the platform's jolt, the redistribution) while it lasts: it is a break
    of its own only if it is still slack, with its torque view fallen, once the first
    break has settled — a second break is found ``settle_s`` late, never a slack cable
    dropped as broken. The aftermath lasts until no cable has fallen slack for ``settle_s``
    (CoGiRo after a break bounces c6 between 0 and 230 N for over 0.5 s: at 0.5 s the
    bounce's next fall, its torque view following, was taken for a second break); a cable
    that stays slack falls once and is judged ``settle_s`` after. When the rest cannot hold
    the platform (:attr:`unheld`), a cable that goes slack afterwards is left to the slack
    monitor (a consequence of the break) until the re-arm: a platform sagging on too few
    cables slackens intact ones, which its sensors cannot tell from a second break."""

    def __init__(
        self,
        limits: MonitorLimits,
        floor_N: float = 2.0,
        confirm_ticks: int = 2,
        torque_fall_fraction: float = 0.25,
        torque_fall_min_N: float = 10.0,
        torque_sigmas: float = 4.0,
        baseline_ticks: int = 20,
        settle_s: float = 0.5,
    ) -> None:
        self.limits, self.floor_N = limits, floor_N
        self.settle_s = settle_s
        self.confirm_ticks = confirm_ticks
        self.torque_fall_fraction = torque_fall_fraction
        self.torque_fall_min_N = torque_fall_min_N
        self.torque_sigmas = torque_sigmas
        self.alpha = 2.0 / (baseline_ticks + 1)
        self.reset(np.zeros(len(limits.names), dtype=bool))
        none = np.zeros(0)  # load the kernels now
        ewma_step(none, none, none, np.zeros(0, dtype=bool), self.alpha)
        quiet_step(none, none, none, 0.0, none, none, np.zeros(0, dtype=bool), 0.1, none, none)

    def reset(self, broken: np.ndarray) -> None:
        """Forget every history; ``broken`` (N,) the cables known to be dropped."""
        self._upset_s = -np.inf
        self._previous_t: np.ndarray | None = None
        self._tq_mean: np.ndarray | None = None
        self._tq_var: np.ndarray | None = None
        self._previous_l0: np.ndarray | None = None
        self._candidates: dict[int, tuple[int, np.ndarray, float, float, float, np.ndarray]] = {}
        """cable → (age, load cells before, torque mean before, torque σ before, Σ torque
        view since, drum-encoder L0 before)"""
        self.broken = broken.copy()
        self._none = np.zeros(broken.size, dtype=bool)
        """No cable pending (shared: never changed)."""
        self.every = np.ones(broken.size, dtype=bool)
        """Every cable's torque view tracked (shared: never changed)."""
        self._unset = tuple(np.zeros(broken.size) for _ in range(4))
        self._judged: list[int] = []
        self.unheld = False
        """The cables left after a break cannot hold the platform (it sags to a refuge or
        stops): until the re-arm, cables that go slack are that break's consequence."""

    def upset(self, time_s: float) -> None:
        """Another fault jolted the platform at ``time_s`` (a slip, a fault stop): a cable
        that goes slack within ``settle_s`` is its consequence while it lasts, as after a
        break."""
        self._upset_s = max(self._upset_s, time_s)

    @property
    def baseline(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(torque view mean, its variance, last load cells, last drum-encoder L0) (N,)
        of :func:`quiet_step`; zeros before the first update (then :attr:`busy`)."""
        if self._previous_t is None or self._previous_l0 is None:
            return self._unset
        assert self._tq_mean is not None and self._tq_var is not None
        return self._tq_mean, self._tq_var, self._previous_t, self._previous_l0

    @property
    def busy(self) -> bool:
        """No baseline yet, or a candidate is being judged: the next tick is not the
        nominal one (:func:`quiet_step`) whatever the cells read."""
        return self._previous_t is None or bool(self._candidates) or bool(self._judged)

    @property
    def pending(self) -> np.ndarray:
        """(N,) the cables this tick's update judged or is still confirming: broken, an
        external load's, or candidates (their slack is no verdict of its own)."""
        if not self._candidates and not self._judged:  # the nominal tick
            return self._none
        mask = np.zeros(self.broken.size, dtype=bool)
        mask[list(self._candidates) + self._judged] = True
        return mask

    def intact_tension_N(
        self,
        i: int,
        views: CableViews,
        before_t: np.ndarray,
        before_l0: np.ndarray,
        jacobian: np.ndarray,
    ) -> float | None:
        """What cable i would carry now if it were intact (N), or None when the others
        cannot fix the platform's motion. Each taut cable's tension is k·(l − L0), so its
        geometric length changed by Δl_j = Δt_j/k_j + ΔL0_j (drum encoder); the others'
        Δl fix the platform's motion δq = J_o⁺·Δl_o (N − 1 ≥ dof), and cable i would carry
        t_i + k_i·(J_i·δq − ΔL0_i). A break sends the platform away from its anchor (the
        intact tension rises); an external load that slackened it moved the platform
        toward it by at least t_i/k_i (the intact tension is ≤ 0) — or slackened other
        cables with it (0: a break leaves the others to take its load)."""
        t = views.tension_loadcell_N
        l0 = views.drum_length_m
        k = self.limits.axial_stiffness_N / l0
        others = views.active & ~self.broken & (t >= self.floor_N) & np.isfinite(t)
        others[i] = False
        carried = views.active & ~self.broken & (before_t >= self.limits.t_min_N / 2)
        carried[i] = False
        if np.any(carried & (t < self.floor_N)):  # others slackened with it: one load
            return 0.0
        if np.count_nonzero(others) < jacobian.shape[1]:
            return None
        dl = (t - before_t) / k + (l0 - before_l0)
        motion, _, rank, _ = np.linalg.lstsq(jacobian[others], dl[others], rcond=None)
        if rank < jacobian.shape[1]:
            return None
        return float(before_t[i] + k[i] * (jacobian[i] @ motion - (l0[i] - before_l0[i])))

    def update(
        self,
        views: CableViews,
        exclude: np.ndarray | None = None,
        jacobian: Callable[[], np.ndarray] | None = None,
    ) -> list[Verdict]:
        """``jacobian()``: ∂l/∂q (N, dof) at the pose (asked for only to judge a
        candidate)."""
        t, tq = views.tension_loadcell_N, views.tension_torque_N
        if (
            self._previous_t is not None
            and self._previous_l0 is not None
            and self._tq_mean is not None
            and self._tq_var is not None
            and not self._candidates
            and quiet_step(
                t,
                tq,
                views.drum_length_m,
                self.floor_N,
                self._tq_mean,
                self._tq_var,
                self.every,
                self.alpha,
                self._previous_t,
                self._previous_l0,
            )
        ):
            if self._judged:
                self._judged = []
            return []
        out: list[Verdict] = []
        if exclude is not None:
            for i in exclude.nonzero()[0]:
                self._candidates.pop(int(i), None)
        low = t < self.floor_N
        if self._previous_t is not None and np.count_nonzero(low):
            assert self._tq_mean is not None and self._tq_var is not None
            before_t = self._previous_t
            dropped = views.active & ~self.broken & low & (before_t >= self.limits.t_min_N / 2)
            if exclude is not None:
                dropped &= ~exclude
            for i in dropped.nonzero()[0]:
                self._candidates.setdefault(
                    int(i),
                    (
                        0,
                        before_t.copy(),
                        float(self._tq_mean[i]),
                        float(np.sqrt(self._tq_var[i])),
                        0.0,
                        self._previous_l0 if self._previous_l0 is not None else views.drum_length_m,
                    ),
                )
        # only cables still carrying can take the load, and not while a break's own
        # redistribution settles: the cable that broke has "moved" by all its tension
        carrying = views.active & ~self.broken
        settled = views.time_s - self._upset_s >= self.settle_s
        if not settled and self._previous_t is not None:
            fell = carrying & low & (self._previous_t >= self.floor_N)
            if fell.any():  # still bouncing: the aftermath goes on
                self._upset_s = views.time_s
        slackened: list[tuple[int, float, int, float]] = []
        confirmed: list[tuple[int, float, float, float, float, bool, np.ndarray]] = []
        self._judged: list[int] = []
        for i, candidate in list(self._candidates.items()):
            age, before_t, before_tq, sigma, sum_tq, before_l0 = candidate
            if self.unheld:  # a slack cable of a platform the rest cannot hold: no break
                del self._candidates[i]
                continue
            sum_tq += float(tq[i])
            k = age + 1
            if not settled:  # slackened by a break's redistribution until it outlasts it
                if t[i] >= self.floor_N:
                    del self._candidates[i]
                else:
                    self._candidates[i] = (k, before_t, before_tq, sigma, sum_tq, before_l0)
                    self._judged.append(i)
                continue
            moved = np.where(carrying, np.abs(t - before_t), 0.0)
            moved[i] = 0.0
            others = float(np.nanmax(moved))
            # this tick's torque view, or its mean over the candidate's ticks (its noise
            # falls as 1/√k): either confirms
            floor_fall = max(self.torque_fall_fraction * before_t[i], self.torque_fall_min_N)
            torque_fall = before_tq - float(tq[i])
            needed = max(floor_fall, self.torque_sigmas * sigma)
            if torque_fall <= needed and k > 1:
                torque_fall = before_tq - sum_tq / k
                needed = max(floor_fall, self.torque_sigmas * sigma / np.sqrt(k))
            # a cable lighter than its torque view's noise is watched for longer
            weak = self.torque_sigmas * sigma > WEAK_FRACTION * before_t[i]
            window = WEAK_CONFIRM_TICKS if weak else self.confirm_ticks
            if torque_fall > needed:
                self._judged.append(i)
                intact = (
                    None
                    if jacobian is None
                    else self.intact_tension_N(i, views, before_t, before_l0, jacobian())
                )
                if intact is None:  # the others cannot tell: how far they moved
                    floor = 2.0 * self.limits.noise_band_N[i]
                    external = others > max(EXTERNAL_RATIO * before_t[i], floor)
                else:
                    external = intact < INTACT_FRACTION * before_t[i]
                confirmed.append((i, before_t[i], torque_fall, needed, others, external, moved))
                del self._candidates[i]
            elif k >= window or t[i] >= self.floor_N:
                del self._candidates[i]
            else:
                self._candidates[i] = (k, before_t, before_tq, sigma, sum_tq, before_l0)
        together = len(confirmed) > 1  # two cables at once: one load, not two breaks
        for i, was, torque_fall, needed, others, external, moved in confirmed:
            if external or together:
                slackened.append((i, float(was), int(np.nanargmax(moved)), others))
                continue
            self.broken[i] = True
            self._upset_s = views.time_s
            out.append(
                Verdict(
                    "break",
                    Severity.FAULT,
                    self.limits.names[i],
                    f"load cell {t[i]:.1f} N (was {was:.1f} N); torque "
                    f"view fell {torque_fall:.1f} N (needed {needed:.1f} N), others "
                    f"moved up to {others:.1f} N",
                    views.time_s,
                    {
                        "tension_N": float(t[i]),
                        "torque_fall_N": torque_fall,
                        "others_N": others,
                    },
                )
            )
        if slackened:  # one external load, however many cables it slackened
            names = self.limits.names
            _, _, j, others = max(slackened, key=lambda c: c[3])
            which = ", ".join(
                f"{names[i]} ({was:.1f} → {t[i]:.1f} N)" for i, was, _, _ in slackened
            )
            out.append(
                Verdict(
                    "snag",
                    Severity.FAULT,
                    names[j],
                    f"an external load: {which} went slack while {names[j]} moved {others:.1f} N",
                    views.time_s,
                    {"excess_N": others, "slackened": float(len(slackened))},
                )
            )
        self._track_torque(tq)
        self._previous_t = t.copy()
        self._previous_l0 = views.drum_length_m.copy()
        return out

    def _track_torque(self, tq: np.ndarray) -> None:
        """Running mean and variance of the torque view, where it is finite and the cable is
        not a candidate (the baseline a break is judged against must predate it)."""
        if self._tq_mean is None or self._tq_var is None:
            self._tq_mean = np.where(np.isfinite(tq), tq, 0.0)
            self._tq_var = np.zeros_like(self._tq_mean)
            return
        track = self.every
        if self._candidates:
            track = track.copy()
            for i in self._candidates:
                track[i] = False
        ewma_step(self._tq_mean, self._tq_var, tq, track, self.alpha)


@njit(cache=True)
def quiet_step(
    t: np.ndarray,
    tq: np.ndarray,
    l0: np.ndarray,
    floor_N: float,
    mean: np.ndarray,
    var: np.ndarray,
    every: np.ndarray,
    alpha: float,
    previous_t: np.ndarray,
    previous_l0: np.ndarray,
) -> bool:
    """The nominal tick of :meth:`BreakMonitor.update` when no cable is a candidate: no load
    cell (N,) below ``floor_N``. Then, in place, the torque view's baseline steps
    (:func:`ewma_step`, ``every`` (N,) all True) and this tick's cells and drum-encoder
    L0 (N,) become the previous ones; True. False, with nothing changed, when a cell is
    below the floor (NaN is not: as numpy's comparison)."""
    n = t.shape[0]
    for i in range(n):
        if t[i] < floor_N:
            return False
    ewma_step(mean, var, tq, every, alpha)
    for i in range(n):
        previous_t[i] = t[i]
        previous_l0[i] = l0[i]
    return True


@njit(cache=True)
def ewma_step(
    mean: np.ndarray, var: np.ndarray, x: np.ndarray, track: np.ndarray, alpha: float
) -> None:
    """Exponentially weighted mean and variance (N,), in place where ``track`` and x is finite:
    δ = x − m, m += α·δ, s² = (1 − α)·(s² + α·δ²) (Finch, "Incremental calculation of
    weighted mean and variance", 2009)."""
    for i in range(x.shape[0]):
        if track[i] and np.isfinite(x[i]):
            d = x[i] - mean[i]
            mean[i] += alpha * d
            var[i] = (1.0 - alpha) * (var[i] + alpha * d * d)
