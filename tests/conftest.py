"""Shared fixtures: the shipped profiles as models."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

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
