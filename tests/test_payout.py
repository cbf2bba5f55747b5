"""The held platform's payout sensitivity ∂t/∂L0 against an independent oracle: the elastic
equilibrium solved again (scipy) with one unstretched length changed by a few µm."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import fsolve

from gateway.model.heldmode import payout_sensitivity
from gateway.model.kinematics import inverse_kinematics
from gateway.profile.loader import load_profile
from gateway.robot import RobotModel
from tests.conftest import PROFILES

STEP_M = 5e-6


def resolved(model: RobotModel, pose: np.ndarray, cable: int) -> tuple[np.ndarray, np.ndarray]:
    """(N,) tension change per metre of ``cable`` paid out, and the tensions at ``pose``:
    cables as springs t = EA·(l(q)/L0 − 1) holding the platform's weight (its moment
    turning with it) at the distribution, the pose found again by a root finder after L0
    of ``cable`` grows by :data:`STEP_M`."""
    ea = model.axial_stiffness_N
    state = inverse_kinematics(model.geometry, pose)
    t0 = model.distributor.solve(state.structure_matrix, model.rest_wrench(pose)).tensions_N
    rest = state.lengths_m / (1.0 + t0 / ea)

    def tensions(q: np.ndarray, unstretched: np.ndarray) -> np.ndarray:
        return ea * (inverse_kinematics(model.geometry, q).lengths_m / unstretched - 1.0)

    def residual(q: np.ndarray, unstretched: np.ndarray) -> np.ndarray:
        at = inverse_kinematics(model.geometry, q).structure_matrix
        return at @ tensions(q, unstretched) + model.rest_wrench(q)

    paid = rest.copy()
    paid[cable] += STEP_M
    q = fsolve(residual, pose, args=(paid,), xtol=1e-14)
    return (tensions(q, paid) - t0) / STEP_M, t0


@pytest.mark.parametrize(
    ("name", "pose", "cable"),
    [
        ("ipanema1", [0.0, 0.0, 1.0, 0.0, 0.0, 0.0], 2),
        ("ipanema1", [0.0, 0.4, 1.0, 0.0, -0.066, 0.0], 2),
        ("room-4x4x3", [0.3, -0.2, 1.6, 0.0, 0.0, 0.05], 0),
        ("cogiro", [1.0, -1.0, 2.5, 0.0, 0.0, 0.1], 5),
        ("skycam-4", [5.0, -3.0, 20.0], 1),
    ],
)
def test_the_payout_sensitivity_is_the_equilibrium_found_again(
    name: str, pose: list[float], cable: int
) -> None:
    model = RobotModel.from_profile(load_profile(PROFILES / f"{name}.yaml"))
    q = np.array(pose)
    active = np.ones(model.n_cables, dtype=bool)
    oracle, held = resolved(model, q, cable)
    ours = payout_sensitivity(model, q, held, active, cable)
    assert ours is not None
    scale = np.abs(oracle).max()
    np.testing.assert_allclose(ours, oracle, atol=0.02 * scale)
    assert ours[cable] < 0.0  # paid out, its own tension falls
