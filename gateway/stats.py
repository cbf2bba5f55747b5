"""The timing summary every benchmark and cycle statistic reports."""

from __future__ import annotations

import numpy as np


def summary_us(samples_s: np.ndarray) -> dict[str, float]:
    """median/p99/max in µs of durations given in seconds (all zero when empty)."""
    us = np.asarray(samples_s, dtype=float) * 1e6
    if us.size == 0:
        return {"median_us": 0.0, "p99_us": 0.0, "max_us": 0.0}
    return {
        "median_us": round(float(np.median(us)), 2),
        "p99_us": round(float(np.percentile(us, 99)), 2),
        "max_us": round(float(us.max()), 2),
    }
