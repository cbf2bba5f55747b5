"""`cdpr-gateway bench realtime`: the cycle in real time against the emulator process.

The emulator runs as its own process (`cdpr-gateway sim --serve`, over AF_UNIX seqpacket
sockets or, ``transport="remote"``, python-can-remote on 127.0.0.1), or with ``--embedded``
in this process's loop on in-process buses (as `make run` has it: no transport, but the
emulator's work shares the loop), the cycle in this one on the absolute-deadline ticker, as
the daemon runs it.
From the first tick on (start-up, enable, pretension, then the platform shuttling along x,
0.1 m at 0.1 m/s, for ``seconds``) every tick is measured; a fault ends the run early and is
reported with the figures up to it.
Reported per rate: tick lateness (start after the deadline) p50/p99/max, overruns (ticks
that found a whole period lost) per minute and in %, and the per-stage compute, where
``exchange`` is mostly waiting for the drives' answers (until 0.9 of the period) and
``gateway_us`` the tick's own work.
"""

from __future__ import annotations

import asyncio

from drivers.bus import open_ports
from gateway.cycle import Cycle
from gateway.profile.canplan import bus_list, make_driver, with_rate, with_urls
from gateway.profile.schema import Robot
from gateway.realtime import Scheduling, realtime
from gateway.robot import RobotModel
from simhw.emulator import Emulator
from simhw.lockstep import bring_to_ready, on_inproc_buses
from tools.bench_cycle import shuttle, stage_stats
from tools.sim_cmd import spawn_sim


async def _measure(
    robot: Robot, rate_hz: float, seconds: float, scheduling: Scheduling = (None, None)
) -> dict:
    loop = asyncio.get_running_loop()
    ports = open_ports(bus_list(robot))
    for port in ports.values():
        port.start(loop)
    cycle = Cycle(RobotModel.from_profile(robot), make_driver(robot, ports), ports, rate_hz)
    out: dict = {}
    task: asyncio.Task[None] | None = None
    try:
        await cycle.configure(timeout_s=10.0)
        with realtime(*scheduling) as out["scheduling"]:
            task = asyncio.create_task(cycle.run())
            out |= await _window(cycle, task, seconds)
        return out
    finally:
        if task is not None and not task.done():
            cycle.request_stop()
            await task
        await cycle.shutdown()
        for port in ports.values():
            port.close()


async def _window(cycle: Cycle, task: asyncio.Task[None], seconds: float) -> dict:
    """Bring the running cycle to ready, shuttle for ``seconds``, stop it; the figures."""
    loop = asyncio.get_running_loop()
    out: dict = {}
    await asyncio.sleep(0.1)
    assert cycle.ticker is not None
    start, lateness_from = cycle.timing.count, cycle.ticker.count
    missing_from = cycle.monitors.comms.ticks_with_missing
    t0 = loop.time()
    try:
        await bring_to_ready(cycle, timeout_s=30.0)
        out["moves"], _ = await shuttle(cycle, seconds)
    except RuntimeError as error:  # measured anyway: the figures show why
        out["stopped"] = str(error)
    elapsed = loop.time() - t0
    cycle.request_stop()
    await task
    out |= stage_stats(cycle, start)
    out["lateness"] = cycle.ticker.lateness_stats_us(since=lateness_from)
    out["overruns"] = cycle.overruns
    out["missed_deadlines"] = cycle.ticker.missed_total
    out["overruns_per_min"] = round(cycle.overruns / elapsed * 60, 2)
    out["overrun_percent"] = round(100 * cycle.ticker.missed_total / max(1, out["ticks"]), 3)
    out["ticks_with_missing_frames_percent"] = round(
        100 * (cycle.monitors.comms.ticks_with_missing - missing_from) / max(1, out["ticks"]), 2
    )
    out["faults"] = [e.message for e in cycle.events if "→ fault" in e.message]
    return out


async def measure_embedded(
    robot: Robot, rate_hz: float, seconds: float, seed: int, scheduling: Scheduling = (None, None)
) -> dict:
    """:func:`_measure` with the emulator in this process and loop, as `make run` has it."""
    robot = on_inproc_buses(robot)
    emulator = Emulator(robot, seed)
    emulator.start(asyncio.get_running_loop())
    try:
        return await _measure(robot, rate_hz, seconds, scheduling)
    finally:
        emulator.stop()


def bench_realtime(
    robot: Robot,
    profile: str,
    rates_hz: list[float],
    seconds: float,
    seed: int = 1,
    embedded: bool = False,
    scheduling: Scheduling = (None, None),
    sim_scheduling: Scheduling = (None, None),
    transport: str = "unix",
) -> dict:
    """One measured window per rate, each against a fresh emulator process (or, embedded,
    a fresh emulator in this process's loop); ``scheduling`` (CPUs, SCHED_FIFO priority)
    for the cycle's thread while it runs, ``sim_scheduling`` for the emulator process."""
    sim_cpus, sim_priority = sim_scheduling
    results: dict = {
        "cables": len(robot.cables),
        "seconds": seconds,
        "emulator": "embedded" if embedded else "process",
        "transport": "in-process" if embedded else transport,
        "rates": {},
    }
    for rate in rates_hz:
        if embedded:
            results["rates"][f"{rate:g}"] = asyncio.run(
                measure_embedded(with_rate(robot, rate), rate, seconds, seed, scheduling)
            )
            continue
        child, urls = spawn_sim(
            [
                "--profile",
                profile,
                "--serve",
                "--serve-over",
                transport,
                "--rate",
                f"{rate:g}",
                "--seed",
                str(seed),
                "--duration",
                f"{seconds + 90:g}",
                "--cpus",
                ",".join(map(str, sim_cpus)) if sim_cpus else "none",
                "--rt-priority",
                "off" if sim_priority is None else str(sim_priority),
            ]
        )
        try:
            at_rate = with_urls(with_rate(robot, rate), urls)
            results["rates"][f"{rate:g}"] = asyncio.run(
                _measure(at_rate, rate, seconds, scheduling)
            )
        finally:
            child.terminate()
            child.wait(10)
    return results
