"""Kernels of the cone of directions at an incision (:class:`qpucm.constraints.cone.DirectionCone`):
the tool's axis where it crosses the wall stays within alpha of the wall's normal, as one
plug-in of the compiled step (:mod:`qpucm.kernels.plugins`) whose functions the reference
step calls too. Each pose function (``rows``, ``angle``, ``correct``) computes the snapshot
and calls its snapshot function (``rows_at``, ``angle_at``, ``correct_at``), which a tool
without kernel parameters (a spline) calls on the snapshot its own closest point gives
(:class:`qpucm.constraints.cone.SnapshotCone`).

``u = R t`` (world) is the unit tangent of the tool at its point closest to the incision
centre O_r; its rate under the body twist ``xi`` of R_e is ``R A xi``, with ``A`` (3, 6, R_e)
``(0, -[t]_x) + kappa (t / (1 - d.kappa))' W`` (``W = -(I, -[r]_x)`` the rate of O_r in R_e;
no sliding term when the closest point is clamped). Rows, in milliradians over one step:
``1e3 Te N B_n R A J x <= 1e3 (rho - N B_n u)`` for the m facets ``N`` (m, 2) of the polygon
inscribed in the circle of radius ``sin(alpha)``, ``B_n`` (2, 3, world) spanning the plane
orthogonal to the wall's normal n.

``params`` (float64): the tool (:data:`qpucm.kernels.geometry.TOOL_SIZE`, R_e, m), the tip
(3, R_e, m), O_r (3, world, m), n (3, world), ``B_n`` (2, 3) row-major, alpha (rad), rho,
the facets m, the through tolerance (m), then N (m, 2) row-major (:func:`cone_params`).
"""

from __future__ import annotations

import math

import numpy as np

from qpucm.kernels import geometry as kg
from qpucm.kernels import plugins as kplug
from qpucm.kernels.jit import njit
from qpucm.kernels.linalg import mat_mul, mat_vec

TOOL, TIP = 0, kg.TOOL_SIZE
CENTRE, NORMAL, PLANE = TIP + 3, TIP + 6, TIP + 9
ALPHA, RHO, M_AT, TOL_AT = PLANE + 6, PLANE + 7, PLANE + 8, PLANE + 9
FACETS = PLANE + 10
MRAD = 1e3  # rows in milliradians
Arr = np.ndarray


def cone_params(
    tool: np.ndarray, tip: np.ndarray, centre: np.ndarray, normal: np.ndarray,
    plane: np.ndarray, alpha: float, rho: float, normals: np.ndarray, through_tolerance: float,
) -> np.ndarray:  # fmt: skip
    """The parameter vector of a cone (see the module)."""
    head = [*tool, *tip, *centre, *normal, *np.asarray(plane).ravel()]
    return np.array(
        [*head, alpha, rho, normals.shape[0], through_tolerance, *normals.ravel()],
        dtype=np.float64,
    )


@njit
def _snapshot(R: np.ndarray, p: np.ndarray, params: np.ndarray) -> np.ndarray:
    """The snapshot relative to O_r at the pose (R, p) (world <- R_e)."""
    snap = np.empty(kg.SNAP_SIZE)
    kg.snapshot(R, p, params[TOOL:TIP], params[TIP:CENTRE], params[CENTRE:NORMAL], snap)
    return snap


@njit
def axis(R: np.ndarray, snap: np.ndarray, u: np.ndarray) -> None:
    """The axis ``u = R t`` (3,), world: the tangent at the snapshot's closest point."""
    t0, t1, t2 = snap[kg.CP + 4], snap[kg.CP + 5], snap[kg.CP + 6]
    for i in range(3):
        u[i] = R[i, 0] * t0 + R[i, 1] * t1 + R[i, 2] * t2


@njit
def _in_plane(params: np.ndarray, u: np.ndarray, out: np.ndarray) -> None:
    """``B_n u`` (2,)."""
    for a in range(2):
        at = PLANE + 3 * a
        out[a] = params[at] * u[0] + params[at + 1] * u[1] + params[at + 2] * u[2]


@njit
def axis_rate(R: np.ndarray, params: np.ndarray, snap: np.ndarray, rate: np.ndarray) -> bool:
    """``rate`` (2, 6) = ``B_n R A``, the rate of ``B_n u`` per unit body twist of R_e at the
    snapshot ``snap`` (the module's ``A``, checked against finite differences of ``B_n u``
    in ``tests/test_extra_constraints.py``); False at the curvature-centre singularity."""
    t = snap[kg.CP + 4 : kg.CP + 7]
    A = np.zeros((3, 6))
    A[0, 4], A[0, 5] = t[2], -t[1]  # -[t]_x: omega x t
    A[1, 3], A[1, 5] = -t[2], t[0]
    A[2, 3], A[2, 4] = t[1], -t[0]
    if snap[kg.CP + 10] == 0.0:
        thales = snap[kg.THALES]
        if thales < kg.THALES_EPS:
            return False
        r0, r1, r2 = snap[kg.R_], snap[kg.R_ + 1], snap[kg.R_ + 2]
        # (t / thales)' W, W = -(I, -[r]_x): the closest point's speed along the tool
        w0, w1, w2 = t[0] / thales, t[1] / thales, t[2] / thales
        s = np.array([-w0, -w1, -w2, w1 * r2 - w2 * r1, w2 * r0 - w0 * r2, w0 * r1 - w1 * r0])
        for i in range(3):
            kappa = snap[kg.CP + 7 + i]
            for j in range(6):
                A[i, j] += kappa * s[j]
    RA = np.empty((3, 6))
    mat_mul(R, A, RA)
    for a in range(2):
        at = PLANE + 3 * a
        for j in range(6):
            rate[a, j] = (
                params[at] * RA[0, j] + params[at + 1] * RA[1, j] + params[at + 2] * RA[2, j]
            )
    return True


@njit
def _facets(params: np.ndarray) -> np.ndarray:
    m = int(params[M_AT])
    return params[FACETS : FACETS + 2 * m].reshape((m, 2))


@njit
def rows_at(
    R: np.ndarray, snap: np.ndarray, J: np.ndarray, dt: float, params: np.ndarray,
    M: np.ndarray, v: np.ndarray,
) -> bool:  # fmt: skip
    """The m rows at the snapshot ``snap`` of the tool at rotation ``R`` (world <- R_e) into
    ``M`` (m, nv) and ``v`` (m,), mrad; False (and NaN rows) at the curvature-centre
    singularity."""
    u, bu, rate = np.empty(3), np.empty(2), np.empty((2, 6))
    axis(R, snap, u)
    if not axis_rate(R, params, snap, rate):
        M[:, :] = math.nan
        v[:] = math.nan
        return False
    _in_plane(params, u, bu)
    N = _facets(params)
    RJ = np.empty((2, J.shape[1]))
    mat_mul(rate, J, RJ)
    for i in range(N.shape[0]):
        for j in range(J.shape[1]):
            M[i, j] = MRAD * dt * (N[i, 0] * RJ[0, j] + N[i, 1] * RJ[1, j])
        v[i] = MRAD * (params[RHO] - (N[i, 0] * bu[0] + N[i, 1] * bu[1]))
    return True


@njit
def rows(
    R: np.ndarray, p: np.ndarray, J: np.ndarray, q: np.ndarray, dt: float, params: np.ndarray,
    M: np.ndarray, v: np.ndarray,
) -> None:  # fmt: skip
    """:func:`rows_at` at the pose (R, p) (the run stops on NaN rows: not finite)."""
    rows_at(R, _snapshot(R, p, params), J, dt, params, M, v)


@njit
def angle_at(R: np.ndarray, snap: np.ndarray, params: np.ndarray, out: np.ndarray) -> None:
    """``out`` (3,): the angle between u and n (rad), ``n . u``, and whether the tool is
    through the incision (1.0, else 0.0: :func:`qpucm.kernels.geometry.through`), at the
    snapshot ``snap`` of the tool at rotation ``R``."""
    u = np.empty(3)
    axis(R, snap, u)
    c = params[NORMAL] * u[0] + params[NORMAL + 1] * u[1] + params[NORMAL + 2] * u[2]
    out[0] = math.acos(max(-1.0, min(1.0, c)))
    out[1] = c
    out[2] = 1.0 if kg.through(snap, params[TOL_AT]) else 0.0


@njit
def angle(R: np.ndarray, p: np.ndarray, params: np.ndarray, out: np.ndarray) -> None:
    """:func:`angle_at` at the pose (R, p)."""
    angle_at(R, _snapshot(R, p, params), params, out)


@njit
def margin(R: np.ndarray, p: np.ndarray, q: np.ndarray, params: np.ndarray) -> float:
    """``alpha - angle(u, n)`` (rad); NaN when the tool is not through the incision or its
    axis points out of the wall (``n . u <= 0``: the rows do not hold there)."""
    out = np.empty(3)
    angle(R, p, params, out)
    if out[2] == 0.0 or out[1] <= 0.0:
        return math.nan
    return params[ALPHA] - out[0]


@njit
def correct_at(
    R: np.ndarray, snap: np.ndarray, Rn: np.ndarray, nxt: np.ndarray, J: np.ndarray,
    x: np.ndarray, dt: float, params: np.ndarray, v: np.ndarray, out: np.ndarray,
) -> None:  # fmt: skip
    """``out`` (m,): ``v`` less ``N m``, m = 1e3 (the true ``B_n u`` after the step ``x``,
    at the snapshot ``nxt`` of the tool at rotation ``Rn``, minus its prediction
    ``B_n (u + Te R A J x)`` from ``snap`` at ``R``), mrad."""
    u, bu, rate = np.empty(3), np.empty(2), np.empty((2, 6))
    axis(R, snap, u)
    axis_rate(R, params, snap, rate)
    _in_plane(params, u, bu)
    xi, rx = np.empty(6), np.empty(2)
    mat_vec(J, x, xi)
    mat_vec(rate, xi, rx)
    un, bn = np.empty(3), np.empty(2)
    axis(Rn, nxt, un)
    _in_plane(params, un, bn)
    m0 = MRAD * (bn[0] - (bu[0] + dt * rx[0]))
    m1 = MRAD * (bn[1] - (bu[1] + dt * rx[1]))
    N = _facets(params)
    for i in range(N.shape[0]):
        out[i] = v[i] - (N[i, 0] * m0 + N[i, 1] * m1)


@njit
def correct(
    R: np.ndarray, p: np.ndarray, J: np.ndarray, q: np.ndarray, dt: float, params: np.ndarray,
    M: np.ndarray, v: np.ndarray, Rn: np.ndarray, pn: np.ndarray, x: np.ndarray, out: np.ndarray,
) -> None:  # fmt: skip
    """:func:`correct_at` of the step ``x`` (nv,) from the pose (R, p) to (Rn, pn)."""
    snap, nxt = _snapshot(R, p, params), _snapshot(Rn, pn, params)
    correct_at(R, snap, Rn, nxt, J, x, dt, params, v, out)


def _entry(io, params, dims, op):  # type: ignore[no-untyped-def]
    return kplug.dispatch(io, params, dims, op, rows, margin, correct)


#: The C entry point of the cone's plug-in (:func:`qpucm.kernels.plugins.dispatch`), as a
#: function that compiles it (or loads it from numba's cache) at its first call.
entry = kplug.cached_entry(_entry)
