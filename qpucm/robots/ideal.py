"""The paper's simulated robot: a free 6-DOF end effector that executes the twist exactly."""

from __future__ import annotations

import numpy as np

from qpucm.geometry.se3 import Array, Pose, so3_exp, so3_log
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
        moved = self.forward(q).moved(qdot, dt)
        # Re-orthonormalise so that 10^5 steps do not let R drift off SO(3).
        R = so3_exp(so3_log(moved.R))
        return np.concatenate([moved.p, R.ravel()])

    @staticmethod
    def configuration(pose: Pose) -> Array:
        """The configuration (12,) of a pose."""
        return np.concatenate([np.asarray(pose.p, float), np.asarray(pose.R, float).ravel()])

    def neutral(self) -> Array:
        return self.configuration(Pose.identity())
