"""`cdpr-gateway bench sim`: simulated seconds per wall second, lockstep, CAN nodes included.

The real CiA 402 master holds the emulated robot at the profile's rate on timed in-process
wires (worst-case frame times), with every drive node answering SYNC, heartbeats running,
and the physics stepping at max(rate, 500 Hz).
"""

from __future__ import annotations

import asyncio
import gc
import time

import numpy as np

from gateway.clock import run_lockstep
from gateway.profile.schema import Robot
from simhw.lockstep import Rig, on_inproc_buses


def bench_sim(robot: Robot, seconds: float = 2.0, seed: int = 1) -> dict:
    robot = on_inproc_buses(robot)

    async def main() -> dict:
        loop = asyncio.get_running_loop()
        rig = await Rig.start(robot, seed)
        try:
            hold = await rig.enable_holding()
            ticks = round(seconds * robot.can.cycle_rate_hz)
            gc.collect()
            gc.freeze()
            clock = time.perf_counter
            spans = np.empty(ticks)
            wall = clock()
            sim = loop.time()
            missing = 0
            for k in range(ticks):
                begin = clock()
                missing += (await rig.tick(hold)).missing_frames
                spans[k] = clock() - begin
            wall = clock() - wall
            sim = loop.time() - sim
        finally:
            rig.close()
        return {
            "realtime_factor": round(sim / wall, 2),
            "simulated_s": round(sim, 4),
            "wall_s": round(wall, 3),
            "cycle_rate_hz": robot.can.cycle_rate_hz,
            "cables": len(robot.cables),
            "nodes": 2 * len(robot.cables),
            "physics_steps": rig.emulator.steps,
            "missing_frames": missing,
            "wall_us_per_tick": round(wall / ticks * 1e6, 1),
            "wall_us_per_tick_median": round(float(np.median(spans)) * 1e6, 1),
            "wall_us_per_tick_p99": round(float(np.percentile(spans, 99)) * 1e6, 1),
        }

    return run_lockstep(main())
