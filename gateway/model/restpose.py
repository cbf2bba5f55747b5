"""Where a platform at rest is, from its cable tensions: the static equilibrium
Aᵀ(q)·t + w_ext(q) = 0 (DESIGN §3) read as dof equations for the pose q.

A cable's direction turns by δq⊥/L when the platform moves, so the tensions' resultant
changes by K_g·δq, K_g = Σ tᵢ/Lᵢ·(I − uᵢuᵢᵀ) (the geometric stiffness) and more in rotation:
on IPAnema (8 cables of ~1.5 m at 100–300 N) a 5 mm offset leaves a few N that averaged
load cells resolve; on SkyCam's 60 m cables it leaves hundredths. So the equilibrium is
fused with the prior (where the platform is parked at power-on, ± its tolerance): the
maximum a posteriori pose of r(q) ~ N(0, Aᵀ·Σₜ·A) and q ~ N(q₀, Σ₀) by Gauss–Newton, with
its posterior covariance (JᵀWJ + Σ₀⁻¹)⁻¹ — each axis ends where the better-known source puts
it.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from gateway.model.kinematics import Geometry, inverse_kinematics
from gateway.robot import RobotModel

STEP = 1e-6
"""Central-difference step of the residual's Jacobian (m, rad)."""
ITERATIONS = 8


@dataclass(frozen=True)
class StaticPose:
    pose: np.ndarray
    """(dof,) the maximum a posteriori pose."""
    sigma: np.ndarray
    """(dof,) its posterior standard deviations (m, rad)."""
    prior_sigma: np.ndarray
    """(dof,) the prior's, for comparison: where sigma is much smaller, the tensions told."""
    residual: np.ndarray
    """(dof,) Aᵀt + w_ext at the pose (N, N·m)."""


def equilibrium_residual(
    model: RobotModel,
    pose: np.ndarray,
    tension_N: np.ndarray,
    payload_kg: float,
    geometry: Geometry | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """r = Aᵀt + w_ext (dof,) and Aᵀ (dof, N) at ``pose`` on ``geometry`` (the model's)."""
    at = inverse_kinematics(geometry or model.geometry, pose).structure_matrix
    return at @ tension_N + model.rest_wrench(pose, payload_kg), at


def equilibrium_jacobian(
    model: RobotModel, pose: np.ndarray, tension_N: np.ndarray, payload_kg: float
) -> np.ndarray:
    """∂r/∂q (dof, dof) at ``pose`` for fixed tensions, by central differences: how the
    platform must move for the same tensions to balance a wrench δr."""
    dof = pose.size
    jac = np.empty((dof, dof))
    for j in range(dof):
        e = np.zeros(dof)
        e[j] = STEP
        plus = equilibrium_residual(model, pose + e, tension_N, payload_kg)[0]
        minus = equilibrium_residual(model, pose - e, tension_N, payload_kg)[0]
        jac[:, j] = (plus - minus) / (2 * STEP)
    return jac


def survey_perturbations(
    geometry: Geometry, base_sigma_m: float, platform_sigma_m: float
) -> Iterator[tuple[float, Geometry]]:
    """Each anchor coordinate moved by :data:`STEP`, with its survey σ (m): the base
    anchors', then the platform's (a point mass has none); σ ≤ 0 skips a set."""
    g = geometry
    for which, sigma in ((0, base_sigma_m), (1, platform_sigma_m if g.pattern.rotates else 0)):
        if sigma <= 0.0:
            continue
        anchors = (g.base_anchors_m, g.platform_anchors_m)[which]
        for index in np.ndindex(anchors.shape):
            moved = anchors.copy()
            moved[index] += STEP
            pair = (moved, g.platform_anchors_m) if which == 0 else (g.base_anchors_m, moved)
            yield sigma, Geometry(g.pattern, *pair)


def survey_covariance(
    model: RobotModel,
    pose: np.ndarray,
    tension_N: np.ndarray,
    base_sigma_m: float,
    platform_sigma_m: float,
    payload_kg: float = 0.0,
) -> np.ndarray:
    """(dof, dof) covariance of r at ``pose`` from anchors known only to ± σ per coordinate
    (base, platform; independent): Σ = Σᵢⱼ σ²·(∂r/∂aᵢⱼ)(∂r/∂aᵢⱼ)ᵀ. A small platform's
    moments are dominated by it (CoGiRo: 1 mm on its anchors is 7 mrad of equilibrium)."""
    r0 = equilibrium_residual(model, pose, tension_N, payload_kg)[0]
    cov = np.zeros((r0.size, r0.size))
    for sigma, moved in survey_perturbations(model.geometry, base_sigma_m, platform_sigma_m):
        dr = equilibrium_residual(model, pose, tension_N, payload_kg, moved)[0] - r0
        dr *= sigma / STEP
        cov += np.outer(dr, dr)
    return cov


def static_pose(
    model: RobotModel,
    tension_N: np.ndarray,
    tension_var_N2: np.ndarray,
    prior: np.ndarray,
    prior_sigma: np.ndarray,
    survey_N: np.ndarray | None = None,
    payload_kg: float = 0.0,
) -> StaticPose:
    """The MAP pose (dof,) of a platform at rest from its averaged tensions (N,) with the
    variances of their means (N,; N²) and the residual's covariance from the anchor survey
    (dof, dof; :func:`survey_covariance`), given the prior pose (dof,) ± ``prior_sigma``
    (dof,) and a payload at the COM."""
    q0 = np.asarray(prior, dtype=float)
    p_inv = np.diag(1.0 / np.asarray(prior_sigma, dtype=float) ** 2)
    dof = q0.size
    q = q0.copy()
    h = np.zeros((dof, dof))
    for _ in range(ITERATIONS):
        r, at = equilibrium_residual(model, q, tension_N, payload_kg)
        jac = equilibrium_jacobian(model, q, tension_N, payload_kg)
        noise = (at * tension_var_N2) @ at.T
        if survey_N is not None:
            noise = noise + survey_N
        w = np.linalg.inv(noise)
        h = jac.T @ w @ jac + p_inv
        step = np.linalg.solve(h, jac.T @ w @ r + p_inv @ (q - q0))
        q = q - step
        if np.max(np.abs(step)) < 1e-9:
            break
    residual = equilibrium_residual(model, q, tension_N, payload_kg)[0]
    sigma = np.sqrt(np.diag(np.linalg.inv(h)))
    return StaticPose(q, sigma, np.asarray(prior_sigma, dtype=float), residual)
