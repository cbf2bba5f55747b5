"""Where the anchor survey's errors put a held platform, held by its lengths or by its
tensions — and so what the tension loop (the admittance) may correct.

The lengths are commanded on the surveyed geometry. Held by them (unstretched lengths
fixed), the platform sits where its true cables balance it: r = Aᵀ(q)·t + w = 0 with
t = t_d + K·δl, so (∂r/∂q + AᵀKJ)·δq_L = −(∂r/∂a + AᵀK·∂l/∂a)·δa (J = ∂l/∂q, K = EA/l;
∂r/∂q at fixed tensions is the geometric stiffness, which holds the directions the cables'
axial stiffness leaves weak). An admittance that drives every tension to the
distribution's t_d moves it on, to where t_d balances on the true geometry:
δq_T = −(∂r/∂q)⁻¹·∂r/∂a·δa. Which is the smaller depends on the robot:
IPAnema's lengths leave its roll to ±30 mrad (σ) and its tensions fix it to ±1 mrad;
CoGiRo's small platform makes its moments weak, so t_d balances ±13 mrad away while its
lengths hold ±7 mrad (measured in tours: 15 mrad from the target with the whole loop,
4 mrad with its internal part alone). Each is summed over the survey's σ per anchor
coordinate (:func:`gateway.model.restpose.survey_perturbations`) and judged by the rms
displacement of the platform's anchor points, δp_i = δr + δφ × R·b_i. A suspended robot
(N < dof: room-4x4x3) is held by its tensions whatever its lengths: gravity fixes the rest.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gateway.model.kinematics import inverse_kinematics, jacobian_of
from gateway.model.pose import pose_frame
from gateway.model.restpose import (
    STEP,
    equilibrium_jacobian,
    equilibrium_residual,
    survey_perturbations,
)
from gateway.robot import RobotModel


@dataclass(frozen=True)
class HeldPoseSpread:
    """σ (dof,) of the held pose from the anchor survey, and the rms anchor-point
    displacement (m) that sums it up, held by the lengths and by the tensions."""

    by_lengths: np.ndarray
    by_tensions: np.ndarray
    by_lengths_m: float
    by_tensions_m: float

    @property
    def tensions_hold_better(self) -> bool:
        return self.by_tensions_m < self.by_lengths_m


def _anchor_rms_m(model: RobotModel, pose: np.ndarray, cov: np.ndarray) -> float:
    """√(mean_i E|δr + δφ × R·b_i|²) for a pose covariance (dof, dof)."""
    dim, dof = model.pattern.dim, model.pattern.dof
    if dof == dim:
        return float(np.sqrt(np.trace(cov)))
    rotation = pose_frame(model.pattern, pose).rotation
    total = 0.0
    for b in model.geometry.platform_anchors_m:
        arm = rotation @ b
        if dim == 3:  # δφ × arm = −[arm]×·δφ
            cross = -np.array(
                [[0.0, -arm[2], arm[1]], [arm[2], 0.0, -arm[0]], [-arm[1], arm[0], 0.0]]
            )
        else:  # planar: δφ ẑ × arm = δφ·(−arm_y, arm_x)
            cross = np.array([[-arm[1]], [arm[0]]])
        jac = np.hstack((np.eye(dim), cross))
        total += float(np.trace(jac @ cov @ jac.T))
    return float(np.sqrt(total / len(model.geometry.platform_anchors_m)))


def held_pose_spread(model: RobotModel, pose: np.ndarray, tension_N: np.ndarray) -> HeldPoseSpread:
    """The module docstring's two spreads at ``pose`` (dof,) under ``tension_N`` (N,), from
    the profile's ``commissioning`` survey (uniform ± a: σ = a/√3)."""
    c = model.profile.commissioning
    geometry = model.geometry
    dof = pose.size
    state = inverse_kinematics(geometry, pose)
    lengths, at = state.lengths_m, state.structure_matrix
    jac = jacobian_of(at, pose)
    k = model.axial_stiffness_N / lengths
    statics = equilibrium_jacobian(model, pose, tension_N, 0.0)
    held = statics + at @ (k[:, None] * jac)  # ∂r/∂q with the unstretched lengths fixed
    r0 = equilibrium_residual(model, pose, tension_N, 0.0)[0]
    cov_l, cov_t = np.zeros((dof, dof)), np.zeros((dof, dof))
    uniform = 1.0 / np.sqrt(3.0)
    spread = survey_perturbations(
        geometry, c.anchor_survey_m * uniform, c.platform_anchor_survey_m * uniform
    )
    suspended = lengths.size < dof  # its lengths leave dof − N coordinates to gravity
    for sigma, moved in spread:
        dr = (equilibrium_residual(model, pose, tension_N, 0.0, moved)[0] - r0) / STEP
        by_t = -np.linalg.lstsq(statics, dr, rcond=None)[0] * sigma
        cov_t += np.outer(by_t, by_t)
        if not suspended:
            dl = (inverse_kinematics(moved, pose).lengths_m - lengths) / STEP
            by_l = -np.linalg.solve(held, dr + at @ (k * dl)) * sigma
            cov_l += np.outer(by_l, by_l)
    if suspended:
        cov_l = np.diag(np.full(dof, np.inf))
    return HeldPoseSpread(
        np.sqrt(np.diag(cov_l)),
        np.sqrt(np.diag(cov_t)),
        np.inf if suspended else _anchor_rms_m(model, pose, cov_l),
        _anchor_rms_m(model, pose, cov_t),
    )


def home_spread(model: RobotModel) -> HeldPoseSpread:
    """:func:`held_pose_spread` at the home pose under the distribution there (on the
    cycle's reference tensions)."""
    pose = model.home_pose
    at = inverse_kinematics(model.geometry, pose).structure_matrix
    td = model.distributor.solve(
        at, model.external_wrench(pose), t_ref_N=model.reference_tensions_N
    )
    return held_pose_spread(model, pose, td.tensions_N)


def admittance_scope(model: RobotModel, spread: HeldPoseSpread | None = None) -> str:
    """``control.tension_feedback.scope`` resolved: "full" or "internal" ("auto": full where
    the tensions hold the platform nearer than its lengths, at home; ``spread``: its
    :func:`home_spread` if already at hand)."""
    scope = model.profile.control.tension_feedback.scope
    if scope != "auto":
        return scope
    if model.n_cables <= model.pattern.dof:  # no internal force: the two are one
        return "full"
    spread = spread if spread is not None else home_spread(model)
    return "full" if spread.tensions_hold_better else "internal"
