"""MCAP recording: every tick and event, JSON-schema channels, a finished file readable by
mcap's own indexed reader; a SIGKILLed daemon's file read back sequentially, losing less
than a second."""

from __future__ import annotations

import asyncio
import json
import signal
import time
from pathlib import Path

import pytest
import zenoh
from mcap.reader import make_reader

from gateway.cycle import Cycle
from gateway.recorder import SCHEMAS, Recorder, read_messages
from gateway.state import Mode
from gateway.telemetry.auth import create_key
from gateway.telemetry.session import zenoh_config
from simhw.lockstep import Rig
from tests.conftest import PROFILES
from tests.cycle_rig import run_ready
from tests.test_daemon import start_daemon
from tests.test_sim_process import free_port
from tools.replay import summarize

pytestmark = pytest.mark.realtime  # on a real clock: run alone, not beside other workers


def test_a_recorded_move_has_every_tick_and_event(tmp_path: Path) -> None:
    path = tmp_path / "move.mcap"
    seen: dict[str, int] = {}

    async def body(rig: Rig, cycle: Cycle) -> None:
        recorder = Recorder(path, "room-4x4x3")
        recorder.start(cycle)
        first = cycle.ticks
        target = cycle.pose_cmd.position.copy()
        target[0] += 0.05
        reply = await cycle.command("move_to", {"pose": target.tolist(), "max_velocity": 0.1})
        assert reply.ok, reply.error
        while cycle.mode is not Mode.HOLDING:
            await asyncio.sleep(cycle.period_s)
        await asyncio.sleep(0.2)
        seen["ticks"] = cycle.ticks - first
        recorder.close()
        seen["messages"] = recorder.messages

    run_ready(body)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics.message_count == seen["messages"]
    assert {c.topic for c in summary.channels.values()} == set(SCHEMAS)
    assert {s.encoding for s in summary.schemas.values()} == {"jsonschema"}
    topics = [topic for topic, _ in read_messages(path)]
    # the tick after the last one counted may already be in the queue: one tick of slack
    assert seen["ticks"] <= topics.count("/state") <= seen["ticks"] + 1
    assert topics.count("/cables") == topics.count("/state")
    events = [b for t, b in read_messages(path) if t == "/events"]
    assert any("planning → moving" in e["message"] for e in events)
    assert any(e["kind"] == "command" and e["message"] == "move_to: ok" for e in events)
    replay = summarize(path)
    assert "moving" in replay["modes"] and replay["faults"] == []
    assert 0 < replay["max_command_estimate_gap_m"] < 0.01


def test_a_killed_daemon_loses_under_a_second(tmp_path: Path) -> None:
    port = free_port()
    key = tmp_path / "command.key"
    create_key(key)
    runs = tmp_path / "runs"
    child, lines = start_daemon(
        [
            "--profile",
            str(PROFILES / "room-4x4x3.yaml"),
            "--no-rate-check",
            "--rate",
            "200",
            "--zenoh-listen",
            f"tcp/127.0.0.1:{port}",
            "--key-file",
            str(key),
            "--record",
            str(runs),
        ]
    )
    try:
        said = [line.strip() for line in lines if line.startswith("recording to ")]
        assert said, lines
        recording = Path(said[0].removeprefix("recording to "))
        session = zenoh.open(zenoh_config([], [f"tcp/127.0.0.1:{port}"]))
        last: list[int] = []
        sub = session.declare_subscriber(
            "cdpr/room-4x4x3/state",
            lambda s: last.append(json.loads(s.payload.to_string())["tick"]),
        )
        time.sleep(3.0)
        tick_at_kill = last[-1]
        child.send_signal(signal.SIGKILL)
        child.wait(10)
        sub.undeclare()
        session.close()
    finally:
        if child.poll() is None:
            child.kill()
    ticks = [b["tick"] for t, b in read_messages(recording) if t == "/state"]
    assert ticks == list(range(ticks[0], ticks[0] + len(ticks)))  # nothing torn inside
    assert tick_at_kill - ticks[-1] < 200, (tick_at_kill, ticks[-1])  # < 1 s at 200 Hz


def test_a_record_it_cannot_encode_is_skipped_and_the_file_goes_on(tmp_path: Path) -> None:
    """A verdict whose values hold a list (not a number) once killed the writer thread and
    left the file without its end: now it is skipped (counted) and the rest is written."""
    from gateway.records import Event
    from gateway.safety.verdict import Severity, Verdict

    path = tmp_path / "r.mcap"
    recorder = Recorder(path, "room-4x4x3")
    recorder.align(0.0)
    bad = Verdict("snag", Severity.FAULT, "c2", "pull", 1.0, {"slackened": ["c5", "c6"]})
    good = Verdict("snag", Severity.FAULT, "c2", "pull", 1.1, {"excess_N": 60.0})
    recorder.put(("c1",), Event(1.0, "verdict", "snag c2", bad))
    recorder.put(("c1",), Event(1.1, "verdict", "snag c2", good))
    recorder.close()
    assert recorder.skipped == 1 and recorder.messages == 1
    with open(path, "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count == 1
