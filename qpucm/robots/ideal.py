"""The paper's simulated robot: a free 6-DOF end effector that executes the twist exactly."""

from __future__ import annotations

import numpy as np

from qpucm.geometry.se3 import Array, Pose
from qpucm.kernels.se3 import ideal_integrate
from qpucm.robots.base import Robot


class IdealRobot(Robot):
    """A 6-DOF end effector with no limits: the joint velocity *is* the body twist.

    Configuration ``q`` (12,): the position of O_e in the world (m, 3) followed by the
    rotation matrix world <- R_e flattened row-major (9). ``qdot`` (6,) is the body twist
    ``(v, omega)`` in R_e; :meth:`integrate` applies ``pose * exp(dt * qdot)`` exactly, as the
    paper's simulator does.
    """

    name = "ideal"
    nq = 12
    nv = 6
    jacobian_conditioned = True  # J = I

    def forward(self, q: Array) -> Pose:
        return Pose(q[3:12].reshape(3, 3), q[:3])

    def jacobian(self, q: Array) -> Array:
        return np.eye(6)

    def joint_velocity(self, q: Array, twist: Array, J: Array | None = None) -> Array:
        return np.array(twist, dtype=float)

    def inverse(self, pose: Pose, q_guess: Array | None = None) -> Array:
        return self.configuration(pose)

    def integrate(self, q: Array, qdot: Array, dt: float) -> Array:
        """``q * exp(dt * qdot)``, R re-orthonormalised through its rotation vector so that
        10^5 steps do not let it drift off SO(3) (:func:`qpucm.kernels.se3.ideal_integrate`)."""
        out = np.empty(12)
        ideal_integrate(
            np.ascontiguousarray(q, dtype=np.float64),
            np.ascontiguousarray(qdot, dtype=np.float64),
            float(dt),
            out,
        )
        return out

    @staticmethod
    def configuration(pose: Pose) -> Array:
        """The configuration (12,) of a pose."""
        return np.concatenate([np.asarray(pose.p, float), np.asarray(pose.R, float).ravel()])

    def neutral(self) -> Array:
        return self.configuration(Pose.identity())
