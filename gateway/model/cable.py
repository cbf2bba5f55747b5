"""Cable, drum and routing physics used by the controller (all SI).

* Elastic stretch (Hooke, linear rope): l = l0·(1 + t/(E·A)), so the spring rate of a free
  length l0 is k = E·A/l0 (N/m) and the unstretched length for a desired tension is
  l0 = l / (1 + t/(E·A)).
* Thermal drift of the modulus: E(T) = E_ref + dE/dT·(T − T_ref).
* Drum with a single-layer grooved helix: one drum turn winds √((2π r_w)² + p²) of cable,
  r_w = drum radius + d/2 (cable centre line) + layer·d·√3/2 for riding layers
  (close-packed rope layers), p = groove pitch.
* Capstan (Euler–Eytelwein) along the routing: T_winch = T_platform·e^{−sign(v)·Σμθ}, v the
  pay-out rate (> 0 paying out: friction holds back the platform side), so hauling in needs
  e^{Σμθ} more tension at the winch than arrives at the platform; sign(v) is entered as
  tanh(v/1 mm/s), so the gain is 1 at rest and continuous through it.
* Catenary sag of a cable of weight q = ρ·A·g (N/m) spanning horizontal distance s under
  horizontal tension H: sag = (H/q)(cosh(q s / 2H) − 1) ≈ q s² / (8 H).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


def cross_section_m2(diameter_m: float | np.ndarray) -> float | np.ndarray:
    """Nominal rope cross-section A = π d²/4 (m²)."""
    return math.pi * np.square(diameter_m) / 4.0


def youngs_modulus_at(
    temperature_C: float | np.ndarray,
    modulus_ref_Pa: float | np.ndarray,
    reference_temperature_C: float | np.ndarray,
    dE_dT_Pa_per_K: float | np.ndarray,
) -> float | np.ndarray:
    """E(T) = E_ref + dE/dT·(T − T_ref) in Pa."""
    return modulus_ref_Pa + dE_dT_Pa_per_K * (np.asarray(temperature_C) - reference_temperature_C)


def stiffness_N_per_m(axial_stiffness_N: np.ndarray, free_length_m: np.ndarray) -> np.ndarray:
    """k = E·A / l0 for axial stiffness E·A (N) and unstretched free length l0 (m)."""
    return axial_stiffness_N / free_length_m


def unstretched_length_m(
    length_m: np.ndarray, tension_N: np.ndarray, axial_stiffness_N: np.ndarray
) -> np.ndarray:
    """l0 = l / (1 + t/(E·A)): free length that stretches to l (m) under tension t (N)."""
    return length_m / (1.0 + tension_N / axial_stiffness_N)


def stretched_length_m(
    unstretched_m: np.ndarray, tension_N: np.ndarray, axial_stiffness_N: np.ndarray
) -> np.ndarray:
    """l = l0·(1 + t/(E·A)) (m)."""
    return unstretched_m * (1.0 + tension_N / axial_stiffness_N)


def winding_radius_m(
    drum_radius_m: float | np.ndarray,
    cable_diameter_m: float | np.ndarray,
    layer: int | np.ndarray = 0,
) -> float | np.ndarray:
    """Radius of the cable centre line on the drum: r + d/2 + layer·d·√3/2 (m)."""
    return drum_radius_m + cable_diameter_m * (0.5 + layer * math.sqrt(3.0) / 2.0)


def length_per_radian_m(
    winding_radius: float | np.ndarray, groove_pitch_m: float | np.ndarray
) -> float | np.ndarray:
    """Cable wound per drum radian on a helix: √(r_w² + (p/2π)²) (m/rad)."""
    return np.sqrt(np.square(winding_radius) + np.square(groove_pitch_m / (2.0 * math.pi)))


def paid_out_length_m(
    drum_angle_rad: np.ndarray,
    drum_radius_m: np.ndarray,
    groove_pitch_m: np.ndarray,
    cable_diameter_m: np.ndarray,
    layer: int = 0,
) -> np.ndarray:
    """Cable paid out (m) for drum rotation θ (rad, positive pays out) on a grooved helix."""
    r_w = winding_radius_m(drum_radius_m, cable_diameter_m, layer)
    return drum_angle_rad * length_per_radian_m(r_w, groove_pitch_m)


def capstan_exponent(wrap_angles_rad: np.ndarray, friction_coefficients: np.ndarray) -> float:
    """Σ μ_j θ_j over the guide wraps of one routing (dimensionless)."""
    return float(np.dot(friction_coefficients, wrap_angles_rad))


@njit(cache=True)
def capstan_gains(payout_rate_m_s: np.ndarray, mu_theta: np.ndarray) -> np.ndarray:
    """Platform-side over winch-side tension of each cable (N,), e^{tanh(v/1 mm/s)·Σμθ} for
    pay-out rates v (N,) (capstan equation, Euler–Eytelwein; the friction band entered
    smoothly around rest, where no friction is assumed): paying out the winch holds less
    than the platform pulls, hauling in it pulls more."""
    gains = np.empty(mu_theta.size)
    for i in range(mu_theta.size):
        gains[i] = capstan_gain(payout_rate_m_s[i], mu_theta[i])
    return gains


@njit(cache=True)
def capstan_gain(payout_rate_m_s: float, mu_theta: float) -> float:
    """One cable's :func:`capstan_gains`."""
    return math.exp(math.tanh(payout_rate_m_s / 1e-3) * mu_theta)


def catenary_sag_m(tension_N: float, span_m: np.ndarray, linear_weight_N_per_m: float) -> float:
    """Mid-span sag (m) of a cable under tension (N) over ``span_m`` (dim,), vertical last.

    Uses the horizontal component H = t·cos(elevation) and the exact catenary
    (H/q)(cosh(q s/2H) − 1); a vertical cable has no sag.
    """
    span = np.asarray(span_m, dtype=float)
    horizontal = float(np.linalg.norm(span[:-1]))
    length = float(np.linalg.norm(span))
    if horizontal == 0.0 or linear_weight_N_per_m == 0.0:
        return 0.0
    if tension_N <= 0.0:
        return float("inf")
    H = tension_N * horizontal / length
    q = linear_weight_N_per_m
    return H / q * (math.cosh(q * horizontal / (2.0 * H)) - 1.0)
