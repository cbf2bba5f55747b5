"""The lockstep loop: simulated time jumps to the next timer and is exact."""

from __future__ import annotations

import asyncio
import itertools
import time

from gateway.clock import run_lockstep


def test_sleeping_costs_no_wall_time_and_time_is_exact() -> None:
    async def main() -> tuple[float, list[float]]:
        loop = asyncio.get_running_loop()
        ticks = []
        for _ in range(1000):
            await asyncio.sleep(0.001)
            ticks.append(loop.time())
        return loop.time(), ticks

    wall = time.perf_counter()
    end, ticks = run_lockstep(main())
    assert time.perf_counter() - wall < 1.0  # one simulated second, much less wall time
    assert abs(end - 1.0) < 1e-9
    assert all(abs(b - a - 0.001) < 1e-9 for a, b in itertools.pairwise(ticks))


def test_timers_fire_in_order_with_call_at() -> None:
    async def main() -> list[tuple[str, float]]:
        loop = asyncio.get_running_loop()
        fired: list[tuple[str, float]] = []
        for name, when in (("c", 0.3), ("a", 0.1), ("b", 0.2)):
            loop.call_at(when, lambda n=name: fired.append((n, loop.time())))
        await asyncio.sleep(0.5)
        return fired

    assert run_lockstep(main()) == [("a", 0.1), ("b", 0.2), ("c", 0.3)]
