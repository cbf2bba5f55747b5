"""Scheduling of the cycle's thread (Linux): pinned to CPUs, and SCHED_FIFO.

On a shared machine the cycle waits for a core behind other runnable threads, and a thread
that wanders between cores starts each tick with cold caches. Measured here (2 cores,
ipanema1 against the emulator process, `cdpr-gateway bench realtime`): the cycle on its
own core at SCHED_FIFO and the emulator on the other went at 500 Hz from 0.26–0.77 %
overruns and 500–1100 µs lateness p99 to none and 1–2 µs, the tick's own work from ~560
to ~350 µs median; the emulator at SCHED_FIFO as well (its served buses' threads no
longer wait behind its loop for a SYNC) made 1 kHz run clean, 0.1–0.3 % overruns.

Both apply to the calling thread and to the threads it starts later (Linux semantics of
``sched_setaffinity``/``sched_setscheduler`` with pid 0), so the daemon applies them in its
loop thread just before the cycle runs, after its other threads exist.

The daemon pins by default (``--cpus auto``): its own core when the process may use two
or more, and runs it SCHED_FIFO at :data:`DEFAULT_PRIORITY` when pinned and permitted
(``--rt-priority auto``, the default of ``run``; ``off`` or a priority when given). A cycle
at ordinary priority shares its core with whatever the operator starts: the monitor's TUI
and each ``cmd`` process took it for 3–19 ms at a time, ticks overran 1–11 deadlines back
to back, and each such gap runs the drives' lines on from a model of them whose error grows
×(m − 1) per gap (:mod:`gateway.interpolation`) — a false snag in a jog's stop at 500 Hz.
(SkyCam's tour at SCHED_FIFO 50 had ended in a snag fault before the catch-up resumed from
the samples that went out; it holds now.) An emulator process (``sim``) takes the other
cores at :data:`EMULATOR_PRIORITY` by default, when permitted (it sleeps between frames).
Measured against the emulator process at 500 Hz (ipanema1, 2 cores): with no scheduling 2
of 2 runs ended in a snag fault; pinned, 3 of 4 ran without a fault (0.3–0.6 % overruns);
pinned at SCHED_FIFO 50 with the emulator left unpinned, a feedback_missing fault (its
threads waited behind the spinning cycle); with the emulator pinned to the other core as
well, 0.02 %. At the defaults (cycle pinned, emulator pinned at SCHED_FIFO 40) 5 of 5
moves of a served tour held with no verdict.
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Iterator, Sequence

Scheduling = tuple[list[int] | None, int | None]
"""CPUs and SCHED_FIFO priority of a thread (None: as they are)."""

#: SCHED_FIFO priority of the cycle's thread by default, when permitted.
DEFAULT_PRIORITY = 50
#: SCHED_FIFO priority of an emulator process by default, below the cycle's.
EMULATOR_PRIORITY = 40


class RealtimeError(RuntimeError):
    """A scheduling request this machine or this process cannot honour (one line)."""


def auto_cpus() -> list[int] | None:
    """The last CPU this process may use, when it may use two or more (the others keep
    zenoh's and the recorder's threads, the path check and an emulator); else None."""
    allowed = sorted(os.sched_getaffinity(0))
    return [allowed[-1]] if len(allowed) >= 2 else None


def auto_emulator_cpus() -> list[int] | None:
    """Every CPU this process may use but the one :func:`auto_cpus` gives the cycle, when
    there are two or more: an emulator process there answers the SYNCs without waiting for
    the cycle to leave its core (ipanema1 at 1 kHz over unix sockets: 1.4 % of the ticks
    lacked a frame pinned so, 2.0 % unpinned)."""
    cycle = auto_cpus()
    return None if cycle is None else sorted(os.sched_getaffinity(0) - set(cycle))


def auto_priority(
    pinned: Sequence[int] | None, priority: int = DEFAULT_PRIORITY, who: str = "the cycle"
) -> tuple[int | None, str]:
    """``priority`` when the thread is ``pinned`` to a core of its own and this process may
    run SCHED_FIFO, else None and why (unpinned, a SCHED_FIFO thread would starve whatever
    shares its core: an emulator process, zenoh's threads)."""
    if not pinned:
        return None, (
            f"--rt-priority auto: {who} is not pinned to a core of its own (--cpus); it runs "
            "at ordinary priority"
        )
    try:
        check_realtime(None, priority)
    except RealtimeError as error:
        reason = str(error).partition(": ")[2]  # "not permitted (what to grant)"
        return None, (
            f"--rt-priority auto: SCHED_FIFO {priority} {reason}; {who} runs at ordinary priority"
        )
    return priority, ""


def parse_priority(text: str) -> int:
    """``"50"`` as a SCHED_FIFO priority (its range is checked where it is applied)."""
    try:
        return int(text)
    except ValueError:
        raise RealtimeError(
            f"--rt-priority {text!r}: expected a SCHED_FIFO priority like 50, auto or off"
        ) from None


def parse_cpus(text: str) -> list[int]:
    """``"1"``, ``"0,2"`` or ``"2-3"`` as CPU numbers."""
    cpus: set[int] = set()
    usage = f"--cpus {text!r}: expected CPU numbers like 1, 0,2 or 2-3"
    for part in text.split(","):
        low, dash, high = part.strip().partition("-")
        if not low.isdigit() or (dash and not high.isdigit()):
            raise RealtimeError(usage)
        first, last = int(low), int(high) if dash else int(low)
        if last < first:
            raise RealtimeError(usage)
        cpus.update(range(first, last + 1))
    return sorted(cpus)


def make_realtime(cpus: Sequence[int] | None, priority: int | None) -> str:
    """Pin the calling thread to ``cpus`` and/or run it SCHED_FIFO at ``priority``;
    returns what it did, for the log. Raises :class:`RealtimeError` naming the value and
    the limit (a CPU this process may not use, a priority outside SCHED_FIFO's range, no
    permission)."""
    done = []
    if cpus:
        allowed = os.sched_getaffinity(0)
        missing = sorted(set(cpus) - allowed)
        if missing:
            raise RealtimeError(
                f"--cpus: CPU {', '.join(map(str, missing))} is not available to this process "
                f"(it may use {', '.join(map(str, sorted(allowed)))})"
            )
        os.sched_setaffinity(0, cpus)
        done.append(f"on CPU {','.join(map(str, cpus))}")
    if priority is not None:
        low = os.sched_get_priority_min(os.SCHED_FIFO)
        high = os.sched_get_priority_max(os.SCHED_FIFO)
        if not low <= priority <= high:
            raise RealtimeError(f"--rt-priority {priority}: SCHED_FIFO takes {low}..{high}")
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except PermissionError:
            raise RealtimeError(
                f"--rt-priority {priority}: not permitted (SCHED_FIFO needs CAP_SYS_NICE or an "
                "RLIMIT_RTPRIO of at least that: run as root, `setcap cap_sys_nice+ep` the "
                "interpreter, or set rtprio in /etc/security/limits.conf)"
            ) from None
        done.append(f"SCHED_FIFO {priority}")
    return ", ".join(done) or "default scheduling"


@contextlib.contextmanager
def realtime(cpus: Sequence[int] | None, priority: int | None) -> Iterator[str]:
    """:func:`make_realtime` for a block; the thread's CPUs and policy as before after it
    (a benchmark that starts the next emulator process from this thread)."""
    affinity, policy, param = (
        os.sched_getaffinity(0),
        os.sched_getscheduler(0),
        os.sched_getparam(0),
    )
    try:
        yield make_realtime(cpus, priority)
    finally:
        os.sched_setaffinity(0, affinity)
        os.sched_setscheduler(0, policy, param)


def check_realtime(cpus: Sequence[int] | None, priority: int | None) -> None:
    """Raise what :func:`make_realtime` would raise, trying it on a throwaway thread (so
    that a daemon refuses bad options before it opens anything, and changes nothing)."""
    errors: list[RealtimeError] = []

    def probe() -> None:
        try:
            make_realtime(cpus, priority)
        except RealtimeError as error:
            errors.append(error)

    thread = threading.Thread(target=probe, name="realtime probe")
    thread.start()
    thread.join()
    if errors:
        raise errors[0]


def make_ordinary() -> None:
    """Back to SCHED_OTHER if this process inherited a real-time policy (background work,
    e.g. the path-check worker, must never take the cycle's core from it)."""
    if os.sched_getscheduler(0) != os.SCHED_OTHER:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
