"""The paper's angular alignment task e_rcm (eqs. 6, 11-17)."""

from __future__ import annotations

import math

import numpy as np

from qpucm.exceptions import GeometryError
from qpucm.geometry.se3 import Array, cross3, skew
from qpucm.tasks.geometry import Snapshot, closest_point_rate_matrix, world_point_rate_matrix


def _unit_rate(x: Array, x_rate: Array) -> tuple[Array, Array]:
    """Unit vector of x (3,) and the (3, 6) rate of that unit vector, given x's rate (3, 6)."""
    n = math.sqrt(float(x @ x))
    u = x / n
    return u, (np.eye(3) - np.outer(u, u)) @ x_rate / n


class AlignmentTask:
    """``e_rcm = u_et' x u_er`` (R_e, (3,)): the chord O_e -> p_t' against O_e -> O_r.

    For a straight tool the chord is the tool axis ``^e y`` and this is eq. 6. The paper's
    matrix (eq. 13) is ``L = [u_et']_x L_uer - [u_er]_x L_uet'`` with

    * ``L_uer = (I - u u^T) / ||r|| @ (-(I, -[r]_x))`` — eq. 9, whose minus sign is right
      (notes items 5, 11);
    * ``L_uet' = (I - u u^T) / ||p_t'|| @ L_et'`` with ``L_et' = t t^T / (1 - d.kappa)
      @ (-(I, -[r]_x))`` — eq. 17, which as printed lacks that minus sign.

    The finite-difference tests decide the signs. ``L`` has rank 2 (notes item 12): its
    pseudo-inverse must be truncated, see :func:`qpucm.controllers.paper.pinv_truncated`.
    """

    def error(self, snap: Snapshot) -> Array:
        """e_rcm in R_e (3,), dimensionless (the sine of the misalignment)."""
        return cross3(_unit(self._chord(snap)), _unit(snap.r))

    def jacobian(self, snap: Snapshot) -> Array:
        """(3, 6) interaction matrix of e_rcm under the body twist of R_e."""
        chord = self._chord(snap)  # raises first where the chord is undefined
        u_er, L_uer = _unit_rate(snap.r, world_point_rate_matrix(snap.r))
        u_et, L_uet = _unit_rate(chord, closest_point_rate_matrix(snap))
        return skew(u_et) @ L_uer - skew(u_er) @ L_uet

    @staticmethod
    def angle_deg(snap: Snapshot) -> float:
        """Misalignment between the chord and O_e -> O_r, degrees (what Table II reports)."""
        return AlignmentTask.chord_angle_deg(snap.closest.point, snap.r)

    @staticmethod
    def chord_angle_deg(closest: Array, r: Array) -> float:
        """:meth:`angle_deg` from the closest point ``closest`` (3,) and O_r ``r`` (3,), both
        in R_e (m); raises GeometryError when the chord is undefined."""
        c0, c1, c2 = AlignmentTask._chord_of(closest).tolist()
        r0, r1, r2 = r.tolist()
        x0, x1, x2 = c1 * r2 - c2 * r1, c2 * r0 - c0 * r2, c0 * r1 - c1 * r0  # c x r
        cross = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
        return math.degrees(math.atan2(cross, c0 * r0 + c1 * r1 + c2 * r2))

    @staticmethod
    def _chord(snap: Snapshot) -> Array:
        return AlignmentTask._chord_of(snap.closest.point)

    @staticmethod
    def _chord_of(c: Array) -> Array:
        if float(c @ c) < 1e-18:
            raise GeometryError(
                "the incision point projects onto the tool base O_e: the chord O_e -> p_t' "
                "is undefined (is the incision behind the end effector?)"
            )
        return c


def _unit(x: Array) -> Array:
    return x / math.sqrt(float(x @ x))
