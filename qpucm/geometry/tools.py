"""Rigid surgical tools, straight or curved, described in the end-effector frame R_e.

Every tool is a curve ``S(s)`` in R_e parameterised by arc length ``s`` in ``[0, length]``
(metres). It starts at the origin O_e of R_e (``S(0) = 0``), leaves it along R_e's +y axis
(the paper's straight tool lies along ``^e y``, eq. 6), and ends at the tool tip O_t
(``S(length)``). A mount offset belongs to the robot's tool-mount transform, not here.

Each tool provides the point, the unit tangent ``t = dS/ds`` and the curvature vector
``kappa = dt/ds`` (1/m, pointing to the centre of curvature), the tip pose, and the closest
point of the tool to a point (:meth:`Tool.closest_point`), clamped at the tool's ends.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from qpucm.exceptions import ConfigError
from qpucm.geometry.se3 import Array, Pose, cross3, look_rotation
from qpucm.kernels import geometry as kg

_Y = np.array([0.0, 1.0, 0.0])


@dataclass(frozen=True)
class ToolPoint:
    """The point of a tool closest to a query point.

    Attributes:
        s: arc length of the point (m).
        point: the point ``S(s)`` in R_e (3,), m.
        tangent: unit tangent at ``s`` in R_e (3,).
        curvature: curvature vector ``dt/ds`` in R_e (3,), 1/m (zero on straight parts).
        clamped: True when the unconstrained closest point lies beyond an end of the tool,
            so that the result is the end itself (then ``s`` does not move with the query).
    """

    s: float
    point: Array
    tangent: Array
    curvature: Array
    clamped: bool


class Tool(ABC):
    """A rigid tool: an arc-length parameterised curve in R_e starting at O_e along +y.

    Attributes:
        length: total arc length, m.
        diameter: outer diameter of the tool body, m (used for drawing and hole sizing).
    """

    length: float
    diameter: float

    @abstractmethod
    def point(self, s: float) -> Array:
        """``S(s)`` in R_e (3,), m."""

    @abstractmethod
    def tangent(self, s: float) -> Array:
        """Unit tangent ``dS/ds`` in R_e (3,)."""

    @abstractmethod
    def curvature(self, s: float) -> Array:
        """Curvature vector ``d tangent/ds`` in R_e (3,), 1/m."""

    @abstractmethod
    def closest_point(self, x: Array) -> ToolPoint:
        """The point of the tool closest to ``x`` (R_e, (3,)), clamped at the tool's ends."""

    @cached_property
    def tip(self) -> Array:
        """Tool tip O_t in R_e (3,), m (read-only: computed once, the tool is rigid)."""
        tip = np.array(self.point(self.length), dtype=float)
        tip.flags.writeable = False
        return tip

    def tip_pose(self) -> Pose:
        """Pose ``R_e <- R_t`` of the tip frame, whose y axis is the tip tangent."""
        return Pose(look_rotation(self.tangent(self.length)), self.tip)

    def sample(self, n: int = 64) -> Array:
        """(n, 3) points evenly spaced in arc length, in R_e (for plots)."""
        return np.array([self.point(s) for s in np.linspace(0.0, self.length, n)])

    def _point_at(self, s: float, clamped: bool) -> ToolPoint:
        return ToolPoint(s, self.point(s), self.tangent(s), self.curvature(s), clamped)


def _positive(field: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise ConfigError(field, f"must be a positive finite number, got {value!r}")
    return value


class StraightTool(Tool):
    """A straight tool of ``length`` m along R_e's +y axis (paper Sec. 3.3)."""

    def __init__(self, length: float, diameter: float = 0.5e-3) -> None:
        self.length = _positive("tool.length_mm", length)
        self.diameter = _positive("tool.diameter_mm", diameter)

    def point(self, s: float) -> Array:
        return np.array([0.0, s, 0.0])

    def tangent(self, s: float) -> Array:
        return _Y.copy()

    def curvature(self, s: float) -> Array:
        return np.zeros(3)

    def closest_point(self, x: Array) -> ToolPoint:
        return _kernel_closest(self._kernel_array, x)

    @cached_property
    def kernel_params(self) -> Array:
        """The tool as the parameter vector of :mod:`qpucm.kernels.geometry` (read-only)."""
        return _read_only(self._kernel_array)

    @cached_property
    def _kernel_array(self) -> Array:
        return _params(kg.STRAIGHT, self.length)


class ArcTool(Tool):
    """The paper's curved tool: a straight shaft ending in a circular arc.

    The shaft runs from O_e along +y for ``shaft_length`` m, then the tool bends towards
    the unit direction ``bend`` (R_e, orthogonal to y) on a circle of radius ``radius`` m
    through ``arc_angle`` rad. The centre of curvature is ``shaft_length * y + radius * bend``.
    The closest point is analytic: the nearer of the shaft's projection and the arc's.
    """

    def __init__(
        self,
        shaft_length: float,
        radius: float,
        arc_angle: float,
        bend: Array | None = None,
        diameter: float = 1.0e-3,
    ) -> None:
        self.shaft_length = float(shaft_length)
        if not math.isfinite(self.shaft_length) or self.shaft_length < 0.0:
            raise ConfigError("tool.shaft_length_mm", f"must be >= 0, got {shaft_length!r}")
        self.radius = _positive("tool.radius_mm", radius)
        self.arc_angle = _positive("tool.arc_angle_deg", arc_angle)
        if self.arc_angle >= math.pi:
            raise ConfigError("tool.arc_angle_deg", "must be below 180 deg")
        b = np.array([0.0, 0.0, 1.0]) if bend is None else np.asarray(bend, float)
        b = b - (b @ _Y) * _Y
        if np.linalg.norm(b) < 1e-9:
            raise ConfigError("tool.bend", "must not be parallel to the shaft (R_e y axis)")
        self.bend = b / np.linalg.norm(b)
        self.diameter = _positive("tool.diameter_mm", diameter)
        self.length = self.shaft_length + self.radius * self.arc_angle
        self.centre = self.shaft_length * _Y + self.radius * self.bend
        self.normal = cross3(_Y, self.bend)  # normal of the plane of the arc

    def _phi(self, s: float) -> float:
        return max(0.0, s - self.shaft_length) / self.radius

    def point(self, s: float) -> Array:
        if s <= self.shaft_length:
            return s * _Y
        phi = self._phi(s)
        return self.centre + self.radius * (math.sin(phi) * _Y - math.cos(phi) * self.bend)

    def tangent(self, s: float) -> Array:
        phi = self._phi(s)
        return math.cos(phi) * _Y + math.sin(phi) * self.bend

    def curvature(self, s: float) -> Array:
        if s < self.shaft_length:
            return np.zeros(3)
        phi = self._phi(s)
        return (math.cos(phi) * self.bend - math.sin(phi) * _Y) / self.radius

    def closest_point(self, x: Array) -> ToolPoint:
        """The nearer of the shaft's projection and the arc's (:func:`qpucm.kernels.geometry.
        closest_point`); on the circle's axis every arc point ties with the shaft's end, and
        the arc is reported so that 1 - d.kappa = 0 flags the singularity (notes item 7)."""
        return _kernel_closest(self._kernel_array, x)

    @cached_property
    def kernel_params(self) -> Array:
        """The tool as the parameter vector of :mod:`qpucm.kernels.geometry` (read-only)."""
        return _read_only(self._kernel_array)

    @cached_property
    def _kernel_array(self) -> Array:
        return _params(
            kg.ARC,
            self.length,
            self.shaft_length,
            self.radius,
            self.arc_angle,
            *self.bend,
            *self.centre,
            *self.normal,
        )


def _params(kind: float, length: float, *rest: float) -> Array:
    out = np.zeros(kg.TOOL_SIZE)
    out[0], out[1] = kind, length
    out[2 : 2 + len(rest)] = rest
    return out


def _read_only(a: Array) -> Array:
    """A read-only view of ``a``. The kernels get ``a`` itself: a read-only array is another
    numba type, so passing both kinds would compile each kernel twice."""
    view = a.view()
    view.flags.writeable = False
    return view


def _kernel_closest(params: Array, x: Array) -> ToolPoint:
    out = np.empty(kg.POINT_SIZE)
    x0, x1, x2 = np.asarray(x, dtype=float).tolist()
    kg.closest_point(params, x0, x1, x2, out)
    return ToolPoint(float(out[0]), out[1:4], out[4:7], out[7:10], bool(out[10]))


class SplineTool(Tool):
    """A general curved tool given by sample points in R_e (a cubic spline through them).

    Args:
        points: (N, 3) points in R_e, m, N >= 2, starting at O_e = (0, 0, 0). The first
            segment should leave along +y (checked loosely: the spline is used as given).
        samples: number of points of the arc-length table used for the closest-point search.
    """

    def __init__(self, points: Array, diameter: float = 1.0e-3, samples: int = 200) -> None:
        from scipy.interpolate import CubicSpline

        pts = np.asarray(points, float)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 2 or not np.isfinite(pts).all():
            raise ConfigError("tool.points_mm", "must be a list of at least 2 finite [x, y, z]")
        if np.linalg.norm(pts[0]) > 1e-9:
            raise ConfigError("tool.points_mm", "the first point must be O_e = [0, 0, 0]")
        chord = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        if np.any(np.diff(chord) <= 0.0):
            raise ConfigError("tool.points_mm", "consecutive points must differ")
        self._spline = CubicSpline(chord, pts, bc_type="natural")
        self._d1 = self._spline.derivative(1)
        self._d2 = self._spline.derivative(2)
        u = np.linspace(0.0, chord[-1], max(int(samples), 8))
        speed = np.linalg.norm(self._d1(u), axis=1)
        s_tab = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(u))])
        self._u_tab, self._s_tab = u, s_tab
        self._pts_tab = self._spline(u)
        self.length = float(s_tab[-1])
        self.diameter = _positive("tool.diameter_mm", diameter)

    def _u(self, s: float) -> float:
        return float(np.interp(s, self._s_tab, self._u_tab))

    def _s(self, u: float) -> float:
        return float(np.interp(u, self._u_tab, self._s_tab))

    def point(self, s: float) -> Array:
        return np.asarray(self._spline(self._u(s)), float)

    def tangent(self, s: float) -> Array:
        d1 = np.asarray(self._d1(self._u(s)), float)
        return d1 / np.linalg.norm(d1)

    def curvature(self, s: float) -> Array:
        u = self._u(s)
        d1 = np.asarray(self._d1(u), float)
        d2 = np.asarray(self._d2(u), float)
        n2 = d1 @ d1
        t = d1 / math.sqrt(n2)
        return (d2 - (d2 @ t) * t) / n2

    def closest_point(self, x: Array) -> ToolPoint:
        i = int(np.argmin(np.sum((self._pts_tab - x) ** 2, axis=1)))
        u = float(self._u_tab[i])
        u_end = float(self._u_tab[-1])
        for _ in range(20):  # Newton on f(u) = (p(u) - x) . p'(u) = 0
            p = np.asarray(self._spline(u), float)
            d1 = np.asarray(self._d1(u), float)
            d2 = np.asarray(self._d2(u), float)
            f = (p - x) @ d1
            df = d1 @ d1 + (p - x) @ d2
            step = f / df if df > 1e-300 else 0.0
            u_new = min(max(u - step, 0.0), u_end)
            if abs(u_new - u) < 1e-15 * max(1.0, u_end):
                u = u_new
                break
            u = u_new
        p = np.asarray(self._spline(u), float)
        clamped = (u <= 0.0 and (x - p) @ self._d1(0.0) < 0.0) or (
            u >= u_end and (x - p) @ self._d1(u_end) > 0.0
        )
        return self._point_at(self._s(u), bool(clamped))
