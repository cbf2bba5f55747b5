"""The lockstep loop: simulated time jumps to the next timer and is exact."""

from __future__ import annotations

import asyncio
import itertools
import socket
import threading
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


def test_a_readable_descriptor_is_served_before_the_clock_jumps() -> None:
    """A real socket that is readable when the loop would jump to its next timer is read at
    the current simulated time, not after the jump."""

    async def main() -> tuple[float, bytes]:
        loop = asyncio.get_running_loop()
        reader, writer = socket.socketpair()
        got: asyncio.Future[tuple[float, bytes]] = loop.create_future()
        loop.add_reader(reader, lambda: got.set_result((loop.time(), reader.recv(16))))
        try:
            await asyncio.sleep(0.25)
            writer.send(b"frame")
            when, data = await asyncio.wait_for(got, timeout=10.0)  # a timer 10 s ahead
        finally:
            loop.remove_reader(reader)
            reader.close()
            writer.close()
        return when, data

    when, data = run_lockstep(main())
    assert data == b"frame"
    assert abs(when - 0.25) < 1e-9


def test_a_callback_from_another_thread_runs_without_a_descriptor_poll() -> None:
    """With only the loop's wake-up socket registered, a thread's callback still runs: it is
    queued as ready, whether the loop is jumping through timers or blocked with none."""

    async def main() -> tuple[int, int]:
        loop = asyncio.get_running_loop()
        seen: list[int] = []
        done = threading.Event()

        def worker() -> None:
            for k in range(200):
                loop.call_soon_threadsafe(seen.append, k)
            done.set()

        threading.Thread(target=worker).start()
        while not done.is_set():  # timers to jump through while the thread posts
            await asyncio.sleep(0.001)
        blocked: asyncio.Future[int] = loop.create_future()  # no timer: the loop blocks
        threading.Timer(0.05, loop.call_soon_threadsafe, (blocked.set_result, 7)).start()
        value = await blocked  # posted after the 200, so they all ran before it
        return len(seen), value

    assert run_lockstep(main()) == (200, 7)
