"""`cdpr-gateway bench peer`: the tick a user would write with the same libraries, timed on
this machine, so that the project's figures can be read as ratios to it.

The peer tick, per pose of a seeded path (consecutive poses 0.1 mm / 0.1 mrad apart, as
between two ticks), for a spatial 6-DoF profile:

* IK in numpy: R from scipy's ``Rotation.from_euler("XYZ")``, lᵢ = ‖aᵢ − r − R bᵢ‖,
  uᵢ = (aᵢ − r − R bᵢ)/lᵢ, A^T = [u; (R b) × u] (6, N);
* FK by ``scipy.optimize.least_squares(method="lm")`` with the analytic Jacobian
  ∂lᵢ/∂q = −[uᵢ, (R bᵢ × uᵢ)·E(q)] from the last estimate, on the lengths of the pose;
* the tension distribution min ½‖t‖² s.t. A^T t = −w, t_min ≤ t ≤ t_max by OSQP's public
  API, set up once, then ``update(q, l, u, Ax)`` and ``solve()`` at eps 1e-7 (polished);
* one ruckig 6-DoF ``update`` toward the path's end (``pass_to_input`` after it).

The same seeded path is used by ``bench model``, so its FK and TD figures compare directly.
"""

from __future__ import annotations

import gc
import time

import numpy as np
import osqp
import ruckig
import scipy.sparse as sp
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from gateway.records import STAGES as CYCLE_STAGES
from gateway.robot import RobotModel
from tools.bench import model_path, stats_us

STAGES = ("ik", "fk", "td", "trajectory")


def _euler_rate(q: np.ndarray) -> np.ndarray:
    """E (3, 3) with ω = E·(ȧ, ḃ, ċ) for R = Rx(a)·Ry(b)·Rz(c) (world-frame ω)."""
    a, b = q[3], q[4]
    ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
    return np.array([[1.0, 0.0, sb], [0.0, ca, -sa * cb], [0.0, sa, ca * cb]])


class PeerTick:
    """The peer's state, set up once: OSQP problem, ruckig generator, last FK estimate."""

    def __init__(self, model: RobotModel, start: np.ndarray, end: np.ndarray) -> None:
        if model.pattern.dof != 6 or model.pattern.dim != 3:
            raise ValueError(
                f"bench peer: profile {model.profile.name!r} has a {model.pattern.dof}-DoF "
                "pattern; the peer tick is the spatial 6-DoF one"
            )
        self.a = model.geometry.base_anchors_m
        self.b = model.geometry.platform_anchors_m
        self.n = n = self.a.shape[0]
        self.t_min, self.t_max = model.t_min_N, model.t_max_N
        self.model = model
        self.estimate = start.copy()
        # OSQP: P = I, A = [A^T; I] with a dense pattern (column-major values)
        pattern = sp.csc_matrix(np.vstack((np.ones((6, n)), np.eye(n))))
        self.solver = osqp.OSQP()
        self.solver.setup(
            sp.identity(n, format="csc"),
            np.zeros(n),
            pattern,
            np.concatenate((np.zeros(6), self.t_min)),
            np.concatenate((np.zeros(6), self.t_max)),
            eps_abs=1e-7,
            eps_rel=1e-7,
            polishing=True,
            warm_starting=True,
            verbose=False,
        )
        self.otg = ruckig.Ruckig(6, 1.0 / model.profile.can.cycle_rate_hz)
        self.inp = ruckig.InputParameter(6)
        self.out = ruckig.OutputParameter(6)
        self.inp.current_position = start.tolist()
        self.inp.target_position = end.tolist()
        self.inp.max_velocity = [0.5] * 3 + [0.5] * 3
        self.inp.max_acceleration = [2.0] * 6
        self.inp.max_jerk = [20.0] * 6

    def ik(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """l (N,), u (N, 3), R b (N, 3) at pose q (6,)."""
        rotation = Rotation.from_euler("XYZ", q[3:]).as_matrix()
        lever = self.b @ rotation.T
        d = self.a - q[:3] - lever
        lengths = np.linalg.norm(d, axis=1)
        return lengths, d / lengths[:, None], lever

    def structure_matrix(self, unit: np.ndarray, lever: np.ndarray) -> np.ndarray:
        """A^T (6, N) = [u; (R b) × u]."""
        return np.vstack((unit.T, np.cross(lever, unit).T))

    def fk(self, lengths: np.ndarray) -> np.ndarray:
        def residual(q: np.ndarray) -> np.ndarray:
            return self.ik(q)[0] - lengths

        def jacobian(q: np.ndarray) -> np.ndarray:
            _, unit, lever = self.ik(q)
            return -np.hstack((unit, np.cross(lever, unit) @ _euler_rate(q)))

        fit = least_squares(residual, self.estimate, jac=jacobian, method="lm", xtol=1e-12)
        self.estimate = fit.x
        return fit.x

    def td(self, at: np.ndarray, wrench: np.ndarray) -> np.ndarray:
        ax = np.vstack((at, np.ones((1, self.n)))).ravel(order="F")  # column j: A^T[:, j], 1
        lower = np.concatenate((-wrench, self.t_min))
        upper = np.concatenate((-wrench, self.t_max))
        self.solver.update(l=lower, u=upper, Ax=ax)
        return self.solver.solve(raise_error=False).x

    def trajectory(self) -> None:
        self.otg.update(self.inp, self.out)
        self.out.pass_to_input(self.inp)


def bench_peer(model: RobotModel, samples: int = 2000, seed: int = 1) -> dict:
    """Per-stage and whole-tick {median_us, p99_us, max_us} of the peer tick."""
    poses = model_path(model, samples + 1, seed)
    peer = PeerTick(model, poses[0], poses[-1])
    wrenches = [model.external_wrench(pose) for pose in poses]
    clock = time.perf_counter_ns
    spans = np.empty((samples, len(STAGES) + 1), dtype=np.int64)
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        for k, pose in enumerate(poses[1:]):
            t0 = clock()
            lengths, unit, lever = peer.ik(pose)
            at = peer.structure_matrix(unit, lever)
            t1 = clock()
            peer.fk(lengths)
            t2 = clock()
            peer.td(at, wrenches[k + 1])
            t3 = clock()
            peer.trajectory()
            t4 = clock()
            spans[k] = (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t4 - t0)
    finally:
        if gc_was_enabled:
            gc.enable()
    warm = slice(min(50, samples // 10), None)
    out = {stage: stats_us(spans[warm, i].tolist()) for i, stage in enumerate(STAGES)}
    out["tick"] = stats_us(spans[warm, -1].tolist())
    out["profile"] = model.profile.name
    out["fk_error_m"] = float(np.abs(peer.estimate[:3] - poses[-1][:3]).max())
    return out


def compare(model: RobotModel, samples: int = 2000, seconds: float = 2.0, seed: int = 1) -> dict:
    """The project's figures beside the peer's, timed in this run, as ratios: FK and TD
    medians (``bench model``) to the peer's FK and TD, the gateway tick's p99 (``bench
    cycle``) and the emulator tick's median (``bench sim``) to the peer tick's median."""
    from tools.bench import bench_model
    from tools.bench_cycle import bench_cycle
    from tools.bench_sim import bench_sim

    peer = bench_peer(model, samples, seed)
    mine = bench_model(model, samples, seed)
    cycle = bench_cycle(model.profile, seconds, seed)
    sim = bench_sim(model.profile, seconds, seed)
    tick = peer["tick"]["median_us"]
    rows = {
        "fk_median": (mine["fk"]["median_us"], peer["fk"]["median_us"]),
        "td_median": (mine["td"]["median_us"], peer["td"]["median_us"]),
        "gateway_tick_p99": (cycle["gateway_us"]["p99_us"], tick),
        "emulator_tick_median": (sim["wall_us_per_tick_median"], tick),
    }
    return {
        "peer": peer,
        "ratios": {
            name: {"project_us": ours, "peer_us": theirs, "ratio": round(ours / theirs, 4)}
            for name, (ours, theirs) in rows.items()
        },
        "cycle_stages": {k: cycle[k] for k in (*CYCLE_STAGES, "gateway_us")},
        "sim": sim,
    }
