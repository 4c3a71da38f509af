"""The per-step geometric snapshot shared by every task.

All vectors here are expressed in the end-effector frame R_e (the paper's left superscript
``e``), in metres, unless the name ends in ``_world``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import numpy as np

from qpucm.geometry.incision import Incision
from qpucm.geometry.se3 import Array, Pose, orthogonal_basis
from qpucm.geometry.tools import Tool, ToolPoint, curvature_centre_error
from qpucm.kernels import geometry as kg
from qpucm.kernels import inside_qp as kq
from qpucm.kernels.geometry import THALES_EPS
from qpucm.kernels.linalg import kernel_array

__all__ = [
    "THALES_EPS",
    "Snapshot",
    "closest_point_rate_matrix",
    "point_velocity_matrix",
    "snapshot",
    "world_point_rate_matrix",
]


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
    """Geometry of the tool and the incision at one instant: the kernels' snapshot vector
    (:mod:`qpucm.kernels.geometry`) with names, and what the rows derive from it, computed
    by the compiled step's own kernels (:func:`qpucm.kernels.inside_qp.plane_geometry`).

    Attributes:
        pose: ``world <- R_e``.
        array: the snapshot vector (:data:`qpucm.kernels.geometry.SNAP_SIZE`,) that every
            lateral row's kernel reads (do not write it).
        tip: tool tip O_t in R_e (3,), m.

    Read-only views of ``array`` (R_e, m): ``r``, the incision centre O_r (the paper's
    ``^e V_er``); ``closest``, the point p_t' of the tool closest to O_r; ``d``, the lateral
    vector ``O_r - p_t'`` (the paper's d_rcm, orthogonal to the tool's tangent at p_t',
    notes item 4); ``lateral``, ``||d||``; ``tip_world``, the tip in the world; ``thales``,
    ``1 - d . kappa`` (the denominator of eqs. 17/38; 1 on straight parts and when p_t' is
    clamped).
    """

    pose: Pose
    array: Array
    tip: Array

    def _view(self, at: int, n: int) -> Array:
        return _read_only(self.array[at : at + n])

    @_cached
    def r(self) -> Array:
        return self._view(kg.R_, 3)

    @_cached
    def d(self) -> Array:
        return self._view(kg.D_, 3)

    @_cached
    def tip_world(self) -> Array:
        return self._view(kg.TIP_W, 3)

    @_cached
    def lateral(self) -> float:
        return float(self.array[kg.LAT])

    @_cached
    def thales(self) -> float:
        return float(self.array[kg.THALES])

    @_cached
    def closest(self) -> ToolPoint:
        at, a = kg.CP, self.array
        return ToolPoint(
            float(a[at]), self._view(at + 1, 3), self._view(at + 4, 3), self._view(at + 7, 3),
            bool(a[at + 10]),
        )  # fmt: skip

    @_cached
    def _plane(self) -> tuple[Array, Array, Array, Array, bool]:
        """(L (3, 6), B L (2, 6), g (6,), B d (2,), singular): the kernel's derived
        quantities; L and B L are not written at the singularity."""
        L, BL, g, pd = np.zeros((3, 6)), np.zeros((2, 6)), np.empty(6), np.empty(2)
        singular = bool(kq.plane_geometry(self.array, L, BL, g, pd))
        return L, BL, g, pd, singular

    def plane_arrays(self) -> tuple[Array, Array, Array, Array]:
        """``(L (3, 6), B L (2, 6), g (6,), B d (2,))`` as the kernels read them (writable
        float64: do not write them); ``L`` and ``B L`` are zeros at the singularity."""
        L, BL, g, pd, _ = self._plane
        return L, BL, g, pd

    @_cached
    def plane_basis(self) -> Array:
        """(2, 3) orthonormal rows spanning the plane orthogonal to the tangent at p_t' (R_e)."""
        return orthogonal_basis(self.closest.tangent)

    @property
    def lateral_jacobian(self) -> Array:
        """(3, 6) interaction matrix of d_rcm (see :class:`qpucm.tasks.lateral.LateralTask`).

        ``L = W - C = P W`` with ``W = (-I, [r]_x)`` (:func:`world_point_rate_matrix`),
        ``C`` of :func:`closest_point_rate_matrix` and ``P = I - t t' / (1 - d.kappa)``
        (``P = I`` when p_t' is clamped); row i is ``(-P_i, P_i x r)``
        (:func:`qpucm.kernels.geometry.lateral_jacobian`). Raises GeometryError at the
        curvature-centre singularity.
        """
        self.require_unique()
        return _read_only(self._plane[0])

    @property
    def plane_d(self) -> Array:
        """(2,) d_rcm in the plane basis: ``plane_basis @ d``, m."""
        return _read_only(self._plane[3])

    @property
    def plane_rate(self) -> Array:
        """(2, 6) rate of :attr:`plane_d` under the body twist (basis held fixed):
        ``plane_basis @ lateral_jacobian``. Raises GeometryError at the singularity."""
        self.require_unique()
        return _read_only(self._plane[1])

    @property
    def norm_rate(self) -> Array:
        """(6,) row g with ``d||d||/dt = g @ xi`` (zeros at ``||d|| = 0``); see
        :meth:`qpucm.tasks.lateral.LateralTask.norm_rate_row`."""
        return _read_only(self._plane[2])

    @property
    def through_hole(self) -> bool:
        """True when the closest point lies inside the tool (not clamped at an end)."""
        return not self.closest.clamped

    def require_unique(self) -> None:
        """Raise GeometryError at the curvature-centre singularity (1 - d.kappa ~ 0, the
        closest point not clamped): there the closest point is not unique."""
        if self._plane[4]:
            raise curvature_centre_error(self.thales)


def _read_only(a: Array) -> Array:
    """A read-only view of ``a`` (the kernels keep reading ``a`` itself)."""
    v = a.view()
    v.flags.writeable = False
    return v


def snapshot(pose: Pose, tool: Tool, incision: Incision) -> Snapshot:
    """Compute the :class:`Snapshot` of ``tool`` at ``pose`` relative to ``incision``."""
    R, p = kernel_array(pose.R), kernel_array(pose.p)
    return Snapshot(pose, tool.snapshot_array(R, p, kernel_array(incision.centre)), tool.tip)


def closest_point_rate_matrix(snap: Snapshot) -> Array:
    """(3, 6) matrix mapping the body twist to the velocity of p_t' along the tool, in R_e.

    ``dp_t'/dt = t t^T / (1 - d.kappa) * dr/dt`` (eqs. 17/39 with the sign of notes item 11;
    ``1 - d.kappa`` equals the paper's ``1 + d^T (C x k)``). Zero when p_t' is clamped at an
    end of the tool. Raises GeometryError at the curvature-centre singularity.
    """
    if snap.closest.clamped:
        return np.zeros((3, 6))
    snap.require_unique()
    t = snap.closest.tangent
    return np.outer(t, t / snap.thales) @ world_point_rate_matrix(snap.r)
