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

Which holds better is decided per pose direction, not for the whole pose, and with what the
sensors leave after the survey: Σ_L adds the drum encoders' quantum (σ = ρ·2π/2^bits/√12 per
cable, through δq = H⁻¹AᵀK·δl), Σ_T the load cells' noise (the datasheet σ per cable, through
δq = (∂r/∂q)⁻¹Aᵀ·δt: on IPAnema 0.5 N leaves its x to ±4.5 mm, its weak roll to ±0.2 mrad).
The generalised eigenvectors of Σ_L·v = λ·Σ_T·v split the pose space: along those with
λ < 4 (the tensions not twice as tight, :data:`TENSIONS_TIGHTER`) the lengths hold it, and
the admittance may not move the platform there; along the rest the tensions do. With an
anchor survey of ±3 mm IPAnema's lengths hold its 3 translations, room's the same, CoGiRo's
all 6: the admittance then corrects the internal force and the moments ("position": no net
force, :func:`held_rows`), or the internal force alone. A calibrated geometry thus holds
the position to its lengths' tens of µm, not to the 0.1 N its tensions are known to
(0.1 mm on IPAnema).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import eigh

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
    lengths_covariance: np.ndarray
    """(dof, dof) Σ_L: the survey's and the drum encoders' quantum (inf: suspended)."""
    tensions_covariance: np.ndarray
    """(dof, dof) Σ_T: the survey's and the load cells' noise."""
    pose: np.ndarray
    """(dof,) where it was taken, under ``tension_N`` (N,)."""
    tension_N: np.ndarray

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
    sensed_t, sensed_l = _sensing_covariances(model, at, k, statics, held)
    return HeldPoseSpread(
        np.sqrt(np.diag(cov_l)),
        np.sqrt(np.diag(cov_t)),
        np.inf if suspended else _anchor_rms_m(model, pose, cov_l),
        _anchor_rms_m(model, pose, cov_t),
        cov_l + sensed_l,
        cov_t + sensed_t,
        np.asarray(pose, dtype=float).copy(),
        np.asarray(tension_N, dtype=float).copy(),
    )


def _sensing_covariances(
    model: RobotModel, at: np.ndarray, k: np.ndarray, statics: np.ndarray, held: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(dof, dof) pose covariances from the load cells' noise σ_t (held by tensions:
    (∂r/∂q)⁻¹Aᵀ·diag σ_t²·A(∂r/∂q)⁻ᵀ) and the drum encoders' quantum σ_l (held by
    lengths: H⁻¹AᵀK·diag σ_l²·KAH⁻ᵀ). ``at`` Aᵀ (dof, N), ``k`` EA/l (N,)."""
    winches = [c.winch for c in model.profile.cables]
    sigma_t = np.array([w.monitors.load_cell_noise_N for w in winches])
    sigma_l = (
        model.drum_length_per_rad_m
        * 2.0
        * math.pi
        / np.exp2([w.drum_encoder_bits for w in winches])
        / math.sqrt(12)
    )
    by_t = np.linalg.lstsq(statics, at * sigma_t, rcond=None)[0]
    by_l = np.linalg.lstsq(held, at * (k * sigma_l), rcond=None)[0]
    return by_t @ by_t.T, by_l @ by_l.T


def home_spread(model: RobotModel) -> HeldPoseSpread:
    """:func:`held_pose_spread` at the home pose under the distribution there (on the
    cycle's reference tensions)."""
    pose = model.home_pose
    at = inverse_kinematics(model.geometry, pose).structure_matrix
    td = model.distributor.solve(
        at, model.external_wrench(pose), t_ref_N=model.reference_tensions_N
    )
    return held_pose_spread(model, pose, td.tensions_N)


TENSIONS_TIGHTER = 2.0
"""The tensions take a direction over only where they hold it this many times tighter (σ):
their equilibrium is reached at the geometric stiffness's pace (τ = 1/(γ·k_g), ~20 s on
CoGiRo) and drifts with the pose's weak moment balance; at λ = 1.5 (CoGiRo's roll-and-heave
at home) a target low in its workspace ended 5.3 mrad off, 3.5 mrad held by its lengths."""


def held_split(spread: HeldPoseSpread) -> tuple[np.ndarray, np.ndarray]:
    """λ (dof,) and V (dof, dof) of Σ_L·v = λ·Σ_T·v (VᵀΣ_TV = I, λ ascending): λ is the
    variance ratio lengths/tensions along v (λ = inf for every v of a suspended robot)."""
    cov_l, cov_t = spread.lengths_covariance, spread.tensions_covariance
    if not np.all(np.isfinite(cov_l)):
        ratio, vectors = eigh(cov_t)
        return np.full(ratio.size, np.inf), vectors / np.sqrt(ratio)
    return eigh(cov_l, cov_t)


def length_held_directions(spread: HeldPoseSpread) -> np.ndarray:
    """(dof, m) the pose directions v the lengths hold: λ of :func:`held_split` below
    :data:`TENSIONS_TIGHTER`² (m = 0 for a suspended robot)."""
    ratio, vectors = held_split(spread)
    return vectors[:, ratio < TENSIONS_TIGHTER**2]


ALONG_AXES = 0.95
"""Smallest cosine of the principal angles between the length-held directions and as many
pose axes (rotations weighed by the platform's anchor radius) for them to count as those
axes."""


def held_coordinates(model: RobotModel, spread: HeldPoseSpread | None = None) -> tuple[int, ...]:
    """The pose coordinates the lengths hold (the admittance exerts no wrench along them),
    ``control.tension_feedback.scope`` resolved: "full" none, "position" the translations,
    "internal" all; "auto" the axes :func:`length_held_directions` lie along (IPAnema: its
    translations; calibrated, its yaw too); a split along no set of axes falls back to
    whichever of the two whole-pose holds puts the anchors nearer. At home on the cycle's
    reference tensions (``spread``: its :func:`home_spread` if already at hand)."""
    scope = model.profile.control.tension_feedback.scope
    dof, dim = model.pattern.dof, model.pattern.dim
    every = tuple(range(dof))
    if scope != "auto":
        return {"full": (), "position": tuple(range(dim)), "internal": every}[scope]
    if model.n_cables <= dof:  # no internal force: the two are one
        return ()
    spread = spread if spread is not None else home_spread(model)
    held = length_held_directions(spread)
    if held.shape[1] in (0, dof):
        return () if held.shape[1] == 0 else every
    arm = float(np.mean(np.linalg.norm(model.geometry.platform_anchors_m, axis=1)))
    basis = np.linalg.qr(held * np.r_[np.ones(dim), np.full(dof - dim, arm)][:, None])[0]
    axes = tuple(sorted({int(np.argmax(np.abs(v))) for v in basis.T}))
    along = len(axes) == held.shape[1]
    if along and np.linalg.svd(basis[list(axes)], compute_uv=False).min() >= ALONG_AXES:
        return axes
    return () if spread.tensions_hold_better else every


def admittance_scope(model: RobotModel, coordinates: tuple[int, ...] | None = None) -> str:
    """What the admittance corrects, for people: "full" (every tension), "position" (the
    internal force and the moments), "internal" (the internal force only) or "split" (the
    wrench but along the held ``coordinates``: :func:`held_coordinates` if at hand)."""
    held = held_coordinates(model) if coordinates is None else coordinates
    dof, dim = model.pattern.dof, model.pattern.dim
    if not held:
        return "full"
    if len(held) == dof:
        return "internal"
    return "position" if held == tuple(range(dim)) else "split"


def held_rows(dof: int, coordinates: tuple[int, ...]) -> np.ndarray:
    """(m, dof) E, the wrench rows the admittance may not exert (E·Aᵀ·K·ΔL0 = 0): the force
    or moment along each held coordinate (a pure moment turns the platform, a force would
    move what its lengths hold)."""
    return np.eye(dof)[list(coordinates)].copy()
