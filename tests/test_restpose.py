"""Where a platform at rest is from its tensions (gateway.model.restpose): the oracle is the
pose the tensions were distributed for (closed form, Pott), and the prior alone when the
tensions say nothing."""

from __future__ import annotations

import numpy as np
import pytest

from gateway.model.kinematics import inverse_kinematics
from gateway.model.restpose import static_pose, survey_covariance
from gateway.model.tension import closed_form_distribution
from gateway.profile.loader import load_profile
from gateway.robot import RobotModel
from tests.conftest import PROFILES

MODEL = RobotModel.from_profile(load_profile(PROFILES / "ipanema1.yaml"))
OFF = np.array([3e-3, -2e-3, 1e-3, 2e-3, -1e-3, 1.5e-3])
"""Where the platform truly rests, from home (m, rad): inside the ±5 mm, ±4 mrad parking."""
PRIOR_SIGMA = np.r_[np.full(3, 5e-3), np.full(3, 4e-3)] / np.sqrt(3)


def tensions_at(pose: np.ndarray) -> np.ndarray:
    """The tensions that hold the platform at ``pose`` (its weight, the profile's box)."""
    at = inverse_kinematics(MODEL.geometry, pose).structure_matrix
    n = MODEL.n_cables
    result = closed_form_distribution(
        at, MODEL.external_wrench(pose), np.full(n, 100.0), np.full(n, 1000.0)
    )
    assert result.feasible
    return result.tensions_N


def test_exact_tensions_put_the_platform_where_they_hold_it() -> None:
    true = MODEL.home_pose + OFF
    fit = static_pose(MODEL, tensions_at(true), np.full(8, 1e-6), MODEL.home_pose, PRIOR_SIGMA)
    np.testing.assert_allclose(fit.pose, true, atol=2e-6)
    assert np.all(fit.sigma < 0.05 * PRIOR_SIGMA)
    np.testing.assert_allclose(fit.residual, 0.0, atol=1e-3)


def test_tensions_that_say_nothing_leave_the_prior() -> None:
    """Load cells with 1 kN of noise on their means: the equilibrium weighs nothing."""
    true = MODEL.home_pose + OFF
    fit = static_pose(MODEL, tensions_at(true), np.full(8, 1e6), MODEL.home_pose, PRIOR_SIGMA)
    np.testing.assert_allclose(fit.pose, MODEL.home_pose, atol=1e-5)
    np.testing.assert_allclose(fit.sigma, PRIOR_SIGMA, rtol=1e-3)


def test_the_anchor_survey_widens_the_equilibrium_quadratically() -> None:
    pose, t = MODEL.home_pose, tensions_at(MODEL.home_pose)
    assert not survey_covariance(MODEL, pose, t, 0.0, 0.0).any()
    one = survey_covariance(MODEL, pose, t, 1e-3, 0.0)
    two = survey_covariance(MODEL, pose, t, 2e-3, 0.0)
    np.testing.assert_allclose(two, 4.0 * one, rtol=1e-9)
    assert np.all(np.linalg.eigvalsh(one) >= -1e-12)
    # 1 mm on a base anchor turns a ~300 N cable by ~1 mrad: ~0.3 N on the force axes
    assert 0.05 < np.sqrt(one[0, 0]) < 2.0
    fit = static_pose(MODEL, t, np.full(8, 1e-6), pose, PRIOR_SIGMA, survey_N=one)
    assert np.all(fit.sigma > static_pose(MODEL, t, np.full(8, 1e-6), pose, PRIOR_SIGMA).sigma)


@pytest.mark.parametrize("payload_kg", [0.0, 5.0])
def test_a_declared_payload_is_part_of_the_equilibrium(payload_kg: float) -> None:
    true = MODEL.home_pose + OFF
    at = inverse_kinematics(MODEL.geometry, true).structure_matrix
    w = MODEL.external_wrench(true) + MODEL.point_mass_wrench(true, payload_kg)
    t = closed_form_distribution(at, w, np.full(8, 100.0), np.full(8, 1000.0)).tensions_N
    fit = static_pose(MODEL, t, np.full(8, 1e-6), MODEL.home_pose, PRIOR_SIGMA, None, payload_kg)
    np.testing.assert_allclose(fit.pose, true, atol=2e-6)
