"""The planner's moves: time-optimal ruckig plans that end at their target within limits."""

from __future__ import annotations

import numpy as np

from gateway.trajectory import Limits, Planner, Sample

V, A, J = 0.5, 1.0, 10.0
"""Every shipped profile's default move limits (m or rad, per s, s², s³)."""


def rest(position: np.ndarray) -> Sample:
    return Sample(np.asarray(position, float), np.zeros(len(position)), np.zeros(len(position)))


def test_moves_a_rounding_off_the_boundary_of_two_profile_shapes_are_planned() -> None:
    """A distance of 2·a³/j² (0.02 at the defaults) is where ruckig's profile with a
    constant-acceleration phase meets the one without: four jerk phases of a/j each, so
    the move takes 4·a/j = 0.4 s. A rounding either side of it (as a user's round-number
    target minus a start the cycle computed) failed in ruckig's first step and the move was
    refused; every one is planned, ends at its target and takes that time."""
    planner = Planner(1)
    limits = Limits(np.array([V]), np.array([A]), np.array([J]))
    boundary = 2 * A**3 / J**2
    rng = np.random.default_rng(7)
    for start in rng.uniform(-1.0, 1.0, 60):
        for ulps in range(-12, 13):
            target = start + boundary + ulps * 2e-17
            plan = planner.to_position(rest([start]), np.array([target]), limits, 0.0)
            assert abs(plan.duration_s - 4 * A / J) < 1e-6
            assert abs(plan.at(plan.duration_s).position[0] - target) < 1e-12


def test_the_room_roll_move_a_user_made_is_planned_within_the_limits() -> None:
    """Room refused this move (0.02 rad of roll with the rest synchronised to the longest
    axis). Planned, it ends at the target and no sample exceeds a limit."""
    start = [0.2039999999999998, -0.2010000000000002, 0.864, -0.03100000000000001, 0.013, -0.076]
    target = np.array([0.021, -0.365, 0.577, -0.011, -0.008, -0.023])
    limits = Limits(np.full(6, V), np.full(6, A), np.full(6, J))
    plan = Planner(6).to_position(rest(start), target, limits, 0.0)
    np.testing.assert_allclose(plan.at(plan.duration_s).position, target, atol=1e-12)
    for t in np.linspace(0.0, plan.duration_s, 400):
        sample = plan.at(t)
        assert np.all(np.abs(sample.velocity) <= V + 1e-12)
        assert np.all(np.abs(sample.acceleration) <= A + 1e-12)
