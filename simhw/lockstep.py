"""Run the emulator and a driver together on one lockstep loop (tests, benchmarks)."""

from __future__ import annotations

import asyncio
import itertools
from dataclasses import dataclass

import numpy as np

from drivers.bus import BusPort, open_ports
from drivers.driver import Feedback, PowerTarget, Setpoints, WinchDriver
from drivers.inproc import time_channel, untime_channel
from gateway.clock import TickCharge
from gateway.cycle import Cycle
from gateway.profile.canplan import bus_list, make_driver
from gateway.profile.schema import Robot
from gateway.robot import RobotModel
from gateway.state import Mode
from simhw.emulator import Emulator
from simhw.physics.truth import Truth

_runs = itertools.count()


def on_inproc_buses(robot: Robot, tag: str | None = None) -> Robot:
    """The profile with every bus moved to a fresh ``inproc:`` channel of this process."""
    tag = tag or f"run{next(_runs)}"
    buses = [b.model_copy(update={"url": f"inproc:{tag}-{b.name}"}) for b in robot.can.buses]
    return robot.model_copy(update={"can": robot.can.model_copy(update={"buses": buses})})


@dataclass
class Rig:
    """Emulator + driver on timed in-process wires, all in the running loop."""

    robot: Robot
    emulator: Emulator
    ports: dict[str, BusPort]
    driver: WinchDriver
    period_s: float

    @classmethod
    async def start(
        cls,
        robot: Robot,
        seed: int = 0,
        start_up: bool = True,
        timed: bool = True,
        truth: Truth | None = None,
    ) -> Rig:
        """Emulator, ports and driver on the running loop; ``start_up`` configures the drives
        (leave it to :meth:`gateway.cycle.Cycle.configure` when a cycle drives the rig);
        ``timed``: frames take their bus time on the wires (lockstep; in real time the
        loop's own latency is the wire's); ``truth``: the emulator's hidden robot (default
        drawn from ``seed``)."""
        loop = asyncio.get_running_loop()
        for bus in robot.can.buses if timed else ():
            time_channel(bus.url.removeprefix("inproc:"), loop, bus.bitrate, bus.data_bitrate)
        emulator = Emulator(robot, seed, truth)
        emulator.start(loop)
        ports = open_ports(bus_list(robot))
        for port in ports.values():
            port.start(loop)
        driver = make_driver(robot, ports)
        period = 1.0 / robot.can.cycle_rate_hz
        if start_up:
            await driver.start_up(period, timeout_s=2.0)
        return cls(robot, emulator, ports, driver, period)

    async def tick(self, setpoints: Setpoints) -> Feedback:
        """One cycle on absolute deadlines: exchange, then sleep to the next period."""
        loop = asyncio.get_running_loop()
        start = loop.time()
        feedback = await self.driver.exchange(setpoints, start + 0.9 * self.period_s, start)
        await asyncio.sleep(max(0.0, start + self.period_s - loop.time()))
        return feedback

    async def enable_holding(self, ticks: int = 20) -> Setpoints:
        """Read where the axes are, hold there with the torque the load cells ask for
        (T·ρ/g at the motor, from the profile's drum data), and enable every drive."""
        fb = await self.tick(Setpoints.zeros(len(self.driver.specs)))
        model = self.emulator.model  # the profile's drum data (not the hidden truth)
        n = model.n_cables
        gear = np.array([c.winch.gear_ratio for c in self.robot.cables])
        ff = np.zeros_like(fb.position)
        ff[:n] = -np.nan_to_num(fb.tension_N[:n]) * model.drum_length_per_rad_m / gear
        hold = Setpoints(np.nan_to_num(fb.position), ff)
        self.driver.request(PowerTarget.ENABLED)
        for _ in range(ticks):
            await self.tick(hold)
        return hold

    def close(self) -> None:
        self.emulator.stop()
        for port in self.ports.values():
            port.close()
        for bus in self.robot.can.buses:
            untime_channel(bus.url.removeprefix("inproc:"))


READY_TIMEOUT_S = 5.0
"""How long a lockstep rig's cycle may take from enable to ready (simulated seconds)."""


async def configured_cycle(rig: Rig) -> Cycle:
    """A :class:`Cycle` on the rig's driver and buses, configured (drives off, not ticking)."""
    cycle = Cycle(RobotModel.from_profile(rig.robot), rig.driver, rig.ports)
    await cycle.configure()
    return cycle


async def ready_cycle(
    rig: Rig,
    timeout_s: float = READY_TIMEOUT_S,
    charge: TickCharge | None = None,
    payload_kg: float = 0.0,
) -> tuple[Cycle, asyncio.Task[None]]:
    """A :class:`Cycle` on the rig, configured, told of ``payload_kg`` at the COM, enabled
    and pretensioned (state ready), and its running task (each tick charged ``charge``);
    ``cycle.request_stop()`` then ``await task`` to end it."""
    cycle = await configured_cycle(rig)
    cycle.carry(payload_kg)
    return cycle, await run_to_ready(cycle, timeout_s, charge)


async def run_to_ready(
    cycle: Cycle, timeout_s: float, charge: TickCharge | None = None
) -> asyncio.Task[None]:
    """Start a configured cycle's task and :func:`bring_to_ready`; on failure the task is
    stopped and the error raised."""
    task = asyncio.create_task(cycle.run(charge=charge))
    try:
        await bring_to_ready(cycle, timeout_s)
    except RuntimeError:
        cycle.request_stop()
        await task
        raise
    return task


async def bring_to_ready(cycle: Cycle, timeout_s: float) -> None:
    """Enable and pretension a running cycle; RuntimeError (with the last events) unless it
    is ready within ``timeout_s``."""
    await asyncio.sleep(0.1)
    enabling = asyncio.ensure_future(cycle.command("enable"))  # answered once the drives are on
    await asyncio.sleep(0.1)
    for reply in (await enabling, await cycle.command("pretension")):
        if not reply.ok:
            raise RuntimeError(f"{reply.error} (last events: {_last_events(cycle)})")
    waited = 0.0
    while cycle.mode is Mode.PRETENSIONING and waited < timeout_s:
        await asyncio.sleep(0.05)
        waited += 0.05
    if cycle.mode is not Mode.READY:
        raise RuntimeError(
            f"not ready after pretension ({cycle.mode.value}): {_last_events(cycle)}"
        )


def _last_events(cycle: Cycle, count: int = 5) -> str:
    return "; ".join(e.message for e in list(cycle.events)[-count:])
