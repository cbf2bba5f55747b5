"""The platform pose estimate (gateway.model.fusion): the oracles are the pose the tensions
were distributed for (Pott's closed form), the numpy statics of gateway.model.restpose,
and, in lockstep, the emulator's true platform."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gateway.clock import run_lockstep
from gateway.estimate import Estimator
from gateway.model.forward import ForwardResult
from gateway.model.fusion import PoseFusion, fuse_into, residual_into
from gateway.model.holding import home_spread
from gateway.model.kinematics import inverse_kinematics
from gateway.model.restpose import equilibrium_residual
from gateway.model.tension import closed_form_distribution
from gateway.profile.loader import load_profile
from gateway.records import TickRecord
from gateway.state import Mode
from simhw.lockstep import Rig, on_inproc_buses, ready_cycle
from tests.conftest import PROFILES, model_of

IPANEMA = model_of("ipanema1")
FUSION = PoseFusion.at_home(IPANEMA, home_spread(IPANEMA))
TRUE = IPANEMA.home_pose + np.array([0.12, -0.08, 0.1, 0.03, -0.02, 0.04])
"""Where the platform is (m, rad): inside IPAnema's workspace."""


def tensions_at(pose: np.ndarray, applied: np.ndarray | None = None) -> np.ndarray:
    """The tensions that hold the platform at ``pose`` against its weight and an applied
    wrench (dof,), from the closed form."""
    at = inverse_kinematics(IPANEMA.geometry, pose).structure_matrix
    n = IPANEMA.n_cables
    result = closed_form_distribution(
        at, IPANEMA.external_wrench(pose, applied), np.full(n, 100.0), np.full(n, 1000.0)
    )
    assert result.feasible
    return result.tensions_N


def fused(start: np.ndarray, tension: np.ndarray, steps: int) -> np.ndarray:
    """c after ``steps`` Gauss–Newton steps from the FK pose ``start`` (no bound)."""
    g = IPANEMA.geometry
    c, out = np.zeros(FUSION.directions.shape[1]), np.empty(6)
    for _ in range(steps):
        assert fuse_into(
            out,
            c,
            g.base_anchors_m,
            g.platform_anchors_m,
            start,
            FUSION.directions,
            np.full(c.size, np.inf),
            FUSION.weight,
            tension,
            IPANEMA.mass_kg,
            np.asarray(IPANEMA.com_m, dtype=float),
            IPANEMA.gravity_m_s2,
            np.zeros(6),
            IPANEMA.inertia_kg_m2,
            np.empty((6, c.size)),
            -1,
        )
    return c


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000))
def test_the_compiled_residual_is_the_statics_of_restpose(seed: int) -> None:
    rng = np.random.default_rng(seed)
    pose = IPANEMA.home_pose + np.r_[rng.uniform(-0.3, 0.3, 3), rng.uniform(-0.2, 0.2, 3)]
    tension = rng.uniform(50.0, 900.0, IPANEMA.n_cables)
    g = IPANEMA.geometry
    have = np.empty(6)
    residual_into(
        have,
        g.base_anchors_m,
        g.platform_anchors_m,
        pose,
        tension,
        IPANEMA.mass_kg,
        np.asarray(IPANEMA.com_m, dtype=float),
        IPANEMA.gravity_m_s2,
        np.zeros(6),
    )
    want = equilibrium_residual(IPANEMA, pose, tension, 0.0)[0]
    np.testing.assert_allclose(have, want, rtol=1e-12, atol=1e-9)


def test_ipanema_takes_its_rotations_from_the_tensions_and_cogiro_nothing() -> None:
    """IPAnema's lengths leave its rotations to ±8–30 mrad, its tensions to ±1 mrad
    (gateway.model.holding): three fused directions, all of them rotations; CoGiRo's
    lengths hold all six, planar-2 has no redundancy: none."""
    assert FUSION.directions.shape == (6, 3)
    rotations = np.linalg.norm(FUSION.directions[3:], axis=0)
    translations = np.linalg.norm(FUSION.directions[:3], axis=0)
    # a radian of a direction moves the anchors (~0.1 m arm) further than its metres
    assert np.all(0.1 * rotations > translations)
    assert FUSION.axes(IPANEMA) == ("a", "b", "c")
    for name in ("cogiro", "planar-2"):
        model = model_of(name)
        fusion = PoseFusion.at_home(model, home_spread(model))
        assert not fusion.fuses and fusion.axes(model) == ()


@pytest.mark.parametrize("roll", [0.01, 0.05])
def test_the_fused_rotation_is_where_the_tensions_balance(roll: float) -> None:
    """FK off by a rotation along the fused directions: the tensions distributed for the
    true pose bring it back, to 1e-9, in three steps (Gauss–Newton on exact data)."""
    tension = tensions_at(TRUE)
    away = np.linalg.lstsq(FUSION.directions, np.r_[0, 0, 0, roll, -roll / 2, roll], None)[0]
    start = TRUE + FUSION.directions @ away
    c = fused(start, tension, 3)
    np.testing.assert_allclose(start + FUSION.directions @ c, TRUE, atol=1e-9)
    assert np.all(np.abs(c) <= FUSION.bound)


def test_an_equilibrium_the_lengths_forbid_leaves_the_fk_pose() -> None:
    """A moment the wrench lacks (a hand on the platform): the tensions balance it, and
    their equilibrium lies beyond what the lengths allow (:data:`PLAUSIBLE` σ, 52 mrad of
    yaw on IPAnema's ±8.6 mrad): the published pose stays the FK's. A tenth of it is
    within, and is fused."""
    every = np.ones(8, dtype=bool)
    still = np.zeros(6)
    push = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 40.0])  # N·m about z: 53 mrad of yaw
    for scale, kept in ((1.0, True), (0.1, False)):
        tension = tensions_at(TRUE, scale * push)
        beyond = bool(np.any(np.abs(fused(TRUE, tension, 6)) > FUSION.bound))
        assert beyond is kept
        estimator = Estimator(IPANEMA)
        estimator.pose = TRUE.copy()
        estimator.fk = ForwardResult(TRUE.copy(), np.zeros(8), 1, True, "")
        for _ in range(4):
            pose = estimator.fuse(tension, every, True, 0.0, still)
        assert bool(np.array_equal(pose, TRUE)) is kept


def test_a_platform_the_cables_do_not_hold_is_where_its_lengths_say() -> None:
    """Not hanging (parked, in fault or estop) or with a dropped cable the tensions do
    not balance the platform's wrench alone: the estimate is the FK pose."""
    estimator = Estimator(IPANEMA)
    start = TRUE + np.array([0, 0, 0, 0.02, 0, 0])
    estimator.pose = start.copy()
    estimator.fk = ForwardResult(start.copy(), np.zeros(8), 1, True, "")
    tension = tensions_at(TRUE)
    one_off = np.ones(8, dtype=bool)
    one_off[3] = False
    for hanging, active in ((False, np.ones(8, bool)), (True, one_off)):
        assert np.array_equal(estimator.fuse(tension, active, hanging, 0.0, np.zeros(6)), start)
    assert not np.array_equal(
        estimator.fuse(tension, np.ones(8, bool), True, 0.0, np.zeros(6)), start
    )


def test_the_published_estimate_turns_as_the_platform_does() -> None:
    """Lockstep, IPAnema with the emulator's seeded survey errors (the daemon's seed 0),
    two moves with rotations: at rest the published pose is within 4 mrad and 3 mm of the
    true platform, where the FK of the lengths alone is 10 mrad off or more on one."""
    robot = on_inproc_buses(load_profile(PROFILES / "ipanema1.yaml"))
    targets = (
        [0.407, 0.295, 1.297, 0.041, -0.019, -0.01],
        [-0.548, -0.341, 1.191, -0.01, -0.039, -0.022],
    )

    async def main() -> list[tuple[float, float, float]]:
        rig = await Rig.start(robot, seed=0, start_up=False)
        errors = []
        try:
            cycle, task = await ready_cycle(rig)
            for target in targets:
                reply = await cycle.command("move_to", {"pose": target})
                assert reply.ok, reply.error
                while cycle.mode is Mode.MOVING:
                    await asyncio.sleep(0.05)
                await asyncio.sleep(2.0)
                assert cycle.mode is Mode.HOLDING
                outbox = cycle.subscribe()
                await asyncio.sleep(0.01)
                true = rig.emulator.plant.pose
                records = []
                while not outbox.empty():
                    item = outbox.get_nowait()
                    if isinstance(item, TickRecord):
                        records.append(item)
                published = records[-1].pose_estimate
                np.testing.assert_array_equal(published, cycle.estimator.platform_pose)
                errors.append(
                    (
                        float(np.max(np.abs(published[3:] - true[3:]))),
                        float(np.linalg.norm(published[:3] - true[:3])),
                        float(np.max(np.abs(cycle.estimator.pose[3:] - true[3:]))),
                    )
                )
            cycle.request_stop()
            await task
        finally:
            rig.close()
        return errors

    errors = run_lockstep(main())
    for angle, position, _ in errors:
        assert angle < 4e-3 and position < 3e-3
    assert max(fk for *_, fk in errors) > 10e-3
