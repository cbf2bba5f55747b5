"""The cycle's model of the drives' CSP lines against the emulator's own interpolator
(:func:`simhw.physics.kernel.command_axis` / ``csp_target``, a second implementation):
the same targets at the same SYNCs put both at the same place at every later time."""

from __future__ import annotations

import numpy as np
import pytest

from gateway.interpolation import DriveInterpolation
from simhw.physics import kernel as kn

PERIOD_S = 0.002
RUN_ON_S = 0.01


def _emulated_axes(n: int) -> tuple[np.ndarray, np.ndarray]:
    axes = np.zeros((len(kn.AXIS_ROWS), n))
    axes[kn.EXTRAPOLATION] = RUN_ON_S
    flags = np.zeros((len(kn.FLAG_ROWS), n), dtype=np.bool_)
    for i in range(n):  # enabled at 0, holding there
        kn.command_axis(axes, flags, i, 0.0, 0.0, True, PERIOD_S, 0.0)
    return axes, flags


def test_the_lines_are_where_the_emulated_drives_are_through_gaps_of_any_length() -> None:
    """200 SYNCs with gaps of 1 to 8 periods (beyond the 5-period run-on too) and targets
    that wander by a mm: between and at the SYNCs the model's targets equal the
    emulator's to the bit (their errors compound ×(m − 1) per gap back to back)."""
    rng = np.random.default_rng(7)
    n = 3
    model = DriveInterpolation(PERIOD_S, RUN_ON_S, np.zeros(n))
    axes, flags = _emulated_axes(n)
    model.sent(np.zeros(n), 0.0)
    t, target = 0.0, np.zeros(n)
    for _ in range(200):
        t += PERIOD_S * int(rng.integers(1, 9))
        for probe in np.linspace(t - 0.9 * PERIOD_S, t, 4):
            emulated = [kn.csp_target(axes, i, probe)[0] for i in range(n)]
            np.testing.assert_array_equal(model.at(probe), emulated)
        target = target + rng.normal(0.0, 1e-3, n)
        model.sent(target, t)
        for i in range(n):
            kn.command_axis(axes, flags, i, target[i], 0.0, True, PERIOD_S, t)


def test_targets_are_rounded_to_the_counts_the_field_carries() -> None:
    """A drive at 10 counts per unit gets 0.1·rint(10·x): the line runs to that."""
    model = DriveInterpolation(PERIOD_S, RUN_ON_S, np.array([10.0, 0.0]))
    model.sent(np.zeros(2), 0.0)
    model.sent(np.array([0.123, 0.123]), PERIOD_S)
    np.testing.assert_allclose(model.target, [0.1, 0.123])
    np.testing.assert_allclose(model.rate, [0.1 / PERIOD_S, 0.123 / PERIOD_S])
    np.testing.assert_allclose(model.at(2 * PERIOD_S + RUN_ON_S + 1.0), [0.6, 0.738])


def test_drives_that_hold_start_their_line_at_the_next_target() -> None:
    """Not following (drives off): no line; the first target after it has no run-on."""
    model = DriveInterpolation(PERIOD_S, RUN_ON_S, np.zeros(1))
    model.sent(np.array([5.0]), 0.0, following=False)
    model.sent(np.array([5.001]), PERIOD_S)
    assert model.rate[0] == pytest.approx(0.001 / PERIOD_S)
    model.restart(np.array([7.0]))
    assert model.at(2 * PERIOD_S)[0] == 7.0  # held where it was taken over
    model.sent(np.array([9.0]), 2 * PERIOD_S)
    assert model.rate[0] == 0.0 and model.at(1.0)[0] == 9.0


def test_a_period_that_is_not_positive_is_refused() -> None:
    with pytest.raises(ValueError, match="period_s: must be > 0, got 0"):
        DriveInterpolation(0.0, RUN_ON_S, np.zeros(1))
