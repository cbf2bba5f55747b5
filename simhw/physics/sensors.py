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

import numpy as np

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


@dataclass(frozen=True, slots=True)
class Readings:
    """One sample of every sensor, (N,) arrays of integers as the drives send them."""

    motor_counts: np.ndarray
    motor_velocity_counts_s: np.ndarray
    drum_counts: np.ndarray
    loadcell_mN: np.ndarray
    torque_permille: np.ndarray
    temperature_dC: np.ndarray
    level_wind_counts: np.ndarray


def _wrap_i32(values: np.ndarray) -> np.ndarray:
    return ((values.astype(np.int64) + 2**31) % 2**32 - 2**31).astype(np.int64)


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
        self.loadcell_noise_N = loadcell_noise_N
        self.torque_noise_Nm = torque_noise_fraction * plant.rated_torque
        z, f = np.zeros(n), np.zeros(n, dtype=bool)
        self.faults = SensorFaults(
            z.copy(), z.copy(), f.copy(), f.copy(), f.copy(), f.copy(), z.copy(), z.copy(), z.copy()
        )
        self._last: Readings | None = None

    def read(self) -> Readings:
        p, f, truth = self.plant, self.faults, self.plant.truth
        s = p.state
        n = p.model.n_cables
        motor = s.motor_rad + truth.motor_encoder_offset_rad + f.motor_encoder_jump_rad
        drum = s.drum_rad + truth.drum_encoder_offset_rad + f.drum_encoder_jump_rad
        motor_counts = _wrap_i32(np.floor(motor * self.motor_cpr / (2 * math.pi)))
        drum_counts = _wrap_i32(np.floor(drum * self.drum_cpr / (2 * math.pi)))
        velocity = np.rint(p.motor_rate_mid * self.motor_cpr / (2 * math.pi)).astype(np.int64)
        drift = f.loadcell_drift_N_s * np.maximum(s.time_s - f.drift_since_s, 0.0)
        load = (
            p.winch_tension_N
            + f.loadcell_offset_N
            + drift
            + self.rng.normal(0.0, self.loadcell_noise_N, n)
        )
        load = np.clip(load, -self.loadcell_range, self.loadcell_range)
        load = np.where(f.loadcell_dead, 0.0, load)
        loadcell = np.rint(load * 1000.0).astype(np.int64)
        torque = p.motor_torque_Nm + self.rng.normal(0.0, 1.0, n) * self.torque_noise_Nm
        torque_pm = np.clip(np.rint(torque / p.rated_torque * 1000.0), -32767, 32767)
        lw = np.floor(s.level_wind_m / self.lw_lead * self.lw_cpr).astype(np.int64)
        readings = Readings(
            motor_counts,
            velocity,
            drum_counts,
            loadcell,
            torque_pm.astype(np.int64),
            np.rint(s.temperature_C * 10).astype(np.int64),
            lw,
        )
        last = self._last
        if last is not None and (
            f.loadcell_stuck.any() or f.motor_encoder_stuck.any() or f.drum_encoder_stuck.any()
        ):
            readings = Readings(
                np.where(f.motor_encoder_stuck, last.motor_counts, readings.motor_counts),
                readings.motor_velocity_counts_s,
                np.where(f.drum_encoder_stuck, last.drum_counts, readings.drum_counts),
                np.where(f.loadcell_stuck, last.loadcell_mN, readings.loadcell_mN),
                readings.torque_permille,
                readings.temperature_dC,
                readings.level_wind_counts,
            )
        self._last = readings
        return readings
