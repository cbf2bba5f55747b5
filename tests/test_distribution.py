"""The cycle's distribution over time, and when a cable counts as still: a wrench changed
at rest eases in, and a cable whose planned length moves is not judged by its load cell
against its torque view until its servo has settled."""

from __future__ import annotations

import numpy as np

from gateway.distribution import EASE_S, EASED_N, Distribution
from gateway.motion import SETTLE_S, STILL_M_S, Motion
from gateway.pathcheck import PathChecker, PoseChecker
from gateway.poseframe import PoseFrame
from gateway.safety.limits import MonitorLimits
from tests.conftest import model_of


def test_a_payload_declared_at_rest_eases_in_and_the_pose_is_followed_meanwhile() -> None:
    """Room at 200 Hz, 3 kg declared at home: the desired tensions are each tick's own
    distribution plus the step to it, fading by 1 − T/τ = 0.95 a tick (τ = EASE_S = 0.1 s),
    so no tick moves L0 by more than T/τ of the step beyond what the pose asks; once the
    step is below EASED_N the ease ends on the distribution itself. The pose moving
    meanwhile (0.1 m/s) is followed at once: a lag of τ on a 1,000 N/s move would be 100 N."""
    model = model_of("room-4x4x3")
    period = 0.005
    frame = PoseFrame(model)
    tension = Distribution(model, model.profile.control, PoseChecker(model), frame, period)
    every, rest, home = np.ones(model.n_cables, bool), np.zeros(6), model.home_pose.copy()
    tension.update(0.0, home, rest, every, False)
    before = tension.desired_N.copy()
    frame.payload_kg = 3.0
    tension.ramp_in()

    decay = 1.0 - period / EASE_S
    ticks = 0
    while True:
        ticks += 1
        pose = home + np.array([0.0005 * ticks, 0, 0, 0, 0, 0])
        tension.update(ticks * period, pose, rest, every, False)
        assert tension.result is not None
        if ticks == 1:
            step = before - tension.result.tensions_N  # to the first tick's pose
            assert np.abs(step).max() > 1.0  # 3 kg is newtons on the cables
        remaining = step * decay**ticks
        if np.abs(remaining).max() < EASED_N:
            np.testing.assert_array_equal(tension.desired_N, tension.result.tensions_N)
            break
        np.testing.assert_allclose(
            tension.desired_N - tension.result.tensions_N, remaining, atol=1e-9
        )
    # ln(EASED_N/|step|)/ln(decay) ticks: ~0.5 s for newtons at 10 mN
    assert ticks == int(np.ceil(np.log(EASED_N / np.abs(step).max()) / np.log(decay)))


def test_a_cable_is_still_only_once_its_planned_length_has_held_still_for_the_settle() -> None:
    """Pose mode at rest: every cable is still. The payload's stretch term moving one
    cable's L0 at 6 mm/s (≥ STILL_M_S) makes that one moving, and it stays so for SETTLE_S
    after its L0 stops (the servo's J·a is still on its torque view); 4 mm/s does not
    count. A moving pose moves every cable."""
    model = model_of("room-4x4x3")
    limits = MonitorLimits.from_profile(model)
    motion = Motion(model, limits, PathChecker(model, limits), 0.005)
    motion.enter_pose(model.home_pose.copy())
    n, t = model.n_cables, 1.0
    rest = np.zeros(n)
    assert motion.still(t, rest).all()
    paying = rest.copy()
    paying[2], paying[5] = 1.2 * STILL_M_S, 0.8 * STILL_M_S
    still = motion.still(t, paying)
    assert not still[2] and still[5] and still.sum() == n - 1
    assert not motion.still(t + SETTLE_S - 0.005, rest)[2]
    assert motion.still(t + SETTLE_S, rest).all()
    motion.pose_cmd.velocity[0] = 2 * STILL_M_S
    assert not motion.still(t + 1.0, rest).any()


def test_a_take_over_eases_the_desired_from_the_measured_and_the_feed_forward_from_before() -> None:
    """ipanema1 held at home, then taken over 5 cm away from measured tensions 150 N
    above the distribution on w2 (what a cable jog leaves): the desired tensions start
    there and the torque feed-forward at home's distribution (a step of it would unwind
    the servo's integral into the cable); each fades by 1 − T/τ a tick to the new pose's
    distribution, and both end on it together."""
    model = model_of("ipanema1")
    period = 0.001
    tension = Distribution(
        model, model.profile.control, PoseChecker(model), PoseFrame(model), period
    )
    every, rest, home = np.ones(model.n_cables, bool), np.zeros(6), model.home_pose.copy()
    tension.update(0.0, home, rest, every, False)
    before = tension.feedforward_N.copy()
    there = home + np.array([0.05, 0, 0, 0, 0, 0])
    measured = tension.desired_N.copy()
    measured[1] += 150.0
    tension.ramp_in(measured, every)
    decay = 1.0 - period / EASE_S
    for k in range(1, 2000):
        tension.update(k * period, there, rest, every, False)
        target = tension.result.tensions_N
        if np.array_equal(tension.desired_N, target):
            break
        np.testing.assert_allclose(tension.desired_N - target, (measured - target) * decay**k)
        np.testing.assert_allclose(tension.feedforward_N - target, (before - target) * decay**k)
    assert np.abs(before - target).max() > 1.0  # the feed-forward had somewhere to go
    np.testing.assert_array_equal(tension.feedforward_N, target)
    assert 900 < k < 1200  # ln(10 mN / 150 N) / ln(0.99): ~0.96 s at 1 kHz
