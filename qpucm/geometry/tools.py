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
import numbers
from abc import ABC, abstractmethod
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from qpucm.exceptions import ConfigError, GeometryError, quote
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


def curvature_centre_error(thales: float) -> GeometryError:
    """The error of the curvature-centre singularity (``1 - d.kappa`` = ``thales``, below
    :data:`qpucm.kernels.geometry.THALES_EPS`): the closest point is not unique there."""
    return GeometryError(
        f"the incision point is at the tool's centre of curvature (1 - d.kappa = "
        f"{thales:.3g}); the closest point on the tool is not unique"
    )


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

    def snapshot_array(self, R: Array, p: Array, centre: Array) -> Array:
        """The kernels' snapshot vector (:data:`qpucm.kernels.geometry.SNAP_SIZE`,) of the
        tool at the pose ``world <- R_e = (R (3, 3), p (3,))`` relative to the world point
        ``centre`` (3,), m: :func:`qpucm.kernels.geometry.snapshot`'s layout, with this
        tool's own :meth:`closest_point` (a tool with kernel parameters runs that kernel in
        one call). ``R``, ``p`` and ``centre`` are float64 C arrays (``kernel_array``)."""
        snap = np.empty(kg.SNAP_SIZE)
        kg.incision_in_tool(R, p, centre, snap)
        cp = self.closest_point(snap[kg.R_ : kg.R_ + 3].copy())
        at = kg.CP
        snap[at] = cp.s
        snap[at + 1 : at + 4], snap[at + 4 : at + 7] = cp.point, cp.tangent
        snap[at + 7 : at + 10] = cp.curvature
        snap[at + 10] = 1.0 if cp.clamped else 0.0
        kg.complete_snapshot(R, p, self._tip_array, snap)
        return snap

    @cached_property
    def _tip_array(self) -> Array:
        """The tip (3,), R_e, m, as the kernels take it (writable: another numba type)."""
        return np.array(self.tip, dtype=np.float64)


#: Plausible tool lengths (total arc length, a shaft, an arc's radius), m: 1 mm to 2 m.
TOOL_LENGTH_M = (1e-3, 2.0)
#: Plausible tool diameters, m: 10 um to 50 mm.
TOOL_DIAMETER_M = (1e-5, 5e-2)
#: An angle above this (rad) was surely given in degrees.
MAX_ANGLE_RAD = 2.0 * math.pi

_HINT = {
    "m": "the Python API takes metres, not mm",
    "m/s": "the Python API takes m/s, not mm/s",
    "rad": "the Python API takes radians, not degrees",
    "1/s": "",
}


def si_text(value: float, unit: str) -> str:
    """``value`` (SI) for a message: a length in um, mm or m as fits, else ``value unit``
    (``0.1 m/s``, ``6.28319 rad``)."""
    if unit == "m" and value != 0.0 and math.isfinite(value):
        if abs(value) < 1e-3:
            return f"{value * 1e6:g} um"
        if abs(value) < 1.0:
            return f"{value * 1e3:g} mm"
    return f"{value:g} {unit}"


def si_number(
    field: str,
    value: Any,
    lo: float,
    hi: float,
    what: str,
    unit: str = "m",
    *,
    lo_open: bool = False,
) -> float:
    """``value`` as a float in the plausible SI range ``[lo, hi]`` (``(lo, hi]`` when
    ``lo_open``), in ``unit`` (``"m"``, ``"m/s"``, ``"rad"``, ``"1/s"``).

    Raises:
        ConfigError: naming ``field`` (the Python argument, e.g. ``"StraightTool.length"``),
            the value, the range and its unit, when ``value`` is not a finite real number or
            lies outside the range (a value in mm, or in degrees, given by mistake).
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ConfigError(field, f"must be a number in {unit}, got {quote(value)}")
    x = float(value)
    if not math.isfinite(x):
        raise ConfigError(field, f"must be a finite number in {unit}, got {x!r}")
    if x < lo or x > hi or (lo_open and x == lo):
        low, high = si_text(lo, unit), si_text(hi, unit)
        span = f"above {low}, up to {high}" if lo_open else f"{low} to {high}"
        if math.isinf(hi):
            span = f"above {low}" if lo_open else f"at least {low}"
        hint = _HINT.get(unit, "")
        raise ConfigError(
            field,
            f"{x:g} {unit} is not a plausible {what} ({span}{'; ' + hint if hint else ''})",
        )
    return x


def _degrees_check(field: str, value: Any) -> None:
    """A ConfigError naming ``field`` when the angle ``value`` exceeds 2 pi rad (degrees?)."""
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        x = float(value)
        if math.isfinite(x) and abs(x) > MAX_ANGLE_RAD:
            raise ConfigError(
                field,
                f"{x:g} rad is above 2 pi rad: degrees? (the Python API takes radians; "
                f"{x:g} deg is {math.radians(x):.6g} rad)",
            )


def _diameter(field: str, value: Any) -> float:
    return si_number(field, value, *TOOL_DIAMETER_M, "tool diameter")


class _KernelTool(Tool):
    """A tool whose closest point is a kernel of :mod:`qpucm.kernels.geometry`: its whole
    snapshot is one kernel call."""

    @property
    @abstractmethod
    def _kernel_array(self) -> Array:
        """The parameter vector, writable (:attr:`kernel_params` is its read-only view)."""

    def closest_point(self, x: Array) -> ToolPoint:
        return _kernel_closest(self._kernel_array, x)

    def snapshot_array(self, R: Array, p: Array, centre: Array) -> Array:
        snap = np.empty(kg.SNAP_SIZE)
        kg.snapshot(R, p, self._kernel_array, self._tip_array, centre, snap)
        return snap

    @cached_property
    def kernel_params(self) -> Array:
        """The tool as the parameter vector of :mod:`qpucm.kernels.geometry` (read-only)."""
        return _read_only(self._kernel_array)


class StraightTool(_KernelTool):
    """A straight tool of ``length`` m along R_e's +y axis (paper Sec. 3.3).

    Args:
        length: m, 1 mm to 2 m (:data:`TOOL_LENGTH_M`).
        diameter: m, 10 um to 50 mm (:data:`TOOL_DIAMETER_M`).

    Raises:
        ConfigError: naming ``StraightTool.length`` or ``StraightTool.diameter`` when a value
            is not a plausible length in metres (``StraightTool(45)`` is a 45 m tool).
    """

    def __init__(self, length: float, diameter: float = 0.5e-3) -> None:
        self.length = si_number("StraightTool.length", length, *TOOL_LENGTH_M, "tool length")
        self.diameter = _diameter("StraightTool.diameter", diameter)

    def point(self, s: float) -> Array:
        return np.array([0.0, s, 0.0])

    def tangent(self, s: float) -> Array:
        return _Y.copy()

    def curvature(self, s: float) -> Array:
        return np.zeros(3)

    @cached_property
    def _kernel_array(self) -> Array:
        return _params(kg.STRAIGHT, self.length)


class ArcTool(_KernelTool):
    """The paper's curved tool: a straight shaft ending in a circular arc.

    The shaft runs from O_e along +y for ``shaft_length`` m, then the tool bends towards
    the unit direction ``bend`` (R_e, orthogonal to y) on a circle of radius ``radius`` m
    through ``arc_angle`` rad. The centre of curvature is ``shaft_length * y + radius * bend``.
    The closest point is analytic (:func:`qpucm.kernels.geometry.closest_point`): the nearer
    of the shaft's projection and the arc's; on the circle's axis every arc point ties with
    the shaft's end, and the arc is reported so that 1 - d.kappa = 0 flags the singularity
    (notes item 7).

    Args:
        shaft_length: m, 0 to 2 m. radius: m, 1 mm to 2 m (the whole tool, shaft plus arc,
            1 mm to 2 m long). arc_angle: rad, in (0, pi); an angle above 2 pi is refused
            as degrees. bend: direction in R_e. diameter: m, 10 um to 50 mm.

    Raises:
        ConfigError: naming the argument (``ArcTool.radius``...) and its SI unit.
    """

    def __init__(
        self,
        shaft_length: float,
        radius: float,
        arc_angle: float,
        bend: Array | None = None,
        diameter: float = 1.0e-3,
    ) -> None:
        self.shaft_length = si_number(
            "ArcTool.shaft_length", shaft_length, 0.0, TOOL_LENGTH_M[1], "shaft length"
        )
        self.radius = si_number("ArcTool.radius", radius, *TOOL_LENGTH_M, "arc radius")
        _degrees_check("ArcTool.arc_angle", arc_angle)
        self.arc_angle = si_number(
            "ArcTool.arc_angle", arc_angle, 0.0, MAX_ANGLE_RAD, "arc angle", "rad", lo_open=True
        )
        if self.arc_angle >= math.pi:
            raise ConfigError(
                "ArcTool.arc_angle",
                f"must be in (0, pi) rad, i.e. (0, 180) deg (less than a half turn), got "
                f"{self.arc_angle:g} rad ({math.degrees(self.arc_angle):g} deg)",
            )
        b = np.array([0.0, 0.0, 1.0]) if bend is None else _vector3("ArcTool.bend", bend)
        b = b - (b @ _Y) * _Y
        if np.linalg.norm(b) < 1e-9:
            raise ConfigError("ArcTool.bend", "must not be parallel to the shaft (R_e y axis)")
        self.bend = b / np.linalg.norm(b)
        self.diameter = _diameter("ArcTool.diameter", diameter)
        self.length = self.shaft_length + self.radius * self.arc_angle
        if self.length > TOOL_LENGTH_M[1]:
            raise ConfigError(
                "ArcTool",
                f"shaft_length + radius * arc_angle = {self.length:g} m is not a plausible "
                f"tool length (1 mm to 2 m; {_HINT['m']})",
            )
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


def _vector3(field: str, value: Any) -> Array:
    """``value`` as a finite (3,) float array, or a ConfigError naming ``field``."""
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(field, f"must be 3 finite numbers, got {quote(value)}") from None
    if v.shape != (3,) or not np.isfinite(v).all():
        raise ConfigError(field, f"must be 3 finite numbers, got {quote(value)}")
    return v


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
        points: (N, 3) points in R_e, m, N >= 2, starting at O_e = (0, 0, 0); the tool they
            make is 1 mm to 2 m long. The first segment should leave along +y (checked
            loosely: the spline is used as given).
        diameter: m, 10 um to 50 mm.
        samples: number of points of the arc-length table used for the closest-point search.

    Raises:
        ConfigError: naming ``SplineTool.points`` (or ``.diameter``) and the unit, metres.
    """

    def __init__(self, points: Array, diameter: float = 1.0e-3, samples: int = 200) -> None:
        from scipy.interpolate import CubicSpline

        bad = "must be a list of at least 2 finite [x, y, z] in m"
        try:
            pts = np.asarray(points, float)
        except (TypeError, ValueError):
            raise ConfigError("SplineTool.points", bad) from None
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 2 or not np.isfinite(pts).all():
            raise ConfigError("SplineTool.points", bad)
        if np.linalg.norm(pts[0]) > 1e-9:
            raise ConfigError("SplineTool.points", "the first point must be O_e = [0, 0, 0]")
        chord = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        if np.any(np.diff(chord) <= 0.0):
            raise ConfigError("SplineTool.points", "consecutive points must differ")
        if not TOOL_LENGTH_M[0] <= chord[-1] <= TOOL_LENGTH_M[1]:
            raise ConfigError(
                "SplineTool.points",
                f"make a tool about {chord[-1]:g} m long, not a plausible tool length "
                f"(1 mm to 2 m; {_HINT['m']})",
            )
        self._spline = CubicSpline(chord, pts, bc_type="natural")
        self._d1 = self._spline.derivative(1)
        self._d2 = self._spline.derivative(2)
        u = np.linspace(0.0, chord[-1], max(int(samples), 8))
        speed = np.linalg.norm(self._d1(u), axis=1)
        s_tab = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(u))])
        self._u_tab, self._s_tab = u, s_tab
        self._pts_tab = self._spline(u)
        self.length = float(s_tab[-1])
        self.diameter = _diameter("SplineTool.diameter", diameter)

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
