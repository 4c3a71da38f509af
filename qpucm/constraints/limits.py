"""Joint limits as bounds on the joint velocity."""

from __future__ import annotations

import numpy as np

from qpucm.geometry.se3 import Array
from qpucm.robots.base import JointLimits


def joint_velocity_bounds(
    q: Array, limits: JointLimits, dt: float, margin: float = 0.0
) -> tuple[Array, Array]:
    """(lb, ub) (nv,) on qdot such that ``q_min + margin <= q + dt qdot <= q_max - margin``
    and ``|qdot| <= v_max``. Where ``q`` is already past a stroke (it never should be), the
    bound lets the joint come back but not go further."""
    lb = np.maximum(-limits.v_max, (limits.q_min + margin - q) / dt)
    ub = np.minimum(limits.v_max, (limits.q_max - margin - q) / dt)
    lb = np.minimum(lb, np.maximum(ub, 0.0))
    ub = np.maximum(ub, np.minimum(lb, 0.0))
    return lb, ub
