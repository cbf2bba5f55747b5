"""Nothing is compiled in a tick: every numba kernel of the gateway is loaded while the
cycle is built (a cold cache compiles for seconds, which in the tick would be a burst of
overruns on the first enable after an install or an upgrade)."""

from __future__ import annotations

import json
import subprocess
import sys

SCRIPT = """
import asyncio, gc, json
from numba.core.registry import CPUDispatcher
from gateway.clock import run_lockstep
from gateway.cycle import Cycle
from gateway.robot import RobotModel
from simhw.lockstep import READY_TIMEOUT_S, Rig, configured_cycle, on_inproc_buses, run_to_ready
from tests.conftest import model_of
from tools.bench_cycle import shuttle

def signatures():
    return {
        f"{d.py_func.__module__}.{d.py_func.__qualname__}": len(d.signatures)
        for d in gc.get_objects()
        if type(d) is CPUDispatcher and d.py_func.__module__.startswith("gateway")
    }

async def main():
    robot = on_inproc_buses(model_of("ipanema1").profile)
    rig = await Rig.start(robot, 1, start_up=False)
    try:
        cycle = await configured_cycle(rig)
        before = signatures()
        task = await run_to_ready(cycle, READY_TIMEOUT_S)
        await shuttle(cycle, 1.0)
        cycle.request_stop()
        await task
        return before, signatures()
    finally:
        rig.close()

print(json.dumps(run_lockstep(main())))
"""


def test_every_gateway_kernel_is_compiled_before_the_first_tick() -> None:
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=600, check=True
    )
    before, after = json.loads(done.stdout.strip().splitlines()[-1])
    assert len(before) >= 10, before  # the kernels of IK, FK, TD, views, monitors, setpoints
    grown = {name: (before.get(name, 0), n) for name, n in after.items() if n > before.get(name, 0)}
    assert not grown, f"compiled in the tick (signatures before, after): {grown}"
