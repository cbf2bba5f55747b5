"""Shared fixtures: the shipped profiles as models."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, settings
from scipy.linalg import eigh

from gateway.model.heldmode import mass_matrix
from gateway.model.kinematics import inverse_kinematics
from gateway.profile.loader import load_profile
from gateway.robot import RobotModel

PROFILES = Path(__file__).resolve().parent.parent / "profiles"

settings.register_profile(
    "ci",
    max_examples=150,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("ci")


def model_of(name: str) -> RobotModel:
    return RobotModel.from_profile(load_profile(PROFILES / f"{name}.yaml"))


def held_mode_oracle_hz(model: RobotModel, pose: np.ndarray) -> float:
    """The slowest mode of JᵀKJ·v = ω²·M·v at ``pose`` with every cable, J by central
    differences of the lengths and the generalised eigenproblem (scipy): the oracle of
    :mod:`gateway.model.heldmode`."""

    def lengths(q: np.ndarray) -> np.ndarray:
        return inverse_kinematics(model.geometry, q).lengths_m

    steps = np.eye(pose.size) * 1e-7
    jac = np.column_stack([(lengths(pose + e) - lengths(pose - e)) / 2e-7 for e in steps])
    k = model.axial_stiffness_N / lengths(pose)
    lowest = eigh(jac.T @ (k[:, None] * jac), mass_matrix(model), eigvals_only=True)[0]
    return float(np.sqrt(lowest) / (2 * np.pi))


@pytest.fixture(scope="session")
def ipanema() -> RobotModel:
    return model_of("ipanema1")


@pytest.fixture(scope="session")
def room() -> RobotModel:
    return model_of("room-4x4x3")


@pytest.fixture(scope="session")
def planar() -> RobotModel:
    return model_of("planar-2")


@pytest.fixture(scope="session", autouse=True)
def compiled_emulator() -> None:
    """The emulator's numba code compiled into its cache once (~12 s on a clean checkout)
    before any test starts processes that would each compile it on their own."""
    from simhw.physics.plant import Plant
    from simhw.physics.sensors import Sensors

    Sensors(Plant(model_of("planar-2")), 0).read()
