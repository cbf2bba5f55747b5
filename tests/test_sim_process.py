"""The emulator as its own process (`cdpr-gateway sim --serve`): the gateway's master drives
it over either transport (AF_UNIX seqpacket, python-can-remote), and faults are injected at
run time over zenoh (loopback, multicast scouting disabled)."""

from __future__ import annotations

import asyncio
import json
import signal
import socket
import time

import numpy as np
import pytest
import zenoh

from drivers.bus import open_ports
from drivers.driver import Setpoints
from gateway.profile.canplan import bus_list, make_driver, with_urls
from gateway.profile.loader import load_profile
from gateway.telemetry.session import zenoh_config
from tests.conftest import PROFILES
from tools.sim_cmd import spawn_sim

pytestmark = pytest.mark.realtime  # on a real clock: run alone, not beside other workers


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.mark.parametrize(
    ("transport", "scheme"), [("unix", "unix:/"), ("remote", "remote:ws://127.0.0.1:")]
)
def test_master_and_zenoh_faults_against_the_sim_process(transport: str, scheme: str) -> None:
    port = free_port()
    child, (url,) = spawn_sim(
        [
            "--profile",
            str(PROFILES / "planar-2.yaml"),
            "--serve",
            "--serve-over",
            transport,
            "--zenoh-listen",
            f"tcp/127.0.0.1:{port}",
            "--duration",
            "60",
        ],
        timeout_s=30,
    )
    try:
        assert url.startswith(scheme)
        robot = with_urls(load_profile(PROFILES / "planar-2.yaml"), [url])
        session = zenoh.open(zenoh_config([], [f"tcp/127.0.0.1:{port}"]))
        time.sleep(0.5)

        def inject(fault: dict) -> dict:
            replies = list(
                session.get("cdpr/planar-2/sim/fault", payload=json.dumps(fault), timeout=5.0)
            )
            return json.loads(replies[0].ok.payload.to_string())

        async def cycle(master) -> object:
            """One exchange a period (on remote buses the master takes the TPDOs that
            answered the previous SYNC: feedback_latency_ticks 1 by default)."""
            loop = asyncio.get_running_loop()
            period = 1 / robot.can.cycle_rate_hz
            feedback = await master.exchange(Setpoints.zeros(4), loop.time() + 0.9 * period)
            await asyncio.sleep(period)
            return feedback

        async def drive() -> tuple[list, list]:
            loop = asyncio.get_running_loop()
            ports = open_ports(bus_list(robot))
            for p in ports.values():
                p.start(loop)
            master = make_driver(robot, ports)
            try:
                await master.start_up(1 / robot.can.cycle_rate_hz, timeout_s=10.0)
                before = [await cycle(master) for _ in range(5)]
                refused = await asyncio.to_thread(inject, {"kind": "cable_break", "cable": "x"})
                assert refused["ok"] is False and "cable 'x' does not exist" in refused["error"]
                accepted = await asyncio.to_thread(inject, {"kind": "cable_break", "cable": "left"})
                assert accepted["ok"] is True
                await asyncio.sleep(0.2)
                after = [await cycle(master) for _ in range(5)]
                return before, after
            finally:
                for p in ports.values():
                    p.close()

        before, after = asyncio.run(drive())
        session.close()
        assert before[-1].tension_N[0] > 3.0  # 1 kg on two ceiling cables: ~6.9 N each
        assert abs(after[-1].tension_N[0]) < 1.0
        assert np.isfinite(after[-1].position).all()
    finally:
        child.send_signal(signal.SIGTERM)
        assert child.wait(timeout=20) == 0
