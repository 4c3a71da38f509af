"""The per-step geometric snapshot shared by every task.

All vectors here are expressed in the end-effector frame R_e (the paper's left superscript
``e``), in metres, unless the name ends in ``_world``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from qpucm.exceptions import GeometryError
from qpucm.geometry.incision import Incision
from qpucm.geometry.se3 import Array, Pose, cross3
from qpucm.geometry.tools import Tool, ToolPoint

#: Below this value of 1 - d.kappa the incision point is (numerically) at the tool's centre
#: of curvature: the closest point is not unique and its rate is unbounded (notes item 7).
THALES_EPS = 1e-6
_X = np.array([1.0, 0.0, 0.0])
_Z = np.array([0.0, 0.0, 1.0])


def point_velocity_matrix(x: Array) -> Array:
    """(3, 6) matrix ``(I, -[x]_x)``: velocity in R_e of a point fixed on the tool at ``x``
    (R_e, m) under the body twist ``(v, omega)`` of R_e (eq. 5)."""
    return np.array(
        [
            [1.0, 0.0, 0.0, 0.0, x[2], -x[1]],
            [0.0, 1.0, 0.0, -x[2], 0.0, x[0]],
            [0.0, 0.0, 1.0, x[1], -x[0], 0.0],
        ]
    )


def world_point_rate_matrix(x: Array) -> Array:
    """(3, 6) matrix ``-(I, -[x]_x)``: rate of the R_e coordinates ``x`` of a point fixed in
    the world, under the body twist of R_e.

    This is eq. 8 *with* the minus sign of eq. 9 (notes items 5 and 11): seen from R_e, the
    incision point moves opposite to the end effector. The finite-difference test of
    ``tests/test_tasks.py`` confirms the sign.
    """
    return -point_velocity_matrix(x)


@dataclass(frozen=True)
class Snapshot:
    """Geometry of the tool and the incision at one instant.

    Attributes:
        pose: ``world <- R_e``.
        r: the incision centre O_r in R_e (3,), m (the paper's ``^e V_er``).
        closest: the point p_t' of the tool closest to O_r.
        d: lateral vector ``O_r - p_t'`` in R_e (3,), m (the paper's d_rcm, taken
            orthogonally to the tool tangent at p_t', notes item 4).
        lateral: ``||d||``, m.
        tip: tool tip O_t in R_e (3,), m.
        tip_world: tool tip in the world (3,), m.
        thales: ``1 - d . kappa`` (the denominator of eqs. 17/38; 1 on straight parts).
    """

    pose: Pose
    r: Array
    closest: ToolPoint
    d: Array
    lateral: float
    tip: Array
    tip_world: Array
    thales: float

    @cached_property
    def plane_basis(self) -> Array:
        """(2, 3) orthonormal rows spanning the plane orthogonal to the tangent at p_t' (R_e)."""
        t = self.closest.tangent
        a = _X if abs(t[0]) < 0.9 else _Z
        b1 = a - (a @ t) * t
        b1 /= np.sqrt(b1 @ b1)
        return np.vstack([b1, cross3(t, b1)])

    @cached_property
    def lateral_jacobian(self) -> Array:
        """(3, 6) interaction matrix of d_rcm (see :class:`qpucm.tasks.lateral.LateralTask`)."""
        return world_point_rate_matrix(self.r) - closest_point_rate_matrix(self)

    @property
    def through_hole(self) -> bool:
        """True when the closest point lies inside the tool (not clamped at an end)."""
        return not self.closest.clamped


def snapshot(pose: Pose, tool: Tool, incision: Incision) -> Snapshot:
    """Compute the :class:`Snapshot` of ``tool`` at ``pose`` relative to ``incision``."""
    r = pose.R.T @ (incision.centre - pose.p)
    cp = tool.closest_point(r)
    d = r - cp.point
    lateral = float(np.sqrt(d @ d))
    thales = 1.0 if cp.clamped else 1.0 - float(d @ cp.curvature)
    tip = tool.tip
    return Snapshot(pose, r, cp, d, lateral, tip, pose.R @ tip + pose.p, thales)


def closest_point_rate_matrix(snap: Snapshot) -> Array:
    """(3, 6) matrix mapping the body twist to the velocity of p_t' along the tool, in R_e.

    ``dp_t'/dt = t t^T / (1 - d.kappa) * dr/dt`` (eqs. 17/39 with the sign of notes item 11;
    ``1 - d.kappa`` equals the paper's ``1 + d^T (C x k)``). Zero when p_t' is clamped at an
    end of the tool. Raises GeometryError at the curvature-centre singularity.
    """
    if snap.closest.clamped:
        return np.zeros((3, 6))
    if snap.thales < THALES_EPS:
        raise GeometryError(
            f"the incision point is at the tool's centre of curvature (1 - d.kappa = "
            f"{snap.thales:.3g}); the closest point on the tool is not unique"
        )
    t = snap.closest.tangent
    return np.outer(t, t / snap.thales) @ world_point_rate_matrix(snap.r)
