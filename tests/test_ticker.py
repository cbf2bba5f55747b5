"""The cycle's ticker: absolute deadlines without drift, overruns skipped and counted."""

from __future__ import annotations

import asyncio

import pytest

from gateway.clock import run_lockstep
from gateway.ticker import SYNC_SLACK, Ticker

pytestmark = pytest.mark.realtime  # on a real clock: run alone, not beside other workers


def test_deadlines_are_an_exact_grid_in_lockstep() -> None:
    async def main() -> list:
        ticker = Ticker(0.001)
        return [await ticker.wait() for _ in range(1000)]

    ticks = run_lockstep(main())
    assert [t.index for t in ticks] == list(range(1, 1001))
    assert all(abs(t.deadline_s - t.index * 0.001) < 1e-12 for t in ticks)
    assert all(t.lateness_s == 0.0 and t.missed == 0 for t in ticks)


def test_an_overrun_skips_the_missed_deadlines_and_is_counted() -> None:
    async def main():
        loop = asyncio.get_running_loop()
        ticker = Ticker(0.001)
        await ticker.wait()  # t = 1 ms
        await asyncio.sleep(0.0035)  # a tick body that takes 3.5 periods: now 4.5 ms
        assert abs(loop.time() - 0.0045) < 1e-12
        late = await ticker.wait()
        after = await ticker.wait()
        return late, after, ticker

    late, after, ticker = run_lockstep(main())
    # at 4.5 ms the 2 ms deadline is 2.5 periods gone: 2, 3 and 4 ms are skipped, the tick
    # lands on 5 ms, the next deadline still ahead
    assert late.missed == 3 and late.index == 5 and late.deadline_s == pytest.approx(0.005)
    assert late.lateness_s == 0.0
    assert after.index == 6 and after.missed == 0
    assert ticker.overruns == 1 and ticker.missed_total == 3


def test_a_stall_while_waiting_skips_the_deadlines_it_slept_through() -> None:
    """The loop stalls 3.7 ms while the ticker sleeps towards the 2 ms deadline (at 1.2 ms):
    it wakes at 4.9 ms, and the tick is the 5 ms one, on time, with the 2, 3 and 4 ms
    deadlines missed — not the 2 ms one 2.9 ms late, whose SYNC would command the drives
    back to where they were before the stall, nor the 4 ms one 0.9 ms late, whose SYNC
    the drives would take as the 4 ms slot's, late."""

    async def main():
        loop = asyncio.get_running_loop()
        ticker = Ticker(0.001)
        await ticker.wait()  # 1 ms
        loop.call_at(0.0012, loop.stall, 0.0037)
        late = await ticker.wait()
        woke = loop.time()
        after = await ticker.wait()
        return late, woke, after, ticker

    late, woke, after, ticker = run_lockstep(main())
    assert woke == pytest.approx(0.005)
    assert late.index == 5 and late.deadline_s == pytest.approx(0.005)
    assert late.missed == 3 and late.lateness_s == 0.0
    assert after.index == 6 and after.missed == 0
    assert ticker.overruns == 1 and ticker.missed_total == 3


@pytest.mark.parametrize(("body_s", "index", "lateness_s"), [(0.00104, 2, 4e-5), (0.0011, 3, 0.0)])
def test_a_tick_runs_late_on_its_slot_only_within_the_slack(
    body_s: float, index: int, lateness_s: float
) -> None:
    """A tick body of 1.04 periods: the next tick starts 4 % of a period late, within
    :data:`SYNC_SLACK`, on its own slot; one of 1.1 periods would send the 2 ms SYNC 0.1
    ms late, so the tick waits for the 3 ms deadline (one missed)."""

    async def main():
        ticker = Ticker(0.001)
        await ticker.wait()  # 1 ms
        await asyncio.sleep(body_s)
        return await ticker.wait(), ticker

    tick, ticker = run_lockstep(main())
    assert SYNC_SLACK == 0.05
    assert tick.index == index and tick.deadline_s == pytest.approx(0.001 * index)
    assert tick.lateness_s == pytest.approx(lateness_s, abs=1e-12)
    assert tick.missed == index - 2 and ticker.overruns == index - 2


def test_real_time_ticks_complete_and_report_lateness() -> None:
    """Wall-clock smoke test only: the figures are measured by `bench ticker`."""

    async def main() -> dict:
        ticker = Ticker(0.002)
        for _ in range(50):
            await ticker.wait()
        return ticker.lateness_stats_us()

    stats = asyncio.run(main())
    assert set(stats) == {"median_us", "p99_us", "max_us"}


def test_a_bad_period_is_refused() -> None:
    with pytest.raises(ValueError, match="period_s: must be > 0, got 0"):
        Ticker(0)
