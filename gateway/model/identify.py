"""Identification of a CDPR's geometry and cable lengths from measurements at rest (DESIGN §8).

At rest at pose q_k, cable i's straight length equals its unstretched length stretched by
its tension, and the unstretched length is an unknown offset plus what the drum encoder
has wound out:

    l_i(q_k; a_i, b_i) = (c_i + ρ_i θ_ik)(1 + t_ik/EA_i)

so each measurement gives the residual r_ik = l_i/(1 + t_ik/EA_i) − c_i − ρ_i θ_ik (m).
Unknowns: the poses q_k (dof each; only commanded, never known), the offsets c_i (m; the
unstretched length at drum angle 0), and in a geometric calibration the base anchors a_i
(and optionally the platform anchors b_i). Solved by Levenberg–Marquardt with the analytic
Jacobian (∂l/∂a_i = u_i, ∂l/∂b_i = −Rᵀu_i, ∂l/∂q = −A·E(q)), as in the self-calibration of
redundant CDPRs from encoder lengths (Miermeister, Pott, Verl, "Auto-calibration method for
overconstrained cable-driven parallel robots", ROBOTIK 2012).

Lengths alone cannot see a rigid motion of the whole base (anchors and poses move together):
those ``gauge`` modes (translations and rotations of the base about its centroid; 6 in
space, 3 in the plane) are fixed by keeping the anchor corrections orthogonal to them, so the
calibrated frame is the one that fits the profile's anchors best — the frame the integrator
surveyed. Load cells are identified from static equilibrium Aᵀ(q_k)·t_k + w_g(q_k) = 0 with
t = (m − o)/g: linear in 1/g and o/g.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from gateway.model.kinematics import Geometry, inverse_kinematics, jacobian_of
from gateway.model.pose import pose_frame

MAX_DESIGN_CONDITION = 1e5
"""A pose set whose identification Jacobian (column-scaled) is worse conditioned than this
is refused before any motion: its weakest parameter would be known to centimetres."""
RANK_TOL = 1e-9
"""Smallest singular value of the column-scaled identification Jacobian, relative to the
largest, below which a parameter counts as unidentifiable."""


@dataclass(frozen=True, slots=True)
class RestSample:
    """One pose at rest, averaged: ``drum_length_m`` (N,) ρ·θ of the drum encoders,
    ``tension_N`` (N,) the trusted tensions, ``pose_cmd`` (dof,) where the gateway meant
    the platform to be (the start of the pose fit), ``pose_estimate`` (dof,) its FK
    estimate there."""

    drum_length_m: np.ndarray
    tension_N: np.ndarray
    pose_cmd: np.ndarray
    pose_estimate: np.ndarray | None = None
    cell_N: np.ndarray | None = None
    """(N,) the load cells alone (capstan-corrected)."""
    tension_var_N2: np.ndarray | None = None
    """(N,) the variance of each mean tension (batch means: correlated noise counts)."""


@dataclass(frozen=True)
class Fit:
    """The identified parameters and how well they are known."""

    geometry: Geometry
    offsets_m: np.ndarray
    """(N,) c_i: unstretched length at drum angle 0."""
    poses: np.ndarray
    """(K, dof) the fitted rest poses."""
    residual_rms_m: float
    residual_before_m: np.ndarray
    """(K, N) residuals at the start values (the profile's geometry)."""
    residual_after_m: np.ndarray
    """(K, N) residuals at the solution."""
    condition: float
    """Condition number of the column-scaled identification Jacobian at the solution."""
    std: dict[str, float]
    """Standard deviation of each named parameter (m, rad), from σ̂²(JᵀJ)⁻¹."""
    iterations: int


class UnidentifiableError(ValueError):
    """A pose set that leaves a parameter undetermined; names it."""


def gauge_basis(base_m: np.ndarray) -> np.ndarray:
    """(N·dim, g) orthonormal rigid-motion modes of the base anchors (N, dim): translations
    and small rotations about their centroid — what lengths cannot see."""
    n, dim = base_m.shape
    centred = base_m - base_m.mean(axis=0)
    modes = []
    for j in range(dim):
        shift = np.zeros((n, dim))
        shift[:, j] = 1.0
        modes.append(shift.ravel())
    axes = np.eye(3) if dim == 3 else np.array([[0.0, 0.0, 1.0]])
    for w in axes:
        if dim == 3:
            modes.append(np.cross(w, centred).ravel())
        else:
            modes.append(np.column_stack((-centred[:, 1], centred[:, 0])).ravel())
    q, _ = np.linalg.qr(np.array(modes).T)
    return q


def _complement(basis: np.ndarray) -> np.ndarray:
    """(m, m − g) orthonormal complement of ``basis`` (m, g)."""
    q, _ = np.linalg.qr(basis, mode="complete")
    return q[:, basis.shape[1] :]


@dataclass(frozen=True)
class _Layout:
    """Where each unknown sits in the parameter vector."""

    n: int
    dim: int
    dof: int
    k: int
    base: np.ndarray | None
    """(N·dim, z) anchor-correction basis (None: anchors fixed)."""
    platform: np.ndarray | None
    """(N·dim, y) platform-anchor correction basis (None: fixed)."""

    @property
    def n_base(self) -> int:
        return 0 if self.base is None else self.base.shape[1]

    @property
    def n_platform(self) -> int:
        return 0 if self.platform is None else self.platform.shape[1]

    @property
    def offsets(self) -> slice:
        start = self.n_base + self.n_platform
        return slice(start, start + self.n)

    def pose(self, k: int) -> slice:
        start = self.offsets.stop + k * self.dof
        return slice(start, start + self.dof)

    @property
    def size(self) -> int:
        return self.offsets.stop + self.k * self.dof


class _Problem:
    """Residuals and their analytic Jacobian for :func:`identify`."""

    def __init__(
        self,
        nominal: Geometry,
        samples: list[RestSample],
        stiffness_N: np.ndarray,
        layout: _Layout,
    ) -> None:
        self.nominal, self.layout = nominal, layout
        self.measured = np.array([s.drum_length_m for s in samples])
        self.stretch = 1.0 + np.array([s.tension_N for s in samples]) / stiffness_N

    def geometry(self, p: np.ndarray) -> Geometry:
        lay, g = self.layout, self.nominal
        base, platform = g.base_anchors_m, g.platform_anchors_m
        shape = base.shape
        if lay.base is not None:
            base = base + (lay.base @ p[: lay.n_base]).reshape(shape)
        if lay.platform is not None:
            platform = platform + (lay.platform @ p[lay.n_base : lay.offsets.start]).reshape(shape)
        return Geometry(g.pattern, base, platform)

    def residuals(self, p: np.ndarray) -> np.ndarray:
        lay = self.layout
        geometry, offsets = self.geometry(p), p[lay.offsets]
        out = np.empty((lay.k, lay.n))
        for k in range(lay.k):
            lengths = inverse_kinematics(geometry, p[lay.pose(k)]).lengths_m
            out[k] = lengths / self.stretch[k] - offsets - self.measured[k]
        return out.ravel()

    def jacobian(self, p: np.ndarray) -> np.ndarray:
        lay = self.layout
        n, dim = lay.n, lay.dim
        geometry = self.geometry(p)
        jac = np.zeros((lay.k * n, lay.size))
        rows = np.arange(n)
        for k in range(lay.k):
            q = p[lay.pose(k)]
            state = inverse_kinematics(geometry, q)
            inv = 1.0 / self.stretch[k]
            block = slice(k * n, (k + 1) * n)
            jac[block, lay.pose(k)] = jacobian_of(state.structure_matrix, q) * inv[:, None]
            jac[block, lay.offsets] = -np.eye(n)
            if lay.base is not None or lay.platform is not None:
                # ∂l_i/∂a_i = u_i; ∂l_i/∂b_i = −Rᵀu_i (one cable row per anchor block)
                dense = np.zeros((n, n * dim))
                cols = rows[:, None] * dim + np.arange(dim)
                u = state.unit_vectors * inv[:, None]
                if lay.base is not None:
                    dense[rows[:, None], cols] = u
                    jac[block, : lay.n_base] = dense @ lay.base
                if lay.platform is not None:
                    rotation = pose_frame(geometry.pattern, q).rotation
                    dense[rows[:, None], cols] = -u @ rotation
                    jac[block, lay.n_base : lay.offsets.start] = dense @ lay.platform
        return jac


def _names(lay: _Layout, cables: tuple[str, ...], axes: tuple[str, ...]) -> list[str]:
    """One name per parameter (anchor corrections are named after solving, per coordinate)."""
    names = [f"base mode {j}" for j in range(lay.n_base)]
    names += [f"platform mode {j}" for j in range(lay.n_platform)]
    names += [f"{c}.offset" for c in cables]
    for k in range(lay.k):
        names += [f"pose{k}.{a}" for a in axes]
    return names


def _coordinate_names(cables: tuple[str, ...], dim: int, what: str) -> list[str]:
    return [f"{c}.{what}.{'xyz'[j]}" for c in cables for j in range(dim)]


def _setup(
    nominal: Geometry,
    samples: list[RestSample],
    stiffness_N: np.ndarray,
    names: tuple[str, ...],
    axes: tuple[str, ...],
    base: bool,
    platform: bool,
) -> tuple[_Layout, _Problem, np.ndarray, list[str]]:
    """Layout, problem, start vector (poses at their commands, offsets 0) and names;
    :class:`UnidentifiableError` when there are fewer equations than unknowns."""
    n, dim = nominal.base_anchors_m.shape
    dof, k = nominal.pattern.dof, len(samples)
    base_basis = _complement(gauge_basis(nominal.base_anchors_m)) if base else None
    platform_basis = None
    if platform:
        if not nominal.pattern.rotates:
            raise UnidentifiableError("a point-mass platform has no platform anchors to identify")
        # the platform frame is free too: b_i moved rigidly with the poses compensating
        platform_basis = _complement(gauge_basis(nominal.platform_anchors_m))
    lay = _Layout(n, dim, dof, k, base_basis, platform_basis)
    if k * n < lay.size:
        raise UnidentifiableError(
            f"{k} rest poses give {k * n} length equations for {lay.size} unknowns "
            f"({lay.size - k * n} short); need at least {_poses_needed(lay)} poses"
        )
    p0 = np.zeros(lay.size)
    for i, s in enumerate(samples):
        p0[lay.pose(i)] = s.pose_cmd
    return lay, _Problem(nominal, samples, stiffness_N, lay), p0, _names(lay, names, axes)


def design_condition(
    geometry: Geometry,
    poses: np.ndarray,
    stiffness_N: np.ndarray,
    tension_N: np.ndarray,
    names: tuple[str, ...],
    axes: tuple[str, ...],
    *,
    base: bool = True,
    platform: bool = False,
) -> float:
    """Before any motion: the condition number of the identification Jacobian of a fit at
    ``poses`` (K, dof) on ``geometry`` (a calibration with ``base``, else homing: poses and
    offsets alone); :class:`UnidentifiableError` (naming the parameter) when the poses leave
    one undetermined."""
    samples = [RestSample(np.zeros(geometry.n_cables), tension_N, q) for q in poses]
    lay, problem, p0, param_names = _setup(
        geometry, samples, stiffness_N, names, axes, base, platform
    )
    jac = problem.jacobian(p0)
    check_identifiable(jac, param_names, lay, names, 1.0 / MAX_DESIGN_CONDITION)
    return _condition(jac)


def identify(
    nominal: Geometry,
    samples: list[RestSample],
    stiffness_N: np.ndarray,
    names: tuple[str, ...],
    axes: tuple[str, ...],
    *,
    base: bool,
    platform: bool = False,
) -> Fit:
    """Fit poses and offsets (and with ``base``/``platform`` the anchors, gauge fixed) to
    ``samples``; :class:`UnidentifiableError` (naming the worst parameter) when the samples do
    not determine them. ``stiffness_N`` (N,) EA. The offsets start from the first sample
    taken at its commanded pose."""
    lay, problem, p0, param_names = _setup(
        nominal, samples, stiffness_N, names, axes, base, platform
    )
    first = inverse_kinematics(nominal, samples[0].pose_cmd).lengths_m
    p0[lay.offsets] = first / problem.stretch[0] - problem.measured[0]
    check_identifiable(problem.jacobian(p0), param_names, lay, names)
    before = problem.residuals(p0).reshape(lay.k, lay.n)
    solution = least_squares(
        problem.residuals,
        p0,
        jac=problem.jacobian,
        method="lm",
        xtol=1e-12,
        ftol=1e-12,
        gtol=1e-12,
        x_scale="jac",
    )
    p = solution.x
    jac = problem.jacobian(p)
    check_identifiable(jac, param_names, lay, names)
    after = solution.fun.reshape(lay.k, lay.n)
    return Fit(
        geometry=problem.geometry(p),
        offsets_m=p[lay.offsets].copy(),
        poses=np.array([p[lay.pose(i)] for i in range(lay.k)]),
        residual_rms_m=float(np.sqrt(np.mean(after**2))),
        residual_before_m=before,
        residual_after_m=after,
        condition=_condition(jac),
        std=_standard_deviations(jac, solution.fun, lay, param_names, names),
        iterations=int(solution.nfev),
    )


def _poses_needed(lay: _Layout) -> int | str:
    redundancy = lay.n - lay.dof
    if redundancy <= 0:
        return "∞ (the cables are no more than the pose coordinates)"
    fixed = lay.n_base + lay.n_platform + lay.n
    return -(-fixed // redundancy)


def _scaled(jac: np.ndarray) -> np.ndarray:
    norms = np.linalg.norm(jac, axis=0)
    return jac / np.where(norms > 0, norms, 1.0)


def _condition(jac: np.ndarray) -> float:
    s = np.linalg.svd(_scaled(jac), compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 0 else float("inf")


def check_identifiable(
    jac: np.ndarray,
    param_names: list[str],
    lay: _Layout,
    cables: tuple[str, ...],
    tol: float = RANK_TOL,
) -> None:
    """:class:`UnidentifiableError` naming the parameter that dominates the weakest direction
    of the column-scaled Jacobian, when its singular value is below ``tol`` of the largest."""
    scaled = _scaled(jac)
    _, s, vt = np.linalg.svd(scaled, full_matrices=False)
    if s.size and s[-1] > tol * s[0]:
        return
    weak = vt[-1]
    worst = int(np.argmax(np.abs(weak)))
    name = param_names[worst]
    if worst < lay.n_base + lay.n_platform:  # a correction mode: name its anchor coordinate
        if worst < lay.n_base:
            assert lay.base is not None
            coords = lay.base @ weak[: lay.n_base]
            label = "base_anchor"
        else:
            assert lay.platform is not None
            coords = lay.platform @ weak[lay.n_base : lay.offsets.start]
            label = "platform_anchor"
        name = _coordinate_names(cables, lay.dim, label)[int(np.argmax(np.abs(coords)))]
    raise UnidentifiableError(
        f"{name} is not identifiable from these poses (condition "
        f"{s[0] / max(s[-1], 1e-300):.3g}, limit {1 / tol:.3g}); choose poses that move it"
    )


def _standard_deviations(
    jac: np.ndarray,
    residuals: np.ndarray,
    lay: _Layout,
    param_names: list[str],
    cables: tuple[str, ...],
) -> dict[str, float]:
    """σ of each parameter from the covariance σ̂²(JᵀJ)⁻¹, σ̂² = |r|²/(m − p); anchor
    corrections mapped back to anchor coordinates."""
    m, p = jac.shape
    sigma2 = float(residuals @ residuals) / max(1, m - p)
    cov = sigma2 * np.linalg.pinv(jac.T @ jac)
    out: dict[str, float] = {}
    start = 0
    for basis, label in ((lay.base, "base_anchor"), (lay.platform, "platform_anchor")):
        if basis is None:
            continue
        block = slice(start, start + basis.shape[1])
        coord_cov = basis @ cov[block, block] @ basis.T
        for name, var in zip(
            _coordinate_names(cables, lay.dim, label), np.diag(coord_cov), strict=True
        ):
            out[name] = float(np.sqrt(max(var, 0.0)))
        start = block.stop
    for i in range(lay.offsets.start, lay.size):
        out[param_names[i]] = float(np.sqrt(max(cov[i, i], 0.0)))
    return out


def information(
    geometry: Geometry,
    pose: np.ndarray,
    stiffness_N: np.ndarray,
    tension_N: np.ndarray,
    platform: bool = False,
) -> np.ndarray:
    """What one rest pose tells about the anchors and offsets once its own pose is fitted:
    F = J_θᵀ(I − J_q J_q⁺)J_θ, θ = (gauge-free anchor corrections, offsets); (p, p)."""
    sample = RestSample(np.zeros(geometry.n_cables), tension_N, pose)
    n, dim = geometry.base_anchors_m.shape
    moves = _complement(gauge_basis(geometry.platform_anchors_m)) if platform else None
    lay = _Layout(n, dim, geometry.dof, 1, _complement(gauge_basis(geometry.base_anchors_m)), moves)
    p = np.zeros(lay.size)
    p[lay.pose(0)] = pose
    jac = _Problem(geometry, [sample], stiffness_N, lay).jacobian(p)
    jq, jt = jac[:, lay.pose(0)], jac[:, : lay.offsets.stop]
    projector = np.eye(n) - jq @ np.linalg.pinv(jq)
    return jt.T @ projector @ jt


@dataclass(frozen=True)
class LoadCellFit:
    """t = (m − offset)/gain for each cell, from static equilibrium at rest."""

    offset_N: np.ndarray
    gain: np.ndarray
    offset_std_N: np.ndarray
    gain_std: np.ndarray
    residual_rms_N: float
    """RMS of the wrench residual Aᵀt + w over the poses (N, N·m)."""
    residual_before_N: float


def identify_loadcells(
    structure: list[np.ndarray],
    wrench: list[np.ndarray],
    measured: list[np.ndarray],
    gains: bool = False,
) -> LoadCellFit:
    """Static equilibrium at K rest poses (A^T_k (dof, N), w_k (dof,), m_k (N,)):
    offsets only, Σ_i A^T_ki·o_i = A^T_k·m_k + w_k (gains 1: tensions span too little of
    a cell's range at rest to tell a gain from an offset, which then absorbs the error);
    with ``gains``, Σ_i A^T_ki(β_i m_ki − γ_i) = −w_k for β = 1/g, γ = o/g. Linear least
    squares; :class:`UnidentifiableError` with too few poses (K·dof ≥ N, or 2N) or poses
    whose cable directions do not change enough."""
    k = len(structure)
    dof, n = structure[0].shape
    unknowns = 2 * n if gains else n
    if k * dof < unknowns:
        what = "an offset and a gain per cell" if gains else "an offset per cell"
        raise UnidentifiableError(
            f"{k} rest poses give {k * dof} equilibrium equations for {unknowns} unknowns "
            f"({what}); need at least {-(-unknowns // dof)} poses"
        )
    rows, rhs = [], []
    for at, w, m in zip(structure, wrench, measured, strict=True):
        rows.append(np.hstack((at * m, -at)) if gains else at)
        rhs.append(-w if gains else at @ m + w)
    a, b = np.vstack(rows), np.concatenate(rhs)
    scale = np.linalg.norm(a, axis=0)
    s = np.linalg.svd(a / scale, compute_uv=False)
    if s[-1] <= RANK_TOL * s[0]:
        raise UnidentifiableError(
            "the rest poses leave a load-cell offset or gain undetermined (their cable "
            "directions do not change enough); choose poses further apart"
        )
    x, *_ = np.linalg.lstsq(a, b, rcond=None)
    r = a @ x - b
    sigma2 = float(r @ r) / max(1, a.shape[0] - a.shape[1])
    cov = sigma2 * np.linalg.inv(a.T @ a)
    if gains:
        beta, gamma = x[:n], x[n:]
        gain, offset = 1.0 / beta, gamma / beta
        # first-order propagation: g = 1/β, o = γ/β
        var_b, var_g, cov_bg = np.diag(cov)[:n], np.diag(cov)[n:], np.diag(cov[:n, n:])
        gain_std = np.sqrt(var_b) / beta**2
        offset_var = var_g / beta**2 + gamma**2 * var_b / beta**4 - 2 * gamma * cov_bg / beta**3
    else:
        gain, offset = np.ones(n), x
        gain_std, offset_var = np.zeros(n), np.diag(cov)
    before = np.concatenate(
        [at @ m + w for at, w, m in zip(structure, wrench, measured, strict=True)]
    )
    return LoadCellFit(
        offset_N=offset,
        gain=gain,
        offset_std_N=np.sqrt(np.maximum(offset_var, 0.0)),
        gain_std=gain_std,
        residual_rms_N=float(np.sqrt(np.mean(r**2))),
        residual_before_N=float(np.sqrt(np.mean(before**2))),
    )
