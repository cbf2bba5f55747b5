"""Monitor thresholds per cable, from the profile (``winch.monitors``), the tension boxes
and the physics of the band the cycle cannot avoid (DESIGN §4).

Tension-tracking band of cable i at tension t and length L (N):

    band_i = (e^{Σμθ_i} − 1)·t + 4·σ_cell,i + (EA_i / L)·δL_i

the capstan band of the routing (the load cell sits at the winch; near rest the friction's
direction is unknown, Euler–Eytelwein), the load cell's noise, and the stiffness times the
length error the cycle can hold in motion (``length_tracking_error_m``; only with more
cables than degrees of freedom: with N = dof a length error moves the platform and the
tensions follow statics). From it:

* slack below t_min − tension_margin (fixed: the cable's floor), and the commanded floor
  t_min + h_i with h_i = max(control.tension_headroom_N, band_i(t_min + h_i, L_home) − margin),
  so that a tracking error within the band never reaches the slack threshold;
* snag when t − t_desired > snag_margin + band_i(t_desired, L) (extra load beyond the band);
* load cell vs torque view apart by more than disagreement + 2·(e^{Σμθ} − 1)·t_desired (the
  two views sit on either side of the routing's friction band).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gateway.model.kinematics import inverse_kinematics
from gateway.robot import RobotModel
from gateway.safety.kernels import agreement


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
    capstan_fraction: np.ndarray
    """e^{Σμθ} − 1 of each routing."""
    noise_band_N: np.ndarray
    """4σ of each load cell."""
    stiffness_band_N_m: np.ndarray
    """EA·δL (N·m): over the cable length L, the stiffness part of the band."""
    headroom_N: np.ndarray
    """h_i: the commanded box is [t_min + h, t_max − h]."""
    axial_stiffness_N: np.ndarray
    """EA_i (N): a length step δ of a cable of length L changes its tension by EA·δ/L."""
    length_error_m: np.ndarray
    """δL_i, the length tracking error. Missed deadlines add none: the drives run their
    targets on and the cycle resumes from there (:meth:`gateway.cycle.Cycle._catch_up`),
    so their run-on is the command, not an error of it."""

    @classmethod
    def from_profile(cls, model: RobotModel) -> MonitorLimits:
        """The limits of ``model``'s profile."""
        robot = model.profile
        cables = robot.cables
        m = [c.winch.monitors for c in cables]

        def arr(values: list[float]) -> np.ndarray:
            return np.array(values, dtype=float)

        capstan = arr(
            [
                np.expm1(sum(g.wrap_angle_rad * g.friction_coefficient for g in c.winch.routing))
                for c in cables
            ]
        )
        noise = arr([4.0 * x.load_cell_noise_N for x in m])
        # a length error stretches cables against each other only where they are redundant
        # (N > dof); with N = dof it moves the platform and statics sets the tensions
        redundant = model.n_cables > model.pattern.dof
        length_error = arr([x.length_tracking_error_m for x in m])
        stiffness = model.axial_stiffness_N * length_error * redundant
        home_length = inverse_kinematics(model.geometry, model.home_pose).lengths_m
        t_min = model.t_min_N
        margins = arr([x.tension_margin_N for x in m])
        # h + margin = band at the floor t_min + h: h = (c·t_min + 4σ + EA·δL/L − margin)/(1 − c)
        needed = (capstan * t_min + noise + stiffness / home_length - margins) / (1.0 - capstan)
        headroom = np.maximum(robot.control.tension_headroom_N or 0.0, needed)
        wfw_margin = robot.control.wfw_margin_warn_N
        if wfw_margin is None:
            wfw_margin = min(5.0, 0.01 * float(np.min(model.t_max_N - t_min)))

        return cls(
            names=tuple(c.name for c in cables),
            t_min_N=arr([c.tension_limits_N[0] for c in cables]),
            t_max_N=arr([c.tension_limits_N[1] for c in cables]),
            tension_margin_N=margins,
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
            wfw_margin_warn_N=wfw_margin,
            capstan_fraction=capstan,
            noise_band_N=noise,
            stiffness_band_N_m=stiffness,
            headroom_N=headroom,
            axial_stiffness_N=np.asarray(model.axial_stiffness_N, dtype=float),
            length_error_m=length_error,
        )

    def band_N(self, tension_N: np.ndarray, length_m: np.ndarray) -> np.ndarray:
        """Tension-tracking band (N,) at tensions t (N,) and cable lengths L (N,)."""
        return (
            self.capstan_fraction * np.abs(tension_N)
            + self.noise_band_N
            + (self.stiffness_band_N_m / length_m)
        )

    def snag_threshold_N(self, desired_N: np.ndarray, length_m: np.ndarray) -> np.ndarray:
        """Excess over the desired tension (N,) beyond which a cable is snagged."""
        return self.snag_margin_N + self.band_N(desired_N, length_m)

    def agreement_N(self, desired_N: np.ndarray) -> np.ndarray:
        """Largest load cell vs torque view gap (N,) of a sound load cell at the desired
        tensions (N,): :func:`~gateway.safety.kernels.agreement` per cable."""
        return np.array(
            [
                agreement(float(base), float(capstan), float(t))
                for base, capstan, t in zip(
                    self.loadcell_torque_N, self.capstan_fraction, desired_N, strict=True
                )
            ]
        )
