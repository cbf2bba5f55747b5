"""An independent CiA 402 slave for tests: canopen's own LocalNode loaded from the EDS.

canopen does the SDO server, NMT slave, heartbeat and PDO encoding; this file adds only the
slave side of the CiA 402 power state machine (controlword → state, CiA 402-2 table 27)
and answers each SYNC with the TPDOs that the master mapped into it.
"""

from __future__ import annotations

import canopen

from drivers.bus import open_bus
from tests.conftest import PROFILES

EDS = str(PROFILES / "eds" / "winch-drive.eds")

# (state, controlword command) → next state, written from the slave's point of view.
STATUS = {
    "NRTSO": 0x0000,
    "SOD": 0x0040,
    "RTSO": 0x0021,
    "SO": 0x0023,
    "OE": 0x0027,
    "QSA": 0x0007,
    "FRA": 0x000F,
    "F": 0x0008,
}


def next_state(state: str, cw: int) -> str:
    if state == "F":
        return "SOD" if cw & 0x80 else "F"
    if state == "NRTSO":
        return "SOD"
    if cw & 0x0002 == 0:  # disable voltage
        return "SOD"
    if cw & 0x0004 == 0:  # quick stop (bits 0..2 = x10)
        return "QSA" if state == "OE" else ("QSA" if state == "QSA" else "SOD")
    low = cw & 0x000F
    if state == "QSA":
        return "QSA"
    if low == 0x6:
        return "RTSO"
    if low == 0x7:
        return "SO" if state in ("RTSO", "SO", "OE") else state
    if low == 0xF:
        return {"SO": "OE", "OE": "OE"}.get(state, state)
    return state


class Peer:
    """A LocalNode on the bus of ``url`` that behaves like a drive."""

    def __init__(self, url: str, node_id: int) -> None:
        self.bus = open_bus(url)
        self.network = canopen.Network(self.bus)
        self.network.connect()
        self.node = canopen.LocalNode(node_id, EDS)
        self.network.add_node(self.node)
        self.state = "SOD"
        self.mute: set[int] = set()
        self.values = {"position": 0, "torque": 0, "drum": 0, "load": 0, "velocity": 0}
        self.rpdo_seen: list[tuple[int, int, int]] = []
        self._configured = False
        self.network.subscribe(0x080, self._on_sync)
        self.network.subscribe(0x200 + node_id, self._on_rpdo)
        self.node.nmt.state = "PRE-OPERATIONAL"

    def _store(self, index: int, value: int) -> None:
        self.node.sdo[index].raw = value

    def _configure(self) -> bool:
        """Read the PDO configuration the master wrote over SDO, once operational."""
        if self.node.nmt.state != "OPERATIONAL":
            return False
        if not self._configured:
            self.node.rpdo[1].read()
            for number in (1, 2, 3):
                self.node.tpdo[number].read()
            self._configured = True
        return True

    def _on_rpdo(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if not self._configure():
            return
        rpdo = self.node.rpdo[1]
        rpdo.data = bytearray(data)
        values = [var.raw for var in rpdo]
        self.rpdo_seen.append(tuple(values))
        self.state = next_state(self.state, values[0])

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if not self._configure():
            return
        self._store(0x6041, STATUS[self.state])
        self._store(0x6064, self.values["position"])
        self._store(0x6077, self.values["torque"])
        self._store(0x2000, self.values["drum"])
        self._store(0x2001, self.values["load"])
        self._store(0x606C, self.values["velocity"])
        counter = data[0] if data else 0
        for number in (1, 2, 3):
            if number in self.mute:
                continue
            tpdo = self.node.tpdo[number]
            if not tpdo.enabled:
                continue
            ttype, start = tpdo.trans_type, self.node.sdo[0x1800 + number - 1][6].raw
            if ttype > 1 and start and (counter - start) % ttype:
                continue
            for var in tpdo:
                var.raw = (
                    self.node.sdo[var.index][var.subindex].raw
                    if var.subindex
                    else self.node.sdo[var.index].raw
                )
            tpdo.transmit()

    def fault(self, code: int = 0x4310) -> None:
        self.state = "F"
        self.node.emcy.send(code, 0x09, b"\x01\x02\x03")

    def close(self) -> None:
        self.node.nmt.stop_heartbeat()
        self.network.disconnect()
