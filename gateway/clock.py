"""Clocks of the control cycle: real time for the daemon, simulated time for lockstep runs.

The gateway reads time only from its event loop (``loop.time()``). A :class:`LockstepLoop`
is an asyncio loop whose clock is virtual: whenever nothing is ready to run, it jumps
straight to the next scheduled timer instead of sleeping. Emulator and gateway share it,
so a run is as fast as the CPU allows and, with in-process buses (no threads), the same
seed gives the same run, bit for bit.
"""

from __future__ import annotations

import asyncio
import heapq
import selectors
from collections.abc import Coroutine
from typing import Any, Protocol, TypeVar

import numpy as np

T = TypeVar("T")


class _LockstepSelector(selectors.DefaultSelector):
    """Polls real file descriptors without waiting, before the clock jumps (not on every
    turn of the loop, which cost an epoll syscall each), and not at all while the loop's
    own wake-up socket is the only one and no signal handler waits on it; waiting advances
    virtual time. Callbacks from other threads are queued as ready by the loop itself (the
    wake-up byte is only needed by a loop that blocks, and a full socket is readable, so it
    wakes that one too)."""

    def __init__(self) -> None:
        super().__init__()
        self.now = 0.0
        self.own_fd = -1
        """The loop's wake-up socket (``LockstepLoop`` sets it)."""

    def select(self, timeout: float | None = None) -> list[Any]:
        if timeout == 0:  # callbacks are ready: run them; descriptors wait for the next jump
            return []
        if timeout is None:  # nothing scheduled: only another thread can wake us
            return super().select(None)
        fds = self._fd_to_key
        if len(fds) > 1 or (fds and self.own_fd not in fds):
            events = super().select(0)
            if events:
                return events
        self.now += timeout
        return []


class LockstepLoop(asyncio.SelectorEventLoop):
    """An event loop on simulated time, starting at ``start_s``."""

    def __init__(self, start_s: float = 0.0) -> None:
        self._lockstep = _LockstepSelector()
        self._lockstep.now = start_s
        super().__init__(selector=self._lockstep)
        self._lockstep.own_fd = self._ssock.fileno()
        # timers due within this many seconds run now; keep it far below any tick
        self._clock_resolution = 1e-9

    def add_signal_handler(self, sig: int, callback: Any, *args: Any) -> None:
        super().add_signal_handler(sig, callback, *args)
        self._lockstep.own_fd = -1  # signals arrive as bytes on the wake-up socket: poll it

    def remove_signal_handler(self, sig: int) -> bool:
        removed = super().remove_signal_handler(sig)
        if not self._signal_handlers and self._ssock is not None:
            self._lockstep.own_fd = self._ssock.fileno()
        return removed

    def time(self) -> float:
        return self._lockstep.now

    def advance_to(self, when: float) -> bool:
        """Move the clock on to ``when`` now, from inside a callback, if nothing else would
        run before then (no ready callback, no earlier timer); False if something would.
        A callback that has a run of timed work (frames on a wire) does it in one go."""
        if self._ready:
            return False
        scheduled = self._scheduled
        if scheduled:
            head = scheduled[0]
            while head._cancelled:  # as BaseEventLoop._run_once does
                heapq.heappop(scheduled)._scheduled = False
                self._timer_cancelled_count -= 1
                if not scheduled:
                    break
                head = scheduled[0]
            else:
                if head._when <= when:
                    return False
        selector = self._lockstep
        if when > selector.now:
            selector.now = when
        return True

    def stall(self, seconds: float) -> None:
        """The loop's thread blocked for ``seconds`` (a page fault, a collection, another
        process on the core), from inside a callback: the clock jumps, and everything that
        fell due meanwhile runs late, in order, at the new time — as after a real stall."""
        self._lockstep.now += seconds


def run_lockstep(main: Coroutine[Any, Any, T], start_s: float = 0.0) -> T:
    """``asyncio.run`` on a fresh :class:`LockstepLoop`."""
    loop = LockstepLoop(start_s)
    try:
        asyncio.set_event_loop(loop)
        return loop.run_until_complete(main)
    finally:
        asyncio.set_event_loop(None)
        loop.close()


class TickCharge(Protocol):
    """Simulated seconds one tick's compute takes on the lockstep clock, from the seconds
    the gateway's own work (the tick without the exchange) took on this machine."""

    def __call__(self, gateway_s: float) -> float: ...


class Slowdown:
    """A machine ``factor`` times slower than this one: each tick takes factor × its
    measured compute of simulated time (overruns happen where they would there; the
    measured time varies, so runs are as repeatable as the machine's timing)."""

    def __init__(self, factor: float) -> None:
        if not factor > 0:
            raise ValueError(f"slowdown: factor must be > 0, got {factor}")
        self.factor = factor

    def __call__(self, gateway_s: float) -> float:
        return self.factor * gateway_s


class SeededOverruns:
    """Deterministic tick costs: ``base`` of the period on every tick, and on a seeded
    ``fraction`` of ticks 1 to ``longest`` periods more (a missed deadline and up to
    ``longest`` skipped ones), whatever this machine measures."""

    def __init__(
        self, period_s: float, fraction: float, longest: int = 3, base: float = 0.3, seed: int = 0
    ) -> None:
        if not 0 <= fraction <= 1:
            raise ValueError(f"fraction: must be in [0, 1], got {fraction}")
        self.period_s, self.fraction, self.longest, self.base = period_s, fraction, longest, base
        self._rng = np.random.default_rng(seed)

    def __call__(self, gateway_s: float) -> float:
        cost = self.base
        if self._rng.random() < self.fraction:
            cost += self._rng.uniform(1.0, self.longest)
        return cost * self.period_s
