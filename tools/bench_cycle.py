"""`cdpr-gateway bench cycle`: per-tick cost of the control cycle, by stage.

Lockstep against the in-process emulator: the robot is pretensioned, then moves back and
forth 0.05 m (along x, or the first position axis and direction it accepts) at 0.1 m/s for
the given simulated time. ``exchange`` includes the
emulated drives answering on the in-process wires (their CPU runs inside the await);
``compute`` is the whole tick and ``gateway_us`` the tick without the exchange. The moves'
path checks run in the worker process, as in the daemon: inline they ran inside a tick's
await (10–60 ms) and left the next 3–5 ticks 2–3× slower on cold caches, which at one
move per 0.7 s was most of the p99.
"""

from __future__ import annotations

import asyncio
import gc
import time

import numpy as np

from gateway.clock import run_lockstep
from gateway.cycle import Cycle
from gateway.profile.schema import Robot
from gateway.state import Mode
from gateway.stats import summary_us
from simhw.lockstep import Rig, on_inproc_buses, ready_cycle


async def shuttle(cycle: Cycle, seconds: float, stroke_m: float = 0.05) -> tuple[int, float]:
    """Move back and forth (0.1 m/s) between the start and ``stroke_m`` away from it, along
    the first position axis and direction (+x, −x, +y, ...) whose move the cycle accepts
    (path check included), for ``seconds`` on the loop clock; returns the number of moves
    and the wall seconds their commands took (in lockstep the path check runs inline)."""
    home = cycle.pose_cmd.position.copy()
    candidates = []
    for axis in range(cycle.model.pattern.dim):
        for sign in (1.0, -1.0):
            target = home.copy()
            target[axis] += sign * stroke_m
            candidates.append(target)
    loop = asyncio.get_running_loop()
    end = loop.time() + seconds
    moves, away, refusals, commands_s = 0, None, [], 0.0
    while loop.time() < end:
        target = (candidates[len(refusals)] if away is None else away) if moves % 2 == 0 else home
        begin = time.perf_counter()
        reply = await cycle.command("move_to", {"pose": target.tolist(), "max_velocity": 0.1})
        commands_s += time.perf_counter() - begin
        if not reply.ok:
            refusals.append(reply.error)
            if away is None and len(refusals) < len(candidates):
                continue
            faults = "; ".join(e.message for e in cycle.events if "→ fault" in e.message)
            raise RuntimeError(f"{'; '.join(refusals)} ({faults or 'no fault'})")
        away = target if moves % 2 == 0 else away
        while cycle.mode is Mode.MOVING:
            await asyncio.sleep(cycle.period_s)
        moves += 1
    return moves, commands_s


def stage_stats(cycle: Cycle, start: int) -> dict:
    """Per-stage {median_us, p99_us, max_us} of the ticks from timing index ``start``, and
    ``gateway_us`` = compute − exchange."""
    n = cycle.timing.count - start
    stages = {k: v[start : start + n] for k, v in cycle.timing.stages.items()}
    out = {k: summary_us(v) for k, v in stages.items()}
    out["gateway_us"] = summary_us(stages["compute"] - stages["exchange"])
    out["ticks"] = int(n)
    out["mean_compute_us"] = round(float(np.mean(stages["compute"])) * 1e6, 1)
    return out


def bench_cycle(robot: Robot, seconds: float = 4.0, seed: int = 1) -> dict:
    robot = on_inproc_buses(robot)

    async def main() -> dict:
        rig = await Rig.start(robot, seed, start_up=False)
        try:
            cycle, task = await ready_cycle(rig)
            await asyncio.get_running_loop().run_in_executor(None, cycle.paths.start_worker)
            gc.collect()
            gc.freeze()
            start = cycle.timing.count
            wall = time.perf_counter()
            _, commands_s = await shuttle(cycle, seconds)
            wall = time.perf_counter() - wall - commands_s
            ticks = cycle.timing.count - start
            cycle.request_stop()
            await task
        finally:
            rig.close()
        out = stage_stats(cycle, start)
        # everything this process does per tick: the emulator's physics and drives beside
        # the tick itself (not the moves' path checks: in real time a worker has them)
        out["wall_us_per_tick"] = round(wall / max(1, ticks) * 1e6, 1)
        out["cables"] = len(robot.cables)
        out["cycle_rate_hz"] = robot.can.cycle_rate_hz
        out["faults"] = [e.message for e in cycle.events if "→ fault" in e.message]
        out["overruns"] = cycle.overruns
        return out

    return run_lockstep(main())
