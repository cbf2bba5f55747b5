"""The CiA 402 master against canopen's own LocalNode (an independent SDO/NMT/PDO stack)."""

from __future__ import annotations

import asyncio
import itertools
import math
import time

import numpy as np
import pytest

from drivers.bus import BusPort, open_bus
from drivers.cia402.master import Cia402Master, MasterSettings, interpolation_period
from drivers.driver import DriveSpec, PowerTarget, Setpoints, StartupError
from drivers.protocol.cia402 import PowerState
from tests.cia402_peer import EDS, Peer

pytestmark = pytest.mark.realtime  # on a real clock: run alone, not beside other workers

_channels = itertools.count()
WINCH = DriveSpec.for_winch(
    "w1", "can0", 3, motor_bits=20, gear_ratio=10.0, drum_bits=21, rated_torque_Nm=4.0
)
LEVEL = DriveSpec.for_level_wind(
    "w1.lw", "can0", 11, motor_bits=17, lead_m=0.005, rated_torque_Nm=0.5
)
SETTINGS = MasterSettings(heartbeat_period_s=0.05, slow_status_every=4)


class Rig:
    """One virtual bus with the master's port and one peer per axis."""

    def __init__(
        self, specs: list[DriveSpec], settings: MasterSettings = SETTINGS, scheme: str = "virtual"
    ) -> None:
        url = f"{scheme}:cia402-test-{next(_channels)}"
        self.port = BusPort("can0", url, open_bus(url))
        self.port.start(asyncio.get_running_loop())
        self.peers = {s.node_id: Peer(url, s.node_id) for s in specs}
        self.master = Cia402Master({"can0": self.port}, specs, EDS, settings)

    async def tick(self, setpoints: Setpoints, timeout: float = 0.05):
        return await self.master.exchange(setpoints, asyncio.get_running_loop().time() + timeout)

    def close(self) -> None:
        for peer in self.peers.values():
            peer.close()
        self.port.close()


def run(coro):
    return asyncio.run(coro)


def test_interpolation_period_encoding() -> None:
    assert interpolation_period(0.001) == (1, 0) or interpolation_period(0.001) == (1, -3)
    assert interpolation_period(0.004) == (4, -3)
    assert interpolation_period(0.0025) == (25, -4)
    with pytest.raises(ValueError, match="no exact 0x60C2 encoding"):
        interpolation_period(1 / 3)


def test_start_up_configures_the_node_over_sdo() -> None:
    async def scenario() -> None:
        rig = Rig([WINCH])
        try:
            await rig.master.start_up(period_s=0.004, timeout_s=2.0)
            sdo = rig.peers[3].node.sdo
            assert sdo[0x6060].raw == 8  # CSP
            assert (sdo[0x60C2][1].raw, sdo[0x60C2][2].raw) == (4, -3)
            assert sdo[0x1006].raw == 4000
            assert sdo[0x1017].raw == 50
            assert sdo[0x1016][1].raw == (0x7F << 16) | 150
            assert sdo[0x1400][1].raw == 0x203 and sdo[0x1400][2].raw == 1
            assert [sdo[0x1600][k].raw for k in range(sdo[0x1600][0].raw + 1)][1:] == [
                0x60400010,
                0x607A0020,
                0x60B20010,
            ]
            assert [sdo[0x1A01][k].raw for k in (1, 2)] == [0x20000020, 0x20010020]
            assert sdo[0x1802][2].raw == 4 and sdo[0x1802][6].raw == 3 % 4 + 1
            assert rig.peers[3].node.nmt.state == "OPERATIONAL"
        finally:
            rig.close()

    run(scenario())


def test_identity_mismatch_names_the_object_and_the_eds() -> None:
    async def scenario() -> None:
        rig = Rig([WINCH])
        rig.peers[3].node.data_store.setdefault(0x1018, {})[2] = (0x999).to_bytes(4, "little")
        try:
            with pytest.raises(
                StartupError,
                match=r"node 3 \(w1\): identity 0x1018:02 product "
                r"code is 0x00000999, the EDS .*winch-drive.eds says 0x00000402",
            ):
                await rig.master.start_up(period_s=0.004, timeout_s=1.0)
        finally:
            rig.close()

    run(scenario())


def test_sdo_abort_names_node_object_and_abort_text() -> None:
    from canopen.sdo.exceptions import SdoAbortedError

    async def scenario() -> None:
        rig = Rig([WINCH])

        def refuse(index: int, subindex: int, od, data) -> None:
            if index == 0x6060:
                raise SdoAbortedError(0x06090030)

        rig.peers[3].node.add_write_callback(refuse)
        try:
            with pytest.raises(
                StartupError,
                match=r"node 3 \(w1\): SDO write 0x6060:00 aborted "
                r"with 0x06090030 \(Value range of parameter exceeded\)",
            ):
                await rig.master.start_up(period_s=0.004, timeout_s=1.0)
        finally:
            rig.close()

    run(scenario())


def test_a_silent_node_is_reported_by_node_and_object() -> None:
    async def scenario() -> None:
        absent = DriveSpec.for_winch("w9", "can0", 9, 20, 10.0, 21, 4.0)
        rig = Rig([])
        rig.master = Cia402Master({"can0": rig.port}, [absent], EDS, SETTINGS)
        try:
            with pytest.raises(
                StartupError,
                match=r"node 9 \(w9\): SDO read 0x1000:00 no answer "
                "within 0.3 s",
            ):
                await rig.master.start_up(period_s=0.004, timeout_s=1.0)
        finally:
            rig.close()

    run(scenario())


def test_cyclic_exchange_scales_both_ways_and_drives_the_state_machine() -> None:
    async def scenario() -> None:
        rig = Rig([WINCH, LEVEL])
        try:
            await rig.master.start_up(period_s=0.004, timeout_s=2.0)
            peer = rig.peers[3]
            peer.values.update(
                position=1 << 20, torque=250, drum=1 << 20, load=123_456, velocity=-(1 << 18)
            )
            rig.master.request(PowerTarget.ENABLED)
            sp = Setpoints(np.array([2.0 * math.pi, 0.0025]), np.array([1.0, 0.0]))
            states = []
            for _ in range(8):
                fb = await rig.tick(sp)
                states.append(PowerState(fb.state[0]))
            assert states[-1] is PowerState.OPERATION_ENABLED
            assert PowerState.READY_TO_SWITCH_ON in states and PowerState.SWITCHED_ON in states
            assert rig.master.reached(PowerTarget.ENABLED)
            assert fb.fresh.all() and fb.fresh_aux[0] and fb.missing_frames == 0
            # motor: 2^20 counts = one motor turn = 1/10 drum turn
            assert fb.position[0] == pytest.approx(2 * math.pi / 10)
            assert fb.torque_Nm[0] == pytest.approx(0.250 * 4.0)
            assert fb.drum_angle_rad[0] == pytest.approx(math.pi)  # half of 2^21
            assert fb.tension_N[0] == pytest.approx(123.456)
            assert fb.velocity[0] == pytest.approx(-(1 << 18) / WINCH.counts_per_unit)
            assert math.isnan(fb.drum_angle_rad[1])
            # what canopen decoded at the drive: controlword, counts, ‰ of rated torque
            cw, target, torque = peer.rpdo_seen[-1]
            assert cw == 0x000F and target == 10 * (1 << 20) and torque == 250
            lw_target = rig.peers[11].rpdo_seen[-1][1]
            assert lw_target == round(0.0025 / 0.005 * (1 << 17))
            rig.master.request(PowerTarget.QUICK_STOP)
            for _ in range(3):
                fb = await rig.tick(sp)
            assert PowerState(fb.state[0]) is PowerState.QUICK_STOP_ACTIVE
        finally:
            rig.close()

    run(scenario())


def test_missing_frames_are_counted_and_flagged_stale() -> None:
    async def scenario() -> None:
        rig = Rig([WINCH])
        try:
            await rig.master.start_up(period_s=0.004, timeout_s=2.0)
            rig.peers[3].mute.add(2)
            fb = await rig.tick(Setpoints.zeros(1), timeout=0.02)
            assert fb.fresh[0] and not fb.fresh_aux[0]
            assert fb.missing_frames == 1 and rig.master.missing_total == 1
        finally:
            rig.close()

    run(scenario())


def test_with_a_tick_of_feedback_latency_the_exchange_returns_the_previous_answers() -> None:
    """feedback_latency_ticks = 1: no wait; each exchange returns the TPDOs that answered the
    SYNC before it (its time and counter), the first one none."""
    settings = MasterSettings(
        heartbeat_period_s=0.05, slow_status_every=4, feedback_latency_ticks=1
    )

    async def scenario() -> None:
        loop = asyncio.get_running_loop()
        rig = Rig([WINCH], settings)
        try:
            await rig.master.start_up(period_s=0.004, timeout_s=2.0)
            peer = rig.peers[3]
            sent, got = [], []
            for k in range(4):
                peer.values.update(load=1000 * (k + 1))  # what the drive answers SYNC k with
                sent.append(loop.time())
                got.append(await rig.tick(Setpoints.zeros(1)))
                await asyncio.sleep(0.004)
            assert got[0].missing_frames == 2 and not got[0].fresh[0]
            for k in range(1, 4):
                assert got[k].fresh.all() and got[k].missing_frames == 0
                assert got[k].tension_N[0] == pytest.approx(1.0 * k)  # SYNC k−1's answer
                assert got[k].time_s == pytest.approx(sent[k - 1], abs=1e-3)
                assert got[k].sync_counter == got[k - 1].sync_counter % 240 + 1
        finally:
            rig.close()

    run(scenario())


async def _reset_to_enabled(rig: Rig) -> None:
    """A fault reset toward OPERATION_ENABLED reaches it within 8 ticks (one axis)."""
    rig.master.request(PowerTarget.ENABLED, reset_faults=True)
    for _ in range(8):
        fb = await rig.tick(Setpoints.zeros(1))
    assert PowerState(fb.state[0]) is PowerState.OPERATION_ENABLED


def test_fault_emcy_and_fault_reset() -> None:
    async def scenario() -> None:
        rig = Rig([WINCH])
        try:
            await rig.master.start_up(period_s=0.004, timeout_s=2.0)
            rig.master.request(PowerTarget.ENABLED)
            for _ in range(6):
                await rig.tick(Setpoints.zeros(1))
            rig.peers[3].fault(0x4310)
            for _ in range(3):
                fb = await rig.tick(Setpoints.zeros(1))
            assert PowerState(fb.state[0]) is PowerState.FAULT
            emcy = [e for e in rig.master.drain_events() if e.kind == "emcy"]
            assert emcy and "0x4310 drive temperature too high" in emcy[0].detail
            assert "register 0x09" in emcy[0].detail and "vendor 0102030000" in emcy[0].detail
            await _reset_to_enabled(rig)
        finally:
            rig.close()

    run(scenario())


def test_a_drive_stuck_on_the_way_is_reported_once_and_watched_again_on_a_new_request() -> None:
    """A drive held in FAULT (no reset asked) never reaches OPERATION_ENABLED: one
    state_timeout after 0.5 s, although its statusword never changes; a new request is
    followed again, to the target."""

    async def scenario() -> None:
        rig = Rig([WINCH])
        loop = asyncio.get_running_loop()
        try:
            await rig.master.start_up(period_s=0.004, timeout_s=2.0)
            rig.peers[3].fault(0x4310)
            rig.master.request(PowerTarget.ENABLED)
            asked = loop.time()
            timeouts = []
            while loop.time() - asked < 0.8:
                await rig.tick(Setpoints.zeros(1), timeout=0.004)
                await asyncio.sleep(0.004)
                timeouts += [e for e in rig.master.drain_events() if e.kind == "state_timeout"]
            assert len(timeouts) == 1
            assert "stuck in FAULT" in timeouts[0].detail
            assert "on the way to OPERATION_ENABLED" in timeouts[0].detail
            assert timeouts[0].time_s - asked >= 0.5
            await _reset_to_enabled(rig)
        finally:
            rig.close()

    run(scenario())


def test_heartbeat_loss_is_reported_within_one_and_a_half_periods() -> None:
    """Reported at the first check after 1.5 producer periods of silence: the check before
    the report still saw a silence within the limit (wall clock, so no absolute latency is
    asserted beyond that; the benchmark of the cycle reports tick lateness)."""

    async def scenario() -> None:
        rig = Rig([WINCH])
        loop = asyncio.get_running_loop()
        try:
            await rig.master.start_up(period_s=0.004, timeout_s=2.0)
            for _ in range(5):
                await rig.tick(Setpoints.zeros(1))
            rig.peers[3].node.nmt.stop_heartbeat()
            stopped = loop.time()
            lost, previous_check = None, loop.time()
            while lost is None and loop.time() - stopped < 1.0:
                await rig.tick(Setpoints.zeros(1), timeout=0.004)
                lost = next(
                    (e for e in rig.master.drain_events() if e.kind == "heartbeat_lost"), None
                )
                if lost is None:
                    previous_check = time.monotonic()
            assert lost is not None and "limit 0.075 s" in lost.detail
            silence = float(lost.detail.split("no heartbeat for ")[1].split(" s")[0])
            last_beat = lost.time_s - silence
            assert silence >= 0.075 - 0.0005
            assert previous_check - last_beat <= 0.075 + 0.002
        finally:
            rig.close()

    run(scenario())


def test_start_up_enable_and_guarded_shutdown_over_the_in_process_bus() -> None:
    async def scenario() -> None:
        rig = Rig([WINCH, LEVEL], scheme="inproc")
        try:
            await rig.master.start_up(period_s=0.004, timeout_s=2.0)
            rig.master.request(PowerTarget.ENABLED)
            for _ in range(6):
                fb = await rig.tick(Setpoints.zeros(2))
            assert rig.master.reached(PowerTarget.ENABLED) and fb.missing_frames == 0
            await rig.master.shutdown(timeout_s=1.0)
            assert rig.master.reached(PowerTarget.DISABLED)
            states = [rig.peers[n].state for n in (3, 11)]
            assert states == ["SOD", "SOD"]  # switch-on disabled after the quick stop
            await asyncio.sleep(0.05)
            assert rig.peers[3].node.nmt.state == "PRE-OPERATIONAL"
        finally:
            rig.close()

    run(scenario())


def test_non_finite_setpoints_keep_the_last_value_and_are_reported() -> None:
    async def scenario() -> None:
        rig = Rig([WINCH])
        try:
            await rig.master.start_up(period_s=0.004, timeout_s=2.0)
            await rig.tick(Setpoints(np.array([0.5]), np.array([0.25])))
            await rig.tick(Setpoints(np.array([math.nan]), np.array([math.inf])))
            await rig.tick(Setpoints(np.array([3e9]), np.array([0.0])))  # beyond i32 counts
            seen = rig.peers[3].rpdo_seen
            events = rig.master.drain_events()
        finally:
            rig.close()
        first, kept, clamped = seen[-3], seen[-2], seen[-1]
        assert kept[1:] == first[1:]
        assert clamped[1] == 2**31 - 1
        kinds = [e.kind for e in events]
        assert "setpoint_invalid" in kinds and "setpoint_saturated" in kinds

    run(scenario())


def test_feedback_latency_defaults_to_a_tick_on_remote_buses_only() -> None:
    """Unset in the profile, the master waits for its own SYNC's answers on in-process
    buses and takes the previous SYNC's on a python-can-remote bus."""
    from drivers.serve import ServedBus
    from gateway.profile.canplan import make_driver
    from gateway.profile.loader import load_profile
    from tests.conftest import PROFILES

    robot = load_profile(PROFILES / "planar-2.yaml")
    assert robot.can.feedback_latency_ticks is None
    with ServedBus(f"virtual:latency-{next(_channels)}") as served:
        for url, latency in ((served.url, 1), (f"inproc:latency-{next(_channels)}", 0)):
            port = BusPort("can0", url, open_bus(url))
            try:
                master = make_driver(robot, {"can0": port})
                assert master.settings.feedback_latency_ticks == latency, url
            finally:
                port.close()


def test_a_drive_that_falls_into_fault_is_reported_by_its_fault_not_as_stuck() -> None:
    """Enabled, then EMCY 0x4310 and FAULT: no state_timeout in 0.8 s (the comms monitor's
    drive_fault and EMCY say it); the enable asked after it is watched again."""

    async def scenario() -> None:
        rig = Rig([WINCH])
        try:
            await rig.master.start_up(period_s=0.004, timeout_s=2.0)
            rig.master.request(PowerTarget.ENABLED)  # no fault reset asked
            for _ in range(6):
                await rig.tick(Setpoints.zeros(1))
            assert rig.master.reached(PowerTarget.ENABLED)
            rig.master.drain_events()
            rig.peers[3].fault(0x4310)
            kinds = []
            for _ in range(200):
                await rig.tick(Setpoints.zeros(1), timeout=0.004)
                await asyncio.sleep(0.004)
                kinds += [e.kind for e in rig.master.drain_events()]
            assert "emcy" in kinds and "state_timeout" not in kinds, kinds
            rig.master.request(PowerTarget.ENABLED)  # asked again, no reset: stuck, said once
            for _ in range(200):
                await rig.tick(Setpoints.zeros(1), timeout=0.004)
                await asyncio.sleep(0.004)
                kinds += [e.kind for e in rig.master.drain_events()]
            assert kinds.count("state_timeout") == 1, kinds
        finally:
            rig.close()

    run(scenario())
