"""The seam between the control cycle and the drives (one interface, several protocols).

Axes are numbered in one order for the whole robot: the winch axes in cable order, then the
level-wind axes in cable order. Positions are SI at the axis: drum angle (rad) for a winch,
carriage travel (m) for a level-wind. Drivers convert to and from counts.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from enum import StrEnum
from typing import NamedTuple, Protocol

import numpy as np


@dataclass(frozen=True, slots=True)
class DriveSpec:
    """What a driver needs to know about one axis: where it is and how to scale it."""

    name: str
    bus: str
    node_id: int
    winch: bool
    motor_turns_per_unit: float
    """Motor turns per drum radian (gear ratio / 2π) or per metre of carriage (1 / lead)."""
    motor_counts_per_turn: int
    drum_counts_per_rad: float
    """Drum absolute encoder counts per drum radian (winch only, else 0)."""
    rated_torque_Nm: float

    @property
    def counts_per_unit(self) -> float:
        """Motor encoder counts per drum radian or per metre of carriage."""
        return self.motor_turns_per_unit * self.motor_counts_per_turn

    @classmethod
    def for_winch(
        cls,
        name: str,
        bus: str,
        node_id: int,
        motor_bits: int,
        gear_ratio: float,
        drum_bits: int,
        rated_torque_Nm: float,
    ) -> DriveSpec:
        return cls(
            name,
            bus,
            node_id,
            True,
            gear_ratio / (2 * math.pi),
            1 << motor_bits,
            (1 << drum_bits) / (2 * math.pi),
            rated_torque_Nm,
        )

    @classmethod
    def for_level_wind(
        cls,
        name: str,
        bus: str,
        node_id: int,
        motor_bits: int,
        lead_m: float,
        rated_torque_Nm: float,
    ) -> DriveSpec:
        return cls(name, bus, node_id, False, 1.0 / lead_m, 1 << motor_bits, 0.0, rated_torque_Nm)


class PowerTarget(StrEnum):
    """What the power state machine should reach (CiA 402 names)."""

    DISABLED = "switch_on_disabled"
    SWITCHED_ON = "switched_on"
    ENABLED = "operation_enabled"
    QUICK_STOP = "quick_stop_active"


@dataclass(slots=True)
class Setpoints:
    """Per axis (M,): position (rad or m) and torque feed-forward (N·m at the motor)."""

    position: np.ndarray
    torque_ff_Nm: np.ndarray

    @classmethod
    def zeros(cls, n_axes: int) -> Setpoints:
        return cls(np.zeros(n_axes), np.zeros(n_axes))


class Feedback(NamedTuple):
    """One tick's view of every axis, arrays (M,). NaN where an axis has no such sensor.

    fresh: the main feedback frame arrived this tick; fresh_aux: the drum-encoder/load-cell
    frame (winches) arrived this tick; age_s: time since the SYNC the main frame last
    answered.
    """

    time_s: float
    sync_counter: int
    statusword: np.ndarray
    state: np.ndarray
    position: np.ndarray
    torque_Nm: np.ndarray
    drum_angle_rad: np.ndarray
    tension_N: np.ndarray
    velocity: np.ndarray
    error_code: np.ndarray
    fresh: np.ndarray
    fresh_aux: np.ndarray
    age_s: np.ndarray
    missing_frames: int


@dataclass(frozen=True, slots=True)
class DriveEvent:
    """Something a drive or the link to it did: ``kind`` e.g. heartbeat_lost, emcy,
    state_timeout, nmt_state, missing_frames, setpoint_saturated."""

    axis: str
    node_id: int
    kind: str
    detail: str
    time_s: float


class StartupError(RuntimeError):
    """A drive could not be configured; the message names node, object and reason."""


class WinchDriver(Protocol):
    """What the cycle uses, whatever the protocol on the wire."""

    specs: list[DriveSpec]
    position_counts: np.ndarray
    """(M,) counts per unit the position setpoints are rounded to on the wire (0: none)."""

    async def start_up(self, period_s: float, timeout_s: float) -> None: ...

    def request(
        self, target: PowerTarget, axes: list[int] | None = None, reset_faults: bool = False
    ) -> None: ...

    def reached(self, target: PowerTarget, axes: list[int] | None = None) -> bool:
        """Every given axis (default all) is in the state ``target`` asks for."""
        ...

    async def exchange(
        self, setpoints: Setpoints, deadline: float, sync_s: float | None = None
    ) -> Feedback:
        """Send ``setpoints`` and gather the answers until ``deadline``; ``sync_s`` is the
        slot of the cycle's time grid the exchange is for (default now, on the loop clock)."""
        ...

    def drain_events(self) -> list[DriveEvent]: ...

    async def shutdown(self, timeout_s: float) -> None: ...


async def first_feedback(
    driver: WinchDriver,
    setpoints: Setpoints,
    n_winches: int,
    next_sync: Callable[[], Awaitable[float]],
    period_s: float,
    timeout_s: float,
) -> tuple[Feedback, float]:
    """Exchange (``setpoints`` held) at each time ``next_sync`` waits for, until every axis
    has reported its position and each of the first ``n_winches`` its drum angle and
    tension: that feedback and the time its exchange was for. Raises StartupError naming
    the silent ones after ``timeout_s``."""
    loop = asyncio.get_running_loop()
    n, end = n_winches, loop.time() + timeout_s
    while True:
        sync_s = await next_sync()
        fb = await driver.exchange(setpoints, sync_s + 0.9 * period_s, sync_s)
        seen = np.isfinite(fb.position)
        seen[:n] &= np.isfinite(fb.drum_angle_rad[:n]) & np.isfinite(fb.tension_N[:n])
        if seen.all():
            return fb, sync_s
        if loop.time() > end:
            names = [s.name for s, ok in zip(driver.specs, seen, strict=True) if not ok]
            raise StartupError(
                f"no feedback within {timeout_s:g} s from {', '.join(names)} after start-up"
            )
