"""Where the platform is, from its lengths and its tensions together (DESIGN §3).

The lengths' FK q_L puts the platform where the measured lengths fit the surveyed
geometry; along a direction the lengths fix poorly an anchor survey's ±3 mm leaves it far
off (IPAnema's roll: ±30 mrad σ, :mod:`gateway.model.holding`). The measured tensions tell
that direction better: the platform is where they balance its wrench,
r(q) = Aᵀ(q)·t + w(q) = 0, with w the gravity of the platform and its payload at the COM,
m·(g − a), and the rotor-free d'Alembert moment −R·I·Rᵀ·α of the commanded acceleration
(±1 mrad σ on IPAnema's roll). So the estimate keeps q_L along the directions the lengths
hold and takes the rest from the equilibrium: q = q_L + Σ_T·V_T·c, with V_T the vectors
of Σ_L·v = λ·Σ_T·v (VᵀΣ_TV = I) whose λ ≥
:data:`~gateway.model.holding.TENSIONS_TIGHTER`² (the split the admittance uses): the
coefficients c = V_Tᵀ·δq have variance 1 from the tensions and λ from the lengths, and
moving along Σ_T·V_T leaves the length-held ones be. c is the weighted least squares min
|r(q_L + Σ_T·V_T·c)|²_W, W the inverse of the residual's covariance from the anchor
survey and the load cells' noise (Aᵀ·diag σ_t²·A). One Gauss–Newton step per tick from
the last tick's c (the equilibrium moves as slowly as the platform); its Jacobian ∂r/∂c
by forward differences of the compiled statics (a relative error of ~STEP·|∂²r|/|∂r|,
1e-6), one column per tick in turn (m ticks old at most, 3 ms: it only steers the step),
two evaluations of r a tick.

Measured against the emulator's truth at rest (lockstep, seed 0, IPAnema, 6 targets): the
FK's angle error 5–21 mrad, this estimate's 1.9–3.6 mrad (the truth is 2–3.4 mrad off
the targets: the tensions hold it there). CoGiRo's lengths hold all six (no V_T): its
estimate is its FK.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from gateway.model.holding import TENSIONS_TIGHTER, HeldPoseSpread, held_split
from gateway.model.kinematics import cable_into, inverse_kinematics
from gateway.model.linalg import cholesky_solve
from gateway.model.pose import pose_arrays
from gateway.model.restpose import survey_covariance
from gateway.model.statics import gravity_arrays, inertial_arrays
from gateway.robot import RobotModel

PLAUSIBLE = 6.0
"""Largest correction, in σ of the lengths along its direction (√λ in the units of c):
an equilibrium farther than the lengths allow means a load the wrench lacks (a contact,
an undeclared payload), and the estimate stays the FK's."""
STEP = 1e-3
"""Forward-difference step of ∂r/∂c (c in σ of the tensions: ~1 µrad on IPAnema)."""


@njit(cache=True)
def residual_into(
    r: np.ndarray,
    base: np.ndarray,
    platform: np.ndarray,
    pose: np.ndarray,
    tension_N: np.ndarray,
    mass_kg: float,
    com_m: np.ndarray,
    gravity_m_s2: np.ndarray,
    moment_Nm: np.ndarray,
) -> None:
    """r (dof,) ← Aᵀ(q)·t + m·g_eff at the COM + a constant wrench, compiled: the
    columns of Aᵀ (:func:`gateway.model.kinematics.cable_into`) summed as they are made."""
    n, dim = base.shape
    dof = pose.shape[0]
    position, rotation = pose_arrays(pose, dim)
    g = gravity_arrays(rotation, mass_kg, com_m, gravity_m_s2, dof)
    for j in range(dof):
        r[j] = g[j] + moment_Nm[j]
    lever, column = np.empty(dim), np.empty(dof)
    for i in range(n):
        cable_into(base, platform, position, rotation, i, lever, column)
        for j in range(dof):
            r[j] += tension_N[i] * column[j]


@njit(cache=True)
def fuse_into(
    out: np.ndarray,
    correction: np.ndarray,
    base: np.ndarray,
    platform: np.ndarray,
    pose: np.ndarray,
    directions: np.ndarray,
    bound: np.ndarray,
    weight: np.ndarray,
    tension_N: np.ndarray,
    mass_kg: float,
    com_m: np.ndarray,
    gravity_m_s2: np.ndarray,
    acceleration: np.ndarray,
    inertia_kg_m2: np.ndarray,
    jac: np.ndarray,
    column: int,
) -> bool:
    """One Gauss–Newton step of min_c |r(q_L + D·c)|²_W from ``correction`` (m,), in
    place: (GᵀWG)·δc = −GᵀW·r, G = ∂r/∂c (dof, m) by forward differences, kept in ``jac``
    and made again in its ``column`` only (all of it where ``column`` < 0); ``out``
    (dof,) ← q_L + D·c. ``pose`` q_L (dof,), ``directions`` D (dof, m), ``weight`` W
    (dof, dof); the platform and its payload (``mass_kg`` at the COM) accelerate at q̈
    (dof,), its d'Alembert moment −R·I·Rᵀ·α taken at q_L. False (``out`` ← q_L, c ← 0)
    where GᵀWG is singular or a |c_k| exceeds its ``bound``."""
    dof, m = directions.shape
    dim = base.shape[1]
    linear = np.empty(dim)
    for j in range(dim):
        linear[j] = gravity_m_s2[j] - acceleration[j]
    turning = acceleration.copy()
    turning[:dim] = 0.0
    if np.any(turning != 0.0):
        moment = inertial_arrays(pose, turning, 0.0, com_m, inertia_kg_m2, dim)
    else:
        moment = np.zeros(dof)
    q = pose.copy()
    for j in range(dof):
        for k in range(m):
            q[j] += directions[j, k] * correction[k]
    r, moved = np.empty(dof), np.empty(dof)
    residual_into(r, base, platform, q, tension_N, mass_kg, com_m, linear, moment)
    for k in range(m):
        if column >= 0 and k != column:
            continue
        for j in range(dof):
            q[j] += STEP * directions[j, k]
        residual_into(moved, base, platform, q, tension_N, mass_kg, com_m, linear, moment)
        for j in range(dof):
            q[j] -= STEP * directions[j, k]
            jac[j, k] = (moved[j] - r[j]) / STEP
    normal, rhs = np.zeros((m, m)), np.zeros(m)
    for a in range(m):
        for i in range(dof):
            wg = 0.0  # (W·G)[i, a]
            for j in range(dof):
                wg += weight[i, j] * jac[j, a]
            rhs[a] -= wg * r[i]
            for b in range(m):
                normal[b, a] += jac[i, b] * wg
    step, ok = cholesky_solve(normal, rhs)
    for k in range(m):
        correction[k] += step[k]
        ok = ok and abs(correction[k]) <= bound[k]
    if not ok:
        correction[:] = 0.0
    for j in range(dof):
        out[j] = pose[j]
        if ok:
            for k in range(m):
                out[j] += directions[j, k] * correction[k]
    return ok


@dataclass(frozen=True)
class PoseFusion:
    """The module docstring's split, set up once at home (the split and W change little
    over the workspace; the residual and its Jacobian are taken at each tick's pose)."""

    directions: np.ndarray
    """(dof, m) D = Σ_T·V_T: the pose moves that change the tension-held coefficients
    c = V_Tᵀ·δq alone, c in σ of the tensions (m = 0: the lengths hold every direction)."""
    bound: np.ndarray
    """(m,) :data:`PLAUSIBLE`·√λ: the largest |c| per direction."""
    weight: np.ndarray
    """(dof, dof) W = (Σ_survey + Aᵀ·diag σ_t²·A)⁻¹ at home (1/N², 1/(N·m)²)."""

    @classmethod
    def at_home(cls, model: RobotModel, spread: HeldPoseSpread) -> PoseFusion:
        """From the holding ``spread`` at home (:func:`gateway.model.holding.home_spread`),
        W at its pose and tensions; no directions where the lengths leave none (N ≤ dof:
        no redundancy to weigh)."""
        dof = model.pattern.dof
        ratio, vectors = held_split(spread)
        tighter = (ratio >= TENSIONS_TIGHTER**2) & np.isfinite(ratio)
        if model.n_cables <= dof:
            tighter[:] = False
        pose, tension = spread.pose, spread.tension_N
        at = inverse_kinematics(model.geometry, pose).structure_matrix
        c = model.profile.commissioning
        uniform = 1.0 / np.sqrt(3.0)
        cov = survey_covariance(
            model,
            pose,
            tension,
            c.anchor_survey_m * uniform,
            c.platform_anchor_survey_m * uniform,
        )
        noise = np.array([w.winch.monitors.load_cell_noise_N for w in model.profile.cables])
        cov += (at * noise**2) @ at.T
        # c_k = v_kᵀ·δq has variance 1 from the tensions, λ_k from the lengths; moving
        # along Σ_T·v_k changes that c_k alone (VᵀΣ_TV = I): the length-held stay
        fusion = cls(
            np.ascontiguousarray(spread.tensions_covariance @ vectors[:, tighter]),
            PLAUSIBLE * np.sqrt(ratio[tighter]),
            np.linalg.inv(cov),
        )
        if fusion.fuses:  # numba loads the compiled code on its first call: now, not in a tick
            g, m = model.geometry, fusion.directions.shape[1]
            fuse_into(
                np.empty(dof),
                np.zeros(m),
                g.base_anchors_m,
                g.platform_anchors_m,
                pose,
                fusion.directions,
                fusion.bound,
                fusion.weight,
                tension,
                model.mass_kg,
                np.asarray(model.com_m, dtype=float),
                model.gravity_m_s2,
                np.zeros(dof),
                model.inertia_kg_m2,
                np.empty((dof, m)),
                -1,
            )
        return fusion

    @property
    def fuses(self) -> bool:
        return self.directions.shape[1] > 0

    def axes(self, model: RobotModel) -> tuple[str, ...]:
        """The pose coordinates the fused directions lie mostly along (rotations weighed
        by the platform's mean anchor radius), for people: IPAnema's ("a", "b", "c")."""
        dim, dof = model.pattern.dim, model.pattern.dof
        arm = float(np.mean(np.linalg.norm(model.geometry.platform_anchors_m, axis=1)))
        scale = np.r_[np.ones(dim), np.full(dof - dim, arm)][:, None]
        along = np.argmax(np.abs(self.directions * scale), axis=0)
        return tuple(model.pattern.pose_names[i] for i in sorted(set(along.tolist())))
