"""`cdpr-gateway bench telemetry`: what telemetry and recording cost per tick, and what they
deliver.

* ``publish_us``: building, serialising and putting one tick's ``state`` (every tick) and
  ``cables`` (every tick here: the worst case) for an 8-cable record, on a zenoh session
  listening on loopback with a subscriber process attached — what the publisher task spends
  in the cycle's loop between ticks.
* ``record_enqueue_us``: the loop-side cost of recording one tick (the hand-over to the
  writer thread); ``record_thread_us``: the writer thread's time per tick (JSON + MCAP).
* ``delivered_per_s``: ``state`` messages a subscriber process receives per second when the
  publisher puts them flat out for ``seconds``.
* ``mcap_MB_per_min``: file growth for a 1 kHz run (state + cables every tick).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import zenoh

from gateway.recorder import Recorder
from gateway.records import TickRecord
from gateway.stats import summary_us
from gateway.telemetry import payloads
from gateway.telemetry.session import zenoh_config

_SUBSCRIBER = """
import json, sys, time, zenoh
from gateway.telemetry.session import zenoh_config
s = zenoh.open(zenoh_config([], [sys.argv[1]]))
count = 0
def on(sample):
    global count
    count += 1
sub = s.declare_subscriber("cdpr/bench/state", on)
print("ready", flush=True)
sys.stdin.readline()
time.sleep(0.5)
print(count, flush=True)
"""


def bench_record(k: int, n: int = 8, dof: int = 6) -> TickRecord:
    rng = np.random.default_rng(k)
    return TickRecord(
        k,
        k * 1e-3,
        "moving",
        rng.normal(size=dof),
        rng.normal(size=dof),
        rng.normal(size=dof),
        rng.normal(size=n),
        rng.uniform(30, 300, n),
        rng.uniform(30, 300, n),
        rng.normal(scale=1e-4, size=n),
        np.ones(n, bool),
        np.zeros(n, bool),
        0.5,
        4e-4,
        2e-5,
    )


def start_subscriber(script: str, endpoint: str) -> subprocess.Popen[str]:
    """``python -c script endpoint`` as a child process, once it has said ``ready`` (its
    subscription declared); it reads a line on stdin to stop and report."""
    child = subprocess.Popen(
        [sys.executable, "-c", script, endpoint],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert child.stdout is not None and child.stdin is not None
    if child.stdout.readline().strip() != "ready":
        child.kill()
        raise RuntimeError(f"the subscriber process on {endpoint} did not come up")
    return child


def bench_telemetry(port: int, ticks: int = 5000, seconds: float = 3.0) -> dict:
    endpoint = f"tcp/127.0.0.1:{port}"
    names = tuple(f"w{i + 1}" for i in range(8))
    records = [bench_record(k) for k in range(ticks)]
    session = zenoh.open(zenoh_config([endpoint], []))
    child = start_subscriber(_SUBSCRIBER, endpoint)
    try:
        assert child.stdout is not None and child.stdin is not None
        time.sleep(0.5)
        drop = zenoh.CongestionControl.DROP
        state = session.declare_publisher("cdpr/bench/state", congestion_control=drop)
        cables = session.declare_publisher("cdpr/bench/cables", congestion_control=drop)
        cost = np.empty(ticks)
        for k, r in enumerate(records):
            t0 = time.perf_counter()
            state.put(payloads.dumps(payloads.state("bench", r)))
            cables.put(payloads.dumps(payloads.cables("bench", names, r)))
            cost[k] = time.perf_counter() - t0
            time.sleep(0.0005)  # a tick's worth of gap, as between ticks of the cycle
        text = payloads.dumps(payloads.state("bench", records[0]))
        sent, end = 0, time.monotonic() + seconds
        # count only the flat-out window: the paced puts above are received too
        child.stdin.write("\n")
        child.stdin.flush()
        baseline = ticks
        while time.monotonic() < end:
            state.put(text)
            sent += 1
        received = int(child.stdout.readline()) - baseline
    finally:
        child.kill()
        session.close()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        recorder = Recorder(path, "bench")
        queue_put = np.empty(ticks)
        t_start = time.perf_counter()
        for k, r in enumerate(records):
            t0 = time.perf_counter()
            recorder.put(names, r)
            queue_put[k] = time.perf_counter() - t0
        recorder.close()
        thread_s = time.perf_counter() - t_start
        size = path.stat().st_size
    return {
        "publish_us": summary_us(cost),
        "record_enqueue_us": summary_us(queue_put),
        "record_thread_us": round(thread_s / ticks * 1e6, 1),
        "sent_flat_out": sent,
        "delivered_per_s": round(received / seconds),
        "delivered_fraction": round(received / max(sent, 1), 3),
        "mcap_MB_per_min": round(size / ticks * 1000 * 60 / 1e6, 1),
        "message_bytes": {
            "state": len(text),
            "cables": len(json.dumps(payloads.cables("bench", names, records[0]))),
        },
    }
