"""The per-cable arithmetic of the tension monitors, compiled (numba): on a nominal tick
they compare eight numbers per rule, which a dozen small numpy calls made cost ~100 µs.

Each kernel is the element-wise form of the rule its monitor's docstring states; NaN views
fail every comparison, as in numpy, so a missing view raises nothing by itself. The
monitors (:mod:`gateway.safety.monitors`) keep the state machine of persistence and the
verdicts.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def settled(
    rate: np.ndarray,
    all_moving: bool,
    threshold: float,
    now_s: float,
    settle_s: float,
    moving_until_s: np.ndarray,
    out: np.ndarray,
) -> np.ndarray:
    """Into ``out`` (N,): the cables whose command has been still (|rate| below
    ``threshold``, not ``all_moving``) for ``settle_s`` up to ``now_s``;
    ``moving_until_s`` (N,) is pushed on, in place, where they move now."""
    for i in range(rate.shape[0]):
        if all_moving or abs(rate[i]) >= threshold:
            moving_until_s[i] = now_s + settle_s
        out[i] = moving_until_s[i] <= now_s
    return out


@njit(cache=True)
def agreement(base_N: float, capstan: float, desired_N: float) -> float:
    """Largest load cell vs torque view gap (N) of a sound cell: the friction band plus
    twice the capstan band of the desired tension (:meth:`MonitorLimits.agreement_N`)."""
    return base_N + 2.0 * capstan * abs(desired_N)


@njit(cache=True)
def loadcell_step(
    t: np.ndarray,
    tq: np.ndarray,
    raw: np.ndarray,
    desired: np.ndarray,
    fresh: np.ndarray,
    still: np.ndarray,
    base_N: np.ndarray,
    capstan: np.ndarray,
    range_N: np.ndarray,
    noisy: np.ndarray,
    count: np.ndarray,
    same: np.ndarray,
    last: np.ndarray,
    degraded: np.ndarray,
    persist: int,
    stuck: int,
    judging: np.ndarray,
    saturated: np.ndarray,
) -> tuple[int, bool]:
    """One tick of the load-cell rules over (N,) arrays, ``count``/``same``/``last``
    updated in place: ticks in a row a fresh, still cable's cell disagrees with its torque
    view beyond :func:`agreement`; fresh readings in a row repeating the last to the count
    (a noisy cell in range); the last fresh reading; ``judging``, the cells counting either,
    and ``saturated``, a fresh reading at the cell's range (in place). Returns how many are
    saturated, and whether a cell not yet ``degraded`` has disagreed ``persist`` ticks or
    repeated ``stuck`` readings (a verdict is due)."""
    n = t.shape[0]
    due = False
    full = 0
    for i in range(n):
        gap = abs(t[i] - tq[i])
        if fresh[i] and still[i] and gap > agreement(base_N[i], capstan[i], desired[i]):
            count[i] += 1
        else:
            count[i] = 0
        saturated[i] = False
        if fresh[i]:
            r = raw[i]
            if noisy[i] and r == last[i] and abs(r) < range_N[i]:
                same[i] += 1
            else:
                same[i] = 0
            last[i] = r
            saturated[i] = abs(t[i]) >= range_N[i]
            full += saturated[i]
        if not degraded[i] and (count[i] >= persist or same[i] >= stuck):
            due = True
        judging[i] = count[i] > 0 or same[i] >= 1
    return full, due


@njit(cache=True)
def judgeable(
    t_loadcell: np.ndarray,
    t_torque: np.ndarray,
    desired: np.ndarray,
    degraded: np.ndarray,
    active: np.ndarray,
    fresh: np.ndarray,
    base_N: np.ndarray,
    capstan: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The trusted tension (N,) (the torque view where the cell is degraded) and the
    cables a limit may be judged on (:meth:`CableViews.judgeable`): active, fresh, finite,
    and no sound cell disputed by its torque view."""
    n = t_loadcell.shape[0]
    trusted = np.empty(n)
    watch = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        trusted[i] = t_torque[i] if degraded[i] else t_loadcell[i]
        disputed = not degraded[i] and abs(t_loadcell[i] - t_torque[i]) > agreement(
            base_N[i], capstan[i], desired[i]
        )
        watch[i] = active[i] and fresh[i] and np.isfinite(trusted[i]) and not disputed
    return trusted, watch


@njit(cache=True)
def outside(
    t: np.ndarray,
    watch: np.ndarray,
    low: np.ndarray,
    high: np.ndarray,
    excluded: np.ndarray,
    slack: np.ndarray,
    over: np.ndarray,
) -> int:
    """(N,) slack (t < low, not ``excluded``) and over-tension (t > high) of the watched
    cables, into ``slack`` and ``over``; returns how many cables are either."""
    count = 0
    for i in range(t.shape[0]):
        slack[i] = watch[i] and t[i] < low[i] and not excluded[i]
        over[i] = watch[i] and t[i] > high[i]
        count += slack[i] or over[i]
    return count


@njit(cache=True)
def excess(
    t: np.ndarray,
    desired: np.ndarray,
    watch: np.ndarray,
    margin: np.ndarray,
    above: np.ndarray,
    over: np.ndarray,
) -> int:
    """(N,) the trusted tension's excess over the desired one (N) into ``above``, and the
    watched cables where it passes ``margin`` (N,) into ``over``; returns their count."""
    count = 0
    for i in range(t.shape[0]):
        above[i] = t[i] - desired[i]
        over[i] = watch[i] and above[i] > margin[i]
        count += over[i]
    return count


@njit(cache=True)
def beyond(x: np.ndarray, active: np.ndarray, limit: np.ndarray, over: np.ndarray) -> int:
    """(N,) the active cables where |x| exceeds ``limit`` (N,) into ``over``; returns their
    count."""
    count = 0
    for i in range(x.shape[0]):
        over[i] = active[i] and abs(x[i]) > limit[i]
        count += over[i]
    return count


@njit(cache=True)
def groove_error(
    carriage_m: np.ndarray,
    reference_m: np.ndarray,
    per_rad_m: np.ndarray,
    drum_rad: np.ndarray,
    reference_rad: np.ndarray,
    fresh: np.ndarray,
    limit_m: np.ndarray,
    error: np.ndarray,
    over: np.ndarray,
) -> int:
    """(N,) the level-wind carriage off the groove it should follow, e = x − x_ref −
    (θ − θ_ref)·p/2π (m, one pitch per drum turn), into ``error``, and the fresh readings
    beyond ``limit_m`` into ``over``; returns their count."""
    count = 0
    for i in range(carriage_m.shape[0]):
        error[i] = carriage_m[i] - reference_m[i] - (drum_rad[i] - reference_rad[i]) * per_rad_m[i]
        over[i] = fresh[i] and abs(error[i]) > limit_m[i]
        count += over[i]
    return count


@njit(cache=True)
def encoder_gap(
    drum_m: np.ndarray,
    motor_m: np.ndarray,
    reference_m: np.ndarray,
    fresh: np.ndarray,
    disagreeing: np.ndarray,
    slip_m: np.ndarray,
    gap: np.ndarray,
    new: np.ndarray,
) -> int:
    """(N,) drum minus motor encoder length beyond their difference when armed (m) into
    ``gap``, and the fresh cables not yet disagreeing where it reaches ``slip_m`` into
    ``new``; returns their count."""
    count = 0
    for i in range(drum_m.shape[0]):
        gap[i] = drum_m[i] - motor_m[i] - reference_m[i]
        new[i] = fresh[i] and not disagreeing[i] and abs(gap[i]) >= slip_m[i]
        count += new[i]
    return count


@njit(cache=True)
def remember(ring: np.ndarray, head: np.ndarray, x: np.ndarray) -> None:
    """``x`` (N,) into row ``head[0]`` of ``ring`` (K, N), the oldest; ``head`` moves on."""
    k = head[0]
    for i in range(x.shape[0]):
        ring[k, i] = x[i]
    head[0] = (k + 1) % ring.shape[0]


@njit(cache=True)
def comms_counts(
    fresh: np.ndarray, state: np.ndarray, fault: int, reacting: int
) -> tuple[int, int]:
    """(axes without a fresh frame, axes whose CiA 402 ``state`` (M,) is ``fault`` or
    ``reacting``) of this tick (``fresh`` (M,))."""
    missing = faulty = 0
    for k in range(fresh.shape[0]):
        missing += not fresh[k]
        faulty += state[k] == fault or state[k] == reacting
    return missing, faulty


def load(n: int) -> None:
    """Compile or load every kernel here for N cables with the types the monitors pass
    (float64 views, bool masks, int64 counters): numba compiles on a kernel's first call
    (seconds when its cache is cold), which must not happen in a real-time tick."""
    zeros, mask = np.zeros(n), np.zeros(n, dtype=np.bool_)
    counts = np.zeros(n, dtype=np.int64)
    loadcell_step(
        zeros,
        zeros,
        zeros,
        zeros,
        mask,
        mask,
        zeros,
        zeros,
        zeros,
        mask,
        counts,
        counts.copy(),
        zeros.copy(),
        mask,
        3,
        5,
        mask.copy(),
        mask.copy(),
    )
    trusted, watch = judgeable(zeros, zeros, zeros, mask, mask, mask, zeros, zeros)
    outside(trusted, watch, zeros, zeros, mask, mask.copy(), mask.copy())
    excess(trusted, zeros, watch, zeros, zeros.copy(), mask.copy())
    beyond(zeros, mask, zeros, mask.copy())
    groove_error(zeros, zeros, zeros, zeros, zeros, mask, zeros, zeros.copy(), mask.copy())
    encoder_gap(zeros, zeros, zeros, mask, mask, zeros, zeros.copy(), mask.copy())
    comms_counts(mask, np.zeros(n, dtype=np.int8), 0, 0)
    remember(np.zeros((4, n)), np.zeros(1, dtype=np.int64), zeros)
