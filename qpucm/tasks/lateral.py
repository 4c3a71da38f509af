"""The lateral (RCM/UCM) task: the vector d_rcm from the tool body to the incision centre."""

from __future__ import annotations

from qpucm.geometry.se3 import Array
from qpucm.tasks.geometry import Snapshot


class LateralTask:
    """Error ``d = O_r - p_t'`` (R_e, (3,), m) and its exact interaction matrix.

    ``dd/dt = L @ xi`` with ``L = (I - t t^T / (1 - d.kappa)) @ (-(I, -[r]_x))`` (3, 6), the
    curvature term included (the closest point slides along a curved tool). The rows that
    act on ``d`` itself are the two orthogonal to the tangent t at p_t'; along t,
    ``L`` describes how the normal plane turns with the closest point.
    """

    def error(self, snap: Snapshot) -> Array:
        """d_rcm in R_e (3,), m."""
        return snap.d

    def jacobian(self, snap: Snapshot) -> Array:
        """(3, 6) interaction matrix of d_rcm under the body twist of R_e (cached on ``snap``)."""
        return snap.lateral_jacobian

    @staticmethod
    def plane_basis(snap: Snapshot) -> Array:
        """(2, 3) orthonormal rows spanning the plane orthogonal to the tangent at p_t'
        (cached on ``snap``)."""
        return snap.plane_basis

    @staticmethod
    def norm_rate_row(snap: Snapshot) -> Array:
        """(6,) row g with ``d||d||/dt = g @ xi`` (valid for ``||d|| > 0``).

        Because d is orthogonal to t, the curvature term drops out: ``g = d^T (-(I,-[r]_x))/||d||``
        (cached on ``snap``).
        """
        return snap.norm_rate
