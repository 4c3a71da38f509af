"""Compiled projection on the built-in reference paths (line, helix, spiral, polyline and
their concatenation), shared by :meth:`qpucm.geometry.paths.Path.project` and the compiled
QP step.

A path is described by three float64 arrays (:func:`assemble` builds them):

* ``table``, shape (k, :data:`TABLE_WIDTH`): one row per segment (a simple path is a
  composite of one segment). Columns: :data:`C_KIND` (a ``KIND_*`` code), :data:`C_OFFSET`
  (arc length where the segment starts in the composite, m), :data:`C_LENGTH` (m),
  :data:`C_DATA` / :data:`C_COUNT` (where the segment's variable-size data starts in ``data``
  and its size parameter), :data:`C_STATE` (where its cache starts in ``state``), then the
  shape's parameters from :data:`C_PARAM` (world frame, m; see the ``_*_PARAMS`` comments).
* ``data``, shape (n,): the polylines' cumulative lengths, segment lengths, vertices and
  directions, and the spirals' ``(phi, s)`` inversion tables. Constant.
* ``state``, shape (:data:`STATE_MEMO` + 2 per spiral,): the mutable part, the last
  projection (its key and result) and each spiral's last ``(s, phi)`` pair, so that the
  kernel repeats the Python objects' caches exactly.

``composite`` (an int) is 1 for a :class:`~qpucm.geometry.paths.CompositePath` (the search
runs over the segments and snaps to joints) and 0 for a simple path.

The kernels reproduce the Python code operation for operation (same window clamp, samples,
Newton iterations, tolerances and tie-breaking), so their results agree to 1e-12 m in ``s``
and the point and to 1e-10 in the tangent and the curvature, as
``tests/test_kernels_paths.py`` asserts.
"""

from __future__ import annotations

import math

import numpy as np

from qpucm.kernels.jit import njit
from qpucm.kernels.stack_arrays import CAPACITY, scratch

KIND_LINE = 0
KIND_HELIX = 1
KIND_SPIRAL = 2
KIND_POLYLINE = 3

C_KIND, C_OFFSET, C_LENGTH, C_DATA, C_COUNT, C_STATE, C_PARAM = 0, 1, 2, 3, 4, 5, 6
TABLE_WIDTH = 22
# line:     C_PARAM + (start (3), direction (3))
# helix:    C_PARAM + (axis point o (3), e1 (3), e2 (3), axis (3), radius, h, L); count 0
# spiral:   C_PARAM + (centre (3), e1 (3), e2 (3), normal (3), r0, b, F(r0), phi_max);
#           count m: data = phi table (m), s table (m); 2 state slots (last s, phi)
# polyline: C_PARAM unused; count n segments: data = cum (n + 1), lens (n), starts (3n),
#           dirs (3n)

PROJECTION_SIZE = 11
"""Size of ``out`` of :func:`project`: ``s`` (m), point (3, m), unit tangent (3), curvature
vector (3, 1/m), all world frame, and ``at_end`` (1.0 or 0.0)."""

STATE_MEMO = 1 + 6 + PROJECTION_SIZE  # valid flag, key (x (3), a, b, end_tol), result
STATUS_OK = 0
STATUS_NOT_FINITE = 1  # x, s_prev or window is not finite
STATUS_NEGATIVE_WINDOW = 2

SAMPLE_STEP = math.pi / 4.0  # rad: sampling step of analytic curves' angle in project()
NEWTON_TOL = 1e-8  # rad: last Newton step (quadratic convergence: the error is ~its square)
NEWTON_MAXITER = 60
TRUST_STEP = 1e-6  # rad: below it, f is too flat to compare and |f'| decides
VERTEX_SNAP = 1e-12  # m: a polyline point this close before a vertex is on the next segment
JOINT_SNAP = 1e-14  # relative: a composite's point this close to a segment's end is the joint


def assemble(
    rows: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(table, data, state)`` of a path from its segments (plain Python, at construction).

    Args:
        rows: per segment ``(row, data, cache)``: its table row (:data:`TABLE_WIDTH`,) with
            :data:`C_OFFSET` set and :data:`C_DATA` relative to its own ``data``, that data,
            and the initial values of its state slots (empty, or ``(s, phi)`` of a spiral).

    Returns:
        The three C-contiguous float64 arrays described in the module docstring.
    """
    table = np.zeros((len(rows), TABLE_WIDTH))
    datas, caches = [], []
    nd, ns = 0, STATE_MEMO
    for j, (row, data, cache) in enumerate(rows):
        table[j] = row
        table[j, C_DATA] = nd
        table[j, C_STATE] = ns
        datas.append(np.asarray(data, dtype=float).ravel())
        caches.append(np.asarray(cache, dtype=float).ravel())
        nd += len(datas[-1])
        ns += len(caches[-1])
    data = np.ascontiguousarray(np.concatenate([np.zeros(0), *datas]))
    state = np.ascontiguousarray(np.concatenate([np.zeros(STATE_MEMO), *caches]))
    return table, data, state


# --------------------------------------------------------------------------------------------
# search helpers


@njit
def _bisect_right(arr, lo, hi, x):  # type: ignore[no-untyped-def]
    """``lo + bisect.bisect_right(arr[lo:hi], x)``."""
    while lo < hi:
        mid = (lo + hi) // 2
        if x < arr[mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo


@njit
def _bisect_left(arr, lo, hi, x):  # type: ignore[no-untyped-def]
    """``lo + bisect.bisect_left(arr[lo:hi], x)``."""
    while lo < hi:
        mid = (lo + hi) // 2
        if arr[mid] < x:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit
def _curve(kind, prm, t):  # type: ignore[no-untyped-def]
    """``(f, f'/2, f''/2)`` of the squared distance at angle ``t`` (helix or spiral).

    ``prm`` is ``(radius, h, L^2, X, Y, Z)`` for the helix and ``(r0, b, Z^2, X, Y, 0)`` for
    the spiral, ``X, Y, Z`` the point in the shape's frame.
    """
    c, sn = math.cos(t), math.sin(t)
    if kind == KIND_HELIX:
        r, h, LL, X, Y, Z = prm
        dx, dy, dz = r * c - X, r * sn - Y, h * t - Z
        g = r * (c * dy - sn * dx) + h * dz
        return dx * dx + dy * dy + dz * dz, g, LL - r * (c * dx + sn * dy)
    r0, bb, ZZ, X, Y, _ = prm
    rho = r0 + bb * t
    dx, dy = rho * c - X, rho * sn - Y
    v1, v2 = bb * c - rho * sn, bb * sn + rho * c
    w1, w2 = -2.0 * bb * sn - rho * c, 2.0 * bb * c - rho * sn
    return (
        dx * dx + dy * dy + ZZ,
        dx * v1 + dy * v2,
        v1 * v1 + v2 * v2 + dx * w1 + dy * w2,
    )


@njit
def _newton(kind, prm, lo, hi, t, f, g, gg):  # type: ignore[no-untyped-def]
    """:func:`qpucm.geometry.paths_base._newton` on :func:`_curve`: ``(t, f(t))``."""
    for _ in range(NEWTON_MAXITER):
        if gg > 0.0:
            step = -g / gg
        else:
            step = (hi - lo) * (-0.5 if g > 0.0 else 0.5)
        tn = t + step
        tn = lo if tn < lo else (hi if tn > hi else tn)
        if abs(tn - t) <= NEWTON_TOL:
            return tn, f  # f changes by ~f' * step: below rounding
        fn, gn, ggn = _curve(kind, prm, tn)
        if fn > f:
            if abs(tn - t) < TRUST_STEP:
                if abs(gn) >= abs(g):
                    break
            else:
                k = 0
                while fn > f and k < 50:
                    tn = t + 0.5 * (tn - t)
                    fn, gn, ggn = _curve(kind, prm, tn)
                    k += 1
                if fn > f:
                    break
        t, f, g, gg = tn, fn, gn, ggn
    return t, f


@njit
def _argmin(kind, prm, lo, hi):  # type: ignore[no-untyped-def]
    """:func:`qpucm.geometry.paths_base._argmin` on :func:`_curve`: ``(t, f(t))``."""
    if not hi > lo:
        return lo, _curve(kind, prm, lo)[0]
    n = int((hi - lo) / SAMPLE_STEP) + 1
    h = (hi - lo) / n
    if n + 1 <= CAPACITY:  # the samples (see qpucm.kernels.stack_arrays)
        ts, fs = scratch(CAPACITY)[: n + 1], scratch(CAPACITY)[: n + 1]
        gs, ggs = scratch(CAPACITY)[: n + 1], scratch(CAPACITY)[: n + 1]
    else:
        ts, fs, gs, ggs = np.empty(n + 1), np.empty(n + 1), np.empty(n + 1), np.empty(n + 1)
    for i in range(n + 1):
        t = lo + i * h if i < n else hi
        ts[i] = t
        fs[i], gs[i], ggs[i] = _curve(kind, prm, t)
    best_t, best_f = lo, math.inf
    for i in range(n + 1):
        fi = fs[i]
        if (i > 0 and fs[i - 1] < fi) or (i < n and fs[i + 1] < fi):
            continue
        a = ts[i - 1] if i > 0 else lo
        b = ts[i + 1] if i < n else hi
        t, f = _newton(kind, prm, a, b, ts[i], fs[i], gs[i], ggs[i])
        if f < best_f:
            best_t, best_f = t, f
    return best_t, best_f


# --------------------------------------------------------------------------------------------
# the shapes: closest point in [a, b] (local arc length) and frame at s


@njit
def _in_frame(row, x0, x1, x2):  # type: ignore[no-untyped-def]
    """``x - origin`` in the shape's frame ``(e1, e2, axis)`` (helix, spiral)."""
    p = C_PARAM
    q0, q1, q2 = x0 - row[p], x1 - row[p + 1], x2 - row[p + 2]
    X = q0 * row[p + 3] + q1 * row[p + 4] + q2 * row[p + 5]
    Y = q0 * row[p + 6] + q1 * row[p + 7] + q2 * row[p + 8]
    Z = q0 * row[p + 9] + q1 * row[p + 10] + q2 * row[p + 11]
    return X, Y, Z


@njit
def _spiral_s_of_phi(row, phi):  # type: ignore[no-untyped-def]
    b = row[C_PARAM + 13]
    rho = row[C_PARAM + 12] + b * phi
    F = 0.5 * (rho * math.sqrt(rho * rho + b * b) / b + b * math.asinh(rho / b))
    return F - row[C_PARAM + 14]


@njit
def _spiral_phi_of_s(row, data, state, s):  # type: ignore[no-untyped-def]
    """``SpiralPath._phi_of_s``: table lookup, then Newton; cached in ``state``."""
    k = int(row[C_STATE])
    if s == state[k]:
        return state[k + 1]
    m, d0 = int(row[C_COUNT]), int(row[C_DATA])
    j = _bisect_right(data, d0 + m, d0 + 2 * m, s) - (d0 + m) - 1
    j = 0 if j < 0 else (m - 2 if j > m - 2 else j)
    pj, pk, sj, sk = data[d0 + j], data[d0 + j + 1], data[d0 + m + j], data[d0 + m + j + 1]
    phi = pj + (pk - pj) * (s - sj) / (sk - sj)
    r0, b = row[C_PARAM + 12], row[C_PARAM + 13]
    for _ in range(8):
        rho = r0 + b * phi
        step = (_spiral_s_of_phi(row, phi) - s) / math.sqrt(rho * rho + b * b)
        phi -= step
        if abs(step) < 1e-8:  # the error left is < step^2 / 4 (s''/s' <= 1/2)
            break
    phi_max = row[C_PARAM + 15]
    phi = 0.0 if phi < 0.0 else (phi_max if phi > phi_max else phi)
    state[k] = s
    state[k + 1] = phi
    return phi


@njit
def _line_closest(row, x0, x1, x2, a, b):  # type: ignore[no-untyped-def]
    p = C_PARAM
    d0, d1, d2 = row[p + 3], row[p + 4], row[p + 5]
    q0, q1, q2 = x0 - row[p], x1 - row[p + 1], x2 - row[p + 2]
    t = q0 * d0 + q1 * d1 + q2 * d2
    t = a if t < a else (b if t > b else t)
    r0, r1, r2 = q0 - t * d0, q1 - t * d1, q2 - t * d2
    return t, r0 * r0 + r1 * r1 + r2 * r2


@njit
def _helix_closest(row, x0, x1, x2, a, b):  # type: ignore[no-untyped-def]
    X, Y, Z = _in_frame(row, x0, x1, x2)
    r, h, L = row[C_PARAM + 12], row[C_PARAM + 13], row[C_PARAM + 14]
    t, f = _argmin(KIND_HELIX, (r, h, L * L, X, Y, Z), a / L, b / L)
    return t * L, f


@njit
def _spiral_closest(row, data, state, x0, x1, x2, a, b):  # type: ignore[no-untyped-def]
    X, Y, Z = _in_frame(row, x0, x1, x2)
    prm = (row[C_PARAM + 12], row[C_PARAM + 13], Z * Z, X, Y, 0.0)
    lo = _spiral_phi_of_s(row, data, state, a)  # before hi: the cache sees the same order
    hi = _spiral_phi_of_s(row, data, state, b)
    t, f = _argmin(KIND_SPIRAL, prm, lo, hi)
    s = _spiral_s_of_phi(row, t)
    k = int(row[C_STATE])
    state[k] = s
    state[k + 1] = t
    return s, f


@njit
def _polyline_closest(row, data, x0, x1, x2, a, b):  # type: ignore[no-untyped-def]
    n, cb = int(row[C_COUNT]), int(row[C_DATA])
    lb, sb, db = cb + n + 1, cb + 2 * n + 1, cb + 5 * n + 1
    j0 = _bisect_left(data, cb, cb + n + 1, a) - cb - 1
    j1 = _bisect_right(data, cb, cb + n + 1, b) - cb - 1
    j0 = 0 if j0 < 0 else j0
    j1 = n - 1 if j1 >= n else j1
    best_s, best_d2 = a, math.inf
    for j in range(j0, j1 + 1):
        c, L = data[cb + j], data[lb + j]
        ta, tb = a - c, b - c
        ta = 0.0 if ta < 0.0 else ta
        tb = L if tb > L else tb
        e0, e1, e2 = data[db + 3 * j], data[db + 3 * j + 1], data[db + 3 * j + 2]
        q0 = x0 - data[sb + 3 * j]
        q1 = x1 - data[sb + 3 * j + 1]
        q2 = x2 - data[sb + 3 * j + 2]
        t = q0 * e0 + q1 * e1 + q2 * e2
        t = ta if t < ta else (tb if t > tb else t)
        r0, r1, r2 = q0 - t * e0, q1 - t * e1, q2 - t * e2
        d2 = r0 * r0 + r1 * r1 + r2 * r2
        if d2 < best_d2:
            best_d2 = d2
            best_s = data[cb + j + 1] if t >= L - VERTEX_SNAP else c + t
    return best_s, best_d2


@njit
def _segment_closest(row, data, state, x0, x1, x2, a, b):  # type: ignore[no-untyped-def]
    """``_closest`` of one shape: ``(s, squared distance)``, ``s`` local to the segment."""
    kind = int(row[C_KIND])
    if kind == KIND_LINE:
        return _line_closest(row, x0, x1, x2, a, b)
    if kind == KIND_HELIX:
        return _helix_closest(row, x0, x1, x2, a, b)
    if kind == KIND_SPIRAL:
        return _spiral_closest(row, data, state, x0, x1, x2, a, b)
    return _polyline_closest(row, data, x0, x1, x2, a, b)


@njit
def _put(out, o, p0, p1, p2, k0, k1, k2, c0, c1, c2):  # type: ignore[no-untyped-def]
    out[o], out[o + 1], out[o + 2] = p0, p1, p2
    out[o + 3], out[o + 4], out[o + 5] = k0, k1, k2
    out[o + 6], out[o + 7], out[o + 8] = c0, c1, c2


@njit
def _plane_frame(row, out, o, p1, p2, p3, k1, k2, k3, c1, c2):  # type: ignore[no-untyped-def]
    """Point ``origin + p1 e1 + p2 e2 + p3 axis``, tangent and curvature in the same basis."""
    p = C_PARAM
    u0, u1, u2 = row[p + 3], row[p + 4], row[p + 5]
    v0, v1, v2 = row[p + 6], row[p + 7], row[p + 8]
    a0, a1, a2 = row[p + 9], row[p + 10], row[p + 11]
    _put(
        out,
        o,
        row[p] + p1 * u0 + p2 * v0 + p3 * a0,
        row[p + 1] + p1 * u1 + p2 * v1 + p3 * a1,
        row[p + 2] + p1 * u2 + p2 * v2 + p3 * a2,
        k1 * u0 + k2 * v0 + k3 * a0,
        k1 * u1 + k2 * v1 + k3 * a1,
        k1 * u2 + k2 * v2 + k3 * a2,
        c1 * u0 + c2 * v0,
        c1 * u1 + c2 * v1,
        c1 * u2 + c2 * v2,
    )


@njit
def _helix_frame(row, s, out, o):  # type: ignore[no-untyped-def]
    r, h, L = row[C_PARAM + 12], row[C_PARAM + 13], row[C_PARAM + 14]
    t = s / L
    c, sn = math.cos(t), math.sin(t)
    p1, p2, p3 = r * c, r * sn, h * t
    w = -r / (L * L)
    _plane_frame(row, out, o, p1, p2, p3, -p2 / L, p1 / L, h / L, w * c, w * sn)


@njit
def _spiral_frame(row, data, state, s, out, o):  # type: ignore[no-untyped-def]
    phi = _spiral_phi_of_s(row, data, state, s)
    b = row[C_PARAM + 13]
    rho = row[C_PARAM + 12] + b * phi
    c, sn, m = math.cos(phi), math.sin(phi), math.sqrt(rho * rho + b * b)
    p1, p2 = rho * c, rho * sn
    k1, k2 = (b * c - p2) / m, (b * sn + p1) / m
    a1, a2 = -2.0 * b * sn - p1, 2.0 * b * c - p2
    along = a1 * k1 + a2 * k2
    m2 = m * m
    _plane_frame(
        row, out, o, p1, p2, 0.0, k1, k2, 0.0, (a1 - along * k1) / m2, (a2 - along * k2) / m2
    )


@njit
def _polyline_frame(row, data, s, out, o):  # type: ignore[no-untyped-def]
    """``PolylinePath._frame``: the point at ``s`` clamped, the tangent of the segment of the
    unclamped ``s`` (outgoing within :data:`VERTEX_SNAP` of a vertex)."""
    n, cb = int(row[C_COUNT]), int(row[C_DATA])
    sb, db = cb + 2 * n + 1, cb + 5 * n + 1
    length = row[C_LENGTH]
    sc = 0.0 if s < 0.0 else (length if s > length else s)
    j = _bisect_right(data, cb, cb + n + 1, sc + VERTEX_SNAP) - cb - 1
    j = 0 if j < 0 else (n - 1 if j >= n else j)
    t = sc - data[cb + j]
    p0 = data[sb + 3 * j] + t * data[db + 3 * j]
    p1 = data[sb + 3 * j + 1] + t * data[db + 3 * j + 1]
    p2 = data[sb + 3 * j + 2] + t * data[db + 3 * j + 2]
    j = _bisect_right(data, cb, cb + n + 1, s + VERTEX_SNAP) - cb - 1
    j = 0 if j < 0 else (n - 1 if j >= n else j)
    k0, k1, k2 = data[db + 3 * j], data[db + 3 * j + 1], data[db + 3 * j + 2]
    _put(out, o, p0, p1, p2, k0, k1, k2, 0.0, 0.0, 0.0)


@njit
def _segment_frame(row, data, state, s, out, o):  # type: ignore[no-untyped-def]
    """``_frame`` of one shape at local ``s``: out[o:o+9] = point, tangent, curvature."""
    kind = int(row[C_KIND])
    if kind == KIND_POLYLINE:
        _polyline_frame(row, data, s, out, o)
        return
    length = row[C_LENGTH]
    s = 0.0 if s < 0.0 else (length if s > length else s)
    if kind == KIND_LINE:
        p = C_PARAM
        d0, d1, d2 = row[p + 3], row[p + 4], row[p + 5]
        p0, p1, p2 = row[p] + s * d0, row[p + 1] + s * d1, row[p + 2] + s * d2
        _put(out, o, p0, p1, p2, d0, d1, d2, 0.0, 0.0, 0.0)
    elif kind == KIND_HELIX:
        _helix_frame(row, s, out, o)
    else:
        _spiral_frame(row, data, state, s, out, o)


# --------------------------------------------------------------------------------------------
# the composite (k rows) and the simple path (one row, composite = 0)


@njit
def _offset(table, j):  # type: ignore[no-untyped-def]
    """Arc length where segment ``j`` starts; ``j = k`` gives the total length."""
    k = table.shape[0]
    if j < k:
        return table[j, C_OFFSET]
    return table[k - 1, C_OFFSET] + table[k - 1, C_LENGTH]


@njit
def path_length(table, composite):  # type: ignore[no-untyped-def]
    """Total arc length of the path, m."""
    return _offset(table, table.shape[0]) if composite else table[0, C_LENGTH]


@njit
def _count(table, x, strict):  # type: ignore[no-untyped-def]
    """How many of the k + 1 offsets are ``< x`` (strict) or ``<= x``: bisect_left/right."""
    n = 0
    for j in range(table.shape[0] + 1):
        o = _offset(table, j)
        if o < x or (not strict and o == x):
            n += 1
    return n


@njit
def _composite_segment(table, s):  # type: ignore[no-untyped-def]
    k = table.shape[0]
    j = _count(table, s, False) - 1
    return 0 if j < 0 else (k - 1 if j >= k else j)


@njit
def _composite_closest(table, data, state, x0, x1, x2, a, b):  # type: ignore[no-untyped-def]
    """``CompositePath._closest``: the best segment; a point at a segment's end is the next
    segment's start."""
    k = table.shape[0]
    j0 = _count(table, a, True) - 1
    j1 = _count(table, b, False) - 1
    j0 = 0 if j0 < 0 else j0
    j1 = k - 1 if j1 > k - 1 else j1
    best_s, best_d2 = a, math.inf
    for j in range(j0, j1 + 1):
        row, o = table[j], table[j, C_OFFSET]
        seg_len = row[C_LENGTH]
        la = a - o
        la = 0.0 if 0.0 > la else la  # max(a - o, 0.0), -0.0 kept as Python does
        lb = b - o
        lb = seg_len if seg_len < lb else lb
        if lb < la:
            continue
        s, d2 = _segment_closest(row, data, state, x0, x1, x2, la, lb)
        if d2 < best_d2:
            best_d2 = d2
            best_s = _offset(table, j + 1) if s >= seg_len * (1.0 - JOINT_SNAP) else o + s
    return best_s, best_d2


@njit
def _frame_into(table, data, state, composite, s, out, o):  # type: ignore[no-untyped-def]
    if composite:
        j = _composite_segment(table, s)
        _segment_frame(table[j], data, state, s - table[j, C_OFFSET], out, o)
    else:
        _segment_frame(table[0], data, state, s, out, o)


@njit
def frame(table, data, state, composite, s, out):  # type: ignore[no-untyped-def]
    """Point (m), unit tangent and curvature vector (1/m) at arc length ``s`` (clamped to
    the path), world frame: ``out[0:3]``, ``out[3:6]``, ``out[6:9]`` (``out`` shape (>= 9,)).

    The same as the path object's ``_frame(s)`` (outgoing tangent at corners and joints).
    """
    _frame_into(table, data, state, composite, s, out, 0)


@njit
def _memo_hit(state, x0, x1, x2, a, b, end_tol):  # type: ignore[no-untyped-def]
    return (
        state[0] == 1.0
        and state[1] == x0
        and state[2] == x1
        and state[3] == x2
        and state[4] == a
        and state[5] == b
        and state[6] == end_tol
    )


@njit
def project(table, data, state, composite, x, s_prev, window, end_tol, out):  # type: ignore[no-untyped-def]
    """``Path.project(x, s_prev, window)``: the closest point with ``s`` in
    ``[s_prev, s_prev + window]`` (both clamped to the path).

    Args:
        table, data, state, composite: the path (module docstring); ``state`` is updated.
        x: the point, m, world frame, shape (3,).
        s_prev: progress of the previous projection, m.
        window: how far ahead to search, m (>= 0).
        end_tol: the path's ``end_tolerance``, m.
        out: shape (:data:`PROJECTION_SIZE`,), written: ``s``, point (3), tangent (3),
            curvature (3), ``at_end`` (1.0 when ``s >= length - end_tol``, else 0.0).

    Returns:
        :data:`STATUS_OK`, or :data:`STATUS_NOT_FINITE` / :data:`STATUS_NEGATIVE_WINDOW`
        (``out`` untouched).
    """
    x0, x1, x2 = x[0], x[1], x[2]
    if not math.isfinite(x0 + x1 + x2 + s_prev + window):
        return STATUS_NOT_FINITE
    if window < 0.0:
        return STATUS_NEGATIVE_WINDOW
    length = path_length(table, composite)
    a = 0.0 if s_prev < 0.0 else (length if s_prev > length else s_prev)
    b = a + window
    if b > length:
        b = length
    if _memo_hit(state, x0, x1, x2, a, b, end_tol):  # a pure function of the key
        for i in range(PROJECTION_SIZE):
            out[i] = state[7 + i]
        return STATUS_OK
    if composite:
        s, _ = _composite_closest(table, data, state, x0, x1, x2, a, b)
    else:
        s, _ = _segment_closest(table[0], data, state, x0, x1, x2, a, b)
    s = a if s < a else (b if s > b else s)
    out[0] = s
    _frame_into(table, data, state, composite, s, out, 1)
    out[10] = 1.0 if s >= length - end_tol else 0.0
    state[0] = 1.0
    state[1], state[2], state[3], state[4], state[5], state[6] = x0, x1, x2, a, b, end_tol
    for i in range(PROJECTION_SIZE):
        state[7 + i] = out[i]
    return STATUS_OK
