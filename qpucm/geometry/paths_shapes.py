"""Analytic reference paths: :class:`LinePath`, :class:`HelixPath`, :class:`SpiralPath`.

World frame (incision frame R_r), SI units; see :mod:`qpucm.geometry.paths`. The line is
projected exactly; the helix and the spiral by :func:`qpucm.geometry.paths_base._argmin`.
"""

from __future__ import annotations

import bisect
import math
from typing import Any

import numpy as np

from qpucm.exceptions import ConfigError
from qpucm.geometry.paths_base import (
    _ZERO3,
    Path,
    _argmin,
    _dot,
    _frozen,
    _plane_basis,
    _positive,
    _unit,
    _vec3,
)
from qpucm.geometry.se3 import Array
from qpucm.kernels import paths as _kp


def _row(kind: int, length: float, count: int, *params: float) -> Array:
    """A kernel table row (see :mod:`qpucm.kernels.paths`), data and state offsets 0."""
    row = np.zeros(_kp.TABLE_WIDTH)
    row[_kp.C_KIND], row[_kp.C_LENGTH], row[_kp.C_COUNT] = kind, length, count
    row[_kp.C_PARAM : _kp.C_PARAM + len(params)] = params
    return row


_EMPTY = np.zeros(0)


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
        self._init_kernel()

    def _kernel_segment(self) -> tuple[Array, Array, Array]:
        """Kernel row: ``start (3), direction (3)``, world frame."""
        return _row(_kp.KIND_LINE, self.length, 0, *self._p, *self._d), _EMPTY, _EMPTY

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
        self._init_kernel()

    def _kernel_segment(self) -> tuple[Array, Array, Array]:
        """Kernel row: ``o, e1, e2, axis`` (3 each, world frame), ``radius, h, L``."""
        params = (*self._o, *self._e1, *self._e2, *self._a, self.radius, self._h, self._L)
        return _row(_kp.KIND_HELIX, self.length, 0, *params), _EMPTY, _EMPTY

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
        self._init_kernel()  # holds the cache of the last (s, phi) pair computed, (0, 0) first

    def _kernel_segment(self) -> tuple[Array, Array, Array]:
        """Kernel row: ``centre, e1, e2, normal`` (3 each, world frame), ``r0, b, F(r0),
        phi_max``; data: the ``phi`` then the ``s`` table; cache: the last ``(s, phi)``."""
        p = (*self._c, *self._e1, *self._e2, *self._n, self.r0, self._b, self._F0, self._phi_max)
        row = _row(_kp.KIND_SPIRAL, self.length, len(self._phi_tab), *p)
        data = np.array(self._phi_tab + self._s_tab)
        return row, data, np.array(self._cache if self._kernel else (0.0, 0.0))

    @property
    def _cache(self) -> tuple[float, float]:
        """The last ``(s, phi)`` pair computed, shared with the kernel (its state slots)."""
        st = self._kernel.state  # type: ignore[union-attr]
        k = _kp.STATE_MEMO
        return float(st[k]), float(st[k + 1])

    @_cache.setter
    def _cache(self, value: tuple[float, float]) -> None:
        st = self._kernel.state  # type: ignore[union-attr]
        st[_kp.STATE_MEMO], st[_kp.STATE_MEMO + 1] = value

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
