"""A profile's CAN side: frames per cycle and their budget, drive specs, the driver."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from drivers.bus import BusPort
from drivers.busload import BusBudget, FrameSpec, bus_budget
from drivers.cia402.master import Cia402Master, MasterSettings
from drivers.driver import DriveSpec, WinchDriver
from drivers.odrive.driver import OdriveDriver
from drivers.protocol import cia402, odrive
from gateway.profile.schema import Cable, CanTopology, Robot

#: ODrive heartbeats are sent every 100 ms by default.
ODRIVE_HEARTBEAT_PERIOD_S = 0.1


@dataclass(frozen=True, slots=True)
class DriveProtocol:
    """What the gateway needs of one drive protocol: the frames one cycle puts on a bus
    (for its budget) and the driver that speaks it (like python-can's interfaces: one
    interface, looked up by name)."""

    cycle_frames: Callable[[CanTopology, list[Cable], bool], list[FrameSpec]]
    """(topology, the bus's cables, FD) → the frames of one cycle on that bus."""
    driver: Callable[[CanTopology, dict[str, BusPort], list[DriveSpec]], WinchDriver]


def _cia402_frames(can: CanTopology, cables: list[Cable], fd: bool) -> list[FrameSpec]:
    nodes = [cia402.NodePlan(c.can.node_id, True) for c in cables]
    nodes += [cia402.NodePlan(c.can.level_wind_node_id, False) for c in cables]
    return cia402.cycle_frames(nodes, fd, can.slow_status_every)


def _cia402_driver(
    can: CanTopology, ports: dict[str, BusPort], specs: list[DriveSpec]
) -> WinchDriver:
    latency = can.feedback_latency_ticks
    if latency is None:
        latency = int(any(p.url.startswith("remote:") for p in ports.values()))
    settings = MasterSettings(
        heartbeat_period_s=can.heartbeat_period_s,
        slow_status_every=can.slow_status_every,
        feedback_latency_ticks=latency,
    )
    return Cia402Master(ports, specs, can.eds, settings)


def _odrive_frames(can: CanTopology, cables: list[Cable], fd: bool) -> list[FrameSpec]:
    ids = [c.can.node_id for c in cables] + [c.can.level_wind_node_id for c in cables]
    every = max(1, round(ODRIVE_HEARTBEAT_PERIOD_S * can.cycle_rate_hz))
    return odrive.cycle_frames(ids, every)


def _odrive_driver(
    can: CanTopology, ports: dict[str, BusPort], specs: list[DriveSpec]
) -> WinchDriver:
    return OdriveDriver(ports, specs, heartbeat_period_s=can.heartbeat_period_s)


PROTOCOLS: dict[str, DriveProtocol] = {
    "cia402": DriveProtocol(_cia402_frames, _cia402_driver),
    "odrive": DriveProtocol(_odrive_frames, _odrive_driver),
}
"""Every protocol a profile may name in ``can.protocol``."""


def bus_budgets(robot: Robot) -> list[BusBudget]:
    """One budget per bus of a resolved profile (node ids and buses filled in)."""
    can = robot.can
    protocol = PROTOCOLS[can.protocol]
    budgets = []
    for bus in can.buses:
        cables = [c for c in robot.cables if c.can.bus == bus.name]
        frames = protocol.cycle_frames(can, cables, bus.data_bitrate is not None)
        budgets.append(
            bus_budget(
                bus.name,
                frames,
                can.cycle_rate_hz,
                can.max_bus_share,
                bus.bitrate,
                bus.data_bitrate,
            )
        )
    return budgets


ANSWER_MARGIN = 1.25
"""The wait for a SYNC's answers covers this many times the worst-case wire time of one
cycle's frames on the busiest bus (RPDOs, SYNC and answers back to back, plus the drives'
turnaround)."""


def answer_window_s(robot: Robot, period_s: float) -> float:
    """How long after it sends its SYNC a tick waits at least for the answers (s): a tick
    that starts late still hears every drive (a window measured from the deadline alone
    shrank to nothing on a slow machine, and the last frames on the wire — the level winds'
    — went missing tick after tick until ``feedback_missing``); at most 0.9 of the period."""
    wire = max((b.time_per_cycle_s for b in bus_budgets(robot)), default=0.0)
    return min(0.9 * period_s, ANSWER_MARGIN * wire)


def drive_specs(robot: Robot) -> list[DriveSpec]:
    """Winch axes in cable order, then level-wind axes in cable order (resolved profile)."""
    winches = [
        DriveSpec.for_winch(
            c.name,
            c.can.bus,
            c.can.node_id,
            c.winch.motor_encoder_bits,
            c.winch.gear_ratio,
            c.winch.drum_encoder_bits,
            c.winch.rated_torque_Nm,
        )
        for c in robot.cables
    ]
    level_winds = [
        DriveSpec.for_level_wind(
            f"{c.name}.lw",
            c.can.bus,
            c.can.level_wind_node_id,
            c.winch.level_wind_encoder_bits,
            c.winch.level_wind_lead_m,
            c.winch.level_wind_rated_torque_Nm,
        )
        for c in robot.cables
    ]
    return winches + level_winds


def make_driver(robot: Robot, ports: dict[str, BusPort]) -> WinchDriver:
    """The driver of the profile's protocol over already opened ports (one per bus)."""
    return PROTOCOLS[robot.can.protocol].driver(robot.can, ports, drive_specs(robot))


def bus_list(robot: Robot) -> list[tuple[str, str, bool]]:
    """(name, url, fd) of every bus of the profile, for :func:`drivers.bus.open_ports`."""
    return [(b.name, b.url, b.data_bitrate is not None) for b in robot.can.buses]


def with_urls(robot: Robot, urls: list[str]) -> Robot:
    if len(urls) != len(robot.can.buses):
        raise ValueError(
            f"--can: the profile has {len(robot.can.buses)} bus(es) "
            f"({', '.join(b.name for b in robot.can.buses)}), got {len(urls)} URL(s)"
        )
    buses = [b.model_copy(update={"url": u}) for b, u in zip(robot.can.buses, urls, strict=True)]
    return robot.model_copy(update={"can": robot.can.model_copy(update={"buses": buses})})


def with_rate(robot: Robot, rate_hz: float) -> Robot:
    """The profile at another cycle rate (SYNC period, drive interpolation period)."""
    return robot.model_copy(
        update={"can": robot.can.model_copy(update={"cycle_rate_hz": float(rate_hz)})}
    )
