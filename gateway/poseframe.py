"""The cable state and the external wrench at one commanded pose, computed once per pose.

Distribution, setpoints and the creep monitor's parity projector each need the IK at the
commanded pose in the same tick; one frame (kept while the pose bytes stay the same)
serves them all.
"""

from __future__ import annotations

import numpy as np

from gateway.model.kinematics import CableState, length_jacobian
from gateway.model.statics import external_arrays, pose_statics
from gateway.robot import RobotModel


class PoseFrame:
    """IK and gravity wrench at the last pose asked for."""

    def __init__(self, model: RobotModel) -> None:
        self.model = model
        self._key: bytes | None = None
        self._state: CableState | None = None
        self._gravity = np.zeros(model.pattern.dof)
        self._parity_key = b""
        self._parity = np.zeros((0, 0))
        self.payload_kg = 0.0
        """The payload declared at the COM (the ``payload`` command): its weight and its
        d'Alembert force join the platform's."""
        # numba loads the compiled code on its first call: now, not in a tick
        self.wrench(model.home_pose.copy(), np.zeros(model.pattern.dof))
        self._key = None

    def _at(self, pose: np.ndarray) -> tuple[CableState, np.ndarray]:
        key = pose.tobytes()
        if key != self._key or self._state is None:
            m = self.model
            self._state, self._gravity = pose_statics(
                m.geometry, pose, m.mass_kg, m.com_m, m.gravity_m_s2
            )
            self._key = key
        return self._state, self._gravity

    def take(self, pose: np.ndarray, state: CableState, gravity: np.ndarray) -> None:
        """IK and gravity wrench (dof,) at ``pose`` made elsewhere in one compiled call
        (:func:`gateway.distribution.distribute_at`): the frame of this pose."""
        self._key, self._state, self._gravity = pose.tobytes(), state, gravity

    def state(self, pose: np.ndarray) -> CableState:
        """IK at ``pose`` (dof,): lengths, unit vectors, structure matrix Aᵀ (dof, N)."""
        return self._at(pose)[0]

    def wrench(self, pose: np.ndarray, acceleration: np.ndarray) -> np.ndarray:
        """w_ext (dof,) = gravity + the platform's d'Alembert wrench at q̈ (no rotor
        terms), and the declared payload's: m_p·(g − a) at the COM."""
        m = self.model
        return external_arrays(
            pose,
            np.asarray(acceleration, dtype=float),
            self._at(pose)[1],
            m.mass_kg,
            m.com_m,
            m.gravity_m_s2,
            m.inertia_kg_m2,
            float(self.payload_kg),
        )

    def jacobian(self, pose: np.ndarray) -> np.ndarray:
        """J = ∂l/∂q (N, dof) at ``pose``."""
        return length_jacobian(self.model.geometry, pose, self.state(pose))

    def parity(self, pose: np.ndarray, active: np.ndarray) -> np.ndarray:
        """P = I − J(JᵀJ)⁻¹Jᵀ (N, N) of the ``active`` cables at ``pose``: the length
        errors no pose offset explains."""
        key = pose.tobytes() + active.tobytes()
        if key != self._parity_key:  # at rest the pose stays: once per pose, not per sample
            jac = self.jacobian(pose) * active[:, None]
            self._parity = np.diag(active.astype(float)) - jac @ np.linalg.pinv(jac)
            self._parity_key = key
        return self._parity
