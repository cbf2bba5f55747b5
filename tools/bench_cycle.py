"""`cdpr-gateway bench cycle`: per-tick cost of the control cycle, by stage.

Lockstep against the in-process emulator: the robot is pretensioned, then moves back and
forth along x (0.1 m at 0.1 m/s) for the given simulated time. ``exchange`` includes the
emulated drives answering on the in-process wires (their CPU runs inside the await);
``compute`` is the whole tick and ``gateway_us`` the tick without the exchange.
"""

from __future__ import annotations

import asyncio
import gc

import numpy as np

from gateway.clock import run_lockstep
from gateway.profile.schema import Robot
from gateway.stats import summary_us
from simhw.lockstep import Rig, on_inproc_buses, ready_cycle


def bench_cycle(robot: Robot, seconds: float = 4.0, seed: int = 1) -> dict:
    robot = on_inproc_buses(robot)

    async def main() -> dict:
        rig = await Rig.start(robot, seed, start_up=False)
        try:
            cycle, task = await ready_cycle(rig)
            gc.collect()
            gc.freeze()
            start = cycle.timing.count
            home = cycle.pose_cmd.position.copy()
            loop = asyncio.get_running_loop()
            end = loop.time() + seconds
            sign = 1.0
            while loop.time() < end:
                target = home.copy()
                target[0] += 0.05 * sign
                reply = await cycle.command(
                    "move_to", {"pose": target.tolist(), "max_velocity": 0.1}
                )
                if not reply.ok:
                    raise RuntimeError(reply.error)
                while cycle.mode.value == "moving":
                    await asyncio.sleep(cycle.period_s)
                sign = -sign
            cycle.request_stop()
            await task
        finally:
            rig.close()
        n = cycle.timing.count - start
        stages = {k: v[start : start + n] for k, v in cycle.timing.stages.items()}
        out = {k: summary_us(v) for k, v in stages.items()}
        out["gateway_us"] = summary_us(stages["compute"] - stages["exchange"])
        out["ticks"] = int(n)
        out["cables"] = len(robot.cables)
        out["cycle_rate_hz"] = robot.can.cycle_rate_hz
        out["faults"] = [e.message for e in cycle.events if "→ fault" in e.message]
        out["overruns"] = cycle.overruns
        out["mean_compute_us"] = round(float(np.mean(stages["compute"])) * 1e6, 1)
        return out

    return run_lockstep(main())
