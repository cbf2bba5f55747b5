"""Procedures as the cycle steps them: pretension on hand-set contexts."""

from __future__ import annotations

import numpy as np
import pytest

from gateway.procedures.base import Context, Outcome
from gateway.procedures.pretension import LOOP_GAIN, Pretension
from gateway.profile.loader import load_profile
from tests.conftest import PROFILES

ROBOT = load_profile(PROFILES / "ipanema1.yaml")  # tolerance 15 N, gain 2e-4, timeout 20 s


def context(now_s: float, tension: float, desired: float = 200.0) -> Context:
    n = 8
    return Context(
        now_s,
        0.004,
        np.full(n, tension),
        np.full(n, desired),
        np.full(n, 226e3),  # EA/L of 565 kN over 2.5 m
        np.ones(n, bool),
        np.full(n, 2.0),
    )


def test_pretension_pays_in_at_the_capped_loop_gain_and_settles() -> None:
    """40 N short of 200 N: v = g·e with g capped so that k·g·T = 0.05 (the profile's 2e-4
    m/(N·s) would be k·g·T = 0.18 at 250 Hz); within 15 N for 0.2 s it is done."""
    p = Pretension(ROBOT.control, tuple(c.name for c in ROBOT.cables))
    assert p.start(context(0.0, 160.0)) is None
    step = p.step(context(0.0, 160.0))
    gain = LOOP_GAIN / (226e3 * 0.004)
    np.testing.assert_allclose(step.velocity_m_s, gain * -40.0)
    assert step.outcome is Outcome.RUNNING
    assert p.step(context(1.0, 190.0)).outcome is Outcome.RUNNING  # within: from 1.0 s
    assert p.step(context(1.1, 190.0)).outcome is Outcome.RUNNING
    assert p.step(context(1.25, 190.0)).outcome is Outcome.DONE


def test_pretension_that_never_gets_there_fails_naming_the_cable() -> None:
    p = Pretension(ROBOT.control, tuple(c.name for c in ROBOT.cables))
    p.start(context(5.0, 100.0))
    assert p.step(context(24.9, 100.0)).outcome is Outcome.RUNNING
    step = p.step(context(25.1, 100.0))
    assert step.outcome is Outcome.FAILED
    assert step.message == "pretension timed out after 20 s: cable w1 at 100.0 N, wants 200.0 N"
    assert np.all(np.abs(step.velocity_m_s) <= 2.0)
    assert step.velocity_m_s[0] == pytest.approx(LOOP_GAIN / (226e3 * 0.004) * -100.0)
