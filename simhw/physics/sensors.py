"""What the drives measure, with the imperfections of real sensors.

* motor encoder: ⌊(θ_m + offset)·2^b/2π⌋ counts, an i32 that wraps;
* drum absolute encoder: ⌊(θ_d + offset)·2^b/2π⌋ counts (multi-turn), at the drum shaft;
* load cell at the winch (after the routing): T_winch + offset + drift·t + N(0, σ),
  saturating at ± its range; faults: stuck (holds its last value), dead (reads 0);
* motor torque estimate: applied torque + N(0, σ) (from the drive's current loop);
* level-wind carriage: its motor encoder through the lead screw;
* motor temperature (0.1 °C), from the plant's thermal model.

Noise is drawn from one seeded generator, so a run is repeatable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numba import njit

from simhw.physics import kernel as kn
from simhw.physics.plant import Plant


@dataclass
class SensorFaults:
    loadcell_offset_N: np.ndarray
    loadcell_drift_N_s: np.ndarray
    loadcell_stuck: np.ndarray
    loadcell_dead: np.ndarray
    motor_encoder_stuck: np.ndarray
    drum_encoder_stuck: np.ndarray
    motor_encoder_jump_rad: np.ndarray
    drum_encoder_jump_rad: np.ndarray
    drift_since_s: np.ndarray = field(default_factory=lambda: np.zeros(0))


#: Rows of a readings table (7, N) of int64, as the drives send them.
READING_ROWS = (
    "motor_counts",
    "motor_velocity_counts_s",
    "drum_counts",
    "loadcell_mN",
    "torque_permille",
    "temperature_dC",
    "level_wind_counts",
)
MOTOR, VELOCITY, DRUM, LOADCELL, TORQUE, TEMPERATURE, LEVEL_WIND = range(len(READING_ROWS))


_NOISE_BLOCK = 256


class Readings(NamedTuple):
    """One sample of every sensor: the table (7, N), rows :data:`READING_ROWS`."""

    table: np.ndarray


@njit(cache=True)
def _wrap_i32(value: float) -> int:
    """An encoder count as its i32 register holds it (wrapping)."""
    return (int(value) + 2**31) % 2**32 - 2**31


@njit(cache=True)
def _sample(
    out: np.ndarray,
    last: np.ndarray,
    axes: np.ndarray,
    offsets: np.ndarray,
    faults: np.ndarray,
    stuck: np.ndarray,
    scales: np.ndarray,
    noise: np.ndarray,
    time_s: float,
) -> None:
    """Readings (7, N) into ``out``; ``last`` the previous ones (a stuck sensor repeats).
    axes: the plant's state table (rows of :mod:`simhw.physics.kernel`); offsets rows:
    motor, drum encoder zero (rad); faults rows: motor, drum jump (rad), load-cell offset
    (N), drift (N/s), drift since (s); stuck rows: load cell, motor, drum encoder, dead
    cell; scales rows: motor, drum, level-wind counts per unit, load-cell range (N),
    torque noise (N·m), rated torque, load-cell noise (N); noise (2, N) standard normal
    draws (load cell, torque)."""
    tau = 2.0 * math.pi
    for i in range(out.shape[1]):
        motor = axes[kn.MOTOR, i] + offsets[0, i] + faults[0, i]
        drum = axes[kn.DRUM, i] + offsets[1, i] + faults[1, i]
        out[MOTOR, i] = _wrap_i32(math.floor(motor * scales[0, i] / tau))
        out[DRUM, i] = _wrap_i32(math.floor(drum * scales[1, i] / tau))
        out[VELOCITY, i] = round(axes[kn.MOTOR_RATE_MID, i] * scales[0, i] / tau)
        drift = faults[3, i] * max(time_s - faults[4, i], 0.0)
        load = axes[kn.WINCH_TENSION, i] + faults[2, i] + drift + noise[0, i] * scales[6, i]
        load = min(max(load, -scales[3, i]), scales[3, i])
        out[LOADCELL, i] = 0 if stuck[3, i] else round(load * 1000.0)
        torque = axes[kn.MOTOR_TORQUE, i] + noise[1, i] * scales[4, i]
        out[TORQUE, i] = min(max(round(torque / scales[5, i] * 1000.0), -32767), 32767)
        out[TEMPERATURE, i] = round(axes[kn.TEMPERATURE, i] * 10.0)
        carriage = axes[kn.LEVEL_WIND, i] + axes[kn.LEVEL_WIND_OFFSET, i]  # its linear scale
        out[LEVEL_WIND, i] = math.floor(carriage * scales[2, i])
        if stuck[0, i]:
            out[LOADCELL, i] = last[LOADCELL, i]
        if stuck[1, i]:
            out[MOTOR, i] = last[MOTOR, i]
        if stuck[2, i]:
            out[DRUM, i] = last[DRUM, i]


class Sensors:
    """Samples a :class:`Plant` through its sensors (seeded noise, injectable faults)."""

    def __init__(
        self,
        plant: Plant,
        seed: int = 0,
        loadcell_noise_N: float = 0.3,
        torque_noise_fraction: float = 0.01,
    ) -> None:
        robot = plant.model.profile
        winches = [c.winch for c in robot.cables]
        n = plant.model.n_cables
        self.plant = plant
        self.rng = np.random.default_rng(seed)
        self.motor_cpr = np.array([1 << w.motor_encoder_bits for w in winches], dtype=float)
        self.drum_cpr = np.array([1 << w.drum_encoder_bits for w in winches], dtype=float)
        self.lw_cpr = np.array([1 << w.level_wind_encoder_bits for w in winches], dtype=float)
        self.lw_lead = np.array([w.level_wind_lead_m for w in winches])
        self.loadcell_range = np.array([w.load_cell_range_N for w in winches])
        self.torque_noise_Nm = torque_noise_fraction * plant.rated_torque
        # the faults' arrays are rows of two tables, which the compiled sampler reads whole
        self._fault_values = values = np.zeros((5, n))
        self._stuck = stuck = np.zeros((4, n), dtype=bool)
        self.faults = SensorFaults(
            loadcell_offset_N=values[2],
            loadcell_drift_N_s=values[3],
            loadcell_stuck=stuck[0],
            loadcell_dead=stuck[3],
            motor_encoder_stuck=stuck[1],
            drum_encoder_stuck=stuck[2],
            motor_encoder_jump_rad=values[0],
            drum_encoder_jump_rad=values[1],
            drift_since_s=values[4],
        )
        self._last: Readings | None = None
        self._offsets = np.array(
            [plant.truth.motor_encoder_offset_rad, plant.truth.drum_encoder_offset_rad]
        )
        self._scales = np.array(
            [
                self.motor_cpr,
                self.drum_cpr,
                self.lw_cpr / self.lw_lead,
                self.loadcell_range,
                self.torque_noise_Nm,
                plant.rated_torque,
                np.full(n, loadcell_noise_N),
            ]
        )
        self._noise = np.empty((0, 2, n))
        """Standard normal draws for the next samples, (S, 2, N), drawn S at a time (one
        draw of a (2, N) array costs as much as one of a few hundred): the stream, and so
        a seeded run, is the same as one draw per sample."""
        self._drawn = 0

    def read(self) -> Readings:
        p = self.plant
        n = p.model.n_cables
        if self._drawn == len(self._noise):
            self._noise = self.rng.standard_normal((_NOISE_BLOCK, 2, n))
            self._drawn = 0
        noise = self._noise[self._drawn]
        self._drawn += 1
        stuck = self._stuck
        if self._last is None:  # nothing to repeat yet
            stuck = stuck.copy()
            stuck[:3] = False
        out = np.empty((len(READING_ROWS), n), dtype=np.int64)
        last = self._last.table if self._last is not None else out
        _sample(
            out,
            last,
            p.axes,
            self._offsets,
            self._fault_values,
            stuck,
            self._scales,
            noise,
            p.state.time_s,
        )
        self._last = Readings(out)
        return self._last
