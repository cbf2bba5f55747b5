"""The emulated robot on its buses: plant, sensors and one CiA 402 node per axis.

Each bus of the profile gets an endpoint here (the same URL the gateway opens, so they
meet on the wire) and a :class:`~simhw.nodes.network.SimNetwork`; each cable gets a winch
node and a level-wind node at the profile's node ids. The physics advances on its own timer
in the event loop; with a :class:`gateway.clock.LockstepLoop` and ``inproc:`` buses the
whole run is deterministic for a seed.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable, Sequence

import can
import numpy as np

from drivers.bus import open_bus
from drivers.inproc import InProcessBus
from drivers.protocol.cia402 import SYNC_ID, Obj, PowerState
from gateway.profile.schema import Robot
from gateway.robot import RobotModel
from simhw.faults import (
    BusOff,
    CableBreak,
    CableTemperature,
    Creep,
    DriveFault,
    EncoderJump,
    EncoderStuck,
    Fault,
    FrameDelay,
    FrameDrop,
    LevelWindDrift,
    LevelWindStall,
    LoadCellDead,
    LoadCellDrift,
    LoadCellOffset,
    LoadCellStuck,
    MotorOverTemperature,
    NodeSilent,
    Payload,
    ScenarioError,
    Slip,
    Snag,
    check_targets,
)
from simhw.nodes.drive import DriveNode, od_key
from simhw.nodes.network import SimNetwork
from simhw.physics.plant import Plant, PlantParams
from simhw.physics.sensors import (
    DRUM,
    LEVEL_WIND,
    LOADCELL,
    MOTOR,
    TEMPERATURE,
    TORQUE,
    VELOCITY,
    Sensors,
)
from simhw.physics.truth import Truth

#: Motor winding temperature at which a drive trips (EMCY 0x4310).
OVER_TEMPERATURE_C = 120.0
THERMAL_CHECK_STEPS = 5
"""The windings are checked against :data:`OVER_TEMPERATURE_C` every this many physics
steps (≤ 10 ms, a drive's thermal protection trips within that; their ~600 s thermal time
constant moves them millikelvin meanwhile), not every step."""

_ENABLED = PowerState.OPERATION_ENABLED
_POSITION = od_key(Obj.POSITION_ACTUAL)
_TORQUE = od_key(Obj.TORQUE_ACTUAL)
_DRUM = od_key(Obj.DRUM_ENCODER)
_LOAD = od_key(Obj.LOAD_CELL_MN)
_VELOCITY = od_key(Obj.VELOCITY_ACTUAL)
_TEMPERATURE = od_key(Obj.MOTOR_TEMPERATURE)


class Emulator:
    """A software robot answering on CAN like real winch drives."""

    def __init__(
        self,
        robot: Robot,
        seed: int = 0,
        truth: Truth | None = None,
        params: PlantParams | None = None,
        physics_rate_hz: float | None = None,
    ) -> None:
        self.robot = robot
        self.model = RobotModel.from_profile(robot)
        self.truth = truth if truth is not None else Truth.draw(self.model, seed)
        self.plant = Plant(self.model, self.truth, params)
        self.sensors = Sensors(self.plant, seed)
        self.dt = 1.0 / (physics_rate_hz or max(robot.can.cycle_rate_hz, 500.0))
        self._loop: asyncio.AbstractEventLoop | None = None
        self.buses: dict[str, can.BusABC] = {}
        self.networks: dict[str, SimNetwork] = {}
        self._notifiers: list[can.Notifier] = []
        for bus in robot.can.buses:
            fd = bus.data_bitrate is not None
            endpoint = open_bus(bus.url, fd=fd)
            self.buses[bus.name] = endpoint
            network = SimNetwork(endpoint, self.now, fd)
            network.subscribe(SYNC_ID, self._on_sync)  # before the nodes: the world first
            self.networks[bus.name] = network
        eds = robot.can.eds
        self.winch_nodes = [
            DriveNode(self.networks[c.can.bus], c.can.node_id, eds, c.name) for c in robot.cables
        ]
        self._indexed_winch_nodes = list(enumerate(self.winch_nodes))
        self.level_wind_nodes = [
            DriveNode(self.networks[c.can.bus], c.can.level_wind_node_id, eds, f"{c.name}.lw")
            for c in robot.cables
        ]
        self._all_nodes = self.winch_nodes + self.level_wind_nodes
        self._nodes_due_s = -math.inf
        """When a node's :meth:`DriveNode.update` may next act (−∞: ask them again)."""
        for node in self._all_nodes:
            node.wake = self._wake_nodes
        winches = [c.winch for c in robot.cables]
        self._lw_scale = np.array(
            [w.level_wind_lead_m / (1 << w.level_wind_encoder_bits) for w in winches]
        )
        self._rad_per_count = (2 * math.pi / self.sensors.motor_cpr).tolist()
        self._motor_offset = self.truth.motor_encoder_offset_rad.tolist()
        self._ff_per_permille = (self.plant.rated_torque / 1000.0).tolist()
        n = len(winches)
        self._commands = (
            np.zeros(n, dtype=bool),
            np.zeros(n),
            np.zeros(n),
            np.zeros(n, dtype=bool),
            np.zeros(n),
            np.zeros(n),
        )
        """The plant command's arrays (N,): new, target, feed-forward, enabled, period,
        start."""
        self._hold: list[float | None] = [None] * len(winches)
        self._seen: list[PowerState | None] = [None] * len(winches)
        """Per winch node, the power state its command was last taken in."""
        self._seen_level_wind: list[tuple[int, PowerState]] = []
        """Per level-wind node, the target and power state it was last commanded with."""
        self._timer: asyncio.TimerHandle | None = None
        self.steps = 0
        self._thermal_check_at = 0
        """The physics step at or after which the windings are checked next."""
        self.fault_log: list[tuple[float, Fault, bool]] = []
        """(loop time, fault, applied or reverted) of every fault, in order."""
        self.fault_observers: list[Callable[[float, Fault, bool], None]] = []
        """Called with each entry of :attr:`fault_log` as it is made (e.g. a recorder)."""

    def now(self) -> float:
        return self._loop.time() if self._loop is not None else 0.0

    @property
    def nodes(self) -> list[DriveNode]:
        return list(self._all_nodes)

    def start(self, loop: asyncio.AbstractEventLoop) -> None:
        """Attach to the buses and start the physics timer (call from the loop's thread)."""
        self._loop = loop
        for k, (name, endpoint) in enumerate(self.buses.items()):
            network = self.networks[name]
            network.loop = loop
            network.now = loop.time
            network.rng = np.random.default_rng([self.truth.seed, k])
            if isinstance(endpoint, InProcessBus):
                endpoint.set_callback(network.on_raw, loop, raw=True)
            else:
                self._notifiers.append(can.Notifier(endpoint, [network.on_frame], loop=loop))
        self._publish()
        self._next = loop.time() + self.dt
        self._timer = loop.call_at(self._next, self._tick)

    def stop(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
        for network in self.networks.values():
            network.stopped = True
        for notifier in self._notifiers:
            notifier.stop()
        for endpoint in self.buses.values():
            endpoint.shutdown()

    # ---- the physics tick ---------------------------------------------------------------

    def _tick(self) -> None:
        self._advance(self.now())
        self._timer = self._loop.call_at(self._next, self._tick)

    def _wake_nodes(self) -> None:
        self._nodes_due_s = -math.inf

    def _on_sync(self, can_id: int, data: bytes, timestamp: float) -> None:
        """Before the drives answer a SYNC: the physics up to its arrival. A busy process
        runs the physics timer late (a real-time loop shared with the cycle); without this
        the drives would answer from a world that lags, and their setpoints would pile up
        for it. In lockstep every step before the SYNC has run: nothing to do."""
        if self._loop is not None and self._next < timestamp:
            self._advance(timestamp - 1e-9)

    def _advance(self, until: float) -> None:
        """Every physics step whose grid time is at or before ``until``, then the readings.
        Heartbeats and the drives' timers run on the loop's clock, the physics on its own
        grid: a command that came after a step's grid time belongs to the next step."""
        now = self.now()
        for network in self.networks.values():
            network.fire_due(now)
        if now >= self._nodes_due_s - 1e-9:  # a fault reaction ends, a heartbeat is late
            for node in self._all_nodes:
                node.update(now)
            self._nodes_due_s = min(node.due_s() for node in self._all_nodes)
        if self._next > until:
            return
        if self.steps >= self._thermal_check_at:  # ~600 s thermal time constant
            self._thermal_check_at = self.steps + THERMAL_CHECK_STEPS
            temperature = self.plant.state.temperature_C
            if temperature.max() > OVER_TEMPERATURE_C:
                for node, degrees in zip(self.winch_nodes, temperature.tolist(), strict=True):
                    if degrees > OVER_TEMPERATURE_C:
                        node.fault(0x4310, 0x09, b"\x00")
        while self._next <= until:
            self._command(self._next)
            self.plant.step(self.dt)
            self.steps += 1
            self._next += self.dt
        self._publish()

    def _command(self, now: float) -> None:
        """Each winch node's CSP targets, handed to the plant in order as its time reaches
        them: the drive interpolates each over 0x60C2 (default the physics step) from its
        SYNC on (stamped at arrival, so SYNCs the loop handled late, together, still each
        begin where they came); a power state that stops the servo takes effect now. The
        step at loop time ``now`` covers [now − dt, now]: loop time τ is plant time
        τ − origin, and a SYNC at or before ``now`` has begun by the step's end."""
        plant = self.plant
        plant_now = plant.state.time_s
        origin = now - self.dt - plant_now
        new, target, ff, enabled, period, start = self._commands
        states = [node.state for node in self.winch_nodes]  # mostly those of the last step
        if states != self._seen:
            self._take_power_states(states, plant_now)
        enabled_state = _ENABLED
        candidates = self._indexed_winch_nodes
        while candidates:  # the next begun setpoint of every enabled axis, round by round
            due = [
                (i, node)
                for i, node in candidates
                if node.setpoints and node.setpoints[0][0] <= now and node.state is enabled_state
            ]
            if not due:
                break
            new[:] = False
            for i, node in due:
                sync_s, counts, torque = node.setpoints.popleft()
                target[i] = counts * self._rad_per_count[i] - self._motor_offset[i]
                ff[i] = torque * self._ff_per_permille[i]
                period[i] = node.interpolation_period_s or self.dt
                start[i] = sync_s - origin
                new[i] = True
            enabled[new] = True
            plant.command(target, ff, enabled, period, start, new)
            candidates = [(i, node) for i, node in due if node.setpoints]  # the rest wait
        lw = [(n.target, n.state) for n in self.level_wind_nodes]
        if lw != self._seen_level_wind:  # a disabled axis holds where it was disabled
            self._seen_level_wind = lw
            enabled = np.array([state is _ENABLED for _, state in lw])
            target = np.array([target for target, _ in lw]) * self._lw_scale
            plant.command_level_wind(target, enabled)

    def _take_power_states(self, states: list[PowerState], plant_now: float) -> None:
        """The winch axes whose drive changed its power state: enabled ones follow their
        setpoints, a quick stop or fault reaction holds where the motor is, a disabled
        drive lets go (its brake holds)."""
        plant = self.plant
        new, target, ff, enabled, period, start = self._commands
        new[:] = False
        for i, (node, state) in enumerate(zip(self.winch_nodes, states, strict=True)):
            if state is self._seen[i]:
                continue
            self._seen[i] = state
            if state is _ENABLED:
                self._hold[i] = None
                continue  # its setpoints follow
            node.setpoints.clear()  # targets of before are not for a later enable
            if node.powered:  # quick stop or fault reaction: hold where it is
                if self._hold[i] is not None:
                    continue
                self._hold[i] = target[i] = float(plant.state.motor_rad[i])
                ff[i], enabled[i] = 0.0, True
            else:
                self._hold[i] = None
                target[i], ff[i], enabled[i] = 0.0, 0.0, False
            period[i], start[i], new[i] = self.dt, plant_now, True
        plant.command(target, ff, enabled, period, start, new)

    def _publish(self) -> None:
        """Sensor readings into the objects the TPDOs carry."""
        table = self.sensors.read().table.tolist()
        rows = zip(
            self.winch_nodes,
            table[MOTOR],
            table[TORQUE],
            table[DRUM],
            table[LOADCELL],
            table[VELOCITY],
            table[TEMPERATURE],
            strict=True,
        )
        for node, motor, torque, drum, load, velocity, temperature in rows:
            v = node.values
            v[_POSITION] = motor
            v[_TORQUE] = torque
            v[_DRUM] = drum
            v[_LOAD] = load
            v[_VELOCITY] = velocity
            v[_TEMPERATURE] = temperature
        for node, position in zip(self.level_wind_nodes, table[LEVEL_WIND], strict=True):
            node.values[_POSITION] = position  # its unmeasured torque maps as 0

    # ---- fault injection ----------------------------------------------------------------

    def inject(self, fault: Fault, at: float | None = None, duration: float | None = None) -> None:
        """Apply ``fault`` ``at`` seconds from now (default its ``at_s``), and revert it after
        ``duration`` (default its ``duration_s``; None: it stays)."""
        self.check_fault(fault)
        loop = self._loop
        if loop is None:
            raise RuntimeError("start the emulator before injecting faults")
        delay = fault.at_s if at is None else at
        hold = fault.duration_s if duration is None else duration
        loop.call_later(delay, self._apply, fault, True)
        if hold is not None:
            loop.call_later(delay + hold, self._apply, fault, False)

    def check_fault(self, fault: Fault) -> None:
        """Raise :class:`~simhw.faults.ScenarioError` if the fault names a cable, axis or bus
        this robot does not have."""
        check_targets(
            fault,
            [c.name for c in self.robot.cables],
            [n.name for n in self.nodes],
            list(self.buses),
        )
        dim = self.plant.pattern.dim
        force = (fault.force_N or fault.force_weights) if isinstance(fault, Snag) else None
        if force is not None and len(force) != dim:
            raise ScenarioError(
                f"snag: the force has {len(force)} components, the "
                f"{self.plant.pattern.value} platform has {dim} translation axes"
            )

    def inject_all(self, faults: Sequence[Fault]) -> None:
        """Check every fault's targets, then apply each on its schedule (nothing runs if
        one is wrong)."""
        for fault in faults:
            self.check_fault(fault)
        for fault in faults:
            self.inject(fault)

    def _apply(self, fault: Fault, on: bool) -> None:
        names = [c.name for c in self.robot.cables]
        cable = getattr(fault, "cable", None)
        i = names.index(cable) if cable is not None else -1
        plant, pf, sf = self.plant, self.plant.faults, self.sensors.faults
        now = self.now()
        self.fault_log.append((now, fault, on))
        for observer in self.fault_observers:
            observer(now, fault, on)
        match fault:
            case CableBreak():
                pf.broken[i] = on
            case Slip():
                if on:
                    pf.pending_slip_rad[i] += fault.amount_m / plant.length_per_rad()[i]
            case Creep():
                pf.creep_m_per_s[i] = fault.rate_m_per_h / 3600.0 if on else 0.0
            case LoadCellOffset():
                sf.loadcell_offset_N[i] = fault.offset_N if on else 0.0
            case LoadCellDrift():
                sf.loadcell_drift_N_s[i] = fault.rate_N_per_s if on else 0.0
                sf.drift_since_s[i] = plant.state.time_s
            case LoadCellStuck():
                sf.loadcell_stuck[i] = on
            case LoadCellDead():
                sf.loadcell_dead[i] = on
            case EncoderStuck():
                stuck = (
                    sf.motor_encoder_stuck if fault.encoder == "motor" else sf.drum_encoder_stuck
                )
                stuck[i] = on
            case EncoderJump():
                jump = (
                    sf.motor_encoder_jump_rad
                    if fault.encoder == "motor"
                    else sf.drum_encoder_jump_rad
                )
                jump[i] += fault.jump_rad if on else -fault.jump_rad
            case LevelWindDrift():
                pf.level_wind_drift_m_s[i] = fault.rate_m_s if on else 0.0
            case LevelWindStall():
                pf.level_wind_stalled[i] = on
            case Payload():
                mass = fault.mass(plant.model.mass_kg)
                plant.carry(mass if on else -mass)
            case Snag():
                model = self.plant.model
                g = float(np.linalg.norm(model.gravity_m_s2))
                force = np.asarray(fault.force(model.mass_kg, g), dtype=float)
                pf.external_force_N = pf.external_force_N + (force if on else -force)
            case MotorOverTemperature():
                if on:
                    plant.state.temperature_C[i] = fault.temperature_C
            case DriveFault():
                if on:
                    self._node(fault.axis).fault(fault.error_code)
            case NodeSilent():
                node = self._node(fault.axis)
                node.silent = on
                muted = node.network.muted
                (muted.add if on else muted.discard)(0x700 + node.node_id)
            case FrameDrop():
                self.networks[fault.bus].drop_probability = fault.probability if on else 0.0
            case FrameDelay():
                self.networks[fault.bus].delay_s = fault.delay_s if on else 0.0
            case CableTemperature():
                temperature = fault.temperature_C if on else plant.params.ambient_C
                if fault.cable is None:
                    plant.cable_temperature_C = np.full(len(names), temperature)
                else:
                    plant.cable_temperature_C = plant.cable_temperature_C.copy()
                    plant.cable_temperature_C[i] = temperature
            case BusOff():
                network = self.networks[fault.bus]
                if on:
                    network.go_bus_off()
                else:
                    network.bus_off = False

    def _node(self, axis: str) -> DriveNode:
        return next(n for n in self.nodes if n.name == axis)
