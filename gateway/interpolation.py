"""The drives' CSP interpolators as the cycle sees them, in the setpoints' own unit.

A cyclic-synchronous-position drive takes each SYNC's target and moves its own target to
it on a line over the interpolation period T (0x60C2), from where that was at the SYNC;
when the next SYNC is late it runs the line on at the same rate for up to
``can.extrapolation_s`` (0: none) and holds there. The line is kept in what went out (a
winch's drum angle, rad, rounded to the counts the field carries), whatever length
reference the cycle had then.

After missed deadlines the cycle resumes from where that left the drives
(:meth:`gateway.motion.Motion.resume`), not from where its own command would have been:
the difference, sent as the next target, is a rate of (difference)/T, which the next gap
runs on again. With every tick 1.5–4 periods late (a machine shared with a monitor and
the operator's tools), each target took back the last run-on and set up a larger one:
IPAnema's drums at rest rang ×3 per gap, to 0 and 650 N within 0.1 s.

The model has to be the drives' arithmetic, rounding included: an error ε in where it puts
a drive's target at a SYNC is a rate error ε/T that a gap of m periods runs on to
(m − 1)·ε at the next — it grows ×(m − 1) per gap while every tick overruns. Unrounded,
a count (0.6 µrad of drum) grew to 4 mrad within 0.1 s of 1–6-period gaps.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _send(
    origin: np.ndarray,
    target: np.ndarray,
    rate: np.ndarray,
    new: np.ndarray,
    counts: np.ndarray,
    line_s: float,
    sync_s: float,
    period_s: float,
    run_on_s: float,
    follow: bool,
) -> None:
    """:meth:`DriveInterpolation.sent` on (N,) arrays in place: ``new`` rounded to
    ``counts`` per unit (0: not rounded), the line from where the last one (started at
    ``line_s``) is at ``sync_s`` when ``follow``, else from ``new`` itself; the same
    float operations as :meth:`DriveInterpolation.at`."""
    for i in range(new.shape[0]):
        value = np.rint(new[i] * counts[i]) / counts[i] if counts[i] > 0.0 else new[i]
        if not follow:
            start = value
        elif sync_s >= line_s + period_s + run_on_s:
            start = target[i] + rate[i] * run_on_s
        elif sync_s <= line_s:
            start = origin[i]
        else:
            start = origin[i] + rate[i] * (sync_s - line_s)
        origin[i], target[i] = start, value
        rate[i] = (value - start) / period_s


class DriveInterpolation:
    """The last SYNC's line (N,): from where the targets were then to what it carried."""

    def __init__(self, period_s: float, run_on_s: float, counts_per_unit: np.ndarray) -> None:
        """``counts_per_unit`` (N,): what each target is rounded to on the wire (0: not
        rounded)."""
        if not period_s > 0:
            raise ValueError(f"period_s: must be > 0, got {period_s}")
        self.period_s, self.run_on_s = period_s, run_on_s
        self._counts = np.asarray(counts_per_unit, dtype=float).copy()
        n = self._counts.size
        self.origin = np.zeros(n)
        self.target = np.zeros(n)
        self.rate = np.zeros(n)
        """(unit/s) (target − origin)/T."""
        self.sync_s = -math.inf
        scratch = np.zeros(n)  # numba loads the compiled code on its first call: now
        _send(
            scratch,
            scratch.copy(),
            scratch.copy(),
            scratch.copy(),
            self._counts,
            0.0,
            1.0,
            period_s,
            run_on_s,
            False,
        )

    def ran_out(self, t: float) -> bool:
        """By loop time ``t`` the lines have run their extrapolation out: the drives hold."""
        return t > self.sync_s + self.period_s + self.run_on_s + 1e-9

    def at(self, t: float) -> np.ndarray:
        """(N,) where the drives' targets are at loop time ``t``: origin + rate·(t − SYNC)
        on the line, run on for at most the extrapolation beyond the target, then held
        (the emulated drive's arithmetic, :func:`simhw.physics.kernel.segment_at`)."""
        if t >= self.sync_s + self.period_s + self.run_on_s:
            return self.target + self.rate * self.run_on_s
        if t <= self.sync_s:
            return self.origin.copy()
        return self.origin + self.rate * (t - self.sync_s)

    def sent(self, target: np.ndarray, sync_s: float, following: bool = True) -> None:
        """A SYNC at ``sync_s`` carried ``target`` (N,), as rounded to counts on the
        wire; ``following``: the drives are enabled and interpolate to it (else they hold
        where they are, and the next target starts a line from this one)."""
        follow = following and math.isfinite(self.sync_s)
        _send(
            self.origin,
            self.target,
            self.rate,
            np.asarray(target, dtype=float),
            self._counts,
            self.sync_s,
            sync_s,
            self.period_s,
            self.run_on_s,
            follow,
        )
        self.sync_s = sync_s

    def restart(self, at: np.ndarray) -> None:
        """The targets jump where the drives do not (a pose taken over at rest): the line
        holds at ``at`` (N,) until the next SYNC's, which starts at its own target."""
        self.sync_s = -math.inf
        self.rate[:] = 0.0
        self.origin[:] = at
        self.target[:] = at
