"""The cyclic PDOs of the CiA 402 master (DESIGN §5): TPDO decoders into the feedback
buffers, and each tick's RPDOs and SYNC per bus.

TPDO1 statusword, position (counts), torque (‰ of rated); TPDO2 (winches) drum encoder
(counts) and load cell (mN); TPDO3 (every ``slow_status_every`` SYNCs) velocity, mode and
error code. RPDO1 controlword, target position (counts) and, on winches, torque
feed-forward (‰).
"""

from __future__ import annotations

from drivers import frames
from drivers.bus import BusPort, FrameHandler
from drivers.driver import DriveSpec
from drivers.feedback import FeedbackBuffers
from drivers.protocol import cia402 as proto


def tpdo_handlers(k: int, spec: DriveSpec, fb: FeedbackBuffers) -> list[tuple[int, FrameHandler]]:
    """(COB-ID, handler) of each TPDO of axis ``k``, decoding into ``fb`` (SI units)."""
    n = spec.node_id
    scale = 1.0 / spec.counts_per_unit
    per_permille = spec.rated_torque_Nm / 1000.0
    statusword, position, torque, mark_main = fb.statusword, fb.position, fb.torque, fb.mark_main
    tpdo1, tpdo2, tpdo3 = proto.TPDO1.unpack_from, proto.TPDO2.unpack_from, proto.TPDO3.unpack_from

    def on_tpdo1(data: bytes) -> None:
        status, counts, torque_pm = tpdo1(data)
        statusword[k] = status
        position[k] = counts * scale
        torque[k] = torque_pm * per_permille
        mark_main(k)

    drum_scale = 1.0 / spec.drum_counts_per_rad if spec.winch else 0.0
    drum, tension, mark_aux = fb.drum, fb.tension, fb.mark_aux

    def on_tpdo2(data: bytes) -> None:
        counts, load_mN = tpdo2(data)
        drum[k] = counts * drum_scale
        tension[k] = load_mN * 1e-3
        mark_aux(k)

    velocity, error = fb.velocity, fb.error

    def on_tpdo3(data: bytes) -> None:
        counts_s, _mode, code = tpdo3(data)
        velocity[k] = counts_s * scale
        error[k] = code

    handlers = [(0x180 + n, on_tpdo1), (0x380 + n, on_tpdo3)]
    if spec.winch:
        handlers.insert(1, (0x280 + n, on_tpdo2))
    return handlers


class CyclicFrames:
    """Each bus's cycle: its axes' RPDOs, then its SYNC, in one batched send."""

    def __init__(self, ports: dict[str, BusPort], specs: list[DriveSpec]) -> None:
        self.ports = ports
        flags = {name: frames.FD | frames.BRS if port.fd else 0 for name, port in ports.items()}
        # each axis' RPDO as (COB-ID, codec, winch, flags), packed anew every tick
        self._rpdo = [
            (
                0x200 + spec.node_id,
                proto.RPDO1 if spec.winch else proto.RPDO1_LEVEL_WIND,
                spec.winch,
                flags[spec.bus],
            )
            for spec in specs
        ]
        self.cycles = {
            name: (flags[name], axes)
            for name in ports
            if (axes := [k for k, spec in enumerate(specs) if spec.bus == name])
        }
        """Each bus with axes: its SYNC's flags and its axes, in the order of its RPDOs."""

    def send(
        self, controlwords: list[int], counts: list[int], torques: list[int], sync_counter: int
    ) -> None:
        """Every axis' RPDO and the SYNC (counter ``sync_counter``) on every bus."""
        rpdos = [
            (cob_id, codec.pack(cw, count, torque) if winch else codec.pack(cw, count), flags)
            for (cob_id, codec, winch, flags), cw, count, torque in zip(
                self._rpdo, controlwords, counts, torques, strict=True
            )
        ]
        counter = bytes((sync_counter,))
        for name, (flags, axes) in self.cycles.items():
            batch: list[frames.Frame] = [rpdos[k] for k in axes]
            batch.append((proto.SYNC_ID, counter, flags))
            self.ports[name].send_frames(batch)
