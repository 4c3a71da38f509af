"""The per-step geometric snapshot shared by every task.

All vectors here are expressed in the end-effector frame R_e (the paper's left superscript
``e``), in metres, unless the name ends in ``_world``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import numpy as np

from qpucm.exceptions import GeometryError
from qpucm.geometry.incision import Incision
from qpucm.geometry.se3 import Array, Pose, orthogonal_basis
from qpucm.geometry.start import lateral_interaction_matrix
from qpucm.geometry.tools import Tool, ToolPoint
from qpucm.kernels.linalg import dot

#: Below this value of 1 - d.kappa the incision point is (numerically) at the tool's centre
#: of curvature: the closest point is not unique and its rate is unbounded (notes item 7).
THALES_EPS = 1e-6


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


_T = TypeVar("_T")


class _cached(Generic[_T]):  # noqa: N801 - used like functools.cached_property
    """``functools.cached_property`` without its lock: Python 3.11 takes an RLock at every
    first access, and a control step reads several of these per snapshot. The value
    goes to the instance's ``__dict__``, which then shadows this (non-data) descriptor."""

    def __init__(self, func: Callable[[Any], _T]) -> None:
        self.func = func
        self.name = func.__name__
        self.__doc__ = func.__doc__

    def __get__(self, obj: Any, owner: type | None = None) -> _T:
        if obj is None:
            return self  # type: ignore[return-value]
        value = self.func(obj)
        obj.__dict__[self.name] = value
        return value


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

    @_cached
    def plane_basis(self) -> Array:
        """(2, 3) orthonormal rows spanning the plane orthogonal to the tangent at p_t' (R_e)."""
        return orthogonal_basis(self.closest.tangent)

    @_cached
    def lateral_jacobian(self) -> Array:
        """(3, 6) interaction matrix of d_rcm (see :class:`qpucm.tasks.lateral.LateralTask`).

        ``L = W - C = P W`` with ``W = (-I, [r]_x)`` (:func:`world_point_rate_matrix`),
        ``C`` of :func:`closest_point_rate_matrix` and ``P = I - t t' / (1 - d.kappa)``
        (``P = I`` when p_t' is clamped); row i is ``(-P_i, P_i x r)``
        (:func:`qpucm.geometry.start.lateral_interaction_matrix`).
        """
        if not self.closest.clamped:
            _check_thales(self)
        return lateral_interaction_matrix(
            self.r, self.closest.tangent, self.closest.clamped, self.thales
        )

    @_cached
    def plane_d(self) -> Array:
        """(2,) d_rcm in the plane basis: ``plane_basis @ d``, m."""
        return dot(self.plane_basis, self.d)  # the kernels' loops (qpucm.kernels.linalg)

    @_cached
    def plane_rate(self) -> Array:
        """(2, 6) rate of :attr:`plane_d` under the body twist (basis held fixed):
        ``plane_basis @ lateral_jacobian``."""
        return dot(self.plane_basis, self.lateral_jacobian)

    @_cached
    def norm_rate(self) -> Array:
        """(6,) row g with ``d||d||/dt = g @ xi`` (zeros at ``||d|| = 0``); see
        :meth:`qpucm.tasks.lateral.LateralTask.norm_rate_row`."""
        if self.lateral < 1e-15:
            return np.zeros(6)
        return (self.d / self.lateral) @ world_point_rate_matrix(self.r)

    @property
    def through_hole(self) -> bool:
        """True when the closest point lies inside the tool (not clamped at an end)."""
        return not self.closest.clamped


def snapshot(pose: Pose, tool: Tool, incision: Incision) -> Snapshot:
    """Compute the :class:`Snapshot` of ``tool`` at ``pose`` relative to ``incision``."""
    # On plain floats: a control step takes three snapshots, and numpy's per-call cost on
    # 3-vectors is larger than the arithmetic.
    R00, R01, R02, R10, R11, R12, R20, R21, R22 = np.asarray(pose.R, dtype=float).ravel().tolist()
    p0, p1, p2 = np.asarray(pose.p, dtype=float).tolist()
    c0, c1, c2 = incision.centre.tolist()
    e0, e1, e2 = c0 - p0, c1 - p1, c2 - p2
    r = np.array(
        [
            R00 * e0 + R10 * e1 + R20 * e2,
            R01 * e0 + R11 * e1 + R21 * e2,
            R02 * e0 + R12 * e1 + R22 * e2,
        ]
    )  # R' (O_r - p)
    cp = tool.closest_point(r)
    d = r - cp.point
    d0, d1, d2 = d.tolist()
    lateral = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    if cp.clamped:
        thales = 1.0
    else:
        k0, k1, k2 = cp.curvature.tolist()
        thales = 1.0 - (d0 * k0 + d1 * k1 + d2 * k2)
    tip = tool.tip
    t0, t1, t2 = tip.tolist()
    tip_world = np.array(
        [
            R00 * t0 + R01 * t1 + R02 * t2 + p0,
            R10 * t0 + R11 * t1 + R12 * t2 + p1,
            R20 * t0 + R21 * t1 + R22 * t2 + p2,
        ]
    )
    return Snapshot(pose, r, cp, d, lateral, tip, tip_world, thales)


def closest_point_rate_matrix(snap: Snapshot) -> Array:
    """(3, 6) matrix mapping the body twist to the velocity of p_t' along the tool, in R_e.

    ``dp_t'/dt = t t^T / (1 - d.kappa) * dr/dt`` (eqs. 17/39 with the sign of notes item 11;
    ``1 - d.kappa`` equals the paper's ``1 + d^T (C x k)``). Zero when p_t' is clamped at an
    end of the tool. Raises GeometryError at the curvature-centre singularity.
    """
    if snap.closest.clamped:
        return np.zeros((3, 6))
    _check_thales(snap)
    t = snap.closest.tangent
    return np.outer(t, t / snap.thales) @ world_point_rate_matrix(snap.r)


def _check_thales(snap: Snapshot) -> None:
    """Raise GeometryError at the curvature-centre singularity (1 - d.kappa ~ 0)."""
    if snap.thales < THALES_EPS:
        raise GeometryError(
            f"the incision point is at the tool's centre of curvature (1 - d.kappa = "
            f"{snap.thales:.3g}); the closest point on the tool is not unique"
        )
