"""`cdpr-gateway sim`: the emulator as its own process, in real time.

It opens the profile's buses (or the ``--can`` URLs), optionally serves each virtual bus to
other processes on this machine (``unix:`` seqpacket sockets in SocketCAN's frame layout, read
in the emulator's loop; or python-can-remote on 127.0.0.1: :mod:`drivers.seqpacket` says
why the first is the default), and answers fault injections on the
zenoh queryable ``cdpr/<robot>/sim/fault`` (JSON fault, reply ``{"ok": ...}``) and
tells its hidden truth on ``cdpr/<robot>/sim/truth`` (true pose and tensions, for tests). zenoh runs
with multicast scouting disabled, on the explicit endpoints given.
"""

from __future__ import annotations

import asyncio
import gc
import json
import os
import signal
import subprocess
import sys
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any

from drivers.seqpacket import SeqpacketServer, socket_dir
from drivers.serve import ServedBus
from gateway.profile.canplan import with_urls
from gateway.profile.schema import Robot
from gateway.realtime import make_realtime
from gateway.telemetry.session import open_session
from simhw.emulator import Emulator
from simhw.faults import ScenarioError, parse_fault
from tools.spawn import spawn_cli


def spawn_sim(args: list[str], timeout_s: float = 60.0) -> tuple[subprocess.Popen[str], list[str]]:
    """Start ``cdpr-gateway sim ARGS`` as a child process; return it once it says it is
    ready, with the served bus URLs in profile order (RuntimeError if it never does)."""
    child, lines = spawn_cli(
        ["sim", *args], lambda line: line.rstrip().endswith("ready"), timeout_s
    )
    urls = [line.strip().split(" served at ")[1] for line in lines if " served at " in line]
    return child, urls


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


def truth_handler(emulator: Emulator, loop: asyncio.AbstractEventLoop) -> Callable[[Any], None]:
    """zenoh query callback: the emulator's hidden truth now (true pose, cable tensions),
    read in the loop, for tests and commissioning checks; the gateway never asks for it."""

    def read() -> str:
        plant = emulator.plant
        return json.dumps(
            {
                "time_s": plant.state.time_s,
                "pose": plant.pose.tolist(),
                "tension_N": plant.tension_N.tolist(),
            }
        )

    def handle(query: Any) -> None:
        answer: Future[str] = Future()
        loop.call_soon_threadsafe(lambda: answer.set_result(read()))
        try:
            text = answer.result(timeout=2.0)
        except TimeoutError:
            text = json.dumps({"ok": False, "error": "the emulator loop did not answer in 2 s"})
        query.reply(query.key_expr, text)

    return handle


SERVE_TRANSPORTS = ("unix", "remote")
"""How ``--serve`` offers the buses: AF_UNIX seqpacket (default) or python-can-remote."""


async def run_sim(
    robot: Robot,
    seed: int,
    serve: str | None,
    listen: list[str],
    connect: list[str],
    duration_s: float | None,
    echo: Callable[[str], None],
    cpus: list[int] | None = None,
    rt_priority: int | None = None,
) -> None:
    loop = asyncio.get_running_loop()
    if cpus or rt_priority is not None:  # first: every thread (the served buses') inherits it
        echo(f"emulator {make_realtime(cpus, rt_priority)}")
    served: list[SeqpacketServer | ServedBus] = []
    if serve is not None:
        if serve not in SERVE_TRANSPORTS:
            raise ValueError(
                f"--serve-over {serve!r}: expected one of {', '.join(SERVE_TRANSPORTS)}"
            )
        for bus in robot.can.buses:
            if not bus.url.startswith("virtual:"):
                raise ValueError(
                    f"--serve: bus {bus.name} is {bus.url}, only virtual: buses can be served"
                )
        # the emulator's own endpoints take the served frames in its loop, no reader thread
        robot = with_urls(
            robot, [f"inproc:sim-{b.url.removeprefix('virtual:')}" for b in robot.can.buses]
        )
        if serve == "unix":
            where = socket_dir()
            served = [
                SeqpacketServer(bus.url, str(where / f"{bus.name}-{os.getpid()}.sock"), loop)
                for bus in robot.can.buses
            ]
        else:
            served = [ServedBus(bus.url) for bus in robot.can.buses]
            # the websocket server's threads need the GIL for every frame: switch more
            # often than the 5 ms default (the SYNC reached the drives 0.93 → 0.75 ms after
            # it was sent, room at 200 Hz)
            sys.setswitchinterval(2e-4)
    emulator = Emulator(robot, seed)
    emulator.start(loop)
    # no full collection (~20 ms) while the gateway waits for the TPDOs
    gc.collect()
    gc.freeze()
    session = None
    if listen or connect:
        session = open_session(listen, connect)
        key = f"cdpr/{robot.name}/sim/fault"
        session.declare_queryable(key, fault_handler(emulator, loop))
        session.declare_queryable(f"cdpr/{robot.name}/sim/truth", truth_handler(emulator, loop))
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
