"""Reference paths for the tool tip (paper Sec. 3.2, eqs. 1-5).

A path ``S_p(s)`` is a curve parameterised by its arc length ``s`` in metres, ``0 <= s <=
length``. The path-following law needs, at every control step, the projection ``p_p`` of the
tool tip on the path, the unit tangent ``k_p`` there and, for the first-order analysis (notes
item 13), the curvature vector ``dk_p/ds``. :meth:`Path.project` gives all of them in one
:class:`PathPoint`.

Frames and units:

* Every point and vector is expressed in the **world frame = incision frame R_r**: origin at
  the incision centre, the wall is the plane ``z = 0``, the body is below (``z < 0``) and the
  insertion direction is ``-z``. Vectors have shape (3,), in metres (points), unitless
  (tangents) or 1/m (curvature vectors).
* Scenario specs (read by :mod:`qpucm.scenarios.paths_spec`) give lengths in mm and
  angles in degrees, in keys whose names carry the unit (``radius_mm``, ``rotation_deg``);
  everything inside is SI.

Projection is **local and monotone**: ``project(x, s_prev, window)`` looks for the closest
point only for ``s`` in ``[s_prev, s_prev + window]``. The progress never goes back, and it
cannot jump to another turn of a helix or another letter of the word as long as the window is
shorter than the path between them. Polylines and lines are projected exactly, segment by
segment; the helix and the spiral by sampling the window every 45 degrees of their angle,
then a safeguarded Newton iteration on each sampled local minimum (well below 1e-12 m).

Shapes:

* :class:`LinePath`, :class:`HelixPath`, :class:`SpiralPath` (analytic);
* :class:`PolylinePath` (sharp corners; tangent piecewise constant; curvature 0);
* :class:`CompositePath` (concatenation, continuity checked);
* :func:`word_path` (the paper's "μRoCS", a reconstruction, see :mod:`qpucm.geometry.word`);
* :func:`polyline_from_csv` (a surgeon's drawn curve).

At a corner (a polyline vertex or a joint of a composite path) the tangent and the curvature
are those of the *outgoing* piece, so that a tip projected on a corner is sent onwards.
"""

from __future__ import annotations

import bisect
import math
import os
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import IO, Any

import numpy as np

from qpucm.exceptions import ConfigError, GeometryError
from qpucm.geometry import word as _word
from qpucm.geometry.se3 import Array

DEFAULT_END_TOLERANCE = 1e-6
"""Default :attr:`Path.end_tolerance`, m: the end is reached when ``s >= length - 1 um``."""

CONTINUITY_TOLERANCE = 1e-9
"""Largest gap (m) allowed between consecutive segments of a :class:`CompositePath`."""

_MIN_SEGMENT = 1e-12  # m: shorter polyline segments (duplicate points) are dropped
_SAMPLE_STEP = math.pi / 4.0  # rad: sampling step of analytic curves' angle in project()
_NEWTON_TOL = 1e-8  # rad: last Newton step (quadratic convergence: the error is ~its square)
_NEWTON_MAXITER = 60
_TRUST_STEP = 1e-6  # rad: below it, f is too flat to compare and |f'| decides
_MM = 1e-3
_DEG = math.pi / 180.0

Vec3 = tuple[float, float, float]
_Func = Callable[[float], tuple[float, float, float]]


def _frozen(v: Iterable[float]) -> Array:
    a = np.array(tuple(v), dtype=float)
    a.flags.writeable = False
    return a


_ZERO3 = _frozen((0.0, 0.0, 0.0))


@dataclass(frozen=True, slots=True)
class PathPoint:
    """The projection of a point on a path (eq. 1).

    Arrays are in the world frame (R_r), shape (3,). They may be shared with the path: treat
    them as read-only.

    Attributes:
        s: arc length of the projection, m, in ``[0, length]``.
        point: projected point ``p_p``, m.
        tangent: unit tangent ``k_p`` at ``s`` (outgoing one at a corner).
        curvature: curvature vector ``dk_p/ds``, 1/m; zeros on straight parts and at corners.
        at_end: True when ``s >= length - end_tolerance``.
    """

    s: float
    point: Array
    tangent: Array
    curvature: Array
    at_end: bool


class Path(ABC):
    """An arc-length parameterised curve in the world frame (R_r).

    Attributes:
        length: total arc length, m (> 0).
        end_tolerance: :attr:`PathPoint.at_end` is set when ``s >= length - end_tolerance``
            (m, default :data:`DEFAULT_END_TOLERANCE`).

    ``point``, ``tangent`` and ``curvature`` clamp ``s`` to ``[0, length]``.
    """

    length: float
    end_tolerance: float = DEFAULT_END_TOLERANCE
    # the last projection, ((x, a, b), result): the controller and the simulator's probe
    # project the same tip from the same progress every step
    _last_projection: tuple[tuple[float, ...], PathPoint] | None = None

    @abstractmethod
    def point(self, s: float) -> Array:
        """Point ``S_p(s)``, m, world frame, shape (3,)."""

    @abstractmethod
    def tangent(self, s: float) -> Array:
        """Unit tangent ``k_p(s) = dS_p/ds``, world frame, shape (3,)."""

    @abstractmethod
    def curvature(self, s: float) -> Array:
        """Curvature vector ``dk_p/ds``, 1/m, world frame, shape (3,)."""

    @abstractmethod
    def _closest(self, x0: float, x1: float, x2: float, a: float, b: float) -> tuple[float, float]:
        """Arc length in ``[a, b]`` of the closest point to ``x``, and its squared distance."""

    def _frame(self, s: float) -> tuple[Array, Array, Array]:
        """``(point, tangent, curvature)`` at ``s`` (subclasses share work between them)."""
        return self.point(s), self.tangent(s), self.curvature(s)

    def project(self, x: Array, s_prev: float, window: float) -> PathPoint:
        """Closest point of the path to ``x`` with ``s`` in ``[s_prev, s_prev + window]``.

        Args:
            x: the point to project (the tool tip ``O_t``), m, world frame, shape (3,).
            s_prev: progress of the previous projection, m (0 at the start). It is clamped to
                ``[0, length]``; the result never goes below it.
            window: how far ahead to search, m (>= 0). It must be shorter than the path between
                two parts that pass close to each other (helix turns, letters) to stay local.

        Returns:
            The projection, with ``s`` in ``[s_prev, min(length, s_prev + window)]``. When
            several points are equally close, the one with the smallest ``s`` is returned.

        Raises:
            GeometryError: ``x``, ``s_prev`` or ``window`` is not finite.
            ConfigError: ``window`` is negative.
        """
        if type(x) is np.ndarray:
            x0, x1, x2 = x.tolist()
        else:
            x0, x1, x2 = float(x[0]), float(x[1]), float(x[2])
        if not math.isfinite(x0 + x1 + x2 + s_prev + window):
            raise GeometryError(f"project: non-finite input x={x!r}, s_prev={s_prev}, {window=}")
        if window < 0.0:
            raise ConfigError("window", f"must be >= 0, got {window}")
        length = self.length
        a = 0.0 if s_prev < 0.0 else (length if s_prev > length else float(s_prev))
        b = a + window
        if b > length:
            b = length
        key = (x0, x1, x2, a, b, self.end_tolerance)
        last = self._last_projection
        if last is not None and last[0] == key:
            return last[1]  # a pure function of the key; PathPoint is immutable
        s, _ = self._closest(x0, x1, x2, a, b)
        s = a if s < a else (b if s > b else s)
        p, k, c = self._frame(s)
        pp = PathPoint(s, p, k, c, s >= length - self.end_tolerance)
        self._last_projection = (key, pp)
        return pp

    def sample(self, n: int) -> Array:
        """``n`` points evenly spaced in ``s`` from start to end (for plots), m, shape (n, 3)."""
        if n < 1:
            raise ConfigError("n", f"must be >= 1, got {n}")
        if n == 1:
            return self.start()[None, :]
        return np.array([self.point(float(s)) for s in np.linspace(0.0, self.length, n)])

    def start(self) -> Array:
        """First point ``S_p(0)``, m, world frame, shape (3,)."""
        return self.point(0.0)

    def end(self) -> Array:
        """Last point ``S_p(length)``, m, world frame, shape (3,)."""
        return self.point(self.length)

    def _clamp(self, s: float) -> float:
        return 0.0 if s < 0.0 else (self.length if s > self.length else float(s))


# ---------------------------------------------------------------------------------------------
# small vector helpers (plain floats: these run on the hot path)


def _vec3(v: Any, name: str) -> Vec3:
    a = np.asarray(v, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ConfigError(name, f"must be 3 finite numbers, got {v!r}")
    return (float(a[0]), float(a[1]), float(a[2]))


def _unit(v: Any, name: str) -> Vec3:
    x, y, z = _vec3(v, name)
    n = math.sqrt(x * x + y * y + z * z)
    if n < 1e-12:
        raise ConfigError(name, f"must be a non-zero vector, got {v!r}")
    return (x / n, y / n, z / n)


def _cross(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _dot(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _positive(value: float, name: str, *, allow_zero: bool = False) -> float:
    v = float(value)
    if not math.isfinite(v) or v < 0.0 or (v == 0.0 and not allow_zero):
        raise ConfigError(name, f"must be {'>=' if allow_zero else '>'} 0, got {value}")
    return v


def _plane_basis(axis: Vec3, rotation: float, reference: Any = None) -> tuple[Vec3, Vec3]:
    """Unit ``e1`` orthogonal to ``axis`` and ``e2 = axis x e1``.

    ``e1`` is ``reference`` (default world x, or world y when the axis is along x) made
    orthogonal to the axis, then rotated by ``rotation`` (rad) about the axis.
    """
    ref = (1.0, 0.0, 0.0) if reference is None else _vec3(reference, "reference")
    d = _dot(ref, axis)
    r = (ref[0] - d * axis[0], ref[1] - d * axis[1], ref[2] - d * axis[2])
    n = math.sqrt(_dot(r, r))
    if n < 1e-9:
        if reference is not None:
            raise ConfigError("reference", f"must not be parallel to the axis {axis}")
        return _plane_basis(axis, rotation, (0.0, 1.0, 0.0))
    u = (r[0] / n, r[1] / n, r[2] / n)
    w = _cross(axis, u)
    c, s = math.cos(rotation), math.sin(rotation)
    e1 = (c * u[0] + s * w[0], c * u[1] + s * w[1], c * u[2] + s * w[2])
    return e1, _cross(axis, e1)


def _argmin(func: _Func, lo: float, hi: float) -> tuple[float, float]:
    """Minimise a smooth ``f`` on ``[lo, hi]``; ``func(t) = (f, f'/2, f''/2)``.

    Samples every :data:`_SAMPLE_STEP` and refines each sampled local minimum (the interval
    ends included) by :func:`_newton` inside its two neighbouring sample intervals.
    Returns ``(t, f(t))``; among equal values the smallest ``t`` wins.
    """
    if not hi > lo:
        return lo, func(lo)[0]
    n = int((hi - lo) / _SAMPLE_STEP) + 1
    h = (hi - lo) / n
    ts = [lo + i * h for i in range(n)] + [hi]
    vals = [func(t) for t in ts]
    best_t, best_f = lo, math.inf
    for i in range(n + 1):
        fi = vals[i][0]
        if (i > 0 and vals[i - 1][0] < fi) or (i < n and vals[i + 1][0] < fi):
            continue
        a, b = (ts[i - 1] if i > 0 else lo), (ts[i + 1] if i < n else hi)
        t, f = _newton(func, a, b, ts[i], vals[i])
        if f < best_f:
            best_t, best_f = t, f
    return best_t, best_f


def _newton(
    func: _Func, lo: float, hi: float, t: float, start: tuple[float, float, float]
) -> tuple[float, float]:
    """Descent Newton iteration on ``f`` from ``t`` (where ``func(t) = start``) in ``[lo, hi]``.

    Where ``f'' <= 0`` it takes a half-interval step downhill instead. A large step that
    does not decrease ``f`` is halved until it does (so the result is never worse than the
    start); below :data:`_TRUST_STEP` the change of ``f`` is at rounding level and a step is
    kept while it reduces ``|f'|``.
    """
    f, g, gg = start
    for _ in range(_NEWTON_MAXITER):
        if gg > 0.0:
            step = -g / gg
        else:
            step = (hi - lo) * (-0.5 if g > 0.0 else 0.5)
        tn = t + step
        tn = lo if tn < lo else (hi if tn > hi else tn)
        if abs(tn - t) <= _NEWTON_TOL:
            return tn, f  # f changes by ~f' * step: below rounding
        fn, gn, ggn = func(tn)
        if fn > f:
            if abs(tn - t) < _TRUST_STEP:
                if abs(gn) >= abs(g):
                    break
            else:
                k = 0
                while fn > f and k < 50:
                    tn = t + 0.5 * (tn - t)
                    fn, gn, ggn = func(tn)
                    k += 1
                if fn > f:
                    break
        t, f, g, gg = tn, fn, gn, ggn
    return t, f


# ---------------------------------------------------------------------------------------------
# shapes


class LinePath(Path):
    """A straight segment ``S_p(s) = start + s * direction``, ``0 <= s <= length``.

    Args:
        start: first point, m, world frame, shape (3,).
        direction: direction (normalised here), world frame, shape (3,).
        length: m, > 0.
    """

    def __init__(self, start: Any, direction: Any, length: float) -> None:
        self._p = _vec3(start, "LinePath.start")
        self._d = _unit(direction, "LinePath.direction")
        self.length = _positive(length, "LinePath.length")
        self._k = _frozen(self._d)

    def __repr__(self) -> str:
        return f"LinePath(start={self._p}, direction={self._d}, length={self.length})"

    def point(self, s: float) -> Array:
        s = self._clamp(s)
        p, d = self._p, self._d
        return np.array((p[0] + s * d[0], p[1] + s * d[1], p[2] + s * d[2]))

    def tangent(self, s: float) -> Array:
        return self._k.copy()

    def curvature(self, s: float) -> Array:
        return np.zeros(3)

    def _frame(self, s: float) -> tuple[Array, Array, Array]:
        return self.point(s), self._k, _ZERO3

    def _closest(self, x0: float, x1: float, x2: float, a: float, b: float) -> tuple[float, float]:
        p, d = self._p, self._d
        q0, q1, q2 = x0 - p[0], x1 - p[1], x2 - p[2]
        t = q0 * d[0] + q1 * d[1] + q2 * d[2]
        t = a if t < a else (b if t > b else t)
        r0, r1, r2 = q0 - t * d[0], q1 - t * d[1], q2 - t * d[2]
        return t, r0 * r0 + r1 * r1 + r2 * r2


_VERTEX_SNAP = 1e-12  # m


class PolylinePath(Path):
    """Straight segments through ``points``; sharp corners allowed.

    The tangent is piecewise constant (the outgoing segment's at a vertex) and the curvature
    is zero everywhere (it is a sum of Dirac impulses at the corners, which are not reported).
    Consecutive duplicate points (closer than 1e-12 m) are dropped.

    Args:
        points: vertices, m, world frame, shape (n, 3), n >= 2.
        field: name used in error messages.

    Raises:
        ConfigError: wrong shape, fewer than 2 points, non-finite values or zero length.
    """

    def __init__(self, points: Any, *, field: str = "points") -> None:
        pts = _polyline_points(points, field)
        seg = np.diff(pts, axis=0)
        lens = np.linalg.norm(seg, axis=1)
        dirs = seg / lens[:, None]
        self.points: Array = pts
        self.points.flags.writeable = False
        self.length = float(lens.sum())
        self._n = len(lens)
        self._cum: list[float] = [0.0, *np.cumsum(lens).tolist()]
        self._cum[-1] = self.length
        self._lens: list[float] = lens.tolist()
        self._starts: list[Vec3] = [(p[0], p[1], p[2]) for p in pts[:-1].tolist()]
        self._dirs: list[Vec3] = [(d[0], d[1], d[2]) for d in dirs.tolist()]
        self._k: list[Array] = [_frozen(d) for d in self._dirs]

    def __repr__(self) -> str:
        return f"PolylinePath({len(self.points)} points, length={self.length:.6g} m)"

    def _segment(self, s: float) -> int:
        # Within 1e-12 m of a vertex, the outgoing segment: a projection that rounding put a
        # hair before a corner must not keep the incoming tangent, or a tip that overshot an
        # acute corner gets alpha k_p + beta d_pf = 0 and stops (seen on the word path).
        j = bisect.bisect_right(self._cum, s + _VERTEX_SNAP) - 1
        return 0 if j < 0 else (self._n - 1 if j >= self._n else j)

    def point(self, s: float) -> Array:
        s = self._clamp(s)
        j = self._segment(s)
        t = s - self._cum[j]
        p, d = self._starts[j], self._dirs[j]
        return np.array((p[0] + t * d[0], p[1] + t * d[1], p[2] + t * d[2]))

    def tangent(self, s: float) -> Array:
        return self._k[self._segment(self._clamp(s))].copy()

    def curvature(self, s: float) -> Array:
        return np.zeros(3)

    def _frame(self, s: float) -> tuple[Array, Array, Array]:
        return self.point(s), self._k[self._segment(s)], _ZERO3

    def _closest(self, x0: float, x1: float, x2: float, a: float, b: float) -> tuple[float, float]:
        cum, lens, starts, dirs = self._cum, self._lens, self._starts, self._dirs
        j0 = bisect.bisect_left(cum, a) - 1
        j1 = bisect.bisect_right(cum, b) - 1
        j0 = 0 if j0 < 0 else j0
        j1 = self._n - 1 if j1 >= self._n else j1
        best_s, best_d2 = a, math.inf
        for j in range(j0, j1 + 1):
            c, L = cum[j], lens[j]
            ta, tb = a - c, b - c
            ta = 0.0 if ta < 0.0 else ta
            tb = L if tb > L else tb
            p, d = starts[j], dirs[j]
            q0, q1, q2 = x0 - p[0], x1 - p[1], x2 - p[2]
            t = q0 * d[0] + q1 * d[1] + q2 * d[2]
            t = ta if t < ta else (tb if t > tb else t)
            r0, r1, r2 = q0 - t * d[0], q1 - t * d[1], q2 - t * d[2]
            d2 = r0 * r0 + r1 * r1 + r2 * r2
            if d2 < best_d2:
                best_d2 = d2
                best_s = cum[j + 1] if t >= L - _VERTEX_SNAP else c + t
        return best_s, best_d2


def _polyline_points(points: Any, field: str) -> Array:
    try:
        pts = np.array(points, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigError(field, f"must be a list of [x, y, z] points ({exc})") from None
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ConfigError(field, f"must have shape (n, 3), got {pts.shape}")
    if len(pts) < 2:
        raise ConfigError(field, f"needs at least 2 points, got {len(pts)}")
    if not np.all(np.isfinite(pts)):
        bad = int(np.argwhere(~np.isfinite(pts))[0, 0])
        raise ConfigError(field, f"point {bad} is not finite: {pts[bad].tolist()}")
    keep = [0]
    for i in range(1, len(pts)):
        if np.linalg.norm(pts[i] - pts[keep[-1]]) > _MIN_SEGMENT:
            keep.append(i)
    if len(keep) < 2:
        raise ConfigError(field, "zero length: all points coincide")
    return pts[keep]


class HelixPath(Path):
    """A circular helix, arc-length parameterised (analytic).

    With ``h = pitch / (2 pi)``, ``L = sqrt(radius^2 + h^2)`` and ``theta = s / L``::

        S_p(s) = o + radius (cos(theta) e1 + sin(theta) e2) + h theta axis,

    where ``o = start - radius e1`` is on the axis, ``e1`` points from the axis to ``start``
    and ``e2 = axis x e1`` (right-handed helix; ``-axis x e1`` if left-handed). The curvature
    vector points to the axis, of norm ``radius / (radius^2 + h^2)``.

    Args:
        start: first point, m, world frame, shape (3,).
        axis: direction the helix advances along (normalised here), world frame, shape (3,).
        radius: m, > 0.
        pitch: advance along the axis per turn, m, >= 0 (0 gives a circle).
        turns: number of turns, > 0.
        radial: direction from the axis to ``start`` (made orthogonal to the axis; default
            world x, or world y if the axis is along x), world frame, shape (3,).
        rotation: extra rotation of ``radial`` about the axis, rad.
        right_handed: True: counter-clockwise about ``axis`` (right-hand rule).
    """

    def __init__(
        self,
        start: Any,
        axis: Any,
        radius: float,
        pitch: float,
        turns: float,
        *,
        radial: Any = None,
        rotation: float = 0.0,
        right_handed: bool = True,
    ) -> None:
        p0 = _vec3(start, "HelixPath.start")
        self._a = _unit(axis, "HelixPath.axis")
        self.radius = _positive(radius, "HelixPath.radius")
        self.pitch = _positive(pitch, "HelixPath.pitch", allow_zero=True)
        self.turns = _positive(turns, "HelixPath.turns")
        e1, e2 = _plane_basis(self._a, rotation, radial)
        self._e1 = e1
        self._e2 = e2 if right_handed else (-e2[0], -e2[1], -e2[2])
        r = self.radius
        self._o = (p0[0] - r * e1[0], p0[1] - r * e1[1], p0[2] - r * e1[2])
        self._h = self.pitch / (2.0 * math.pi)
        self._L = math.hypot(r, self._h)
        self.length = 2.0 * math.pi * self.turns * self._L

    def __repr__(self) -> str:
        return f"HelixPath(radius={self.radius}, pitch={self.pitch}, turns={self.turns})"

    @property
    def curvature_norm(self) -> float:
        """``radius / (radius^2 + h^2)``, 1/m, with ``h = pitch / (2 pi)``."""
        return self.radius / (self._L * self._L)

    def _combine(self, c1: float, c2: float, c3: float) -> Array:
        e1, e2, a = self._e1, self._e2, self._a
        return np.array(
            (
                c1 * e1[0] + c2 * e2[0] + c3 * a[0],
                c1 * e1[1] + c2 * e2[1] + c3 * a[1],
                c1 * e1[2] + c2 * e2[2] + c3 * a[2],
            )
        )

    def point(self, s: float) -> Array:
        t = self._clamp(s) / self._L
        r = self.radius
        return self._combine(r * math.cos(t), r * math.sin(t), self._h * t) + self._o

    def tangent(self, s: float) -> Array:
        t = self._clamp(s) / self._L
        r, L = self.radius, self._L
        return self._combine(-r * math.sin(t) / L, r * math.cos(t) / L, self._h / L)

    def curvature(self, s: float) -> Array:
        t = self._clamp(s) / self._L
        k = -self.radius / (self._L * self._L)
        return self._combine(k * math.cos(t), k * math.sin(t), 0.0)

    def _frame(self, s: float) -> tuple[Array, Array, Array]:
        t = self._clamp(s) / self._L
        c, sn = math.cos(t), math.sin(t)
        r, h, L, o = self.radius, self._h, self._L, self._o
        (u0, u1, u2), (v0, v1, v2), (a0, a1, a2) = self._e1, self._e2, self._a
        p1, p2, p3 = r * c, r * sn, h * t
        k1, k2, k3 = -p2 / L, p1 / L, h / L
        w = -r / (L * L)
        c1, c2 = w * c, w * sn
        return (
            np.array(
                (
                    o[0] + p1 * u0 + p2 * v0 + p3 * a0,
                    o[1] + p1 * u1 + p2 * v1 + p3 * a1,
                    o[2] + p1 * u2 + p2 * v2 + p3 * a2,
                )
            ),
            np.array(
                (
                    k1 * u0 + k2 * v0 + k3 * a0,
                    k1 * u1 + k2 * v1 + k3 * a1,
                    k1 * u2 + k2 * v2 + k3 * a2,
                )
            ),
            np.array((c1 * u0 + c2 * v0, c1 * u1 + c2 * v1, c1 * u2 + c2 * v2)),
        )

    def _closest(self, x0: float, x1: float, x2: float, a: float, b: float) -> tuple[float, float]:
        o, L, r, h = self._o, self._L, self.radius, self._h
        q = (x0 - o[0], x1 - o[1], x2 - o[2])
        X, Y, Z = _dot(q, self._e1), _dot(q, self._e2), _dot(q, self._a)
        LL = L * L

        def func(t: float) -> tuple[float, float, float]:
            c, sn = math.cos(t), math.sin(t)
            dx, dy, dz = r * c - X, r * sn - Y, h * t - Z
            g = r * (c * dy - sn * dx) + h * dz
            return dx * dx + dy * dy + dz * dz, g, LL - r * (c * dx + sn * dy)

        t, f = _argmin(func, a / L, b / L)
        return t * L, f


class SpiralPath(Path):
    """A planar Archimedean spiral, arc-length parameterised (analytic).

    In the plane through ``centre`` orthogonal to ``normal``, with ``rho(phi) = r0 + b phi``,
    ``b = (r_max - r0) / (2 pi turns)``, ``0 <= phi <= 2 pi turns``::

        S_p = centre + rho(phi) (cos(phi) e1 + sin(phi) e2),  e2 = normal x e1 (ccw)

    The arc length has the closed form ``s(phi) = F(rho(phi)) - F(r0)`` with
    ``F(rho) = (rho sqrt(rho^2 + b^2) / b + b asinh(rho / b)) / 2``; ``phi(s)`` is found by
    Newton's method from a precomputed table. The curvature is
    ``(rho^2 + 2 b^2) / (rho^2 + b^2)^1.5`` (``2 / b`` at the centre when ``r0 = 0``).

    Args:
        centre: centre of the spiral, m, world frame, shape (3,).
        normal: normal of the plane (normalised here), world frame, shape (3,).
        r0: radius at the start, m, >= 0.
        r_max: radius at the end, m, > r0.
        turns: number of turns, > 0.
        reference: direction of the start from the centre (made orthogonal to the normal;
            default world x, or world y if the normal is along x), world frame, shape (3,).
        rotation: extra rotation of ``reference`` about the normal, rad.
        ccw: True: counter-clockwise about ``normal`` (right-hand rule).
    """

    def __init__(
        self,
        centre: Any,
        normal: Any,
        r0: float,
        r_max: float,
        turns: float,
        *,
        reference: Any = None,
        rotation: float = 0.0,
        ccw: bool = True,
    ) -> None:
        self._c = _vec3(centre, "SpiralPath.centre")
        self._n = _unit(normal, "SpiralPath.normal")
        self.r0 = _positive(r0, "SpiralPath.r0", allow_zero=True)
        self.r_max = _positive(r_max, "SpiralPath.r_max")
        if not self.r_max > self.r0:
            raise ConfigError("SpiralPath.r_max", f"must be > r0 = {r0}, got {r_max}")
        self.turns = _positive(turns, "SpiralPath.turns")
        e1, e2 = _plane_basis(self._n, rotation, reference)
        self._e1 = e1
        self._e2 = e2 if ccw else (-e2[0], -e2[1], -e2[2])
        self._phi_max = 2.0 * math.pi * self.turns
        self._b = (self.r_max - self.r0) / self._phi_max
        self._F0 = self._F(self.r0)
        self.length = self._F(self.r_max) - self._F0
        m = int(512 * self.turns) + 2
        self._phi_tab = [self._phi_max * i / (m - 1) for i in range(m)]
        self._s_tab = [self._s_of_phi(p) for p in self._phi_tab]
        self._s_tab[-1] = self.length
        self._cache = (0.0, 0.0)  # last (s, phi) pair computed

    def __repr__(self) -> str:
        return f"SpiralPath(r0={self.r0}, r_max={self.r_max}, turns={self.turns})"

    def _F(self, rho: float) -> float:
        b = self._b
        return 0.5 * (rho * math.sqrt(rho * rho + b * b) / b + b * math.asinh(rho / b))

    def _s_of_phi(self, phi: float) -> float:
        return self._F(self.r0 + self._b * phi) - self._F0

    def _phi_of_s(self, s: float) -> float:
        if s == self._cache[0]:
            return self._cache[1]
        st, pt = self._s_tab, self._phi_tab
        j = bisect.bisect_right(st, s) - 1
        j = 0 if j < 0 else (len(st) - 2 if j > len(st) - 2 else j)
        phi = pt[j] + (pt[j + 1] - pt[j]) * (s - st[j]) / (st[j + 1] - st[j])
        b, r0 = self._b, self.r0
        for _ in range(8):
            rho = r0 + b * phi
            step = (self._s_of_phi(phi) - s) / math.sqrt(rho * rho + b * b)
            phi -= step
            if abs(step) < 1e-8:  # the error left is < step^2 / 4 (s''/s' <= 1/2)
                break
        phi = 0.0 if phi < 0.0 else (self._phi_max if phi > self._phi_max else phi)
        self._cache = (s, phi)
        return phi

    def _planar(self, s: float) -> tuple[float, float, float, float, float]:
        """``(rho, cos phi, sin phi, b, |dS/dphi|)`` at ``s``."""
        phi = self._phi_of_s(self._clamp(s))
        rho, b = self.r0 + self._b * phi, self._b
        return rho, math.cos(phi), math.sin(phi), b, math.sqrt(rho * rho + b * b)

    def _combine(self, c1: float, c2: float) -> Array:
        e1, e2 = self._e1, self._e2
        return np.array((c1 * e1[0] + c2 * e2[0], c1 * e1[1] + c2 * e2[1], c1 * e1[2] + c2 * e2[2]))

    def point(self, s: float) -> Array:
        rho, c, sn, _, _ = self._planar(s)
        p = self._combine(rho * c, rho * sn)
        return p + self._c

    def tangent(self, s: float) -> Array:
        rho, c, sn, b, m = self._planar(s)
        return self._combine((b * c - rho * sn) / m, (b * sn + rho * c) / m)

    def curvature(self, s: float) -> Array:
        rho, c, sn, b, m = self._planar(s)
        k1, k2 = (b * c - rho * sn) / m, (b * sn + rho * c) / m
        a1, a2 = -2.0 * b * sn - rho * c, 2.0 * b * c - rho * sn  # d2S/dphi2
        along = a1 * k1 + a2 * k2
        m2 = m * m
        return self._combine((a1 - along * k1) / m2, (a2 - along * k2) / m2)

    def _frame(self, s: float) -> tuple[Array, Array, Array]:
        rho, c, sn, b, m = self._planar(s)
        (u0, u1, u2), (v0, v1, v2), o = self._e1, self._e2, self._c
        p1, p2 = rho * c, rho * sn
        k1, k2 = (b * c - p2) / m, (b * sn + p1) / m
        a1, a2 = -2.0 * b * sn - p1, 2.0 * b * c - p2
        along = a1 * k1 + a2 * k2
        m2 = m * m
        c1, c2 = (a1 - along * k1) / m2, (a2 - along * k2) / m2
        return (
            np.array(
                (o[0] + p1 * u0 + p2 * v0, o[1] + p1 * u1 + p2 * v1, o[2] + p1 * u2 + p2 * v2)
            ),
            np.array((k1 * u0 + k2 * v0, k1 * u1 + k2 * v1, k1 * u2 + k2 * v2)),
            np.array((c1 * u0 + c2 * v0, c1 * u1 + c2 * v1, c1 * u2 + c2 * v2)),
        )

    def _closest(self, x0: float, x1: float, x2: float, a: float, b: float) -> tuple[float, float]:
        c0 = self._c
        q = (x0 - c0[0], x1 - c0[1], x2 - c0[2])
        X, Y, Z = _dot(q, self._e1), _dot(q, self._e2), _dot(q, self._n)
        ZZ, r0, bb = Z * Z, self.r0, self._b

        def func(t: float) -> tuple[float, float, float]:
            rho, c, sn = r0 + bb * t, math.cos(t), math.sin(t)
            dx, dy = rho * c - X, rho * sn - Y
            v1, v2 = bb * c - rho * sn, bb * sn + rho * c
            w1, w2 = -2.0 * bb * sn - rho * c, 2.0 * bb * c - rho * sn
            return (
                dx * dx + dy * dy + ZZ,
                dx * v1 + dy * v2,
                v1 * v1 + v2 * v2 + dx * w1 + dy * w2,
            )

        t, f = _argmin(func, self._phi_of_s(a), self._phi_of_s(b))
        s = self._s_of_phi(t)
        self._cache = (s, t)
        return s, f


class CompositePath(Path):
    """Concatenation of paths; each one must start where the previous one ends.

    Nested composites are flattened. At a joint, the tangent and curvature are the outgoing
    segment's.

    Args:
        segments: the pieces, in order (at least one).
        tolerance: largest allowed gap between the end of a piece and the start of the next, m.

    Raises:
        GeometryError: a piece does not start where the previous one ends.
    """

    def __init__(self, segments: Sequence[Path], *, tolerance: float = CONTINUITY_TOLERANCE):
        flat: list[Path] = []
        for seg in segments:
            flat.extend(seg.segments if isinstance(seg, CompositePath) else [seg])
        if not flat:
            raise ConfigError("segments", "needs at least one segment")
        for i in range(1, len(flat)):
            gap = float(np.linalg.norm(flat[i].start() - flat[i - 1].end()))
            if gap > tolerance:
                raise GeometryError(
                    f"segment {i} starts {gap * 1e3:.6g} mm away from the end of segment "
                    f"{i - 1}; consecutive segments must be continuous"
                )
        self.segments: tuple[Path, ...] = tuple(flat)
        offsets = [0.0]
        for seg in flat:
            offsets.append(offsets[-1] + seg.length)
        self._off = offsets
        self.length = offsets[-1]

    def __repr__(self) -> str:
        return f"CompositePath({list(self.segments)!r})"

    def _segment(self, s: float) -> int:
        j = bisect.bisect_right(self._off, s) - 1
        n = len(self.segments)
        return 0 if j < 0 else (n - 1 if j >= n else j)

    def point(self, s: float) -> Array:
        j = self._segment(s)
        return self.segments[j].point(s - self._off[j])

    def tangent(self, s: float) -> Array:
        j = self._segment(s)
        return self.segments[j].tangent(s - self._off[j])

    def curvature(self, s: float) -> Array:
        j = self._segment(s)
        return self.segments[j].curvature(s - self._off[j])

    def _frame(self, s: float) -> tuple[Array, Array, Array]:
        j = self._segment(s)
        return self.segments[j]._frame(s - self._off[j])

    def _closest(self, x0: float, x1: float, x2: float, a: float, b: float) -> tuple[float, float]:
        off, segs = self._off, self.segments
        j0 = max(bisect.bisect_left(off, a) - 1, 0)
        j1 = min(bisect.bisect_right(off, b) - 1, len(segs) - 1)
        best_s, best_d2 = a, math.inf
        for j in range(j0, j1 + 1):
            seg, o = segs[j], off[j]
            la = max(a - o, 0.0)
            lb = min(b - o, seg.length)
            if lb < la:
                continue
            s, d2 = seg._closest(x0, x1, x2, la, lb)
            if d2 < best_d2:
                best_d2 = d2
                best_s = off[j + 1] if s >= seg.length * (1.0 - 1e-14) else o + s
        return best_s, best_d2


# ---------------------------------------------------------------------------------------------
# the word and the CSV curve


def word_path(
    height: float = 2.5e-3,
    start: Any = (0.0, 0.0, 0.0),
    *,
    rotation: float = 0.0,
    lead_in: bool = True,
) -> PolylinePath:
    """The paper's word "μRoCS" (Sec. 6.3) as one continuous polyline in a horizontal plane.

    This is a **reconstruction**: the paper only shows the word in Fig. 14(a), without
    coordinates. The glyphs are in :mod:`qpucm.geometry.word`: polygonal letters with sharp
    corners, joined by connecting strokes in the same plane, 3.8 capital heights wide (9.5 mm
    for the default 2.5 mm height).

    The word lies in the plane ``z = start[2]``. Seen from above (from +z, the incision side),
    it reads left to right along ``cos(rotation) x + sin(rotation) y`` with the letters'
    up along ``-sin(rotation) x + cos(rotation) y``. With ``lead_in`` (default) the polyline
    starts at ``start`` under the middle of the word (so a word started below the incision is
    centred under it) and runs under the letters to the μ; otherwise it starts at the bottom
    of the μ's descender.

    Args:
        height: capital height of the letters, m, > 0 (the μ's descender adds 35 %).
        start: first point, m, world frame, shape (3,).
        rotation: rotation of the word about world z, rad.
        lead_in: start under the middle of the word (True) or at the μ (False).

    Returns:
        The polyline, world frame.
    """
    h = _positive(height, "word.height")
    p0 = _vec3(start, "word.start")
    c, s = math.cos(rotation), math.sin(rotation)
    uv = np.array(_word.outline(lead_in=lead_in))
    u, v = h * uv[:, 0], h * uv[:, 1]
    pts = np.column_stack([p0[0] + c * u - s * v, p0[1] + s * u + c * v, np.full(len(u), p0[2])])
    return PolylinePath(pts, field="word")


_UNITS = {"mm": 1e-3, "m": 1.0}


def polyline_from_csv(
    file: str | os.PathLike[str] | IO[str], units: str = "mm", *, field: str = "csv"
) -> PolylinePath:
    """Load a user polyline (e.g. a curve drawn by the surgeon) from a CSV file.

    Format: one point per line, columns ``x, y, z`` in the world frame (R_r) separated by
    commas (or by whitespace when a line has no comma). An optional header line names the
    columns; it must contain ``x``, ``y`` and ``z`` (any order, case-insensitive, other columns
    are ignored). Blank lines and lines starting with ``#`` are skipped.

    Args:
        file: a path or an open text file.
        units: ``"mm"`` (default) or ``"m"``.
        field: name used in error messages (the scenario reader passes ``"path.file"``).

    Returns:
        The polyline, in metres.

    Raises:
        ConfigError: unreadable file, unknown units, a bad header or cell, a non-finite value,
            fewer than 2 points, or zero length.
    """
    if units not in _UNITS:
        raise ConfigError(field, f"unknown units {units!r}; allowed: {', '.join(_UNITS)}")
    name, text = _read_text(file, field)
    rows = _csv_rows(text, f"{field} ({name})")
    pts = np.array(rows, dtype=float).reshape(-1, 3) * _UNITS[units]
    if len(pts) < 2:
        raise ConfigError(field, f"{name}: needs at least 2 points, got {len(pts)}")
    return PolylinePath(pts, field=field)


def _read_text(file: str | os.PathLike[str] | IO[str], field: str) -> tuple[str, str]:
    if hasattr(file, "read"):
        return str(getattr(file, "name", "<stream>")), str(file.read())
    try:
        with open(file, encoding="utf-8-sig") as fh:
            return str(file), fh.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(field, f"cannot read {str(file)!r}: {exc}") from None


def _csv_rows(text: str, where: str) -> list[list[float]]:
    cols: tuple[int, int, int] | None = None
    width = 3
    rows: list[list[float]] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        cells = [c.strip() for c in line.split(",")] if "," in line else line.split()
        if cols is None and not rows and not _numeric(cells):
            cols, width = _header(cells, where, lineno), len(cells)
            continue
        if len(cells) != width:
            raise ConfigError(where, f"line {lineno}: expected {width} columns, got {len(cells)}")
        idx = cols or (0, 1, 2)
        rows.append([_cell(cells[i], where, lineno) for i in idx])
    return rows


def _numeric(cells: list[str]) -> bool:
    try:
        [float(c) for c in cells]
    except ValueError:
        return False
    return True


def _header(cells: list[str], where: str, lineno: int) -> tuple[int, int, int]:
    names = [c.lower() for c in cells]
    missing = [k for k in "xyz" if k not in names]
    if missing:
        raise ConfigError(
            where,
            f"line {lineno}: header {cells} must name the columns x, y, z (missing "
            f"{', '.join(missing)})",
        )
    return names.index("x"), names.index("y"), names.index("z")


def _cell(cell: str, where: str, lineno: int) -> float:
    try:
        v = float(cell)
    except ValueError:
        raise ConfigError(where, f"line {lineno}: {cell!r} is not a number") from None
    if not math.isfinite(v):
        raise ConfigError(where, f"line {lineno}: non-finite value {cell!r}")
    return v
