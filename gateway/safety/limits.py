"""Monitor thresholds per cable, from the profile (``winch.monitors``) and tension boxes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gateway.profile.schema import Robot


@dataclass(frozen=True, slots=True)
class MonitorLimits:
    """(N,) arrays in cable order."""

    names: tuple[str, ...]
    t_min_N: np.ndarray
    t_max_N: np.ndarray
    tension_margin_N: np.ndarray
    snag_margin_N: np.ndarray
    slip_m: np.ndarray
    loadcell_torque_N: np.ndarray
    loadcell_range_N: np.ndarray
    creep_warn_m_per_s: np.ndarray
    fk_residual_m: np.ndarray
    level_wind_error_m: np.ndarray
    """Largest level-wind following error: layering fraction × groove pitch."""
    wfw_margin_warn_N: float

    @classmethod
    def from_profile(cls, robot: Robot) -> MonitorLimits:
        cables = robot.cables
        m = [c.winch.monitors for c in cables]

        def arr(values: list[float]) -> np.ndarray:
            return np.array(values, dtype=float)

        return cls(
            names=tuple(c.name for c in cables),
            t_min_N=arr([c.tension_limits_N[0] for c in cables]),
            t_max_N=arr([c.tension_limits_N[1] for c in cables]),
            tension_margin_N=arr([x.tension_margin_N for x in m]),
            snag_margin_N=arr([x.snag_margin_N for x in m]),
            slip_m=arr([x.slip_m for x in m]),
            loadcell_torque_N=arr([x.loadcell_torque_disagreement_N for x in m]),
            loadcell_range_N=arr([c.winch.load_cell_range_N for c in cables]),
            creep_warn_m_per_s=arr([x.creep_warn_m_per_h / 3600.0 for x in m]),
            fk_residual_m=arr([x.fk_residual_m for x in m]),
            level_wind_error_m=arr(
                [
                    c.winch.monitors.layering_fraction_of_pitch * c.winch.groove_pitch_m
                    for c in cables
                ]
            ),
            wfw_margin_warn_N=robot.control.wfw_margin_warn_N,
        )
