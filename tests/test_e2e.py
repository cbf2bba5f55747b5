"""End to end across processes, all on loopback (zenoh multicast scouting off): the emulator
process serves its buses over AF_UNIX seqpacket sockets, the daemon drives them from its own
process, a plain zenoh subscriber process counts the state messages, and a move command
over zenoh moves the emulated platform — its true pose, read from the emulator — to the
target."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from gateway.telemetry.auth import create_key
from gateway.telemetry.session import zenoh_config
from tests.conftest import PROFILES
from tests.test_daemon import ROBOT, Watcher, start_daemon
from tests.test_sim_process import free_port
from tools.cmd_client import send_command
from tools.sim_cmd import spawn_sim

pytestmark = pytest.mark.realtime  # on a real clock: run alone, not beside other workers

#: The cycle rate across processes: four processes (emulator, daemon, subscriber, test)
#: share two cores, and the daemon's tick p99 there is ~3 ms on a slow machine; 100 Hz
#: leaves it the 40 % of the period the rate fit asks for (`tools/rate_fit.py`).
RATE_HZ = 100

#: Counts cdpr/ROBOT/state for argv[2] seconds and prints what it saw as one JSON line.
SUBSCRIBER = """
import json, sys, time, zenoh

conf = zenoh.Config()
conf.insert_json5("mode", '"client"')
conf.insert_json5("connect/endpoints", json.dumps([sys.argv[1]]))
conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("scouting/gossip/enabled", "false")
ticks = []
with zenoh.open(conf) as session:
    sub = session.declare_subscriber(
        "cdpr/room-4x4x3/state",
        lambda s: ticks.append(json.loads(s.payload.to_string())["tick"]),
    )
    time.sleep(float(sys.argv[2]))
print(json.dumps({"messages": len(ticks), "ticks": ticks[-1] - ticks[0] if ticks else 0}))
"""


def run_daemon(profile: Path, urls: list[str], endpoint: str, key: Path) -> subprocess.Popen:
    can = [arg for url in urls for arg in ("--can", url)]
    child, _ = start_daemon(
        [
            "--profile",
            str(profile),
            "--no-rate-check",
            "--rate",
            str(RATE_HZ),
            *can,
            "--zenoh-listen",
            endpoint,
            "--key-file",
            str(key),
            "--no-record",
            "--state-every",
            "4",
        ]
    )
    return child


def test_emulator_daemon_and_subscriber_processes(tmp_path: Path) -> None:
    profile = PROFILES / f"{ROBOT}.yaml"
    sim_endpoint = f"tcp/127.0.0.1:{free_port()}"
    sim, urls = spawn_sim(
        [
            "--profile",
            str(profile),
            "--serve",
            "--rate",
            str(RATE_HZ),
            "--seed",
            "3",
            "--zenoh-listen",
            sim_endpoint,
            "--duration",
            "180",
        ]
    )
    key = tmp_path / "command.key"
    create_key(key)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    daemon = None
    try:
        assert len(urls) == 2 and all(u.startswith("unix:/") for u in urls)
        daemon = run_daemon(profile, urls, endpoint, key)
        session = zenoh.open(zenoh_config([], [endpoint, sim_endpoint]))
        try:
            watch = Watcher(session)

            def truth() -> dict:
                replies = list(session.get(f"cdpr/{ROBOT}/sim/truth", timeout=5.0))
                return json.loads(replies[0].ok.payload.to_string())

            # the subscriber process: state every 4th tick
            counted = subprocess.run(
                [sys.executable, "-c", SUBSCRIBER, endpoint, "2.0"],
                capture_output=True,
                text=True,
                timeout=60,
            )
            seen = json.loads(counted.stdout.strip().splitlines()[-1])
            per_2s = 2.0 * RATE_HZ  # ticks in the subscriber's 2 s, every 4th one sent
            assert 0.8 * per_2s / 4 <= seen["messages"] <= 1.1 * per_2s / 4, seen
            assert 0.8 * per_2s <= seen["ticks"] <= 1.1 * per_2s, seen

            for name in ("enable", "pretension"):
                assert send_command(ROBOT, name, {}, [endpoint], key)["ok"] is True
                time.sleep(0.3)
            ready = watch.wait_mode("ready", 20.0)
            before = np.array(truth()["pose"])
            target = np.array(ready["pose_estimate"])
            target[0] += 0.05
            reply = send_command(
                ROBOT, "move_to", {"pose": target.tolist(), "max_velocity": 0.05}, [endpoint], key
            )
            assert reply["ok"] is True, reply
            held = watch.wait_mode("holding", 20.0)
            after = np.array(truth()["pose"])
            # the true platform went 50 mm along x and stayed on its other axes; it ends
            # where the gateway believes within the calibration error of the seeded
            # geometry (anchors ±3 mm)
            assert abs((after[0] - before[0]) - 0.05) < 0.002, (before, after)
            assert np.max(np.abs(after[1:3] - before[1:3])) < 0.002
            assert np.max(np.abs(after[:3] - np.array(held["pose_estimate"][:3]))) < 0.005
            assert min(truth()["tension_N"]) > 5.0
            faults = [
                e for e in watch.events if e["verdict"] and e["verdict"]["severity"] == "fault"
            ]
            assert not faults, faults
        finally:
            session.close()
        daemon.send_signal(signal.SIGTERM)
        out, _ = daemon.communicate(timeout=30)
        assert daemon.returncode == 0, out
        assert "stopping from state holding" in out
    finally:
        for child in (daemon, sim):
            if child is not None and child.poll() is None:
                child.terminate()
                child.wait(10)
