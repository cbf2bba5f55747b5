"""Setpoints (SI) → the fields their frames carry, repaired where they cannot be sent.

One rule for every protocol: position·scale (rounded to counts and clamped to i32 where
the field is an integer) and τ_ff·scale rounded and clamped to i16; a non-finite pair
keeps the axis' last values. Each repair is an event (``setpoint_invalid``,
``setpoint_saturated``), never an exception in the tick.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from drivers.driver import Setpoints
from drivers.feedback import EventLog

I16_MAX = 32767
I32_MAX = 2**31 - 1


@njit(cache=True)
def _to_fields(
    position: np.ndarray,
    position_scale: np.ndarray,
    torque_ff_Nm: np.ndarray,
    torque_scale: np.ndarray,
    integer_position: bool,
    last_positions: np.ndarray,
    last_torques: np.ndarray,
    positions: np.ndarray,
    torques: np.ndarray,
    raw: np.ndarray,
) -> bool:
    """The fields of M axes, in place; raw (2, M) the scaled values before repair; last_*
    become what is sent. True when nothing needed repair."""
    clean = True
    for k in range(position.size):
        value = position[k] * position_scale[k]
        if integer_position:
            value = np.rint(value)
        torque = np.rint(torque_ff_Nm[k] * torque_scale[k])
        raw[0, k], raw[1, k] = value, torque
        if not (math.isfinite(value) and math.isfinite(torque)):
            clean = False
            positions[k], torques[k] = last_positions[k], last_torques[k]
            continue
        if (integer_position and abs(value) > I32_MAX) or abs(torque) > I16_MAX:
            clean = False
        if integer_position:
            value = min(max(value, -I32_MAX), I32_MAX)
        positions[k] = value
        torques[k] = int(min(max(torque, -I16_MAX), I16_MAX))
        last_positions[k], last_torques[k] = positions[k], torques[k]
    return clean


class SetpointFields:
    """The position and torque fields of M axes, encoded anew every tick."""

    def __init__(
        self,
        position_scale: np.ndarray,
        torque_scale: np.ndarray,
        events: EventLog,
        units: tuple[str, str],
        integer_position: bool = True,
    ) -> None:
        """``position_scale`` (M,) field units per SI unit, ``torque_scale`` (M,) per N·m,
        ``units`` the names of the two field units (for the events)."""
        m = position_scale.size
        self.position_scale = np.asarray(position_scale, dtype=float)
        self.torque_scale = np.asarray(torque_scale, dtype=float)
        self.events = events
        self.units = units
        self.integer_position = integer_position
        kind = np.int64 if integer_position else np.float64
        self.positions = np.zeros(m, dtype=kind)
        self.torques = np.zeros(m, dtype=np.int64)
        self._last = (np.zeros(m, dtype=kind), np.zeros(m, dtype=np.int64))
        self._raw = np.zeros((2, m))
        self.position_counts = self.position_scale if integer_position else np.zeros(m)
        """(M,) counts per SI unit of each position field (0: not rounded to counts)."""
        self.encode(Setpoints.zeros(m))  # loads the compiled code now, not in a tick

    def encode(self, sp: Setpoints) -> tuple[list, list[int]]:
        """This tick's position and torque fields (python numbers, ready to pack)."""
        if not _to_fields(
            sp.position,
            self.position_scale,
            sp.torque_ff_Nm,
            self.torque_scale,
            self.integer_position,
            *self._last,
            self.positions,
            self.torques,
            self._raw,
        ):
            self._report()
        return self.positions.tolist(), self.torques.tolist()

    def _report(self) -> None:
        position_unit, torque_unit = self.units
        raw_positions, raw_torques = self._raw.tolist()
        for k in range(self.positions.size):
            position, torque = raw_positions[k], raw_torques[k]
            if not (math.isfinite(position) and math.isfinite(torque)):
                self.events.add(
                    k,
                    "setpoint_invalid",
                    f"non-finite setpoint (position {position} {position_unit}, torque "
                    f"{torque} {torque_unit}): last value kept",
                )
            elif self.positions[k] != position or self.torques[k] != torque:
                self.events.add(
                    k,
                    "setpoint_saturated",
                    f"position {position:.6g} {position_unit}, torque {torque:.0f} "
                    f"{torque_unit} outside the frame's fields: clamped",
                )
