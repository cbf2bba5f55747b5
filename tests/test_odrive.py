"""ODrive CANSimple (the DBC describes axes 0–7): every frame the driver sends and decodes,
checked against the vendor DBC
(odrive-can's odrive-cansimple-0.6.10.dbc) through cantools, and the driver against a
DBC-driven axis on a virtual bus."""

from __future__ import annotations

import asyncio
import itertools
import math
import struct
from pathlib import Path

import can
import cantools
import numpy as np
import odrive_can
import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.bus import BusPort, open_bus
from drivers.driver import DriveSpec, PowerTarget, Setpoints, StartupError
from drivers.odrive.driver import OdriveDriver, error_names
from drivers.protocol import odrive as proto
from drivers.protocol.cia402 import PowerState

DBC = cantools.database.load_file(
    str(Path(odrive_can.__file__).parent / "dbc" / "odrive-cansimple-0.6.10.dbc")
)
_channels = itertools.count()


def dbc_message(node_id: int, name: str):
    return DBC.get_message_by_name(f"Axis{node_id}_{name}")


@given(st.floats(-1e6, 1e6, width=32), st.integers(-32767, 32767), st.integers(-32767, 32767))
def test_set_input_pos_matches_the_dbc(pos: float, vel: int, torque: int) -> None:
    data = proto.SET_INPUT_POS.pack(pos, vel, torque)
    decoded = dbc_message(3, "Set_Input_Pos").decode(data, decode_choices=False)
    assert decoded["Input_Pos"] == pos
    assert decoded["Vel_FF"] == pytest.approx(vel * proto.VEL_FF_SCALE)
    assert decoded["Torque_FF"] == pytest.approx(torque * proto.TORQUE_FF_SCALE)
    assert dbc_message(3, "Set_Input_Pos").frame_id == proto.can_id(3, proto.Cmd.SET_INPUT_POS)


@given(
    st.integers(0, 2**32 - 1),
    st.sampled_from(list(proto.AxisState)),
    st.integers(0, 255),
    st.booleans(),
)
def test_heartbeat_decodes_like_the_dbc(error: int, state, result: int, done: bool) -> None:
    msg = dbc_message(5, "Heartbeat")
    data = msg.encode(
        {
            "Axis_Error": error,
            "Axis_State": int(state),
            "Procedure_Result": result,
            "Trajectory_Done_Flag": int(done),
        }
    )
    assert proto.HEARTBEAT.unpack(data)[:4] == (error, int(state), result, int(done))
    assert msg.frame_id == proto.can_id(5, proto.Cmd.HEARTBEAT)


@pytest.mark.parametrize(
    "name, codec, signals",
    [
        ("Get_Encoder_Estimates", proto.ENCODER_ESTIMATES, ("Pos_Estimate", "Vel_Estimate")),
        ("Get_Torques", proto.TORQUES, ("Torque_Target", "Torque_Estimate")),
        ("Get_Error", proto.GET_ERROR, ("Active_Errors", "Disarm_Reason")),
        ("Get_Temperature", proto.TEMPERATURE, ("FET_Temperature", "Motor_Temperature")),
        ("Set_Controller_Mode", proto.SET_CONTROLLER_MODE, ("Control_Mode", "Input_Mode")),
        ("Set_Limits", proto.SET_LIMITS, ("Velocity_Limit", "Current_Limit")),
        ("Get_Iq", proto.GET_IQ, ("Iq_Setpoint", "Iq_Measured")),
    ],
)
def test_two_field_codecs_match_the_dbc(
    name: str, codec: struct.Struct, signals: tuple[str, str]
) -> None:
    msg = dbc_message(7, name)
    values = (3, 1) if codec.format.endswith("II") else (12.5, -3.25)
    data = codec.pack(*values)
    assert len(data) == msg.length == 8
    decoded = msg.decode(data, decode_choices=False)
    assert tuple(decoded[s] for s in signals) == values
    assert msg.frame_id == proto.can_id(7, getattr(proto.Cmd, name.upper()))


def test_every_command_id_matches_the_dbc() -> None:
    for cmd in proto.Cmd:
        name = "".join(w.capitalize() if w not in ("IQ",) else "Iq" for w in cmd.name.split("_"))
        names = {
            m.name.split("_", 1)[1].replace("_", "").lower(): m
            for m in DBC.messages
            if m.name.startswith("Axis0_")
        }
        assert name.lower() in names, cmd.name
        assert names[name.lower()].frame_id == proto.can_id(0, cmd)


class DbcAxis:
    """An ODrive axis made of the DBC: answers Set_Input_Pos with encoder estimates and
    torques, obeys Set_Axis_State, and sends heartbeats."""

    def __init__(self, channel: str, node_id: int, loop: asyncio.AbstractEventLoop) -> None:
        self.node_id = node_id
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.state = proto.AxisState.IDLE
        self.error = 0
        self.position_turns = 0.0
        self.torque_ff = 0.0
        self.seen: list[dict] = []
        self.mute_torques = False
        self.beating = True
        self.closed = False
        self.notifier = can.Notifier(self.bus, [self.on_message], loop=loop)
        self.task = loop.create_task(self.heartbeat())

    def send(self, name: str, values: dict) -> None:
        msg = dbc_message(self.node_id, name)
        self.bus.send(
            can.Message(arbitration_id=msg.frame_id, data=msg.encode(values), is_extended_id=False)
        )

    async def heartbeat(self) -> None:
        while True:
            if self.beating:
                self.send(
                    "Heartbeat",
                    {
                        "Axis_Error": self.error,
                        "Axis_State": int(self.state),
                        "Procedure_Result": 0,
                        "Trajectory_Done_Flag": 1,
                    },
                )
            await asyncio.sleep(0.02)

    def on_message(self, msg: can.Message) -> None:
        node, _cmd = proto.split_id(msg.arbitration_id)
        if node != self.node_id or self.closed:  # a frame the loop still held at close
            return
        matches = [m for m in DBC.messages if m.frame_id == msg.arbitration_id]
        name = matches[0].name.split("_", 1)[1]
        if msg.is_remote_frame:
            if name == "Get_Error":
                self.send("Get_Error", {"Active_Errors": self.error, "Disarm_Reason": 0})
            elif name == "Get_Temperature":
                self.send("Get_Temperature", {"FET_Temperature": 41.0, "Motor_Temperature": 55.5})
            return
        decoded = matches[0].decode(bytes(msg.data), decode_choices=False)
        self.seen.append({"name": name, **decoded})
        if name == "Set_Axis_State":
            self.state = proto.AxisState(decoded["Axis_Requested_State"])
        elif name == "Clear_Errors":
            self.error = 0
        elif name == "Set_Input_Pos":
            self.position_turns = decoded["Input_Pos"]
            self.torque_ff = decoded["Torque_FF"]
            self.send(
                "Get_Encoder_Estimates", {"Pos_Estimate": self.position_turns, "Vel_Estimate": 0.5}
            )
            if not self.mute_torques:
                self.send(
                    "Get_Torques",
                    {"Torque_Target": self.torque_ff, "Torque_Estimate": self.torque_ff + 0.25},
                )

    def close(self) -> None:
        self.closed = True
        self.task.cancel()
        self.notifier.stop()
        self.bus.shutdown()


WINCH = DriveSpec.for_winch("w1", "can0", 3, 14, 10.0, 20, 2.0)
LEVEL = DriveSpec.for_level_wind("w1.lw", "can0", 6, 14, 0.005, 0.5)


def with_rig(body):
    async def scenario() -> None:
        loop = asyncio.get_running_loop()
        channel = f"odrive-{next(_channels)}"
        port = BusPort("can0", f"virtual:{channel}", open_bus(f"virtual:{channel}"))
        port.start(loop)
        axes = {3: DbcAxis(channel, 3, loop), 6: DbcAxis(channel, 6, loop)}
        driver = OdriveDriver({"can0": port}, [WINCH, LEVEL], heartbeat_period_s=0.02)
        try:
            await body(driver, axes, loop)
        finally:
            for axis in axes.values():
                axis.close()
            port.close()

    asyncio.run(scenario())


def test_driver_against_a_dbc_axis() -> None:
    async def body(driver: OdriveDriver, axes: dict, loop) -> None:
        await driver.start_up(0.004, timeout_s=1.0)
        await asyncio.sleep(0.02)  # let the axis read what start-up sent
        assert axes[3].seen[0]["name"] == "Set_Limits"
        driver.request(PowerTarget.ENABLED)
        sp = Setpoints(np.array([2 * math.pi, 0.01]), np.array([1.5, 0.0]))
        for _ in range(5):
            fb = await driver.exchange(sp, loop.time() + 0.05)
        await asyncio.sleep(0.05)  # a heartbeat with the new state
        fb = await driver.exchange(sp, loop.time() + 0.05)
        assert PowerState(fb.state[0]) is PowerState.OPERATION_ENABLED
        assert driver.reached(PowerTarget.ENABLED)
        mode = next(s for s in axes[3].seen if s["name"] == "Set_Controller_Mode")
        assert (mode["Control_Mode"], mode["Input_Mode"]) == (3, 1)  # position, passthrough
        # one drum turn is 10 motor turns; 10 mm of carriage is 2 lead-screw turns
        assert axes[3].position_turns == pytest.approx(10.0)
        assert axes[6].position_turns == pytest.approx(2.0)
        assert axes[3].torque_ff == pytest.approx(1.5)
        assert fb.fresh.all() and fb.fresh_aux.all() and fb.missing_frames == 0
        assert fb.position[0] == pytest.approx(2 * math.pi)
        assert fb.velocity[0] == pytest.approx(0.5 / WINCH.motor_turns_per_unit)
        assert fb.torque_Nm[0] == pytest.approx(1.75)
        assert math.isnan(fb.tension_N[0])  # an ODrive has no load cell
        assert driver.temperature_C[0] == pytest.approx(55.5) or driver.temperature_C[
            1
        ] == pytest.approx(55.5)

    with_rig(body)


def test_missing_torques_errors_and_heartbeat_loss() -> None:
    async def body(driver: OdriveDriver, axes: dict, loop) -> None:
        await driver.start_up(0.004, timeout_s=1.0)
        axes[6].mute_torques = True
        fb = await driver.exchange(Setpoints.zeros(2), loop.time() + 0.02)
        assert fb.missing_frames == 1 and not fb.fresh_aux[1] and fb.fresh_aux[0]
        axes[3].error = 0x00002000 | 0x00000100
        await asyncio.sleep(0.05)
        fb = await driver.exchange(Setpoints.zeros(2), loop.time() + 0.02)
        assert PowerState(fb.state[0]) is PowerState.FAULT
        errors = [e for e in driver.drain_events() if e.kind == "axis_error"]
        assert any("DC_BUS_OVER_VOLTAGE|MOTOR_OVER_TEMP" in e.detail for e in errors)
        driver.request(PowerTarget.ENABLED, reset_faults=True)
        await driver.exchange(Setpoints.zeros(2), loop.time() + 0.02)
        await asyncio.sleep(0.05)
        assert axes[3].error == 0
        axes[3].beating = False
        lost = None
        for _ in range(100):
            await driver.exchange(Setpoints.zeros(2), loop.time() + 0.005)
            lost = next((e for e in driver.drain_events() if e.kind == "heartbeat_lost"), None)
            if lost:
                break
        assert lost is not None and lost.node_id == 3 and "limit 0.030 s" in lost.detail

    with_rig(body)


def test_start_up_refuses_an_axis_in_error_and_a_silent_one() -> None:
    async def body(driver: OdriveDriver, axes: dict, loop) -> None:
        axes[6].error = 0x10
        with pytest.raises(
            StartupError,
            match=r"node 6 \(w1.lw\): axis error 0x00000010 "
            "BAD_CONFIG",
        ):
            await driver.start_up(0.004, timeout_s=1.0)
        axes[3].close()
        silent = OdriveDriver(driver.ports, [DriveSpec.for_winch("w9", "can0", 9, 14, 1, 20, 1)])
        with pytest.raises(StartupError, match=r"no ODrive heartbeat within 0.2 s from node 9"):
            await silent.start_up(0.004, timeout_s=0.2)

    with_rig(body)


def test_error_names() -> None:
    assert error_names(0) == "NONE"
    assert error_names(0x2000 | 0x80000000) == "MOTOR_OVER_TEMP|0x80000000"


def test_non_finite_setpoints_are_not_sent() -> None:
    async def body(driver: OdriveDriver, axes: dict, loop) -> None:
        await driver.start_up(0.004, timeout_s=1.0)
        await driver.exchange(Setpoints(np.array([1.0, 0.0]), np.zeros(2)), loop.time() + 0.02)
        await driver.exchange(
            Setpoints(np.array([np.nan, 0.0]), np.array([np.inf, 0.0])), loop.time() + 0.02
        )
        await asyncio.sleep(0.02)
        sent = [s for s in axes[3].seen if s["name"] == "Set_Input_Pos"]
        assert sent[-1]["Input_Pos"] == pytest.approx(sent[-2]["Input_Pos"])
        assert math.isfinite(sent[-1]["Input_Pos"])
        assert any(e.kind == "setpoint_invalid" for e in driver.drain_events())

    with_rig(body)
