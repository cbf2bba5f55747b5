"""Scheduling of the cycle's thread: CPUs and SCHED_FIFO, on the calling thread only."""

from __future__ import annotations

import json
import os
import threading
from collections.abc import Callable
from typing import Any

import pytest
from typer.testing import CliRunner

from gateway.realtime import (
    DEFAULT_PRIORITY,
    RealtimeError,
    auto_cpus,
    auto_priority,
    check_realtime,
    make_ordinary,
    make_realtime,
    parse_cpus,
    realtime,
)
from tools.cli import app

pytestmark = pytest.mark.realtime  # on a real clock: run alone, not beside other workers


def on_thread(body: Callable[[], Any]) -> Any:
    """``body``'s result (or exception) on a fresh thread, so nothing here changes the test
    process's own scheduling."""
    out: list[Any] = []

    def run() -> None:
        try:
            out.append(body())
        except Exception as error:  # handed to the caller
            out.append(error)

    thread = threading.Thread(target=run)
    thread.start()
    thread.join()
    return out[0]


@pytest.mark.parametrize(
    ("text", "cpus"), [("1", [1]), ("0,2", [0, 2]), ("2-3", [2, 3]), (" 0 , 1-2", [0, 1, 2])]
)
def test_cpu_lists(text: str, cpus: list[int]) -> None:
    assert parse_cpus(text) == cpus


@pytest.mark.parametrize("text", ["", "x", "1-", "-1", "a,b", "3-2", "1,,2"])
def test_a_cpu_list_that_is_not_one_names_the_flag(text: str) -> None:
    with pytest.raises(RealtimeError, match=r"--cpus .*expected CPU numbers like 1, 0,2 or 2-3"):
        parse_cpus(text)


def test_pinning_applies_to_the_calling_thread_only() -> None:
    before = os.sched_getaffinity(0)
    cpu = min(before)

    def pin() -> tuple[str, set[int]]:
        return make_realtime([cpu], None), os.sched_getaffinity(0)

    said, pinned = on_thread(pin)
    assert said == f"on CPU {cpu}" and pinned == {cpu}
    assert os.sched_getaffinity(0) == before


def test_a_cpu_the_process_may_not_use_is_refused_with_the_ones_it_may() -> None:
    allowed = sorted(os.sched_getaffinity(0))
    missing = max(allowed) + 1
    error = on_thread(lambda: make_realtime([missing], None))
    assert isinstance(error, RealtimeError)
    assert str(error) == (
        f"--cpus: CPU {missing} is not available to this process "
        f"(it may use {', '.join(map(str, allowed))})"
    )


def test_a_priority_outside_sched_fifo_is_refused_with_its_range() -> None:
    high = os.sched_get_priority_max(os.SCHED_FIFO)
    with pytest.raises(
        RealtimeError, match=rf"--rt-priority {high + 1}: SCHED_FIFO takes 1\.\.{high}"
    ):
        check_realtime(None, high + 1)


def test_sched_fifo_on_a_thread_or_the_reason_it_is_not_permitted() -> None:
    """Root (or CAP_SYS_NICE) gets SCHED_FIFO; anyone else the reason and what to do."""

    def fifo() -> int:
        make_realtime(None, 10)
        policy = os.sched_getscheduler(0)
        make_ordinary()
        assert os.sched_getscheduler(0) == os.SCHED_OTHER
        return policy

    got = on_thread(fifo)
    if isinstance(got, RealtimeError):
        assert "not permitted (SCHED_FIFO needs CAP_SYS_NICE" in str(got)
    else:
        assert got == os.SCHED_FIFO
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


def test_the_block_form_restores_the_thread() -> None:
    before = os.sched_getaffinity(0)

    def block() -> tuple[set[int], set[int]]:
        with realtime([min(before)], None):
            inside = os.sched_getaffinity(0)
        return inside, os.sched_getaffinity(0)

    inside, after = on_thread(block)
    assert inside == {min(before)} and after == before


def test_the_daemon_refuses_bad_scheduling_before_it_opens_anything() -> None:
    runner = CliRunner()
    missing = max(os.sched_getaffinity(0)) + 1
    result = runner.invoke(app, ["run", "--cpus", str(missing), "--no-record"])
    assert result.exit_code == 1
    assert f"--cpus: CPU {missing} is not available" in result.stderr
    result = runner.invoke(app, ["run", "--cpus", "one", "--no-record"])
    assert result.exit_code == 2 and "--cpus 'one': expected CPU numbers" in result.stderr


def test_the_emulator_process_refuses_bad_scheduling_before_it_serves() -> None:
    result = CliRunner().invoke(
        app, ["sim", "--profile", "profiles/room-4x4x3.yaml", "--serve", "--rt-priority", "0"]
    )
    assert result.exit_code == 2 and "--rt-priority 0: SCHED_FIFO takes 1..99" in result.stderr


def test_auto_takes_the_last_cpu_of_several_and_fifo_when_permitted() -> None:
    allowed = sorted(os.sched_getaffinity(0))
    assert auto_cpus() == ([allowed[-1]] if len(allowed) >= 2 else None)
    priority, note = auto_priority([allowed[-1]])
    permitted = on_thread(lambda: make_realtime(None, DEFAULT_PRIORITY))
    if isinstance(permitted, RealtimeError):
        assert priority is None
        assert note.startswith(f"--rt-priority auto: SCHED_FIFO {DEFAULT_PRIORITY} not permitted")
        assert note.endswith("the cycle runs at ordinary priority")
    else:
        assert (priority, note) == (DEFAULT_PRIORITY, "")
    assert os.sched_getscheduler(0) == os.SCHED_OTHER  # the probe changed nothing here


def test_auto_priority_needs_a_core_of_its_own() -> None:
    """Unpinned, a SCHED_FIFO thread would starve whatever shares its core."""
    priority, note = auto_priority(None, 40, "the emulator")
    assert priority is None
    assert note == (
        "--rt-priority auto: the emulator is not pinned to a core of its own (--cpus); it runs "
        "at ordinary priority"
    )


def test_scheduling_words_and_bad_priorities_on_the_command_line() -> None:
    runner = CliRunner()
    result = runner.invoke(app, ["run", "--rt-priority", "fast", "--no-record"])
    assert result.exit_code == 2
    assert "--rt-priority 'fast': expected a SCHED_FIFO priority like 50, auto or off" in (
        result.stderr
    )
    result = runner.invoke(app, ["run", "--rt-priority", "120", "--no-record"])
    assert result.exit_code == 1 and "--rt-priority 120: SCHED_FIFO takes 1..99" in result.stderr


@pytest.mark.skipif(os.geteuid() != 0, reason="without root the test above takes this branch")
def test_auto_priority_falls_back_and_says_what_to_grant_when_not_permitted() -> None:
    """A forked child that gives up root (uid/gid nobody) is refused SCHED_FIFO: auto falls
    back to ordinary priority and says why, with the priority it asked for."""
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: never returns into pytest
        try:
            os.close(read)
            os.setgid(65534)
            os.setuid(65534)
            os.write(write, json.dumps(auto_priority([0])).encode())
        finally:
            os._exit(0)
    os.close(write)
    with os.fdopen(read) as pipe:
        said = pipe.read()
    os.waitpid(pid, 0)
    priority, note = json.loads(said)
    assert priority is None
    assert note.startswith(
        f"--rt-priority auto: SCHED_FIFO {DEFAULT_PRIORITY} not permitted (SCHED_FIFO needs "
        "CAP_SYS_NICE"
    )
    assert note.endswith("; the cycle runs at ordinary priority")
