"""Kernels of the tool and incision geometry: the closest point on a tool, the snapshot of
:mod:`qpucm.tasks.geometry` and the lateral vector's rows, on float64 arrays.

A tool is a parameter vector ``tool`` (:data:`TOOL_SIZE`,), built by the tool classes of
:mod:`qpucm.geometry.tools` (``kernel_params()``)::

    [kind, length, shaft_length, radius, arc_angle, bend (3), centre (3), normal (3)]

``kind`` is :data:`STRAIGHT` (only ``length`` is read) or :data:`ARC`. All vectors are in
the end-effector frame R_e, in metres.

A closest point is written to ``out`` (:data:`POINT_SIZE`,)::

    [s, point (3), tangent (3), curvature (3), clamped (0. or 1.)]

A snapshot (the geometry of one instant, :class:`qpucm.tasks.geometry.Snapshot`) is
``snap`` (:data:`SNAP_SIZE`,), with the offsets below.
"""

from __future__ import annotations

import math

import numpy as np

from qpucm.kernels.jit import njit
from qpucm.kernels.stack_arrays import scratch2

STRAIGHT = 0.0
ARC = 1.0
TOOL_SIZE = 14
POINT_SIZE = 11

# offsets in a snapshot vector
R_ = 0  # O_r in R_e (3)
CP = 3  # the closest point (POINT_SIZE): s, point, tangent, curvature, clamped
D_ = 14  # d = O_r - p_t' (3)
LAT = 17  # ||d||
THALES = 18  # 1 - d . kappa
TIP_W = 19  # tip in the world (3)
SNAP_SIZE = 22
#: Below this value of 1 - d.kappa the incision point is (numerically) at the tool's centre
#: of curvature: the closest point is not unique and its rate is unbounded (notes item 7).
THALES_EPS = 1e-6


@njit
def _arc_point(tool: np.ndarray, s: float, out: np.ndarray, k: int) -> None:
    """The arc tool's point at ``s`` into ``out[k:k+3]`` (:meth:`ArcTool._arc_point`)."""
    shaft = tool[2]
    if s <= shaft:
        out[k], out[k + 1], out[k + 2] = 0.0, s, 0.0
        return
    r = tool[3]
    phi = max(0.0, s - shaft) / r
    sp, cp = math.sin(phi), math.cos(phi)
    out[k] = tool[8] - r * (cp * tool[5])
    out[k + 1] = tool[9] + r * (sp - cp * tool[6])
    out[k + 2] = tool[10] - r * (cp * tool[7])


@njit
def _arc_point_at(tool: np.ndarray, s: float, clamped: bool, out: np.ndarray) -> None:
    """point, tangent and curvature of the arc tool at ``s`` (:meth:`ArcTool._point_at`)."""
    shaft, r = tool[2], tool[3]
    b0, b1, b2 = tool[5], tool[6], tool[7]
    phi = max(0.0, s - shaft) / r
    sp, cp = math.sin(phi), math.cos(phi)
    out[0] = s
    _arc_point(tool, s, out, 1)
    out[4], out[5], out[6] = sp * b0, cp + sp * b1, sp * b2
    if s < shaft:
        out[7], out[8], out[9] = 0.0, 0.0, 0.0
    else:
        out[7], out[8], out[9] = cp * b0 / r, (cp * b1 - sp) / r, cp * b2 / r
    out[10] = 1.0 if clamped else 0.0


@njit
def _shaft_point(s: float, clamped: bool, out: np.ndarray) -> None:
    out[0] = s
    out[1], out[2], out[3] = 0.0, s, 0.0
    out[4], out[5], out[6] = 0.0, 1.0, 0.0
    out[7], out[8], out[9] = 0.0, 0.0, 0.0
    out[10] = 1.0 if clamped else 0.0


@njit
def closest_point(tool: np.ndarray, x0: float, x1: float, x2: float, out: np.ndarray) -> None:
    """The tool's point closest to ``x`` (R_e, m), clamped at its ends, into ``out``.

    Straight tool: the projection on the y axis. Arc tool: the nearer of the shaft's
    projection and the arc's (:meth:`qpucm.geometry.tools.ArcTool.closest_point`, same
    operations in the same order); on the circle's axis the arc's start is reported, so
    that ``1 - d.kappa = 0`` flags the singularity.
    """
    if tool[0] == STRAIGHT:
        length = tool[1]
        clamped = x1 < 0.0 or x1 > length
        _shaft_point(min(max(x1, 0.0), length), clamped, out)
        return
    shaft, radius, arc_angle = tool[2], tool[3], tool[4]
    r0, r1, r2 = x0 - tool[8], x1 - tool[9], x2 - tool[10]
    n0, n1, n2 = tool[11], tool[12], tool[13]
    rn = r0 * n0 + r1 * n1 + r2 * n2
    i0, i1, i2 = r0 - rn * n0, r1 - rn * n1, r2 - rn * n2
    if i0 * i0 + i1 * i1 + i2 * i2 < (1e-9 * radius) ** 2:
        _arc_point_at(tool, shaft, False, out)
        return
    s_shaft = min(max(x1, 0.0), shaft)
    d_shaft = x0 * x0 + (x1 - s_shaft) ** 2 + x2 * x2
    b0, b1, b2 = tool[5], tool[6], tool[7]
    phi = math.atan2(r1, -(r0 * b0 + r1 * b1 + r2 * b2))
    clamped = False
    if phi < 0.0 or phi > arc_angle:
        clamped = True
        _arc_point(tool, tool[1], out, 1)
        ds = x0 * x0 + (x1 - shaft) ** 2 + x2 * x2
        de = (x0 - out[1]) ** 2 + (x1 - out[2]) ** 2 + (x2 - out[3]) ** 2
        phi = 0.0 if ds <= de else arc_angle
    s_arc = shaft + radius * phi
    _arc_point(tool, s_arc, out, 1)
    e0, e1, e2 = x0 - out[1], x1 - out[2], x2 - out[3]
    if d_shaft < e0 * e0 + e1 * e1 + e2 * e2:
        # past the shaft's far end the arc takes over, so only the base end is a clamp
        _shaft_point(s_shaft, x1 < 0.0, out)
        return
    _arc_point_at(tool, s_arc, clamped, out)


@njit
def snapshot(
    R: np.ndarray,
    p: np.ndarray,
    tool: np.ndarray,
    tip: np.ndarray,
    centre: np.ndarray,
    snap: np.ndarray,
) -> None:
    """The snapshot at the pose ``world <- R_e = (R (3, 3), p (3,))`` of the tool (tip
    ``tip`` (3,) in R_e) relative to the incision centre ``centre`` (3,), world, into
    ``snap`` (:data:`SNAP_SIZE`,) (:func:`qpucm.tasks.geometry.snapshot`): the centre in
    R_e (:func:`incision_in_tool`), the tool's closest point to it, then the rest
    (:func:`complete_snapshot`)."""
    incision_in_tool(R, p, centre, snap)
    closest_point(tool, snap[R_], snap[R_ + 1], snap[R_ + 2], snap[CP : CP + POINT_SIZE])
    complete_snapshot(R, p, tip, snap)


@njit
def incision_in_tool(R: np.ndarray, p: np.ndarray, centre: np.ndarray, snap: np.ndarray) -> None:
    """``snap[R_:R_+3] = R' (centre - p)``: the incision centre O_r (3,), world, in R_e."""
    e0, e1, e2 = centre[0] - p[0], centre[1] - p[1], centre[2] - p[2]
    snap[R_] = R[0, 0] * e0 + R[1, 0] * e1 + R[2, 0] * e2
    snap[R_ + 1] = R[0, 1] * e0 + R[1, 1] * e1 + R[2, 1] * e2
    snap[R_ + 2] = R[0, 2] * e0 + R[1, 2] * e1 + R[2, 2] * e2


@njit
def complete_snapshot(R: np.ndarray, p: np.ndarray, tip: np.ndarray, snap: np.ndarray) -> None:
    """The snapshot's lateral vector, its norm, ``1 - d.kappa`` and the tip in the world,
    from its O_r and closest point (written by :func:`incision_in_tool` and a tool's
    closest point, compiled or not)."""
    cp = snap[CP : CP + POINT_SIZE]
    d0, d1, d2 = snap[R_] - cp[1], snap[R_ + 1] - cp[2], snap[R_ + 2] - cp[3]
    snap[D_], snap[D_ + 1], snap[D_ + 2] = d0, d1, d2
    snap[LAT] = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    if cp[10] != 0.0:
        snap[THALES] = 1.0
    else:
        snap[THALES] = 1.0 - (d0 * cp[7] + d1 * cp[8] + d2 * cp[9])
    t0, t1, t2 = tip[0], tip[1], tip[2]
    snap[TIP_W] = R[0, 0] * t0 + R[0, 1] * t1 + R[0, 2] * t2 + p[0]
    snap[TIP_W + 1] = R[1, 0] * t0 + R[1, 1] * t1 + R[1, 2] * t2 + p[1]
    snap[TIP_W + 2] = R[2, 0] * t0 + R[2, 1] * t1 + R[2, 2] * t2 + p[2]


@njit
def singular(snap: np.ndarray) -> bool:
    """The curvature-centre singularity: the closest point is not clamped and
    ``1 - d.kappa`` is below :data:`THALES_EPS` (it is not unique; its rate is unbounded)."""
    return snap[CP + 10] == 0.0 and snap[THALES] < THALES_EPS


@njit
def through(snap: np.ndarray, tolerance: float) -> bool:
    """The tool passes through the hole: its point closest to the hole's centre is not
    clamped at an end of the tool, or lies within ``tolerance`` (m) of the centre (the tip
    entering the hole). Otherwise the hole lies beyond the tool, even where the in-plane
    lateral error is zero."""
    return snap[CP + 10] == 0.0 or snap[LAT] <= tolerance


@njit
def plane_basis(t0: float, t1: float, t2: float, B: np.ndarray) -> None:
    """(2, 3) orthonormal rows spanning the plane orthogonal to the unit ``t``
    (:func:`qpucm.geometry.se3.orthogonal_basis`)."""
    if abs(t0) < 0.9:
        a0, a1, a2 = 1.0 - t0 * t0, -t0 * t1, -t0 * t2
    else:
        a0, a1, a2 = -t2 * t0, -t2 * t1, 1.0 - t2 * t2
    n = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    a0, a1, a2 = a0 / n, a1 / n, a2 / n
    B[0, 0], B[0, 1], B[0, 2] = a0, a1, a2
    B[1, 0], B[1, 1], B[1, 2] = t1 * a2 - t2 * a1, t2 * a0 - t0 * a2, t0 * a1 - t1 * a0


@njit
def lateral_jacobian(snap: np.ndarray, L: np.ndarray) -> None:
    """(3, 6) interaction matrix of d_rcm, ``L = P W``, row i ``(-P_i, P_i x r)``
    (:attr:`qpucm.tasks.geometry.Snapshot.lateral_jacobian`; the caller checks
    ``1 - d.kappa``)."""
    r0, r1, r2 = snap[R_], snap[R_ + 1], snap[R_ + 2]
    P = scratch2(3, 3)
    if snap[CP + 10] != 0.0:
        for i in range(3):
            for j in range(3):
                P[i, j] = 1.0 if i == j else 0.0
    else:
        k = 1.0 / snap[THALES]
        for i in range(3):
            ti = snap[CP + 4 + i]
            for j in range(3):
                P[i, j] = (1.0 if i == j else 0.0) - ti * (snap[CP + 4 + j] * k)
    for i in range(3):
        p0, p1, p2 = P[i, 0], P[i, 1], P[i, 2]
        L[i, 0], L[i, 1], L[i, 2] = -p0, -p1, -p2
        L[i, 3] = p1 * r2 - p2 * r1
        L[i, 4] = p2 * r0 - p0 * r2
        L[i, 5] = p0 * r1 - p1 * r0
