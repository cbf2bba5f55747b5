"""`cdpr-gateway bench can`: cost of one CiA 402 exchange per tick, and remote throughput.

The exchange runs the real master against a responder that answers each SYNC with the
TPDOs of every node (prebuilt frames, so the responder costs as little as possible). On
python-can's ``virtual`` bus the responder is a thread of this process; on the in-process
bus it answers in the event loop. Both figures include the responder's share, so they are
upper bounds on the gateway side.
"""

from __future__ import annotations

import asyncio
import gc
import threading
import time

import can

from drivers.bus import BusPort, open_bus, send_in_order
from drivers.cia402.master import Cia402Master, MasterSettings
from drivers.driver import DriveSpec, Setpoints
from drivers.protocol import cia402 as proto
from drivers.serve import ServedBus
from tools.bench import stats_us


def _tpdos(node_ids: list[int]) -> list[can.Message]:
    frames = []
    for n in node_ids:
        frames.append(
            can.Message(
                arbitration_id=0x180 + n,
                is_extended_id=False,
                data=proto.TPDO1.pack(0x0027, 1000 * n, 10),
            )
        )
        frames.append(
            can.Message(
                arbitration_id=0x280 + n,
                is_extended_id=False,
                data=proto.TPDO2.pack(500 * n, 100_000),
            )
        )
    return frames


class _ThreadResponder(threading.Thread):
    """Answers SYNC with TPDO1 + TPDO2 of every node from its own reader thread."""

    def __init__(self, url: str, node_ids: list[int]) -> None:
        super().__init__(daemon=True)
        self.bus = open_bus(url)
        self.frames = _tpdos(node_ids)
        self.running = True
        self.start()

    def run(self) -> None:
        while self.running:
            msg = self.bus.recv(0.1)
            if msg is not None and msg.arbitration_id == proto.SYNC_ID:
                for frame in self.frames:
                    self.bus.send(frame)

    def stop(self) -> None:
        self.running = False
        self.join(1.0)
        self.bus.shutdown()


class _LoopResponder:
    """The same answer, delivered in the event loop by the in-process bus (no thread)."""

    def __init__(self, url: str, node_ids: list[int], loop: asyncio.AbstractEventLoop) -> None:
        self.bus = open_bus(url)
        self.frames = _tpdos(node_ids)
        self.bus.set_callback(self._on_frame, loop)

    def _on_frame(self, msg: can.Message) -> None:
        if msg.arbitration_id == proto.SYNC_ID:
            for frame in self.frames:
                self.bus.send(frame)

    def stop(self) -> None:
        self.bus.shutdown()


async def _exchange_bench(url: str, n_winches: int, ticks: int) -> dict[str, dict]:
    loop = asyncio.get_running_loop()
    specs = [
        DriveSpec.for_winch(f"w{n}", "can0", n, 20, 10.0, 21, 3.0) for n in range(1, n_winches + 1)
    ]
    port = BusPort("can0", url, open_bus(url))
    port.start(loop)
    ids = [s.node_id for s in specs]
    responder = (
        _LoopResponder(url, ids, loop) if url.startswith("inproc:") else _ThreadResponder(url, ids)
    )
    master = Cia402Master({"can0": port}, specs, "", MasterSettings(heartbeat_period_s=3600))
    setpoints = Setpoints.zeros(n_winches)
    wall, missing = [], 0
    clock = time.perf_counter_ns
    try:
        for tick in range(ticks + 100):
            start = clock()
            fb = await master.exchange(setpoints, loop.time() + 0.05)
            if tick >= 100:
                wall.append(clock() - start)
                missing += fb.missing_frames
    finally:
        responder.stop()
        port.close()
    return {"exchange": stats_us(wall), "missing_frames": {"total": missing}}


def _remote_throughput(frames: int, batch: int) -> float:
    """Frames per second from a remote client into a served virtual bus, ``batch`` frames
    per send (a cycle's frames on one bus go as one batch)."""
    with ServedBus("virtual:bench-remote") as served:
        sink = can.Bus(interface="virtual", channel="bench-remote")
        client = open_bus(served.url)
        msgs = [can.Message(arbitration_id=0x181, data=bytes(8), is_extended_id=False)] * batch
        frames -= frames % batch
        try:
            start = time.perf_counter()
            for _ in range(frames // batch):
                send_in_order(client, msgs)
            received = 0
            while received < frames and sink.recv(2.0) is not None:
                received += 1
            elapsed = time.perf_counter() - start
        finally:
            client.shutdown()
            sink.shutdown()
    return received / elapsed


def bench_can(n_winches: int = 8, ticks: int = 2000, remote_frames: int = 5000) -> dict:
    gc.collect()
    gc.freeze()
    virtual = asyncio.run(_exchange_bench("virtual:bench-can", n_winches, ticks))
    inproc = asyncio.run(_exchange_bench("inproc:bench-can", n_winches, ticks))
    return {
        "exchange_virtual": virtual["exchange"],
        "exchange_inproc": inproc["exchange"],
        "missing_frames": {
            "virtual": virtual["missing_frames"]["total"],
            "inproc": inproc["missing_frames"]["total"],
        },
        "remote": {
            "frames_per_s": round(_remote_throughput(remote_frames, 1), 1),
            "frames_per_s_batched_12": round(_remote_throughput(remote_frames, 12), 1),
        },
    }
