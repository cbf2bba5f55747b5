"""The zenoh bridge in-process (lockstep cycle, a real zenoh session on loopback with
multicast scouting off): a record whose payload cannot be encoded is counted and logged,
and publishing goes on with the next ones."""

from __future__ import annotations

import asyncio
import json
import logging
import os
import threading
import time

import numpy as np
import pytest
import zenoh

from gateway.clock import run_lockstep
from gateway.profile.loader import load_profile
from gateway.telemetry.auth import Verifier
from gateway.telemetry.bridge import ZenohBridge
from gateway.telemetry.session import zenoh_config
from simhw.lockstep import Rig, on_inproc_buses, ready_cycle
from tests.conftest import PROFILES
from tests.test_sim_process import free_port

pytestmark = pytest.mark.realtime  # on a real clock: run alone, not beside other workers


def test_an_unencodable_record_is_counted_and_publishing_goes_on(
    caplog: pytest.LogCaptureFixture,
) -> None:
    robot = on_inproc_buses(load_profile(PROFILES / "room-4x4x3.yaml"))
    ticks: list[int] = []
    arrived = threading.Condition()

    def on_state(sample: zenoh.Sample) -> None:
        with arrived:
            ticks.append(json.loads(sample.payload.to_string())["tick"])
            arrived.notify_all()

    async def main() -> tuple[int, int]:
        rig = await Rig.start(robot, 1, start_up=False)
        session = zenoh.open(zenoh_config([f"tcp/127.0.0.1:{free_port()}"], []))
        try:
            cycle, task = await ready_cycle(rig)
            subscriber = session.declare_subscriber(f"cdpr/{robot.name}/state", on_state)
            bridge = ZenohBridge(cycle, session, robot.name, Verifier(os.urandom(32)))
            publisher = bridge.start()
            records = cycle.subscribe()
            await asyncio.sleep(2 * cycle.period_s)
            record = await records.get()
            # a numpy integer where the payload wants an int: json cannot encode it
            cycle.outbox.publish(record._replace(index=np.int64(record.index)))
            await asyncio.sleep(5 * cycle.period_s)  # the publisher runs between ticks
            good = cycle.ticks
            with arrived:  # zenoh delivers on its own thread, in real time
                arrived.wait_for(lambda: good in ticks, timeout=5.0)
            time.sleep(0.05)
            publisher.cancel()
            bridge.close()
            subscriber.undeclare()
            cycle.request_stop()
            await task
            return bridge.publish_failures, good
        finally:
            session.close()
            rig.close()

    with caplog.at_level(logging.ERROR, logger="gateway.telemetry.bridge"):
        failures, good = run_lockstep(main())
    assert failures == 1
    assert good in ticks and good - 1 in ticks  # the ticks after the bad record went out
    assert "could not publish a TickRecord (1 so far)" in caplog.text
    assert "not JSON serializable" in caplog.text
