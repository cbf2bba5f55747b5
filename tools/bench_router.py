"""`cdpr-gateway bench router`: telemetry through a zenoh router against the direct link,
on loopback, both timed in the same run.

A publisher in this process puts ``state`` payloads (the daemon's own, ~0.4 kB) at the
cycle's rate, each stamped with CLOCK_MONOTONIC (shared by every process on the machine)
in its attachment; a subscriber process takes the latency of each. Then it puts flat out
for the throughput. Direct: the publisher listens (a peer) and the subscriber connects to
it; routed: both are clients of a router process (``cdpr-gateway router``).
"""

from __future__ import annotations

import json
import time

import numpy as np
import zenoh

from gateway.telemetry import payloads
from gateway.telemetry.session import open_session
from tools.bench_telemetry import bench_record, start_subscriber
from tools.spawn import spawn_cli

_SUBSCRIBER = """
import json, sys, time, zenoh
import numpy as np
from gateway.telemetry.session import open_session
s = open_session([], [sys.argv[1]])
latencies, flat = [], [0]
def on(sample):
    if sample.attachment is None:
        flat[0] += 1
    else:
        latencies.append(time.monotonic_ns() - int(sample.attachment.to_string()))
sub = s.declare_subscriber("cdpr/bench/state", on)
print("ready", flush=True)
sys.stdin.readline()
time.sleep(0.5)
print(json.dumps({"latencies_ns": latencies, "flat": flat[0]}), flush=True)
"""


def _path(publisher: zenoh.Session, endpoint: str, rate_hz: float, seconds: float) -> dict:
    """One path's figures: paced delivery and latency, then flat-out messages/s."""
    child = start_subscriber(_SUBSCRIBER, endpoint)
    try:
        assert child.stdout is not None and child.stdin is not None
        drop = zenoh.CongestionControl.DROP
        state = publisher.declare_publisher("cdpr/bench/state", congestion_control=drop)
        time.sleep(1.0)  # the subscription is routed
        body = payloads.dumps(payloads.state("bench", bench_record(1)))
        ticks = round(rate_hz * seconds)
        start = time.monotonic()
        for k in range(ticks):
            pause = start + k / rate_hz - time.monotonic()
            if pause > 0:
                time.sleep(pause)
            state.put(body, attachment=str(time.monotonic_ns()))
        time.sleep(0.2)
        sent, end = 0, time.monotonic() + seconds
        while time.monotonic() < end:
            state.put(body)
            sent += 1
        child.stdin.write("\n")
        child.stdin.flush()
        got = json.loads(child.stdout.readline())
        state.undeclare()
    finally:
        child.kill()
        child.wait(10)
    latency = np.array(got["latencies_ns"], dtype=float) * 1e-3
    return {
        "paced_sent": ticks,
        "paced_delivered": int(latency.size),
        "latency_p50_us": round(float(np.percentile(latency, 50)), 1) if latency.size else None,
        "latency_p99_us": round(float(np.percentile(latency, 99)), 1) if latency.size else None,
        "latency_max_us": round(float(latency.max()), 1) if latency.size else None,
        "flat_out_per_s": round(got["flat"] / seconds),
        "flat_out_sent_per_s": round(sent / seconds),
    }


def bench_router(ports: tuple[int, int], rate_hz: float = 500.0, seconds: float = 3.0) -> dict:
    """Direct and routed figures, and routed / direct ratios."""
    direct_ep, router_ep = (f"tcp/127.0.0.1:{p}" for p in ports)
    publisher = open_session([direct_ep], [])
    try:
        direct = _path(publisher, direct_ep, rate_hz, seconds)
    finally:
        publisher.close()
    router, _ = spawn_cli(["router", "--listen", router_ep], lambda line: "listening" in line)
    try:
        publisher = open_session([], [router_ep])
        try:
            routed = _path(publisher, router_ep, rate_hz, seconds)
        finally:
            publisher.close()
    finally:
        router.terminate()
        router.wait(10)
    ratios = {
        key: round(routed[key] / direct[key], 2)
        for key in ("latency_p50_us", "latency_p99_us", "flat_out_per_s")
        if routed[key] and direct[key]
    }
    return {"rate_hz": rate_hz, "direct": direct, "routed": routed, "routed_over_direct": ratios}
