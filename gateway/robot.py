"""The numeric model of one robot, built once from its validated profile.

Holds the arrays the math works on (anchors, tension boxes, axial stiffness, mass) and the
solvers that are set up once per robot (the OSQP distributor), so that the cycle, the CLI and
the emulator all read the profile the same way.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gateway.model.cable import cross_section_m2, length_per_radian_m, winding_radius_m
from gateway.model.forward import forward_kinematics
from gateway.model.kinematics import Geometry, inverse_kinematics, length_jacobian
from gateway.model.pose import MotionPattern
from gateway.model.statics import gravity_wrench, inertial_wrench, pose_statics
from gateway.model.tension import QPDistributor
from gateway.model.workspace import FeasibilityResult, WrenchSet, wrench_feasible
from gateway.profile.schema import Robot


@dataclass(frozen=True)
class RobotModel:
    """Arrays of one robot; N cables, dof pose coordinates, dim anchor coordinates."""

    profile: Robot
    geometry: Geometry
    cable_names: tuple[str, ...]
    t_min_N: np.ndarray
    """(N,) lower tension limits."""
    t_max_N: np.ndarray
    """(N,) upper tension limits."""
    axial_stiffness_N: np.ndarray
    """(N,) E·A of each cable at its reference temperature."""
    mass_kg: float
    com_m: np.ndarray
    """(dim,) COM in the platform frame."""
    gravity_m_s2: np.ndarray
    """(dim,)."""
    home_pose: np.ndarray
    """(dof,)."""
    drum_length_per_rad_m: np.ndarray
    """(N,) cable wound per drum radian on the first layer (groove helix, m/rad)."""
    inertia_kg_m2: np.ndarray
    """Platform inertia about its origin, platform frame: (3, 3) 3R3T, (1, 1) Izz 1R2T,
    (0, 0) point mass; unset in the profile: 0.1·m (3R3T) or 0.01·m (1R2T) kg·m²."""
    distributor: QPDistributor = field(repr=False)

    @classmethod
    def from_profile(cls, robot: Robot) -> RobotModel:
        pattern = robot.platform.motion_pattern
        limits = np.array([c.tension_limits_N for c in robot.cables], dtype=float)
        materials = [c.winch.material for c in robot.cables]
        ea = np.array([m.youngs_modulus_Pa * cross_section_m2(m.diameter_m) for m in materials])
        return cls(
            profile=robot,
            geometry=Geometry(
                pattern,
                np.array([c.base_anchor_m for c in robot.cables], dtype=float),
                np.array([c.platform_anchor_m for c in robot.cables], dtype=float),
            ),
            cable_names=tuple(c.name for c in robot.cables),
            t_min_N=limits[:, 0],
            t_max_N=limits[:, 1],
            axial_stiffness_N=ea,
            mass_kg=robot.platform.mass_kg,
            com_m=np.array(robot.platform.com_m, dtype=float),
            gravity_m_s2=np.array(robot.gravity_m_s2, dtype=float),
            home_pose=np.array(robot.workspace.home_pose, dtype=float),
            drum_length_per_rad_m=np.array(
                [
                    length_per_radian_m(
                        winding_radius_m(c.winch.drum_radius_m, c.winch.material.diameter_m),
                        c.winch.groove_pitch_m,
                    )
                    for c in robot.cables
                ]
            ),
            inertia_kg_m2=_inertia(pattern, robot.platform.mass_kg, robot.platform.inertia_kg_m2),
            distributor=QPDistributor(pattern.dof, limits[:, 0], limits[:, 1]),
        )

    @property
    def pattern(self) -> MotionPattern:
        return self.geometry.pattern

    @property
    def n_cables(self) -> int:
        return self.geometry.n_cables

    def external_wrench(
        self, pose: np.ndarray, applied: np.ndarray | None = None, gravity: bool = True
    ) -> np.ndarray:
        """w_ext (dof,) = gravity of the platform at the COM + an applied wrench (dof,)."""
        w = np.zeros(self.pattern.dof) if applied is None else np.asarray(applied, dtype=float)
        if gravity:
            w = w + gravity_wrench(self.pattern, pose, self.mass_kg, self.com_m, self.gravity_m_s2)
        return w

    def rest_wrench(self, pose: np.ndarray, payload_kg: float = 0.0) -> np.ndarray:
        """w_ext (dof,) at rest: the platform's gravity and a payload's at the COM."""
        w = self.external_wrench(pose)
        if payload_kg > 0.0:
            w = w + self.point_mass_wrench(pose, payload_kg)
        return w

    @property
    def reference_tensions_N(self) -> np.ndarray:
        """(N,) t_min + 10 % of each cable's range: the distribution's reference (its
        min-norm objective's centre)."""
        return self.t_min_N + 0.1 * (self.t_max_N - self.t_min_N)

    def inertial_wrench(self, pose: np.ndarray, acceleration: np.ndarray) -> np.ndarray:
        """The platform's d'Alembert wrench (dof,) at ``pose`` accelerating at q̈ (dof,)."""
        return inertial_wrench(
            self.pattern, pose, acceleration, self.mass_kg, self.com_m, self.inertia_kg_m2
        )

    def point_mass_wrench(
        self, pose: np.ndarray, mass_kg: float, acceleration: np.ndarray | None = None
    ) -> np.ndarray:
        """Weight and d'Alembert force (dof,) of a point mass at the COM, m·(g − a), with
        the platform accelerating at q̈ (dof,; None: at rest): a payload."""
        dim = self.pattern.dim
        accel = np.zeros(dim) if acceleration is None else acceleration[:dim]
        return gravity_wrench(self.pattern, pose, mass_kg, self.com_m, self.gravity_m_s2 - accel)

    def wrench_set(
        self, pose: np.ndarray, acceleration: np.ndarray | None = None, payload_kg: float = 0.0
    ) -> WrenchSet:
        """The profile's wrench set at ``pose``: gravity, ± payload, ± external box, and
        with ``acceleration`` q̈ (dof,) the d'Alembert wrench of the platform (and of the
        payload's mass, as a point at the COM) moving so. A declared ``payload_kg`` is
        carried for sure (in the nominal wrench); what the profile allows beyond it may be
        present or not."""
        ws = self.profile.workspace
        payload = self.point_mass_wrench(pose, max(0.0, ws.payload_kg - payload_kg), acceleration)
        nominal = self.external_wrench(pose)
        if acceleration is not None:
            nominal = nominal + self.inertial_wrench(pose, acceleration)
        if payload_kg > 0.0:
            nominal = nominal + self.point_mass_wrench(pose, payload_kg, acceleration)
        half = np.array(list(ws.force_range_N) + list(ws.moment_range_Nm), dtype=float)
        return WrenchSet(nominal, payload, half)

    def load_compiled(self) -> None:
        """Call each compiled kinematics routine once: numba loads it from its cache on the
        first call (~5 ms each), which must not happen inside a real-time tick (the creep
        monitor's first parity projector stalled one 5.3 ms)."""
        home, geometry = self.home_pose, self.geometry
        state = inverse_kinematics(geometry, home)
        length_jacobian(geometry, home, state)
        forward_kinematics(geometry, state.lengths_m, home)
        pose_statics(geometry, home, self.mass_kg, self.com_m, self.gravity_m_s2)

    def pose_feasible(
        self, pose: np.ndarray, active: np.ndarray | None = None
    ) -> FeasibilityResult:
        """WFW membership of ``pose`` for the profile's wrench set."""
        state = inverse_kinematics(self.geometry, pose)
        return wrench_feasible(
            self.distributor, state.structure_matrix, self.wrench_set(pose).vertices(), active
        )


def _inertia(
    pattern: MotionPattern, mass_kg: float, inertia: list[float] | list[list[float]] | float | None
) -> np.ndarray:
    if pattern is MotionPattern.P3R3T:
        if inertia is None:
            return np.eye(3) * 0.1 * mass_kg
        return np.diag(inertia) if np.ndim(inertia) == 1 else np.array(inertia, dtype=float)
    if pattern is MotionPattern.P1R2T:
        return np.array([[float(inertia) if inertia is not None else 0.01 * mass_kg]])
    return np.zeros((0, 0))
