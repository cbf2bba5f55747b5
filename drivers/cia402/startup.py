"""The SDO start-up of one CiA 402 drive (DESIGN §5), in the event loop, never in the hot
path; canopen parses the EDS.

Per node: device type and identity against the EDS, mode 8 (CSP), interpolation period
0x60C2, cycle period 0x1006, SYNC counter overflow 0x1019, heartbeat producer 0x1017 and
consumer 0x1016, and the PDO mappings of :mod:`drivers.protocol.cia402`. Every failure
names node, object and reason.
"""

from __future__ import annotations

import struct
from collections.abc import Awaitable
from dataclasses import dataclass

import can

from drivers.bus import BusPort
from drivers.cia402.sdo import SdoClient, SdoError
from drivers.driver import DriveSpec, StartupError
from drivers.protocol import cia402 as proto
from drivers.protocol.cia402 import Obj

U8, I8, U16, U32 = (
    struct.Struct("<B"),
    struct.Struct("<b"),
    struct.Struct("<H"),
    struct.Struct("<I"),
)
SYNC_OVERFLOW = 240
"""The SYNC counter runs 1..240 (0x1019)."""


@dataclass(frozen=True, slots=True)
class MasterSettings:
    heartbeat_period_s: float = 0.1
    """Producer heartbeat of every drive; a drive silent for 1.5× this is reported lost."""
    master_node_id: int = 0x7F
    """Node id of the gateway's own heartbeat, which the drives consume."""
    slow_status_every: int = 10
    sdo_timeout_s: float = 0.3
    feedback_latency_ticks: int = 0
    """0: a tick waits for the TPDOs answering its own SYNC (until the deadline); 1: it
    takes those that answered the previous SYNC and does not wait, for links whose round
    trip does not fit in a period (python-can-remote: ~1–1.5 ms)."""


def interpolation_period(period_s: float) -> tuple[int, int]:
    """0x60C2 encoding: period = value·10^index, value u8, the coarsest exact index."""
    for index in range(0, -7, -1):
        value = period_s / 10.0**index
        if abs(value - round(value)) < 1e-9 and 1 <= round(value) <= 255:
            return round(value), index
    raise ValueError(f"cycle period {period_s} s has no exact 0x60C2 encoding (u8 · 10^n)")


def nmt(command: int, node_id: int) -> can.Message:
    """NMT command to one node (0: all nodes)."""
    return can.Message(
        arbitration_id=proto.NMT_ID, data=bytes([command, node_id]), is_extended_id=False
    )


async def configure_drive(
    port: BusPort,
    spec: DriveSpec,
    settings: MasterSettings,
    eds: str,
    info: object,
    period_s: float,
) -> None:
    """Pre-operational, then the SDO sequence for one drive (``info``: the EDS's device
    information)."""
    s = settings
    port.send(nmt(proto.NmtCommand.PRE_OPERATIONAL, spec.node_id))
    sdo = SdoClient(port, spec.node_id)
    ip_value, ip_index = interpolation_period(period_s)

    async def read(index: int, sub: int, codec: struct.Struct) -> int:
        data = await _sdo(sdo.upload(index, sub, s.sdo_timeout_s), spec, "read", index, sub)
        return codec.unpack(data.ljust(codec.size, b"\0")[: codec.size])[0]

    async def write(index: int, sub: int, codec: struct.Struct, value: int) -> None:
        transfer = sdo.download(index, sub, codec.pack(value), s.sdo_timeout_s)
        await _sdo(transfer, spec, "write", index, sub)

    device_type = await read(Obj.DEVICE_TYPE, 0, U32)
    if device_type & 0xFFFF != proto.DEVICE_TYPE_402:
        raise StartupError(
            f"node {spec.node_id} ({spec.name}): device type 0x"
            f"{device_type:08X} is not a CiA 402 drive (0x…0192)"
        )
    for sub, name, want in (
        (1, "vendor id", info.vendor_number),
        (2, "product code", info.product_number),
        (3, "revision", info.revision_number),
    ):
        got = await read(Obj.IDENTITY, sub, U32)
        if want is not None and got != want:
            raise StartupError(
                f"node {spec.node_id} ({spec.name}): identity 0x1018:"
                f"{sub:02X} {name} is 0x{got:08X}, the EDS {eds} says "
                f"0x{want:08X}"
            )
    await write(Obj.MODES_OF_OPERATION, 0, I8, proto.MODE_CSP)
    await write(Obj.INTERPOLATION_PERIOD, 1, U8, ip_value)
    await write(Obj.INTERPOLATION_PERIOD, 2, I8, ip_index)
    await write(Obj.COMM_CYCLE_PERIOD, 0, U32, round(period_s * 1e6))
    await write(Obj.SYNC_OVERFLOW, 0, U8, SYNC_OVERFLOW)
    await write(Obj.PRODUCER_HEARTBEAT, 0, U16, round(s.heartbeat_period_s * 1e3))
    consumer_ms = round(3 * s.heartbeat_period_s * 1e3)
    await write(Obj.CONSUMER_HEARTBEAT, 1, U32, (s.master_node_id << 16) | consumer_ms)
    n = spec.node_id
    k_slow = s.slow_status_every
    rpdo_map = proto.RPDO1_WINCH_MAP if spec.winch else proto.RPDO1_LEVEL_WIND_MAP
    pdos = [
        (Obj.RPDO1_COMM, Obj.RPDO1_MAP, 0x200 + n, rpdo_map, 1, None),
        (Obj.TPDO1_COMM, Obj.TPDO1_MAP, 0x180 + n, proto.TPDO1_MAP, 1, None),
        (Obj.TPDO3_COMM, Obj.TPDO3_MAP, 0x380 + n, proto.TPDO3_MAP, k_slow, n % k_slow + 1),
    ]
    if spec.winch:
        pdos.insert(2, (Obj.TPDO2_COMM, Obj.TPDO2_MAP, 0x280 + n, proto.TPDO2_MAP, 1, None))
    else:
        await write(Obj.TPDO2_COMM, 1, U32, 0x80000000 | (0x280 + n))  # disabled
    for comm, mapping, cob, entries, ttype, start in pdos:
        await write(comm, 1, U32, 0x80000000 | cob)
        await write(mapping, 0, U8, 0)
        for j, (index, sub, bits) in enumerate(entries, start=1):
            await write(mapping, j, U32, proto.mapping_entry(index, sub, bits))
        await write(mapping, 0, U8, len(entries))
        await write(comm, 2, U8, ttype)
        if start is not None:
            await write(comm, 6, U8, start)
        await write(comm, 1, U32, cob)


async def _sdo(
    transfer: Awaitable[bytes | None], spec: DriveSpec, op: str, index: int, sub: int
) -> bytes:
    try:
        return (await transfer) or b""
    except SdoError as error:
        raise StartupError(
            f"node {spec.node_id} ({spec.name}): SDO {op} 0x{index:04X}:{sub:02X} {error}"
        ) from None
