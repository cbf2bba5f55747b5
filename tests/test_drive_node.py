"""Our emulated drive node driven by canopen's own master code (RemoteNode: SDO client,
NMT master, heartbeat consumer, PDO configuration and codecs) — an independent oracle."""

from __future__ import annotations

import asyncio

import canopen
import numpy as np

from drivers.bus import open_bus
from gateway.profile.loader import load_profile
from simhw.emulator import Emulator
from simhw.lockstep import on_inproc_buses
from tests.conftest import PROFILES


def test_canopen_master_drives_the_emulated_node() -> None:
    robot = on_inproc_buses(load_profile(PROFILES / "planar-2.yaml"))
    url = robot.can.buses[0].url

    def master_side() -> dict:
        network = canopen.Network(open_bus(url))
        network.connect()
        node = network.add_node(canopen.RemoteNode(1, robot.can.eds))
        out: dict = {}
        try:
            out["device_type"] = node.sdo[0x1000].raw
            out["vendor"] = node.sdo[0x1018][1].raw
            node.sdo[0x6060].raw = 8
            out["mode"] = node.sdo[0x6060].raw
            node.sdo[0x1017].raw = 50
            node.nmt.wait_for_heartbeat(2.0)
            out["nmt_pre"] = node.nmt.state
            node.tpdo.read()
            node.rpdo.read()
            out["tpdo1"] = [var.name for var in node.tpdo[1]]
            node.nmt.state = "OPERATIONAL"
            node.nmt.wait_for_heartbeat(2.0)
            out["nmt_op"] = node.nmt.state
            network.sync.transmit(1)
            node.tpdo[1].wait_for_reception(2.0)
            out["status_0"] = node.tpdo[1]["Statusword"].raw
            node.rpdo[1]["Controlword"].raw = 0x0006  # shutdown → ready to switch on
            node.rpdo[1].transmit()
            network.sync.transmit(2)
            node.tpdo[1].wait_for_reception(2.0)
            network.sync.transmit(3)
            node.tpdo[1].wait_for_reception(2.0)
            out["status_1"] = node.tpdo[1]["Statusword"].raw
            try:
                node.sdo[0x1000].raw = 1
            except canopen.SdoAbortedError as error:
                out["abort"] = error.code
        finally:
            network.disconnect()
        return out

    async def main() -> dict:
        emulator = Emulator(robot, seed=1)
        emulator.start(asyncio.get_running_loop())
        try:
            return await asyncio.to_thread(master_side)
        finally:
            emulator.stop()

    out = asyncio.run(main())
    assert out["device_type"] == 0x00020192 and out["vendor"] == 0x00CD9001
    assert out["mode"] == 8
    assert out["nmt_pre"] == "PRE-OPERATIONAL" and out["nmt_op"] == "OPERATIONAL"
    assert out["tpdo1"] == ["Statusword", "Position actual value", "Torque actual value"]
    assert out["status_0"] == 0x0040  # switch on disabled
    assert out["status_1"] == 0x0021  # ready to switch on, applied at the SYNC after the RPDO
    assert out["abort"] == 0x06010002  # attempt to write a read-only object


def test_the_sync_lock_keeps_a_steady_grid_through_delivery_jitter() -> None:
    """SYNCs every 5 ms arriving 0–1 ms late (seeded): the drive's grid stays within
    0.2 ms of the true SYNC times and its periods within 0.15 ms of 5 ms (the arrivals'
    own spread is 1 ms); a lost SYNC (more than a period late) relocks on arrival."""
    from simhw.nodes.drive import DriveNode
    from simhw.nodes.network import SimNetwork

    robot = load_profile(PROFILES / "planar-2.yaml")
    network = SimNetwork(open_bus(on_inproc_buses(robot).can.buses[0].url), lambda: 0.0)
    node = DriveNode(network, 1, robot.can.eds, "left")
    node.interpolation_period_s = 0.005
    rng = np.random.default_rng(5)
    true = 1.0 + 0.005 * np.arange(2000)
    grid = []
    for k, t in enumerate(true):
        node.sync_count = k + 1
        node.sync_time_s = node._lock_sync(t + (0.0 if k == 0 else rng.uniform(0, 0.001)))
        grid.append(node.sync_time_s)
    grid = np.array(grid)
    assert np.max(np.abs(grid[100:] - true[100:])) < 2e-4
    assert np.max(np.abs(np.diff(grid[100:]) - 0.005)) < 1.5e-4
    node.sync_count += 1
    lost = node._lock_sync(true[-1] + 0.0105)  # two periods on: a SYNC was lost
    assert lost == true[-1] + 0.0105
    network.bus.shutdown()


def test_a_sync_late_by_more_than_a_period_keeps_the_slot_its_counter_names() -> None:
    """1 kHz SYNCs with their counter: the one after a 1.5 ms stall of the master arrives
    1.13 ms late and the next 0.4 ms late; both stay on the grid (within the lock's 0.5 %
    of a period), where re-locking to the first had put the segments 1.1 ms behind, then
    0.6 ms ahead. One more than ten periods late locks the grid to it again (the drive
    held meanwhile)."""
    from simhw.nodes.drive import LATE_SYNC_PERIODS, SYNC_LOCK_GAIN, DriveNode
    from simhw.nodes.network import SimNetwork

    robot = load_profile(PROFILES / "planar-2.yaml")
    network = SimNetwork(open_bus(on_inproc_buses(robot).can.buses[0].url), lambda: 0.0)
    node = DriveNode(network, 1, robot.can.eds, "left")
    node.interpolation_period_s = 0.001
    slots = 1.0 + 0.001 * np.arange(20)
    lateness = np.zeros(20)
    lateness[10], lateness[11] = 1.13e-3, 0.4e-3
    grid = []
    for k, (slot, late) in enumerate(zip(slots, lateness, strict=True)):
        node.sync_count = k + 1
        node.sync_time_s = node._lock_sync(slot + late, k % 240 + 1)
        grid.append(node.sync_time_s)
    np.testing.assert_allclose(grid, slots, atol=2 * SYNC_LOCK_GAIN * 0.001)
    node.sync_count += 1
    far = slots[-1] + 0.001 + (LATE_SYNC_PERIODS + 0.5) * 0.001
    assert node._lock_sync(far, 21) == far
    network.bus.shutdown()


def test_a_drive_configured_again_without_a_sync_between_takes_the_new_period() -> None:
    """The daemon's link check configures the drives at 1 kHz, finds the link too slow and
    configures them again at 500 Hz: PRE-OPERATIONAL, SDO, START with no SYNC between.
    The drives then interpolate each CSP target over 2 ms, not the 1 ms of before (the
    platform moved in steps, half a period still, and snagged its cables)."""
    from drivers.driver import Setpoints
    from gateway.clock import run_lockstep
    from gateway.profile.canplan import make_driver
    from gateway.profile.loader import load_profile
    from simhw.lockstep import Rig, on_inproc_buses
    from tests.conftest import PROFILES

    async def main() -> list[float | None]:
        robot = on_inproc_buses(load_profile(PROFILES / "room-4x4x3.yaml"))
        rig = await Rig.start(robot, seed=1, start_up=False)
        try:
            await rig.driver.start_up(0.001, timeout_s=2.0)
            for _ in range(3):
                await rig.tick(Setpoints.zeros(len(rig.driver.specs)))
            before = [n.interpolation_period_s for n in rig.emulator.winch_nodes]
            rig.driver = make_driver(robot, rig.ports)  # the next rate's master
            await rig.driver.start_up(0.002, timeout_s=2.0)
            rig.period_s = 0.002
            for _ in range(3):
                await rig.tick(Setpoints.zeros(len(rig.driver.specs)))
            return before + [n.interpolation_period_s for n in rig.emulator.winch_nodes]
        finally:
            rig.close()

    periods = run_lockstep(main())
    half = len(periods) // 2
    assert periods[:half] == [0.001] * half
    assert periods[half:] == [0.002] * half
