"""Cable, drum and routing physics against hand calculations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from gateway.model import cable


def test_stiffness_of_a_4mm_hmpe_cable_by_hand() -> None:
    # E·A = 45 GPa · π·(2 mm)² = 565.5 kN; over 2.5 m: k = 226.2 kN/m.
    ea = 45e9 * cable.cross_section_m2(0.004)
    assert ea == pytest.approx(565_486.7, rel=1e-6)
    assert cable.stiffness_N_per_m(np.array([ea]), np.array([2.5]))[0] == pytest.approx(
        226_194.7, rel=1e-6
    )


@given(st.floats(0.1, 100.0), st.floats(0.0, 5000.0), st.floats(1e4, 1e7))
def test_unstretched_and_stretched_lengths_are_inverse(
    length: float, tension: float, ea: float
) -> None:
    l0 = cable.unstretched_length_m(np.array([length]), np.array([tension]), np.array([ea]))
    assert l0[0] <= length
    back = cable.stretched_length_m(l0, np.array([tension]), np.array([ea]))
    assert back[0] == pytest.approx(length, rel=1e-12)
    # Hooke: the stretch is t/k with k = EA/l0
    assert length - l0[0] == pytest.approx(tension / (ea / l0[0]), rel=1e-9, abs=length * 1e-14)


def test_one_drum_turn_on_a_grooved_helix() -> None:
    # r = 50 mm drum, d = 4 mm cable → r_w = 52 mm; pitch 5 mm.
    one_turn = cable.paid_out_length_m(np.array([2 * math.pi]), 0.05, 0.005, 0.004)[0]
    assert one_turn == pytest.approx(math.sqrt((2 * math.pi * 0.052) ** 2 + 0.005**2), rel=1e-12)
    # the helix adds 0.12 µm per turn here; without the pitch it is the plain circumference
    assert one_turn - 2 * math.pi * 0.052 == pytest.approx(
        0.005**2 / (2 * 2 * math.pi * 0.052), rel=1e-3
    )


def test_riding_layer_increases_the_winding_radius() -> None:
    base = cable.winding_radius_m(0.05, 0.004)
    second = cable.winding_radius_m(0.05, 0.004, layer=1)
    assert second - base == pytest.approx(0.004 * math.sqrt(3) / 2, rel=1e-12)


def test_capstan_depends_on_the_direction_of_motion() -> None:
    # Two wraps: 90° at μ = 0.1 and 45° at μ = 0.2 → Σμθ = 0.1·π/2 + 0.2·π/4 = π/10.
    mu_theta = cable.capstan_exponent(np.array([math.pi / 2, math.pi / 4]), np.array([0.1, 0.2]))
    assert mu_theta == pytest.approx(math.pi / 10, rel=1e-12)
    v = np.array([-0.1, 0.0, 0.1, 0.0005])  # hauling in, at rest, paying out, 0.5 mm/s
    gains = cable.capstan_gains(v, np.full(4, mu_theta))
    # 100 mm/s is far outside the ±1 mm/s band: e^{±Σμθ} to tanh(100) = 1 − 3e-87
    np.testing.assert_allclose(
        gains[:3], [math.exp(-math.pi / 10), 1.0, math.exp(math.pi / 10)], rtol=1e-12
    )
    assert gains[3] == pytest.approx(math.exp(math.tanh(0.5) * math.pi / 10), rel=1e-12)
    winch = 100.0 / gains  # the tension the winch sees for 100 N at the platform
    assert winch[0] > 100.0 > winch[2]  # hauling in pulls more, paying out holds less


def test_thermal_modulus() -> None:
    # 45 GPa at 20 °C, −0.2 GPa/K: at 35 °C E = 42 GPa.
    assert cable.youngs_modulus_at(35.0, 45e9, 20.0, -0.2e9) == pytest.approx(42e9)


def test_catenary_sag_against_the_parabola_and_edge_cases() -> None:
    q = 0.139  # N/m: 5 mm HMPE at 720 kg/m³
    span = np.array([70.0, 0.0, 0.0])
    sag = cable.catenary_sag_m(500.0, span, q)
    parabola = q * 70.0**2 / (8 * 500.0)
    assert sag == pytest.approx(parabola, rel=1e-3)  # shallow: catenary ≈ parabola
    assert sag > parabola  # cosh grows faster than its quadratic term
    assert cable.catenary_sag_m(500.0, np.array([0.0, 0.0, 10.0]), q) == 0.0  # vertical
    assert cable.catenary_sag_m(0.0, span, q) == math.inf  # slack
    # a sloped span uses the horizontal component of the tension
    sloped = cable.catenary_sag_m(500.0, np.array([70.0, 0.0, 70.0]), q)
    assert sloped == pytest.approx(q * 70.0**2 / (8 * 500.0 / math.sqrt(2)), rel=1e-3)
