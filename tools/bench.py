"""`cdpr-gateway bench model`: per-call cost of the model's hot-path functions.

Each metric runs on a seeded path of poses around home (consecutive poses 0.1 mm / 0.1 mrad
apart, as between two ticks), after a warm-up, with the garbage collector off so that a
collection is not charged to one sample.
"""

from __future__ import annotations

import gc
import time
from collections.abc import Callable

import numpy as np

from gateway.model.forward import forward_kinematics
from gateway.model.kinematics import inverse_kinematics
from gateway.model.tension import closed_form_distribution
from gateway.robot import RobotModel
from gateway.stats import summary_us


def stats_us(samples_ns: list[int]) -> dict[str, float]:
    """:func:`gateway.stats.summary_us` of perf_counter_ns samples."""
    return summary_us(np.asarray(samples_ns, dtype=float) / 1e9)


def _time(calls: list[Callable[[], object]], warmup: int = 50) -> dict[str, float]:
    for call in calls[:warmup]:
        call()
    samples = []
    clock = time.perf_counter_ns
    for call in calls:
        start = clock()
        call()
        samples.append(clock() - start)
    return stats_us(samples)


def model_path(model: RobotModel, n: int, seed: int) -> np.ndarray:
    """Random walk of n poses (n, dof) from home, 0.1 mm / 0.1 mrad steps."""
    rng = np.random.default_rng(seed)
    steps = rng.normal(scale=1e-4, size=(n, model.pattern.dof))
    return model.home_pose + np.cumsum(steps, axis=0)


def bench_model(model: RobotModel, samples: int = 3000, seed: int = 1) -> dict[str, dict]:
    poses = model_path(model, samples + 1, seed)
    geometry = model.geometry
    states = [inverse_kinematics(geometry, p) for p in poses]
    wrenches = [model.external_wrench(p) for p in poses]
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        results = {
            "ik": _time([lambda p=p: inverse_kinematics(geometry, p) for p in poses[1:]]),
            "fk": _time(
                [
                    lambda k=k: forward_kinematics(geometry, states[k + 1].lengths_m, poses[k])
                    for k in range(samples)
                ]
            ),
            "td": _time(
                [
                    lambda s=s, w=w: model.distributor.solve(s.structure_matrix, w)
                    for s, w in zip(states[1:], wrenches[1:], strict=True)
                ]
            ),
            "td_osqp": _time(
                [
                    lambda s=s, w=w: model.distributor.osqp(s.structure_matrix, w)
                    for s, w in zip(states[1:], wrenches[1:], strict=True)
                ]
            ),
            "td_closed_form": _time(
                [
                    lambda s=s, w=w: closed_form_distribution(
                        s.structure_matrix, w, model.t_min_N, model.t_max_N
                    )
                    for s, w in zip(states[1:], wrenches[1:], strict=True)
                ]
            ),
        }
    finally:
        if gc_was_enabled:
            gc.enable()
    return results
