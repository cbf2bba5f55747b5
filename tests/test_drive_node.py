"""Our emulated drive node driven by canopen's own master code (RemoteNode: SDO client,
NMT master, heartbeat consumer, PDO configuration and codecs) — an independent oracle."""

from __future__ import annotations

import asyncio

import canopen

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
