"""The minimum distance between two tools' bodies, its witnesses and its rate under the tools'
body twists (issue 27, item 2): the geometry of the tool-to-tool hard inequality.

A body is the set of points within ``diameter / 2`` of the tool's centre curve, so the body
distance is the centre curves' distance less both radii (negative when the bodies overlap).
A centre curve is cut into world pieces: a straight tool is a segment, an arc tool its shaft
(if any) then its arc, a spline tool one curve. The distance is the least over piece pairs:

* segment-segment: the clamped closed form and each end against the other segment;
* segment-arc, exact: each piece's ends against the other (closed forms) and the interior
  stationary points, the roots of a quartic in ``tan(phi / 2)``;
* arc-arc and any pair with a spline: a scan of one piece against the other's exact closest
  point, then, around each local minimum the scan's Lipschitz bound does not rule out, the
  root of the distance's slope (to 1e-14 in the parameter). No brute-force distance of the
  tests comes below it by 1e-12 m (the most seen: 2e-16 m; 2e-12 m with a spline);
* a spline is refined on a cubic Hermite curve through its points and unit tangents every
  :data:`SPLINE_NODE_SPACING_M` (read once per tool), 2e-10 m off its curve for a 16 mm bend.

The rate under the body twists ``xi = (v, omega)`` of both R_e frames (in R_e, m/s and
rad/s, :mod:`qpucm.geometry.se3`) is the witnesses' relative velocity along the normal,
``d(distance)/dt = Ga @ xi_a + Gb @ xi_b``: at a minimum the witnesses' motion along the
curves does not enter to first order. Where the minimum is not unique (parallel segments, two
equal minima) the distance is not differentiable; the rows use the reported witnesses.
"""

from __future__ import annotations

import bisect
import math
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from itertools import pairwise
from typing import Any

import numpy as np

from qpucm.exceptions import ConfigError, quote
from qpucm.geometry.se3 import Array, Pose, orthogonal_basis
from qpucm.geometry.tools import ArcTool, SplineTool, StraightTool, Tool, si_number
from qpucm.kernels import tool_pairs as _kpairs
from qpucm.kernels.linalg import dot, kernel_array
from qpucm.units import MM_PER_M

Vec = tuple[float, float, float]
_ZERO: Vec = (0.0, 0.0, 0.0)
_KINDS = "StraightTool, ArcTool or SplineTool"  # the tools this module knows
#: ``x -> (distance, slope, other)``: a piece's distance to another at its parameter ``x``,
#: a number of the sign of ``d distance / dx``, the other piece's parameter.
Probe = Callable[[float], tuple[float, float, float]]

#: A spline's Hermite table has nodes at most this far apart along the tool, m.
SPLINE_NODE_SPACING_M = 1e-4
#: Its coarse scan visits nodes about this far apart, m.
SPLINE_SCAN_SPACING_M = 5e-4
#: Cells of an arc's coarse scan (an arc is less than a half turn: under 0.05 rad a cell).
ARC_SCAN_CELLS = 64
_UNIT_GRID = np.linspace(0.0, 1.0, ARC_SCAN_CELLS + 1)  # an arc's scan, in units of its angle
#: Centre curves closer than this, m, touch: the normal is taken from the tangents.
TOUCH_M = _kpairs.TOUCH_M
_X_TOLERANCE = 1e-14  # the refinements' last bracket, in the piece's parameter (m or rad)
_MAX_CANDIDATES = 4  # the scan refines at most this many of its local minima (the lowest)


def _sub(a: Vec, b: Vec) -> Vec:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _dot(a: Vec, b: Vec) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _along(a: Vec, t: float, u: Vec) -> Vec:  # a + t u
    return (a[0] + t * u[0], a[1] + t * u[1], a[2] + t * u[2])


def _cross(a: Vec, b: Vec) -> Vec:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _norm(a: Vec) -> float:
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


def _clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


class _Frame:
    """A pose world <- R_e on plain floats, for the per-call arithmetic, from a :class:`Pose`
    with a finite rotation (3, 3) and translation (3,), m; else a ConfigError naming ``field``."""

    __slots__ = ("R", "p")

    def __init__(self, field: str, pose: Any) -> None:
        if not isinstance(pose, Pose):
            raise ConfigError(field, f"must be a qpucm Pose (world <- R_e), got {quote(pose)}")
        R, p = np.asarray(pose.R), np.asarray(pose.p)
        numeric = R.dtype.kind in "fi" and p.dtype.kind in "fi"
        if not numeric or R.shape != (3, 3) or p.shape != (3,):
            raise ConfigError(field, f"R, p must be (3, 3), (3,) numbers: {R.shape}, {p.shape}")
        self.R: list[Vec] = [tuple(row) for row in R.tolist()]  # type: ignore[misc]
        self.p: Vec = tuple(p.tolist())  # type: ignore[assignment]
        if not all(math.isfinite(x) for x in (*self.R[0], *self.R[1], *self.R[2], *self.p)):
            raise ConfigError(field, "R and p must be finite (no nan or inf), m")
        r0, r1, r2 = self.R
        gram = [_dot(r0, r0) - 1.0, _dot(r1, r1) - 1.0, _dot(r2, r2) - 1.0]
        gram += [_dot(r0, r1), _dot(r0, r2), _dot(r1, r2)]
        if max(map(abs, gram)) > 1e-6 or _dot(r0, _cross(r1, r2)) < 0.0:
            raise ConfigError(field, "R must be a rotation matrix (orthonormal, det +1)")

    def rotate(self, x: Vec) -> Vec:
        r0, r1, r2 = self.R
        return (_dot(r0, x), _dot(r1, x), _dot(r2, x))

    def act(self, x: Vec) -> Vec:
        r = self.rotate(x)
        return (r[0] + self.p[0], r[1] + self.p[1], r[2] + self.p[2])


class _Segment:
    """``start + t axis``, ``t`` in ``[0, length]`` (world, m): the tool's arc length."""

    __slots__ = ("start", "axis", "length")

    def __init__(self, start: Vec, axis: Vec, length: float) -> None:
        self.start, self.axis, self.length = start, axis, length

    def point(self, t: float) -> Vec:
        return _along(self.start, t, self.axis)

    def velocity(self, t: float) -> Vec:
        return self.axis

    def arc_length(self, t: float) -> float:
        return t

    def closest(self, x: Vec) -> tuple[float, float, Vec]:
        """``(t, distance, point)`` of the segment's point closest to ``x`` (world)."""
        t = _clamp(_dot(_sub(x, self.start), self.axis), 0.0, self.length)
        q = self.point(t)
        return t, _norm(_sub(x, q)), q

    def distances(self, X: Array) -> Array:
        """(n,) distances of the points ``X`` (n, 3), world, to the segment."""
        rel = X - np.asarray(self.start)
        t = np.clip(rel @ np.asarray(self.axis), 0.0, self.length)
        return np.linalg.norm(rel - t[:, None] * np.asarray(self.axis), axis=1)


class _Arc:
    """``centre + radius (sin phi e1 - cos phi e2)``, ``phi`` in ``[0, angle]`` (world, m);
    tool arc length ``s0 + radius phi``."""

    __slots__ = ("centre", "e1", "e2", "radius", "angle", "s0", "speed")

    def __init__(self, centre: Vec, e1: Vec, e2: Vec, r: float, angle: float, s0: float) -> None:
        self.centre, self.e1, self.e2 = centre, e1, e2
        self.radius, self.angle, self.s0, self.speed = r, angle, s0, r

    def point(self, phi: float) -> Vec:
        r = self.radius
        return _along(_along(self.centre, r * math.sin(phi), self.e1), -r * math.cos(phi), self.e2)

    def velocity(self, phi: float) -> Vec:
        r = self.radius
        return _along(_along(_ZERO, r * math.cos(phi), self.e1), r * math.sin(phi), self.e2)

    def arc_length(self, phi: float) -> float:
        return self.s0 + self.radius * phi

    def closest(self, x: Vec) -> tuple[float, float, Vec]:
        """``(phi, distance, point)`` of the arc's point closest to ``x`` (world): the circle's
        nearest point if on the arc, else the nearer end (on the axis all tie: ``phi = 0``)."""
        rel = _sub(x, self.centre)
        phi = math.atan2(_dot(rel, self.e1), -_dot(rel, self.e2))
        if not 0.0 <= phi <= self.angle:
            q0, q1 = self.point(0.0), self.point(self.angle)
            phi = 0.0 if _norm(_sub(x, q0)) <= _norm(_sub(x, q1)) else self.angle
        q = self.point(phi)
        return phi, _norm(_sub(x, q)), q

    def points(self, phi: Array) -> Array:
        """(n, 3) arc points at the angles ``phi`` (n,) (the scan's: :meth:`grid`), world."""
        a, b = self.radius * np.sin(phi)[:, None], -self.radius * np.cos(phi)[:, None]
        return np.asarray(self.centre) + a * np.asarray(self.e1) + b * np.asarray(self.e2)

    def distances(self, X: Array) -> Array:
        """(n,) distances of the points ``X`` (n, 3), world, to the arc."""
        rel = X - np.asarray(self.centre)
        phi = np.arctan2(rel @ np.asarray(self.e1), -(rel @ np.asarray(self.e2)))
        on = np.linalg.norm(X - self.points(np.clip(phi, 0.0, self.angle)), axis=1)
        ends = self.points(np.array([0.0, self.angle]))
        d_ends = np.linalg.norm(X[:, None, :] - ends[None, :, :], axis=2).min(axis=1)
        return np.where((phi >= 0.0) & (phi <= self.angle), on, d_ends)

    def grid(self) -> Array:
        return self.angle * _UNIT_GRID


@dataclass(frozen=True)
class _HermiteTable:
    """A spline tool's points and unit tangents (R_e) at nodes ``s`` (m), read once per tool
    from its ``point`` and ``tangent``; ``scan`` indexes every few nodes (the coarse scan)."""

    s: list[float]
    points: list[Vec]
    tangents: list[Vec]
    scan: Array  # node indices of the coarse scan, int (m,)
    scan_points: Array  # (m, 3), R_e, m

    @staticmethod
    def of(tool: SplineTool) -> _HermiteTable:
        n = max(33, math.ceil(tool.length / SPLINE_NODE_SPACING_M) + 1)
        s = np.linspace(0.0, tool.length, n)
        pts = np.array([tool.point(float(x)) for x in s])
        tans = np.array([tool.tangent(float(x)) for x in s])
        stride = max(1, round(SPLINE_SCAN_SPACING_M / (s[1] - s[0])))
        scan = np.unique(np.append(np.arange(0, n, stride), n - 1))
        vecs = [tuple(r) for r in pts.tolist()], [tuple(r) for r in tans.tolist()]
        return _HermiteTable(s.tolist(), *vecs, scan, pts[scan])  # type: ignore[arg-type]

    def at(self, s: float, derivative: bool) -> Vec:
        """The Hermite curve's point at arc length ``s`` (R_e, m), or its derivative."""
        i = min(max(bisect.bisect_right(self.s, s) - 1, 0), len(self.s) - 2)
        h = self.s[i + 1] - self.s[i]
        u = (s - self.s[i]) / h
        if derivative:  # d/ds = (1/h) d/du
            c0 = (6.0 * u * u - 6.0 * u) / h
            c1, c2, c3 = 3.0 * u * u - 4.0 * u + 1.0, -c0, 3.0 * u * u - 2.0 * u
        else:
            u2, u3 = u * u, u * u * u
            c0, c1 = 2.0 * u3 - 3.0 * u2 + 1.0, h * (u3 - 2.0 * u2 + u)
            c2, c3 = 1.0 - c0, h * (u3 - u2)
        p0, t0, p1, t1 = self.points[i], self.tangents[i], self.points[i + 1], self.tangents[i + 1]
        x, y, z = (c0 * p0[k] + c1 * t0[k] + c2 * p1[k] + c3 * t1[k] for k in range(3))
        return (x, y, z)


#: The Hermite table of each spline tool alive (a tool is rigid: read once).
_TABLES: weakref.WeakKeyDictionary[SplineTool, _HermiteTable] = weakref.WeakKeyDictionary()


class _Curve:
    """A spline tool's centre curve in the world, parameterised by its arc length ``s``."""

    __slots__ = ("frame", "table", "scan_world", "spacing")
    speed = 1.0

    def __init__(self, tool: SplineTool, pose: Pose, frame: _Frame) -> None:
        self.frame = frame
        self.table = _TABLES.get(tool) or _TABLES.setdefault(tool, _HermiteTable.of(tool))
        self.scan_world = self.table.scan_points @ pose.R.T + pose.p  # (m, 3)
        self.spacing = float(np.diff(self.grid()).max())  # of the scan, m

    def point(self, s: float) -> Vec:
        return self.frame.act(self.table.at(s, False))

    def velocity(self, s: float) -> Vec:
        return self.frame.rotate(self.table.at(s, True))

    def arc_length(self, s: float) -> float:
        return s

    def grid(self) -> Array:
        return np.asarray(self.table.s)[self.table.scan]

    def points(self, s: Array) -> Array:
        return self.scan_world  # at the scan's nodes, s = grid()

    def distances(self, X: Array) -> Array:
        """(n,) distances of ``X`` (n, 3), world, to the nearest scan node (<= spacing off)."""
        diff = X[:, None, :] - self.scan_world[None, :, :]
        return np.sqrt(np.einsum("ijk,ijk->ij", diff, diff).min(axis=1))

    def closest(self, x: Vec) -> tuple[float, float, Vec]:
        """``(s, distance, point)`` of the curve's point closest to ``x`` (world)."""

        def probe(s: float) -> tuple[float, float, float]:
            gap = _sub(self.point(s), x)
            return _norm(gap), _dot(gap, self.velocity(s)), 0.0

        grid = self.grid()
        values = np.linalg.norm(self.scan_world - np.asarray(x), axis=1)
        d, s, _ = min(_least(probe, *b) for b in _brackets(grid, values, self.spacing))
        return s, d, self.point(s)


Piece = Any  # _Segment | _Arc | _Curve (duck-typed: point, velocity, arc_length, closest)


def _brackets(grid: Array, values: Array, slack: float) -> list[tuple[float, float]]:
    """The scan cells either side of each sampled local minimum of ``values`` (at ``grid``)
    within ``slack`` of the least sample, lowest first, at most :data:`_MAX_CANDIDATES`."""
    left = np.concatenate([[np.inf], values[:-1]])
    right = np.concatenate([values[1:], [np.inf]])
    idx = np.flatnonzero((values <= left) & (values <= right) & (values <= values.min() + slack))
    last = len(grid) - 1
    best = sorted(idx.tolist(), key=lambda i: values[i])[:_MAX_CANDIDATES]
    return [(float(grid[max(i - 1, 0)]), float(grid[min(i + 1, last)])) for i in best]


def _least(probe: Probe, lo: float, hi: float) -> tuple[float, float, float]:
    """``(distance, x, other)``: the least of ``probe`` on ``[lo, hi]``, at an end or where its
    slope goes from - to + (:func:`_root`); else the bracket is cut in 8, each part so searched."""
    xs, ps = [lo, hi], [probe(lo), probe(hi)]
    if not ps[0][1] < 0.0 < ps[1][1]:
        xs = np.linspace(lo, hi, 9).tolist()
        ps = [ps[0], *(probe(x) for x in xs[1:-1]), ps[1]]
    best = min((p[0], x, p[2]) for x, p in zip(xs, ps, strict=True))
    for (x0, p0), (x1, p1) in pairwise(zip(xs, ps, strict=True)):
        if p0[1] < 0.0 < p1[1]:
            x = _root(lambda t: probe(t)[1], x0, p0[1], x1, p1[1])
            p = probe(x)
            best = min(best, (p[0], x, p[2]))
    return best


def _root(f: Callable[[float], float], x0: float, f0: float, x1: float, f1: float) -> float:
    """A root of ``f`` between ``x0`` and ``x1`` (``f0 f1 < 0``), to :data:`_X_TOLERANCE`:
    Illinois steps, and a bisection when three steps have not halved the bracket (a kink)."""
    width = abs(x1 - x0)
    for k in range(400):
        x = (x0 * f1 - x1 * f0) / (f1 - f0)
        slow = k % 3 == 2 and abs(x1 - x0) > 0.5 * width
        if slow or not min(x0, x1) < x < max(x0, x1):
            x = 0.5 * (x0 + x1)
        if k % 3 == 2:
            width = abs(x1 - x0)
        fx = f(x)
        if fx == 0.0:
            return x
        if fx * f1 < 0.0:
            x0, f0 = x1, f1
        else:
            f0 *= 0.5  # Illinois: the end kept twice counts half
        x1, f1 = x, fx
        if abs(x1 - x0) <= _X_TOLERANCE:
            break
    return x1


def _segment_segment(a: _Segment, b: _Segment) -> tuple[float, float, float]:
    """``(distance, t_a, t_b)`` (:func:`qpucm.kernels.tool_pairs.segment_pair`: the lines'
    solution clamped and each end against the other segment; parallel segments, within
    1e-12 rad: the middle of their overlap)."""
    got: tuple[float, float, float] = _kpairs.segment_pair(
        np.array(a.start), np.array(a.axis), a.length, np.array(b.start), np.array(b.axis),
        b.length,
    )  # fmt: skip
    return got


def _horner(c: list[float], x: float) -> float:
    y = 0.0
    for ck in c:
        y = y * x + ck
    return y


def _polynomial_roots(c: list[float], lo: float, hi: float) -> list[float]:
    """The roots in ``[lo, hi]`` where the polynomial ``c`` (highest power first) changes sign,
    between its derivative's roots (where it is monotone); for a derivative, the extrema."""
    n = len(c) - 1
    if n < 1:
        return []
    if n == 2 and c[0] != 0.0:  # closed form, the stable way round
        disc = c[1] * c[1] - 4.0 * c[0] * c[2]
        if disc <= 0.0:
            return []  # no root, or a double one (no change of sign)
        q = -0.5 * (c[1] + math.copysign(math.sqrt(disc), c[1]))
        return sorted(x for x in (q / c[0], c[2] / q) if lo <= x <= hi)
    crit = _polynomial_roots([ck * (n - k) for k, ck in enumerate(c[:-1])], lo, hi)
    roots = []
    for x0, x1 in pairwise([lo, *crit, hi]):
        f0, f1 = _horner(c, x0), _horner(c, x1)
        if f0 == 0.0:
            roots.append(x0)
        elif f0 * f1 < 0.0:
            roots.append(_root(lambda x: _horner(c, x), x0, f0, x1, f1))
    return roots


def _segment_arc(a: _Segment, b: _Arc) -> tuple[float, float, float]:
    """``(distance, t, phi)``, exact: the least of each piece's ends against the other
    piece and of the interior stationary points. With ``Q`` the projection orthogonal to
    the segment, ``w(phi) = Q (arc(phi) - start) = w0 + sin(phi) alpha + cos(phi) beta``;
    ``w . w' = A c - B s + E s c + D (c^2 - s^2)`` vanishes at a root of the quartic below in
    ``t = tan(phi / 2)`` (times ``(1 + t^2)^2 > 0``)."""
    best = (math.inf, 0.0, 0.0)
    for t in (0.0, a.length):
        phi, d, _ = b.closest(a.point(t))
        best = min(best, (d, t, phi))
    for phi in (0.0, b.angle):
        t, d, _ = a.closest(b.point(phi))
        best = min(best, (d, t, phi))
    u = a.axis

    def project(x: Vec) -> Vec:
        return _along(x, -_dot(x, u), u)

    r = b.radius
    w0 = project(_sub(b.centre, a.start))
    alpha = project((r * b.e1[0], r * b.e1[1], r * b.e1[2]))
    beta = project((-r * b.e2[0], -r * b.e2[1], -r * b.e2[2]))
    A, B, D = _dot(w0, alpha), _dot(w0, beta), _dot(alpha, beta)
    E = _dot(alpha, alpha) - _dot(beta, beta)
    quartic = [D - A, -2.0 * (B + E), -6.0 * D, 2.0 * (E - B), A + D]
    for t_half in _polynomial_roots(quartic, 0.0, math.tan(0.5 * b.angle)):
        phi = 2.0 * math.atan(t_half)
        x = b.point(phi)
        t = _dot(_sub(x, a.start), u)
        if 0.0 <= t <= a.length:
            best = min(best, (_norm(_sub(x, a.point(t))), t, phi))
    return best


def _scanned(a: _Arc | _Curve, b: Piece) -> tuple[float, float, float]:
    """``(distance, param_a, param_b)``: ``a`` scanned against ``b``'s exact closest point (a
    spline b's scan nodes), refined around each candidate. A cell cannot hide a value below its
    samples by more than ``a.speed * cell`` (plus a spline b's node spacing): 1-Lipschitz."""
    grid = a.grid()
    values = b.distances(a.points(grid))
    slack = a.speed * float(grid[1] - grid[0]) + (b.spacing if isinstance(b, _Curve) else 0.0)

    def probe(x: float) -> tuple[float, float, float]:
        p = a.point(x)
        xb, d, q = b.closest(p)
        return d, _dot(_sub(p, q), a.velocity(x)), xb

    return min(_least(probe, *bracket) for bracket in _brackets(grid, values, slack))


def _piece_pair(a: Piece, b: Piece) -> tuple[float, float, float]:
    """``(centre distance, param_a, param_b)`` of two pieces."""
    if isinstance(a, _Segment) and isinstance(b, _Segment):
        return _segment_segment(a, b)
    if isinstance(a, _Segment) and isinstance(b, _Arc):
        return _segment_arc(a, b)
    if isinstance(a, _Curve) or (isinstance(a, _Arc) and isinstance(b, _Arc)):
        return _scanned(a, b)
    d, xb, xa = _piece_pair(b, a)  # (arc, segment) or (segment or arc, curve)
    return d, xa, xb


def _pieces(field: str, tool: Tool, pose: Pose, frame: _Frame) -> list[Piece]:
    """The tool's centre curve as world pieces at ``pose`` (``frame``: the same in floats)."""
    axis = frame.rotate((0.0, 1.0, 0.0))
    if isinstance(tool, StraightTool):
        return [_Segment(frame.p, axis, tool.length)]
    if isinstance(tool, ArcTool):
        bend = frame.rotate(tuple(tool.bend.tolist()))  # type: ignore[arg-type]
        centre = frame.act(tuple(tool.centre.tolist()))  # type: ignore[arg-type]
        arc = _Arc(centre, axis, bend, tool.radius, tool.arc_angle, tool.shaft_length)
        shaft = _Segment(frame.p, axis, tool.shaft_length)
        return [shaft, arc] if tool.shaft_length > 0.0 else [arc]
    if isinstance(tool, SplineTool):
        return [_Curve(tool, pose, frame)]
    raise ConfigError(field, f"must be a {_KINDS}, got {type(tool).__name__}")


@dataclass(frozen=True)
class ClosestPair:
    """The closest points of two tools' bodies at two poses (all vectors world, m).

    Attributes:
        distance_m: body-to-body distance, the centre distance less both radii, m (< 0: overlap).
        centre_distance_m: the centre curves' minimum distance, m (>= 0).
        s_a, s_b: arc lengths of the witness points along each tool, m.
        point_a_w, point_b_w: the witness points on the centre curves (3,), world, m (a
            spline's on its Hermite curve: within about 1e-9 m of ``tool.point(s)``).
        normal_w: unit (3,), world, from a's witness to b's; where the centre curves touch
            (:data:`TOUCH_M`), the tangents' unit cross product (or a normal to a's tangent).
        pose_a, pose_b: the poses world <- R_e the pair was computed at.
        radius_a_m, radius_b_m: the tools' radii (diameter / 2), m.
    """

    distance_m: float
    centre_distance_m: float
    s_a: float
    s_b: float
    point_a_w: Array
    point_b_w: Array
    normal_w: Array
    pose_a: Pose
    pose_b: Pose
    radius_a_m: float
    radius_b_m: float


def closest_pair(tool_a: Tool, pose_a: Pose, tool_b: Tool, pose_b: Pose) -> ClosestPair:
    """The exact minimum distance between the bodies of ``tool_a`` at ``pose_a`` and
    ``tool_b`` at ``pose_b`` (poses world <- R_e), with its witness points and normal.

    Raises:
        ConfigError: naming ``tool_a``/``tool_b`` for a tool not a StraightTool, ArcTool or
            SplineTool, ``pose_a``/``pose_b`` for a pose not a finite rotation and translation.
    """
    pieces_a = _pieces("tool_a", tool_a, pose_a, _Frame("pose_a", pose_a))
    pieces_b = _pieces("tool_b", tool_b, pose_b, _Frame("pose_b", pose_b))
    found = [(_piece_pair(pa, pb), pa, pb) for pa in pieces_a for pb in pieces_b]
    (_, xa, xb), pa, pb = min(found, key=lambda f: f[0][0])
    point_a, point_b = pa.point(xa), pb.point(xb)
    normal = _normal(point_a, point_b, pa.velocity(xa), pb.velocity(xb))
    ra, rb = 0.5 * tool_a.diameter, 0.5 * tool_b.diameter
    centre = _norm(_sub(point_b, point_a))
    s_ab, points = (pa.arc_length(xa), pb.arc_length(xb)), (np.array(point_a), np.array(point_b))
    return ClosestPair(centre - ra - rb, centre, *s_ab, *points, normal, pose_a, pose_b, ra, rb)


def _normal(point_a: Vec, point_b: Vec, tangent_a: Vec, tangent_b: Vec) -> Array:
    """Unit (3,), world, from a to b; from the tangents where the centre curves touch."""
    gap = _sub(point_b, point_a)
    length = _norm(gap)
    if length > TOUCH_M:
        return np.array(gap) / length
    n = _cross(tangent_a, tangent_b)
    if _norm(n) > 1e-9 * _norm(tangent_a) * _norm(tangent_b):
        return np.array(n) / _norm(n)
    return orthogonal_basis(np.array(tangent_a) / _norm(tangent_a))[0]


def distance_jacobians(pair: ClosestPair) -> tuple[Array, Array]:
    """``(Ga, Gb)``, each (1, 6): ``d(distance_m)/dt = Ga @ xi_a + Gb @ xi_b`` for the body
    twists ``xi = (v, omega)`` of each tool's R_e (in R_e, m/s and rad/s), m per (m/s,
    rad/s). A body point ``x`` (R_e) moves at ``v + omega x x``: ``Gb = (n, x_b x n)`` with
    the normal ``n`` and b's witness ``x_b`` in R_e_b, ``Ga = -(n, x_a x n)`` in R_e_a."""
    rows = []
    normal = kernel_array(pair.normal_w)
    for pose, point in ((pair.pose_a, pair.point_a_w), (pair.pose_b, pair.point_b_w)):
        row = np.empty((1, 6))  # (n, x x n) in the kernels' loops: the compiled step's floats
        _kpairs.witness_row(kernel_array(pose.R), kernel_array(pose.p), kernel_array(point),
                            normal, row[0])  # fmt: skip
        rows.append(row)
    return -rows[0], rows[1]


@dataclass(frozen=True)
class DistanceRows:
    """The vector-field inequality ``-(Ga xi_a + Gb xi_b) <= eta (d - d_safe)`` over one
    step ``dt``, as ``A_a @ xi_a + A_b @ xi_b <= b``, in mm of motion over the step like
    qpucm's lateral rows (:class:`qpucm.constraints.base.Rows`).

    Attributes:
        A_a, A_b: (1, 6), mm per unit of each tool's body twist (m/s, rad/s), ``dt``
            included: ``-1e3 dt Ga`` and ``-1e3 dt Gb``.
        b: (1,), mm: ``1e3 dt eta (distance_m - d_safe)``.
    """

    A_a: Array
    A_b: Array
    b: Array

    def joint_row(self, J_a: Array, cols_a: slice, J_b: Array, cols_b: slice, nx: int) -> Array:
        """(1, nx): the row on the stacked joint velocities ``x`` (nx,), each tool's body
        Jacobian ``J`` (6, nv) placed in its instrument's columns (the same columns for two
        tools of one robot add up)."""
        M = np.zeros((1, nx))
        M[:, cols_a] += dot(self.A_a, J_a)  # the kernels' loops, as the compiled step's
        M[:, cols_b] += dot(self.A_b, J_b)
        return M


def distance_rows(pair: ClosestPair, eta: float, d_safe: float, dt: float) -> DistanceRows:
    """The tool-to-tool rows of issue 27: the distance may shrink at most at
    ``eta (d - d_safe)`` (m/s), and must grow at that rate when below ``d_safe``.

    Args:
        pair: from :func:`closest_pair`. eta: the gain, 1/s, with ``0 < eta dt <= 1`` (the
            step removes at most the whole margin). d_safe: the required clearance between
            the bodies, m, 0 to 0.1 m. dt: the control period Te, s, above 0 up to 1 s.

    Raises:
        ConfigError: naming ``eta``, ``d_safe`` or ``dt``.
    """
    eta = si_number("eta", eta, 0.0, math.inf, "vector-field gain", "1/s", lo_open=True)
    d_safe = si_number("d_safe", d_safe, 0.0, 0.1, "tool clearance")
    dt = si_number("dt", dt, 0.0, 1.0, "control period", "s", lo_open=True)
    if eta * dt > 1.0:
        raise ConfigError("eta", f"eta dt = {eta * dt:g} must be at most 1 (eta <= 1/dt)")
    Ga, Gb = distance_jacobians(pair)
    scale = MM_PER_M * dt
    b = np.array([scale * eta * (pair.distance_m - d_safe)])
    return DistanceRows(-scale * Ga, -scale * Gb, b)
