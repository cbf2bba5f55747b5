"""The cycle's per-stage timing ring: what the live diagnostics summarise."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gateway.records import STAGES, Timing


@settings(max_examples=60, deadline=None)
@given(count=st.integers(1, 700), last=st.integers(1, 300), seed=st.integers(0, 2**16))
def test_the_recent_stats_are_numpys_percentiles_of_the_last_ticks(
    count: int, last: int, seed: int
) -> None:
    """Ticks written into a 250-row ring (wrapping for count > 250): the stats of the last
    ``last`` equal numpy's ``median``/``percentile(99)``/``max`` of those ticks (the
    oracle) for every stage."""
    rng = np.random.default_rng(seed)
    timing, written = Timing(history=250), []
    for _ in range(count):
        row = tuple(rng.exponential(1e-4, len(STAGES) + 1))
        timing.add(row)
        written.append(row)
    kept = np.array(written[-min(last, 250) :])
    stats = timing.stats_us(last)
    for j, name in enumerate((*STAGES, "compute")):
        us = kept[:, j] * 1e6
        oracle = {
            "median_us": round(float(np.median(us)), 2),
            "p99_us": round(float(np.percentile(us, 99)), 2),
            "max_us": round(float(us.max()), 2),
        }
        for key, value in oracle.items():
            assert stats[name][key] == value or abs(stats[name][key] - value) <= 0.011, (
                name,
                key,
            )


def test_no_ticks_give_zeros() -> None:
    assert Timing(history=8).stats_us()["compute"] == {
        "median_us": 0.0,
        "p99_us": 0.0,
        "max_us": 0.0,
    }
