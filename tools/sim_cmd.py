"""`cdpr-gateway sim`: the emulator as its own process, in real time.

It opens the profile's buses (or the ``--can`` URLs), optionally serves each virtual bus to
other processes over python-can-remote on 127.0.0.1, and answers fault injections on the
zenoh queryable ``cdpr/<robot>/sim/fault`` (JSON fault, reply ``{"ok": ...}``). zenoh runs
with multicast scouting disabled, on the explicit endpoints given.
"""

from __future__ import annotations

import asyncio
import json
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from typing import Any

from drivers.serve import ServedBus
from gateway.profile.schema import Robot
from gateway.telemetry.session import zenoh_config
from simhw.emulator import Emulator
from simhw.faults import ScenarioError, parse_fault


def spawn_sim(args: list[str], timeout_s: float = 60.0) -> tuple[subprocess.Popen[str], list[str]]:
    """Start ``cdpr-gateway sim ARGS`` as a child process; return it once it says it is
    ready, with the served bus URLs in profile order (RuntimeError if it never does)."""
    child = subprocess.Popen(
        [sys.executable, "-m", "tools.cli", "sim", *args], stdout=subprocess.PIPE, text=True
    )
    assert child.stdout is not None
    urls: list[str] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = child.stdout.readline()
        if not line:
            break
        if " served at " in line:
            urls.append(line.strip().split(" served at ")[1])
        if line.rstrip().endswith("ready"):
            return child, urls
    child.kill()
    raise RuntimeError(f"the emulator process did not come up (exit {child.poll()})")


def fault_handler(emulator: Emulator, loop: asyncio.AbstractEventLoop) -> Callable[[Any], None]:
    """zenoh query callback (a zenoh thread): validate, schedule in the loop, reply."""

    def handle(query: Any) -> None:
        try:
            text = query.payload.to_string() if query.payload is not None else ""
            fault = parse_fault(json.loads(text))
            emulator.check_fault(fault)
        except (ValueError, ScenarioError) as error:
            query.reply(query.key_expr, json.dumps({"ok": False, "error": str(error)}))
            return
        loop.call_soon_threadsafe(emulator.inject, fault)
        query.reply(query.key_expr, json.dumps({"ok": True, "fault": fault.model_dump()}))

    return handle


async def run_sim(
    robot: Robot,
    seed: int,
    serve: bool,
    listen: list[str],
    connect: list[str],
    duration_s: float | None,
    echo: Callable[[str], None],
) -> None:
    loop = asyncio.get_running_loop()
    served = []
    if serve:
        for bus in robot.can.buses:
            if not bus.url.startswith("virtual:"):
                raise ValueError(
                    f"--serve: bus {bus.name} is {bus.url}, only virtual: buses can be served"
                )
            served.append(ServedBus(bus.url.removeprefix("virtual:")))
    emulator = Emulator(robot, seed)
    emulator.start(loop)
    session = None
    if listen or connect:
        import zenoh

        session = zenoh.open(zenoh_config(listen, connect))
        key = f"cdpr/{robot.name}/sim/fault"
        session.declare_queryable(key, fault_handler(emulator, loop))
        echo(f"faults: zenoh queryable {key} on {', '.join(listen + connect)}")
    for bus, server in zip(robot.can.buses, served, strict=False):
        echo(f"bus {bus.name}: {bus.url} served at {server.url}")
    if not served:
        for bus in robot.can.buses:
            echo(f"bus {bus.name}: {bus.url}")
    echo(
        f"emulating {robot.name}: {len(emulator.nodes)} drive nodes, physics at "
        f"{1 / emulator.dt:g} Hz, seed {seed}; ready"
    )
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    try:
        if duration_s is None:
            await stop.wait()
        else:
            await asyncio.wait_for(stop.wait(), duration_s)
    except TimeoutError:
        pass
    finally:
        emulator.stop()
        if session is not None:
            session.close()
        for server in served:
            server.close()
