"""The overload watch's run-on product: back-to-back gaps of m periods multiply how far the
drives' targets may be from the cycle's model by m − 1 each; a tick on time ends it."""

from __future__ import annotations

import pytest

from gateway.overload import RUN_ON_LIMIT, RUN_ON_SETTLE_S, OverloadWatch

PERIOD_S = 0.002


def ticks(watch: OverloadWatch, missed: list[int], start_s: float = 1.0) -> float:
    """Ticks after ``missed`` skipped deadlines each, from ``start_s``; the last one's time."""
    now = start_s
    for m in missed:
        now += (m + 1) * PERIOD_S
        watch.gap(now, m)
    return now


def test_isolated_overruns_and_two_period_gaps_leave_the_targets_known() -> None:
    """Gaps of up to 4 periods with ticks on time between them (×3 at most, then reset),
    and any number of 2-period gaps in a row (×1: the run-on of one period is what the
    next line starts from, no more)."""
    watch = OverloadWatch(PERIOD_S, 0.2)
    now = ticks(watch, [0, 3, 0, 0, 2, 0, 3, 0] + [1] * 30)
    assert watch.targets_unknown(now) is None


def test_three_back_to_back_three_period_gaps_make_the_targets_unknown_for_a_while() -> None:
    watch = OverloadWatch(PERIOD_S, 0.2)
    assert RUN_ON_LIMIT == 8.0
    now = ticks(watch, [0, 2, 2])
    assert watch.targets_unknown(now) is None  # ×4
    now = ticks(watch, [2], now)
    why = watch.targets_unknown(now)
    assert why is not None
    assert "3 back-to-back missed deadlines since 1.002 s" in why
    assert "gaps of up to 3 periods" in why and "×8" in why and "500 Hz" in why
    later = ticks(watch, [0] * 10, now)  # on time again: the excursion settles
    assert watch.targets_unknown(later) == why
    assert watch.targets_unknown(now + RUN_ON_SETTLE_S + 1e-6) is None


@pytest.mark.parametrize("missed", [[4, 0, 4], [3, 1, 3]])
def test_a_tick_on_time_ends_the_product_and_a_two_period_gap_does_not(
    missed: list[int],
) -> None:
    """4 · 4 after a tick on time is two products of 4; 3 · 1 · 3 back to back is 9."""
    watch = OverloadWatch(PERIOD_S, 0.2)
    now = ticks(watch, missed)
    unknown = watch.targets_unknown(now) is not None
    assert unknown is (0 not in missed)
