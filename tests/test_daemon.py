"""The daemon as its own process (`cdpr-gateway run`, embedded emulator, room-4x4x3 at
200 Hz, real time) watched and commanded by this process over zenoh on loopback (multicast
scouting off): state at the configured rate, a liveliness token, every bad command answered
with its reason while the tick counter keeps advancing, a move over zenoh, and a SIGTERM
that stops it cleanly."""

from __future__ import annotations

import io
import json
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest
import zenoh
from rich.console import Console

from gateway.realtime import auto_cpus, auto_priority
from gateway.telemetry.auth import create_key, load_key, sign
from gateway.telemetry.session import zenoh_config
from tests.conftest import PROFILES
from tests.test_sim_process import free_port
from tools.cmd_client import send_command
from tools.monitor import render, run_monitor
from tools.spawn import spawn_cli

pytestmark = pytest.mark.realtime  # on a real clock: run alone, not beside other workers

ROBOT = "room-4x4x3"


class Watcher:
    """A plain zenoh subscriber on cdpr/ROBOT/state and /events."""

    def __init__(self, session: zenoh.Session) -> None:
        self.states: list[dict] = []
        self.events: list[dict] = []
        self._lock = threading.Lock()
        self._subs = [
            session.declare_subscriber(f"cdpr/{ROBOT}/state", self._on(self.states)),
            session.declare_subscriber(f"cdpr/{ROBOT}/events", self._on(self.events)),
        ]

    def _on(self, into: list[dict]):
        def handle(sample: zenoh.Sample) -> None:
            with self._lock:
                into.append(json.loads(sample.payload.to_string()))

        return handle

    def last(self) -> dict:
        with self._lock:
            return self.states[-1]

    def wait_mode(self, mode: str, timeout_s: float) -> dict:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.states and self.last()["mode"] == mode:
                return self.last()
            time.sleep(0.05)
        with self._lock:
            said = [
                e["message"]
                for e in self.events
                if e["kind"] != "command" and not e["message"].startswith("overrun")
            ][-12:]
        raise AssertionError(f"not {mode} within {timeout_s} s: {self.last()['mode']}; {said}")


def start_daemon(args: list[str]) -> tuple[subprocess.Popen, list[str]]:
    """``cdpr-gateway run ARGS`` as a child process, once it says how to watch it; with
    the lines it printed until then."""
    return spawn_cli(["run", *args], lambda line: line.startswith("watch:"))


@pytest.fixture
def daemon(tmp_path: Path, request: pytest.FixtureRequest):
    rate = getattr(request, "param", 200)
    port = free_port()
    key = tmp_path / "command.key"
    create_key(key)
    child, said = start_daemon(
        [
            "--profile",
            str(PROFILES / f"{ROBOT}.yaml"),
            "--no-rate-check",
            "--rate",
            str(rate),
            "--zenoh-listen",
            f"tcp/127.0.0.1:{port}",
            "--key-file",
            str(key),
            "--seed",
            "3",
            "--state-every",
            "4",
        ]
    )
    try:
        # by default the cycle takes its own core (of two or more), SCHED_FIFO where that
        # is permitted (else ordinary priority)
        (start,) = [s for s in said if s.startswith(f"cdpr-gateway {ROBOT}: {rate} Hz")]
        cpus = auto_cpus()
        assert (f"on CPU {cpus[0]}" in start) == (cpus is not None), start
        priority, _ = auto_priority(cpus)
        assert ("SCHED_FIFO" in start) == (priority is not None), start
        yield child, f"tcp/127.0.0.1:{port}", key
    finally:
        if child.poll() is None:  # a stop as an operator's (a SIGKILL leaks its worker's)
            child.send_signal(signal.SIGTERM)
            try:
                child.wait(15)
            except subprocess.TimeoutExpired:
                child.kill()
                child.wait(10)


def test_daemon_over_zenoh(daemon) -> None:
    child, endpoint, key = daemon
    session = zenoh.open(zenoh_config([], [endpoint]))
    try:
        watch = Watcher(session)
        time.sleep(1.5)
        first, count = watch.last(), len(watch.states)
        assert first["version"] == 1 and first["mode"] == "configured"
        # every 4th tick is published: the rate a loaded 2-core machine keeps varies (CI's
        # kept 60 of 200 Hz while the path worker started), so count 200 ticks, not a second
        deadline = time.monotonic() + 20.0
        while watch.last()["tick"] - first["tick"] < 200 and time.monotonic() < deadline:
            time.sleep(0.05)
        ticks = watch.last()["tick"] - first["tick"]
        messages = len(watch.states) - count
        assert abs(messages - ticks / 4) <= 2 and ticks >= 200, (ticks, messages)
        alive = list(session.liveliness().get(f"cdpr/{ROBOT}/alive", timeout=5.0))
        assert [str(r.ok.key_expr) for r in alive if r.ok is not None] == [f"cdpr/{ROBOT}/alive"]

        def raw(name: str, text: str) -> dict:
            replies = list(session.get(f"cdpr/{ROBOT}/cmd/{name}", payload=text, timeout=10.0))
            return json.loads(replies[0].ok.payload.to_string())

        def signed(name: str, args: dict) -> dict:
            return raw(name, json.dumps({**args, "auth": sign(load_key(key), name, args)}))

        before = watch.last()["tick"]
        bad = {
            "payload is not JSON": raw("enable", "{not json"),
            "must be a JSON object": raw("enable", "[1, 2]"),
            "unauthorized: the payload has no 'auth'": raw("enable", "{}"),
            "does not match this command": raw(
                "enable", json.dumps({"auth": sign(b"not the key", "enable", {})})
            ),
            "pose.0: Input should be a valid number": signed(
                "move_to", {"pose": ["x", 0, 1.5, 0, 0, 0]}
            ),
            "pose.0: Input should be a finite number": signed(
                "move_to", {"pose": [float("nan"), 0, 1.5, 0, 0, 0]}
            ),
            "unknown command 'fly'": signed("fly", {}),
            "move_to refused in state configured": signed(
                "move_to", {"pose": [0, 0, 1.5, 0, 0, 0]}
            ),
        }
        for expected, reply in bad.items():
            assert reply["ok"] is False and expected in reply["error"], (expected, reply)
        args = {}
        once = json.dumps({"auth": sign(load_key(key), "enable", args)})
        assert raw("enable", once)["ok"] is True
        assert "replay" in raw("enable", once)["error"]
        time.sleep(0.3)
        assert watch.last()["tick"] > before + 10  # the cycle kept ticking through all that

        assert send_command(ROBOT, "pretension", {}, [endpoint], key)["ok"] is True
        ready = watch.wait_mode("ready", 20.0)
        target = list(ready["pose_estimate"])
        target[0] += 0.02  # slowly: the real-time emulator's 2 ms physics steps jitter the
        # servo targets, and on these MN/m-class cables 0.1 mm is 10 N
        move = {"pose": target, "max_velocity": 0.02}
        reply = send_command(ROBOT, "move_to", move, [endpoint], key)
        assert reply["ok"] is True, reply
        watch.wait_mode("moving", 2.0)
        held = watch.wait_mode("holding", 10.0)
        assert abs(held["pose_estimate"][0] - target[0]) < 0.003, held["pose_estimate"]
        kinds = {e["kind"] for e in watch.events}
        assert {"state", "command"} <= kinds
        assert not [e for e in watch.events if e["verdict"] and e["verdict"]["severity"] == "fault"]
    finally:
        session.close()
    child.send_signal(signal.SIGTERM)
    out, _ = child.communicate(timeout=20)
    assert child.returncode == 0
    assert "stopping from state holding" in out and "stopped after" in out


def test_monitor_draws_a_live_daemon_headless(daemon) -> None:
    """The monitor against the running daemon, drawn into a string console: the mode, a
    tension bar per cable (boxes from the info queryable) and the cycle's timing."""
    _, endpoint, _ = daemon
    out = io.StringIO()
    view = run_monitor(ROBOT, [endpoint], 1.5, console=Console(file=out, width=120))
    assert view.received > 20 and view.info["robot"] == ROBOT
    assert [c["name"] for c in view.info["cables"]] == [f"c{k}" for k in range(1, 9)]
    screen = Console(file=io.StringIO(), width=120, record=True)
    screen.print(render(view))
    text = screen.export_text()
    assert "configured" in text and "ticks" in text and "compute p50" in text
    for k in range(1, 9):
        assert f"c{k} " in text
    assert text.count("[") >= 8  # the tension bars


@pytest.mark.parametrize("daemon", [100], indirect=True)
def test_commission_home_on_the_running_daemon(daemon) -> None:
    """`commission home --connect`: the procedure on the daemon over zenoh, its progress and
    its report on cdpr/<robot>/events, the daemon ready at the pose it found. At 100 Hz:
    at 200 Hz on this 2-core machine, where the embedded emulator shares the daemon's loop,
    its real-time stalls (2 deadlines at a time) fault about half the homings — the open
    real-time defect of the zero-false-faults issue, not this path."""
    from gateway.profile.loader import load_profile
    from tools.commission_remote import commission_remote

    _child, endpoint, key = daemon
    robot = load_profile(PROFILES / f"{ROBOT}.yaml")
    reply = send_command(ROBOT, "enable", {}, [endpoint], key, 20.0)
    assert reply["ok"], reply
    time.sleep(0.5)  # the drives switch on within a few ticks
    said: list[str] = []
    session = commission_remote(robot, "home", [endpoint], None, said.append, key, 120.0)
    (report,) = session.reports
    assert report["procedure"] == "home" and report["rest_poses"] == 14
    assert report["residual_rms_m"] < 1e-4
    assert any(m.startswith("home: step 14 of 14") for m in said), said[-3:]
    refused = send_command(ROBOT, "retension", {}, [endpoint], None, 20.0)
    assert not refused["ok"] and "unauthorized" in refused["error"]


def test_a_held_jog_key_over_zenoh_jogs_for_as_long_as_it_is_held(daemon) -> None:
    """`cmd jog --hold S` as an operator holds a key: the jog is renewed within the
    profile's 0.5 s dead-man time for 1.5 s from one zenoh session, so the platform travels
    about v·1.5 s (one jog command alone stops after 0.5 s), then holds; no verdict."""
    from tools.cmd_client import CommandClient

    _child, endpoint, key = daemon
    session = zenoh.open(zenoh_config([], [endpoint]))
    try:
        watch = Watcher(session)
        with CommandClient(ROBOT, [endpoint], key, 20.0) as client:
            assert client.send("enable", {}, 20.0)["ok"]
            watch.wait_mode("enabled", 10.0)
            assert client.send("pretension", {}, 20.0)["ok"]
            start = watch.wait_mode("ready", 20.0)["pose_estimate"][0]
            reply = client.hold_jog({"axis": "x", "velocity": 0.05}, 1.5, 20.0)
        assert reply["ok"] and reply["stop"]["ok"], reply
        assert reply["renewals"] >= 8 and 1.5 <= reply["held_s"] < 1.8, reply
        held = watch.wait_mode("holding", 10.0)["pose_estimate"][0]
        assert 0.06 < held - start < 0.085, (start, held)
        assert not [e for e in watch.events if e["verdict"]], watch.events[-5:]
    finally:
        session.close()
