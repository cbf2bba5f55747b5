"""ODrive CANSimple behind the same driver interface as the CiA 402 master.

No SYNC: each tick sends Set_Input_Pos (position in motor turns, velocity and torque
feed-forward) to every axis and gathers the cyclic Get_Encoder_Estimates and Get_Torques
messages the axes stream, until every axis has reported or the deadline passes. The
heartbeat carries axis state and error; Get_Error and Get_Temperature, which ODrive sends
only on request, are polled with remote frames, one axis per tick in turn.
"""

from __future__ import annotations

import asyncio
import math

import can
import numpy as np

from drivers.bus import BusPort, FrameHandler
from drivers.driver import DriveEvent, DriveSpec, Feedback, PowerTarget, Setpoints, StartupError
from drivers.feedback import EventLog, FeedbackBuffers, LoopClock
from drivers.protocol import odrive as proto
from drivers.protocol.cia402 import PowerState
from drivers.protocol.odrive import AxisState, Cmd, can_id
from drivers.setpoint_fields import SetpointFields

#: ODrive 0.6 ODriveError bits (odrive-interface.yaml), for readable events.
ODRIVE_ERRORS = {
    0x00000001: "INITIALIZING",
    0x00000002: "SYSTEM_LEVEL",
    0x00000004: "TIMING_ERROR",
    0x00000008: "MISSING_ESTIMATE",
    0x00000010: "BAD_CONFIG",
    0x00000020: "DRV_FAULT",
    0x00000040: "MISSING_INPUT",
    0x00000100: "DC_BUS_OVER_VOLTAGE",
    0x00000200: "DC_BUS_UNDER_VOLTAGE",
    0x00000400: "DC_BUS_OVER_CURRENT",
    0x00000800: "DC_BUS_OVER_REGEN_CURRENT",
    0x00001000: "CURRENT_LIMIT_VIOLATION",
    0x00002000: "MOTOR_OVER_TEMP",
    0x00004000: "INVERTER_OVER_TEMP",
    0x00008000: "VELOCITY_LIMIT_VIOLATION",
    0x00010000: "POSITION_LIMIT_VIOLATION",
    0x01000000: "WATCHDOG_TIMER_EXPIRED",
    0x02000000: "ESTOP_REQUESTED",
    0x04000000: "SPINOUT_DETECTED",
    0x08000000: "BRAKE_RESISTOR_DISARMED",
    0x10000000: "THERMISTOR_DISCONNECTED",
    0x40000000: "CALIBRATION_ERROR",
}


def error_names(bits: int) -> str:
    names = [name for bit, name in ODRIVE_ERRORS.items() if bits & bit]
    unknown = bits & ~sum(ODRIVE_ERRORS)
    if unknown:
        names.append(f"0x{unknown:X}")
    return "|".join(names) or "NONE"


def as_power_state(axis_state: int, axis_error: int) -> PowerState:
    """The CiA 402 state an ODrive axis state corresponds to, for one Feedback type."""
    if axis_error:
        return PowerState.FAULT
    if axis_state == AxisState.CLOSED_LOOP_CONTROL:
        return PowerState.OPERATION_ENABLED
    if axis_state == AxisState.IDLE:
        return PowerState.SWITCH_ON_DISABLED
    return PowerState.NOT_READY_TO_SWITCH_ON


class OdriveDriver:
    """ODrive axes on any number of buses (classical CAN, 11-bit ids, node ids ≤ 63)."""

    def __init__(
        self,
        ports: dict[str, BusPort],
        specs: list[DriveSpec],
        heartbeat_period_s: float = 0.1,
        velocity_limit_turns_s: float = 50.0,
        current_limit_A: float = 20.0,
    ) -> None:
        for spec in specs:
            if spec.bus not in ports:
                raise ValueError(f"axis {spec.name}: no bus {spec.bus!r} (have {list(ports)})")
            if not 0 <= spec.node_id <= 63:
                raise ValueError(f"axis {spec.name}: ODrive node id {spec.node_id} not in 0..63")
        self.ports, self.specs = ports, specs
        self.heartbeat_period_s = heartbeat_period_s
        self.limits = (velocity_limit_turns_s, current_limit_A)
        m = len(specs)
        self.clock = LoopClock()
        self._fb = FeedbackBuffers(m, expected=2 * m)
        self.events = EventLog(specs, self.clock)
        self.missing_total = 0
        self._axis_state = np.zeros(m, dtype=np.int64)
        self._axis_error = np.zeros(m, dtype=np.int64)
        self._last_hb = np.full(m, -math.inf)
        self._lost = np.zeros(m, dtype=bool)
        self._target = [PowerTarget.DISABLED] * m
        self._sent_target: list[PowerTarget | None] = [None] * m
        self._reset: list[bool] = [False] * m
        self.temperature_C = np.full(m, np.nan)
        self._poll_next = 0
        self._tick = 0
        self._fields = SetpointFields(
            np.array([s.motor_turns_per_unit for s in specs]),
            np.full(m, 1.0 / proto.TORQUE_FF_SCALE),
            self.events,
            ("turns", "mN·m"),
            integer_position=False,
        )
        self.position_counts = self._fields.position_counts
        self._input_pos = [
            can.Message(
                arbitration_id=can_id(s.node_id, Cmd.SET_INPUT_POS),
                data=bytearray(proto.SET_INPUT_POS.size),
                is_extended_id=False,
            )
            for s in specs
        ]
        for k, spec in enumerate(specs):
            port = ports[spec.bus]
            port.subscribe(can_id(spec.node_id, Cmd.HEARTBEAT), self._on_heartbeat(k))
            port.subscribe(can_id(spec.node_id, Cmd.GET_ENCODER_ESTIMATES), self._on_encoder(k))
            port.subscribe(can_id(spec.node_id, Cmd.GET_TORQUES), self._on_torques(k))
            port.subscribe(can_id(spec.node_id, Cmd.GET_ERROR), self._on_error(k))
            port.subscribe(can_id(spec.node_id, Cmd.GET_TEMPERATURE), self._on_temperature(k))

    # ---- receive ----------------------------------------------------------------------

    def _on_heartbeat(self, k: int) -> FrameHandler:
        def handle(data: bytes) -> None:
            error, state, _result, _done, _pad = proto.HEARTBEAT.unpack_from(data)
            self._last_hb[k] = self.clock()
            if self._lost[k]:
                self._lost[k] = False
                self.events.add(k, "heartbeat_back", f"axis state {AxisState(state).name}")
            if error != self._axis_error[k] and error:
                self.events.add(k, "axis_error", f"0x{error:08X} {error_names(error)}")
            self._axis_state[k], self._axis_error[k] = state, error
            self._fb.error[k] = error

        return handle

    def _on_encoder(self, k: int) -> FrameHandler:
        scale = 1.0 / self.specs[k].motor_turns_per_unit
        fb = self._fb

        def handle(data: bytes) -> None:
            position, velocity = proto.ENCODER_ESTIMATES.unpack_from(data)
            fb.position[k] = position * scale
            fb.velocity[k] = velocity * scale
            fb.mark_main(k)

        return handle

    def _on_torques(self, k: int) -> FrameHandler:
        fb = self._fb

        def handle(data: bytes) -> None:
            _target, estimate = proto.TORQUES.unpack_from(data)
            fb.torque[k] = estimate
            fb.mark_aux(k)

        return handle

    def _on_error(self, k: int) -> FrameHandler:
        def handle(data: bytes) -> None:
            active, disarm = proto.GET_ERROR.unpack_from(data)
            if active or disarm:
                self.events.add(
                    k,
                    "axis_error",
                    f"active {error_names(active)}, disarm reason {error_names(disarm)}",
                )

        return handle

    def _on_temperature(self, k: int) -> FrameHandler:
        def handle(data: bytes) -> None:
            _fet, motor = proto.TEMPERATURE.unpack_from(data)
            self.temperature_C[k] = motor

        return handle

    def drain_events(self) -> list[DriveEvent]:
        return self.events.drain()

    # ---- commands ---------------------------------------------------------------------

    def _send(self, k: int, cmd: Cmd, data: bytes = b"", remote: bool = False) -> None:
        spec = self.specs[k]
        self.ports[spec.bus].send(
            can.Message(
                arbitration_id=can_id(spec.node_id, cmd),
                data=data,
                is_extended_id=False,
                is_remote_frame=remote,
                dlc=8 if remote else len(data),
            )
        )

    def request(
        self, target: PowerTarget, axes: list[int] | None = None, reset_faults: bool = False
    ) -> None:
        for k in range(len(self.specs)) if axes is None else axes:
            self._target[k], self._reset[k] = target, reset_faults
            self._sent_target[k] = None

    def reached(self, target: PowerTarget, axes: list[int] | None = None) -> bool:
        closed = (PowerTarget.ENABLED, PowerTarget.QUICK_STOP)
        want = AxisState.CLOSED_LOOP_CONTROL if target in closed else AxisState.IDLE
        ks = range(len(self.specs)) if axes is None else axes
        return all(self._axis_state[k] == want and not self._axis_error[k] for k in ks)

    def _apply_targets(self) -> None:
        for k, target in enumerate(self._target):
            if self._sent_target[k] is target and not self._reset[k]:
                continue
            if self._reset[k] and self._axis_error[k]:
                self._send(k, Cmd.CLEAR_ERRORS, b"\x00")
                self._reset[k] = False
            if target is PowerTarget.ENABLED:
                self._send(
                    k,
                    Cmd.SET_CONTROLLER_MODE,
                    proto.SET_CONTROLLER_MODE.pack(
                        proto.ControlMode.POSITION, proto.InputMode.PASSTHROUGH
                    ),
                )
                state = AxisState.CLOSED_LOOP_CONTROL
            else:  # ODrive has no separate switched-on or quick-stop state: idle disarms
                state = AxisState.IDLE
            self._send(k, Cmd.SET_AXIS_STATE, proto.SET_AXIS_STATE.pack(state) + bytes(4))
            self._sent_target[k] = target

    # ---- cycle ------------------------------------------------------------------------

    async def exchange(
        self, setpoints: Setpoints, deadline: float, sync_s: float | None = None
    ) -> Feedback:
        """ODrive's CAN protocol has no SYNC: each axis takes its target when it comes,
        so ``sync_s`` (the cycle's grid slot) has nothing to number."""
        loop = asyncio.get_running_loop()
        self.clock.bind(loop)
        now = self.clock()
        self._tick += 1
        self._fb.begin_tick()
        self._apply_targets()
        turns, torques = self._fields.encode(setpoints)
        for k, msg in enumerate(self._input_pos):
            proto.SET_INPUT_POS.pack_into(msg.data, 0, turns[k], 0, torques[k])
            self.ports[self.specs[k].bus].send(msg)
        if self.specs:
            k = self._poll_next
            self._send(k, Cmd.GET_ERROR if self._tick % 2 else Cmd.GET_TEMPERATURE, remote=True)
            self._poll_next = (k + 1) % len(self.specs)
        await self._fb.gather(loop, deadline)
        self._watch_heartbeats(self.clock())
        for k in range(len(self.specs)):
            self._fb.state[k] = as_power_state(int(self._axis_state[k]), int(self._axis_error[k]))
        missing = self._fb.missing
        self.missing_total += missing
        return self._fb.snapshot(now, 0, missing)

    def _watch_heartbeats(self, now: float) -> None:
        limit = 1.5 * self.heartbeat_period_s
        for k in np.flatnonzero(
            (now - self._last_hb > limit) & ~self._lost & np.isfinite(self._last_hb)
        ):
            self._lost[k] = True
            self.events.add(
                int(k),
                "heartbeat_lost",
                f"no heartbeat for {now - self._last_hb[k]:.3f} s (limit {limit:.3f} s)",
            )

    async def start_up(self, period_s: float, timeout_s: float = 2.0) -> None:
        """Wait for every axis' heartbeat, check it reports no error, set limits and mode."""
        self.clock.bind(asyncio.get_running_loop())
        end = self.clock() + timeout_s
        while not np.all(np.isfinite(self._last_hb)):
            if self.clock() > end:
                silent = [
                    f"node {s.node_id} ({s.name})"
                    for k, s in enumerate(self.specs)
                    if not np.isfinite(self._last_hb[k])
                ]
                raise StartupError(
                    f"no ODrive heartbeat within {timeout_s:g} s from " + ", ".join(silent)
                )
            await asyncio.sleep(0.005)
        for k, spec in enumerate(self.specs):
            if self._axis_error[k]:
                raise StartupError(
                    f"node {spec.node_id} ({spec.name}): axis error 0x"
                    f"{int(self._axis_error[k]):08X} "
                    f"{error_names(int(self._axis_error[k]))}; clear it first"
                )
            self._send(k, Cmd.SET_LIMITS, proto.SET_LIMITS.pack(*self.limits))
            self._send(
                k,
                Cmd.SET_CONTROLLER_MODE,
                proto.SET_CONTROLLER_MODE.pack(
                    proto.ControlMode.POSITION, proto.InputMode.PASSTHROUGH
                ),
            )

    async def shutdown(self, timeout_s: float = 1.0) -> None:
        """Every axis to IDLE, confirmed by heartbeat or the timeout."""
        self.request(PowerTarget.DISABLED)
        self._apply_targets()
        end = self.clock() + timeout_s
        while self.clock() < end and not self.reached(PowerTarget.DISABLED):
            await asyncio.sleep(0.005)
