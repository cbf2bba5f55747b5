"""The timing summary every benchmark and cycle statistic reports."""

from __future__ import annotations

import numpy as np

_EMPTY = {"median_us": 0.0, "p99_us": 0.0, "max_us": 0.0}


def summaries_us(columns_s: np.ndarray) -> list[dict[str, float]]:
    """median/p99/max in µs of each row of ``columns_s`` (k, n), durations in seconds,
    in one partition of them (linear interpolation, as ``np.percentile``; all zero when
    n = 0). The live diagnostics summarise 7 stages × 2048 ticks in ~0.4 ms this way."""
    columns = np.asarray(columns_s, dtype=float)
    k, n = columns.shape
    if n == 0:
        return [dict(_EMPTY) for _ in range(k)]
    spots = [((n - 1) * q, int((n - 1) * q)) for q in (0.5, 0.99)]
    kth = sorted({j for _, i in spots for j in (i, min(i + 1, n - 1))})
    ordered = np.partition(columns, kth, axis=1)
    median, p99 = (
        ordered[:, i] + (pos - i) * (ordered[:, min(i + 1, n - 1)] - ordered[:, i])
        for pos, i in spots
    )
    top = columns.max(axis=1)
    return [
        {
            "median_us": round(float(median[j]) * 1e6, 2),
            "p99_us": round(float(p99[j]) * 1e6, 2),
            "max_us": round(float(top[j]) * 1e6, 2),
        }
        for j in range(k)
    ]


def summary_us(samples_s: np.ndarray) -> dict[str, float]:
    """:func:`summaries_us` of one series of durations (s)."""
    return summaries_us(np.asarray(samples_s, dtype=float).reshape(1, -1))[0]
