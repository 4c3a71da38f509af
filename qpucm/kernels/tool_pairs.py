"""Kernels of the tool-to-tool distance (issue 27, item 2), on float64 arrays: the closest
points of two segments, a witness point's row of the distance's rate, and the whole
vector-field row of two straight tools.

:mod:`qpucm.geometry.distance` calls the first two for every pair of tools (its
segment-segment pieces and its Jacobians), and the compiled coupled QP
(:mod:`qpucm.instruments.compiled_coupled`) the third for a pair of straight tools, so that
both engines take the same floats (exactly (==), ``tests/test_tool_pair_kernel.py``).
Vectors are in the world frame unless a name ends in ``_e`` (R_e, a tool's end-effector
frame); lengths in m.
"""

from __future__ import annotations

import math

import numpy as np

from qpucm.kernels.jit import njit
from qpucm.kernels.linalg import mat_mul

#: Segments whose ``sin^2`` of the angle between them is below this are parallel.
PARALLEL = 1e-24
#: Centre curves closer than this, m, touch: the normal is taken from the tangents (which
#: :func:`straight_pair_row` leaves to Python: it returns NaN).
TOUCH_M = 1e-12
MM_PER_M = 1e3


@njit
def _clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


@njit
def _closest(s: np.ndarray, u: np.ndarray, length: float, x0: float, x1: float, x2: float):
    """``(t, distance)`` of the point of ``s + t u`` (t in [0, length]) closest to x."""
    t = _clamp((x0 - s[0]) * u[0] + (x1 - s[1]) * u[1] + (x2 - s[2]) * u[2], 0.0, length)
    d0, d1, d2 = x0 - (s[0] + t * u[0]), x1 - (s[1] + t * u[1]), x2 - (s[2] + t * u[2])
    return t, math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)


@njit
def _less(d: float, ta: float, tb: float, bd: float, bta: float, btb: float) -> bool:
    """``(d, ta, tb) < (bd, bta, btb)`` as Python compares tuples."""
    if d != bd:
        return d < bd
    return ta < bta if ta != bta else tb < btb


@njit
def segment_pair(
    sa: np.ndarray, ua: np.ndarray, la: float, sb: np.ndarray, ub: np.ndarray, lb: float
) -> tuple[float, float, float]:
    """``(distance, t_a, t_b)`` of the segments ``s + t u`` (unit u, t in [0, l]): the lines'
    solution clamped (on b, b's closest to it, then a's to that) and, as it is
    ill-conditioned for nearly parallel segments, each end against the other segment.
    Parallel segments (``sin^2`` below :data:`PARALLEL`): the middle of their overlap."""
    w0, w1, w2 = sa[0] - sb[0], sa[1] - sb[1], sa[2] - sb[2]
    c = ua[0] * ub[0] + ua[1] * ub[1] + ua[2] * ub[2]
    d = ua[0] * w0 + ua[1] * w1 + ua[2] * w2
    e = ub[0] * w0 + ub[1] * w1 + ub[2] * w2
    if abs(c) < 0.5:
        den = 1.0 - c * c
    else:
        n0 = ua[1] * ub[2] - ua[2] * ub[1]
        n1 = ua[2] * ub[0] - ua[0] * ub[2]
        n2 = ua[0] * ub[1] - ua[1] * ub[0]
        den = n0 * n0 + n1 * n1 + n2 * n2
    if den > PARALLEL:
        ta = _clamp((c * e - d) / den, 0.0, la)
    else:  # b projected on a: [-d, -d + c lb]
        q0, q1 = -d, -d + c * lb
        lo, hi = max(0.0, min(q0, q1)), min(la, max(q0, q1))
        ta = 0.5 * (lo + hi) if lo <= hi else (0.0 if max(q0, q1) < 0.0 else la)
    tb = _clamp(e + c * ta, 0.0, lb)
    ta = _clamp(c * tb - d, 0.0, la)
    g0 = (sa[0] + ta * ua[0]) - (sb[0] + tb * ub[0])
    g1 = (sa[1] + ta * ua[1]) - (sb[1] + tb * ub[1])
    g2 = (sa[2] + ta * ua[2]) - (sb[2] + tb * ub[2])
    bd, bta, btb = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2), ta, tb
    if den <= PARALLEL:
        return bd, bta, btb
    for t in (0.0, la):
        tb, dist = _closest(sb, ub, lb, sa[0] + t * ua[0], sa[1] + t * ua[1], sa[2] + t * ua[2])
        if _less(dist, t, tb, bd, bta, btb):
            bd, bta, btb = dist, t, tb
    for t in (0.0, lb):
        ta, dist = _closest(sa, ua, la, sb[0] + t * ub[0], sb[1] + t * ub[1], sb[2] + t * ub[2])
        if _less(dist, ta, t, bd, bta, btb):
            bd, bta, btb = dist, ta, t
    return bd, bta, btb


@njit
def witness_row(R: np.ndarray, p: np.ndarray, point: np.ndarray, normal: np.ndarray,
                out: np.ndarray) -> None:  # fmt: skip
    """``out = (n_e, x_e x n_e)`` (6,): the rate of a witness point's motion along the unit
    ``normal`` (world) under its tool's body twist ``(v, omega)`` (R_e, m/s and rad/s), with
    ``n_e = R' normal`` and ``x_e = R' (point - p)`` the witness in R_e (pose ``(R, p)``:
    world <- R_e); each product summed over the rows of R in order."""
    w0, w1, w2 = point[0] - p[0], point[1] - p[1], point[2] - p[2]
    for i in range(3):
        out[i] = 0.0 + R[0, i] * normal[0] + R[1, i] * normal[1] + R[2, i] * normal[2]
    x0 = 0.0 + R[0, 0] * w0 + R[1, 0] * w1 + R[2, 0] * w2
    x1 = 0.0 + R[0, 1] * w0 + R[1, 1] * w1 + R[2, 1] * w2
    x2 = 0.0 + R[0, 2] * w0 + R[1, 2] * w1 + R[2, 2] * w2
    out[3] = x1 * out[2] - x2 * out[1]
    out[4] = x2 * out[0] - x0 * out[2]
    out[5] = x0 * out[1] - x1 * out[0]


@njit
def _straight_points(Ra, pa, la, Rb, pb, lb):  # type: ignore[no-untyped-def]
    """The closest points (3,) of two straight tools' centre lines along their R_e's +y from
    ``p`` (poses ``(R, p)``: world <- R_e, lengths ``l``, m), the gap (3,) from a's to b's
    and its length, m."""
    ua, ub = Ra[:, 1].copy(), Rb[:, 1].copy()  # R_e's +y in the world: the tools' axes
    _, ta, tb = segment_pair(pa, ua, la, pb, ub, lb)
    point_a = np.array([pa[0] + ta * ua[0], pa[1] + ta * ua[1], pa[2] + ta * ua[2]])
    point_b = np.array([pb[0] + tb * ub[0], pb[1] + tb * ub[1], pb[2] + tb * ub[2]])
    gap = point_b - point_a
    centre = math.sqrt(gap[0] * gap[0] + gap[1] * gap[1] + gap[2] * gap[2])
    return point_a, point_b, gap, centre


@njit
def surface_points(
    point_a: np.ndarray, point_b: np.ndarray, normal: np.ndarray, radius_a: float,
    radius_b: float, out: np.ndarray,
) -> None:  # fmt: skip
    """``out`` (6,): the witnesses on two bodies' surfaces, world, m: the centre curves'
    closest points (3,) each moved by its radius (m) along the unit ``normal`` (3,) from a's
    to b's (:meth:`qpucm.constraints.clearance.ToolClearance.witness`)."""
    for i in range(3):
        out[i] = point_a[i] + radius_a * normal[i]
        out[3 + i] = point_b[i] - radius_b * normal[i]


@njit
def straight_grade(
    Ra: np.ndarray, pa: np.ndarray, la: float, diameter_a: float,
    Rb: np.ndarray, pb: np.ndarray, lb: float, diameter_b: float, out: np.ndarray,
) -> bool:  # fmt: skip
    """The grading of two straight tools (see :func:`straight_pair_row`): ``out`` (7,) gets
    their bodies' distance (m) and the witness points on each body's surface (3,) each,
    world, m (:func:`surface_points`; the distance that of
    :meth:`qpucm.constraints.clearance.ToolClearance.margin`, exactly (==),
    ``tests/test_tool_pair_kernel.py``). False, ``out`` untouched, where the centre lines
    touch (the normal is then Python's)."""
    point_a, point_b, gap, centre = _straight_points(Ra, pa, la, Rb, pb, lb)
    if not centre > TOUCH_M:
        return False
    normal = gap / centre
    ra, rb = 0.5 * diameter_a, 0.5 * diameter_b
    out[0] = centre - ra - rb
    surface_points(point_a, point_b, normal, ra, rb, out[1:])
    return True


@njit
def straight_pair_row(
    Ra: np.ndarray, pa: np.ndarray, la: float, diameter_a: float, Ja: np.ndarray,
    Rb: np.ndarray, pb: np.ndarray, lb: float, diameter_b: float, Jb: np.ndarray,
    eta: float, d_safe: float, dt: float, row_a: np.ndarray, row_b: np.ndarray,
) -> tuple[float, float]:  # fmt: skip
    """The vector-field row ``row_a @ x_a + row_b @ x_b <= v`` (mm over one step) of two
    straight tools along their R_e's +y from ``p`` (poses ``(R, p)``: world <- R_e), with
    body Jacobians ``J`` (6, nv): ``row = -1e3 dt G J`` with ``Ga = -(n_e, x_e x n_e)`` on
    a's witness, ``Gb = (n_e, x_e x n_e)`` on b's, ``v = 1e3 dt eta (d - d_safe)``
    (:func:`qpucm.geometry.distance.distance_rows`). Returns ``(v, d)``, d the body distance
    (m); NaN for both where the centre lines touch (the normal is then Python's)."""
    point_a, point_b, gap, centre = _straight_points(Ra, pa, la, Rb, pb, lb)
    if not centre > TOUCH_M:
        return math.nan, math.nan
    normal = gap / centre
    distance = centre - 0.5 * diameter_a - 0.5 * diameter_b
    scale = MM_PER_M * dt
    g = np.empty((1, 6))
    witness_row(Ra, pa, point_a, normal, g[0])
    for k in range(6):
        g[0, k] = -scale * (-g[0, k])  # -scale Ga, Ga = -(n_e, x_e x n_e)
    mat_mul(g, Ja, row_a.reshape(1, -1))
    witness_row(Rb, pb, point_b, normal, g[0])
    for k in range(6):
        g[0, k] = -scale * g[0, k]
    mat_mul(g, Jb, row_b.reshape(1, -1))
    return scale * eta * (distance - d_safe), distance
