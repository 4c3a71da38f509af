"""The :class:`Path` interface of the tool tip's reference paths and its shared numerics.

:class:`PathPoint` (the projection of a point, eq. 1), the abstract :class:`Path` with its
local, monotone :meth:`Path.project`, the plain-float vector helpers the shapes run on the hot
path, and the safeguarded sampling + Newton minimiser (:func:`_argmin`) used to project on
analytic curves. Everything is in the world frame (incision frame R_r), SI units; see
:mod:`qpucm.geometry.paths` for the conventions and the list of shapes.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from qpucm.exceptions import ConfigError, GeometryError
from qpucm.geometry.se3 import Array
from qpucm.kernels import paths as _kp

DEFAULT_END_TOLERANCE = 1e-6
"""Default :attr:`Path.end_tolerance`, m: the end is reached when ``s >= length - 1 um``."""

# the search's constants live with the kernel that runs it (one source for both codes)
_SAMPLE_STEP = _kp.SAMPLE_STEP  # rad: sampling step of analytic curves' angle in project()
_NEWTON_TOL = _kp.NEWTON_TOL  # rad: last Newton step (quadratic convergence: error ~ its square)
_NEWTON_MAXITER = _kp.NEWTON_MAXITER
_TRUST_STEP = _kp.TRUST_STEP  # rad: below it, f is too flat to compare and |f'| decides

PROJECTION_SIZE = _kp.PROJECTION_SIZE
"""Size of the ``out`` array of :meth:`Path.project_into`."""

Vec3 = tuple[float, float, float]
_Func = Callable[[float], tuple[float, float, float]]


def _frozen(v: Iterable[float]) -> Array:
    a = np.array(tuple(v), dtype=float)
    a.flags.writeable = False
    return a


_ZERO3 = _frozen((0.0, 0.0, 0.0))
_F64 = np.dtype(np.float64)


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


#: The methods a path's kernel table stands for.
_GEOMETRY_METHODS = (
    "_closest", "_frame", "point", "tangent", "curvature", "project", "_kernel_segment",
)  # fmt: skip


class KernelTable(NamedTuple):
    """A built-in path as the compiled kernels of :mod:`qpucm.kernels.paths` read it.

    Attributes:
        table: one row per segment, shape (k, ``TABLE_WIDTH``), float64 (kind codes, arc
            length offsets, world-frame parameters in m).
        data: the polylines' vertices and cumulative lengths and the spirals' inversion
            tables, shape (n,), float64.
        state: the mutable caches (last projection, spirals' last ``(s, phi)``), float64;
            the kernels and the path object update it in place.
        composite: 1 for a :class:`~qpucm.geometry.paths.CompositePath`, else 0.
    """

    table: Array
    data: Array
    state: Array
    composite: int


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
    # the compiled description of a built-in path; None: the generic Python projection
    _kernel: KernelTable | None = None
    # project()'s own memo with a kernel, keyed on the raw (x, s_prev, window, tolerance)
    _last_kernel_projection: tuple[tuple[float, ...], PathPoint] | None = None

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

        A built-in path runs :func:`qpucm.kernels.paths.project` on its
        :meth:`kernel_table`; it agrees with the generic :meth:`_project_python`, which
        projects paths without a table, to 1e-12 m in ``s`` and the point and to 1e-10 in
        the tangent and the curvature (``tests/test_kernels_paths.py``).
        """
        kt = self._kernel
        if kt is None:
            return self._project_python(x, s_prev, window)
        if type(x) is np.ndarray:
            x0, x1, x2 = x.tolist()
        else:
            x0, x1, x2 = float(x[0]), float(x[1]), float(x[2])
        tol = self.end_tolerance
        # keyed on the raw inputs (a valid key is never NaN): the kernel has the clamped one
        key = (x0, x1, x2, s_prev, window, tol)
        last = self._last_kernel_projection
        if last is not None and last[0] == key:
            return last[1]  # a pure function of the key; PathPoint is immutable
        out = np.empty(PROJECTION_SIZE)
        if type(x) is np.ndarray and x.dtype is _F64 and x.ndim == 1 and x.flags.c_contiguous:
            xa = x  # read only
        else:
            xa = np.array((x0, x1, x2), dtype=np.float64)
        status = _kp.project(
            kt.table, kt.data, kt.state, kt.composite, xa, float(s_prev), float(window), tol, out
        )
        if status:
            _raise_projection(status, x, s_prev, window)
        pp = PathPoint(float(out[0]), out[1:4], out[4:7], out[7:10], bool(out[10] != 0.0))
        self._last_kernel_projection = (key, pp)
        return pp

    def project_into(self, x: Array, s_prev: float, window: float, out: Array) -> None:
        """:meth:`project` without allocating: the projection is written into ``out``.

        Args:
            x: the point to project, m, world frame, float64 array, shape (3,).
            s_prev, window: as in :meth:`project`, m.
            out: float64 C-contiguous array, shape (:data:`PROJECTION_SIZE`,): ``s`` (m),
                point (3, m), unit tangent (3), curvature vector (3, 1/m), all world frame,
                and ``at_end`` (1.0 or 0.0).

        Raises:
            GeometryError, ConfigError: as :meth:`project`; ConfigError also for a wrong
                shape of ``x`` or ``out``.
        """
        if out.shape != (PROJECTION_SIZE,) or x.shape != (3,):
            raise ConfigError(
                "project_into", f"x must have shape (3,) and out ({PROJECTION_SIZE},)"
            )
        kt = self._kernel
        if kt is None:
            pp = self.project(x, s_prev, window)
            out[0] = pp.s
            out[1:4], out[4:7], out[7:10] = pp.point, pp.tangent, pp.curvature
            out[10] = 1.0 if pp.at_end else 0.0
            return
        status = _kp.project(
            kt.table,
            kt.data,
            kt.state,
            kt.composite,
            x,
            float(s_prev),
            float(window),
            self.end_tolerance,
            out,
        )
        if status:
            _raise_projection(status, x, s_prev, window)

    def kernel_table(self) -> KernelTable | None:
        """The arrays the compiled kernels of :mod:`qpucm.kernels.paths` read (built once at
        construction), or None for a path that has none (a user-defined subclass: it is
        projected by the generic Python code, :meth:`_project_python`).

        Pass them to :func:`qpucm.kernels.paths.project` as ``(*table, x, s_prev, window,
        end_tolerance, out)``.
        """
        return self._kernel

    def _kernel_segment(self) -> tuple[Array, Array, Array] | None:
        """This path as one segment of a kernel table: ``(row, data, cache)`` (see
        :func:`qpucm.kernels.paths.assemble`), or None when it has no compiled form."""
        return None

    def _has_compiled_form(self) -> bool:
        """Whether the kernels compute this path: False for a subclass of a built-in path
        that overrides its geometry (the kernels would ignore the override), which then
        runs the generic Python projection."""
        owner = next(c for c in type(self).__mro__ if c.__module__.startswith("qpucm.geometry"))
        return all(getattr(type(self), name) is getattr(owner, name) for name in _GEOMETRY_METHODS)

    def _init_kernel(self) -> None:
        """Build :attr:`_kernel` from :meth:`_kernel_segment` (end of a built-in __init__)."""
        if not self._has_compiled_form():
            return
        seg = self._kernel_segment()
        if seg is not None:
            self._kernel = KernelTable(*_kp.assemble([seg]), 0)

    def _project_python(self, x: Array, s_prev: float, window: float) -> PathPoint:
        """The generic projection in Python on :meth:`_closest` and :meth:`_frame` (used for
        paths without a kernel table; same arguments and result as :meth:`project`)."""
        if type(x) is np.ndarray:
            x0, x1, x2 = x.tolist()
        else:
            x0, x1, x2 = float(x[0]), float(x[1]), float(x[2])
        if not math.isfinite(x0 + x1 + x2 + s_prev + window):
            _raise_projection(_kp.STATUS_NOT_FINITE, x, s_prev, window)
        if window < 0.0:
            _raise_projection(_kp.STATUS_NEGATIVE_WINDOW, x, s_prev, window)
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


def _raise_projection(status: int, x: Any, s_prev: float, window: float) -> None:
    """Raise the error of a projection kernel's status (the messages of the Python code)."""
    if status == _kp.STATUS_NOT_FINITE:
        raise GeometryError(f"project: non-finite input x={x!r}, s_prev={s_prev}, {window=}")
    if status == _kp.STATUS_NEGATIVE_WINDOW:
        raise ConfigError("window", f"must be >= 0, got {window}")
    raise GeometryError(f"project: kernel status {status}")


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
