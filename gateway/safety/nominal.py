"""The nominal tick of the redundancy monitors in one compiled call.

On almost every tick no rule finds anything: each monitor's kernel compares its eight
numbers and its Python state machine has nothing to count. :func:`nominal_tick` runs those
kernels in the order :meth:`gateway.supervision.MonitorSet.update` does — encoders, breaks,
level winds, load cells, tension bounds, FK residuals, snags — with what each rule does on
a tick that raises nothing (the encoders' ring of recent cells, the break monitor's
torque baseline, the load cells' counts), and stops at the first stage that finds
something. From that stage on, the monitors' own ``update`` (the load cells' ``judge``,
their step having run) decides, as without this module. One call instead of seven
monitors' Python (~20 µs a tick on ipanema1).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from gateway.safety.breaks import quiet_step
from gateway.safety.kernels import (
    beyond,
    encoder_gap,
    excess,
    groove_error,
    judgeable,
    loadcell_step,
    outside,
    remember,
)

ENCODERS, BREAKS, LEVEL_WINDS, LOADCELLS, BOUNDS, RESIDUALS, SNAGS, STAGES = range(8)
"""The stages, in the order the monitors run."""

SLIP, LAYERING, AGREEMENT, CAPSTAN, RANGE, LOW, HIGH, RESIDUAL, SNAG_MARGIN, ROWS = range(10)
"""Rows of the constants (ROWS, N): slip_m, level_wind_error_m, loadcell_torque_N,
capstan_fraction, loadcell_range_N, the slack and over-tension thresholds (N),
fk_residual_m, snag_margin_N."""


@njit(cache=True)
def nominal_tick(
    end: int,
    t: np.ndarray,
    tq: np.ndarray,
    raw: np.ndarray,
    desired: np.ndarray,
    drum_m: np.ndarray,
    motor_m: np.ndarray,
    residual_m: np.ndarray,
    fresh: np.ndarray,
    active: np.ndarray,
    still: np.ndarray,
    carriage_m: np.ndarray,
    fresh_carriage: np.ndarray,
    drum_rad: np.ndarray,
    groove_m: np.ndarray,
    groove_per_rad_m: np.ndarray,
    groove_rad: np.ndarray,
    constants: np.ndarray,
    encoder_reference: np.ndarray,
    disagreeing: np.ndarray,
    recent: np.ndarray,
    head: np.ndarray,
    floor_N: float,
    alpha: float,
    tq_mean: np.ndarray,
    tq_var: np.ndarray,
    previous_t: np.ndarray,
    previous_l0: np.ndarray,
    noisy: np.ndarray,
    count: np.ndarray,
    same: np.ndarray,
    last: np.ndarray,
    degraded_cells: np.ndarray,
    persist: int,
    stuck: int,
    judging: np.ndarray,
    saturated: np.ndarray,
    degraded: np.ndarray,
    pending: np.ndarray,
) -> int:
    """Run the stages before ``end`` while each finds nothing; returns the first that did
    (its kernel has run: only the load cells' changed state), else ``end``. (N,) views and
    masks; ``groove_*`` (N,): where the grooves are, carriage reference (m), pitch per
    radian (m) and drum reference (rad) (:func:`~gateway.safety.kernels.groove_error`);
    ``constants`` (:data:`ROWS`, N); ``recent`` (K, N) and ``head`` (1,) the
    encoder monitor's ring; ``degraded`` (N,) the cycle's degraded cells (the load cell
    monitor's own are ``degraded_cells``), ``pending`` (N,) the break monitor's."""
    n = t.shape[0]
    gap, flags = np.empty(n), np.empty(n, dtype=np.bool_)
    if end <= ENCODERS:
        return end
    if encoder_gap(
        drum_m, motor_m, encoder_reference, fresh, disagreeing, constants[SLIP], gap, flags
    ):
        return ENCODERS
    remember(recent, head, t)
    if end <= BREAKS:
        return end
    if not quiet_step(
        t,
        tq,
        drum_m,
        floor_N,
        tq_mean,
        tq_var,
        np.ones(n, dtype=np.bool_),
        alpha,
        previous_t,
        previous_l0,
    ):
        return BREAKS
    if end <= LEVEL_WINDS:
        return end
    if groove_error(
        carriage_m,
        groove_m,
        groove_per_rad_m,
        drum_rad,
        groove_rad,
        fresh_carriage,
        constants[LAYERING],
        gap,
        flags,
    ):
        return LEVEL_WINDS
    if end <= LOADCELLS:
        return end
    full, due = loadcell_step(
        t,
        tq,
        raw,
        desired,
        fresh,
        still,
        constants[AGREEMENT],
        constants[CAPSTAN],
        constants[RANGE],
        noisy,
        count,
        same,
        last,
        degraded_cells,
        persist,
        stuck,
        judging,
        saturated,
    )
    if full or due:
        return LOADCELLS
    if end <= BOUNDS:
        return end
    either = degraded | degraded_cells
    trusted, watch = judgeable(
        t, tq, desired, either, active, fresh, constants[AGREEMENT], constants[CAPSTAN]
    )
    over = np.empty(n, dtype=np.bool_)
    if outside(trusted, watch, constants[LOW], constants[HIGH], pending | judging, flags, over):
        return BOUNDS
    if end <= RESIDUALS:
        return end
    if beyond(residual_m, active, constants[RESIDUAL], flags):
        return RESIDUALS
    if end <= SNAGS:
        return end
    if excess(trusted, desired, watch, constants[SNAG_MARGIN], gap, flags):
        return SNAGS
    return end


def load(n: int) -> None:
    """Compile or load :func:`nominal_tick` for N cables with the types the monitor set
    passes (float64 views, bool masks, int64 counters), before any real-time tick."""
    zeros, mask, counts = np.zeros(n), np.zeros(n, dtype=np.bool_), np.zeros(n, dtype=np.int64)
    nominal_tick(
        0,
        *([zeros] * 7),
        *([mask] * 3),
        zeros,
        mask,
        *([zeros] * 4),
        np.zeros((ROWS, n)),
        zeros,
        mask,
        np.zeros((4, n)),
        np.zeros(1, dtype=np.int64),
        2.0,
        0.1,
        *([zeros] * 4),
        mask,
        counts,
        counts,
        zeros,
        mask,
        3,
        5,
        mask,
        mask,
        mask,
        mask,
    )
