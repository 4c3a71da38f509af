"""Polylines: :class:`PolylinePath`, the word (:func:`word_path`) and a CSV curve
(:func:`polyline_from_csv`).

A polyline has sharp corners: its tangent is piecewise constant (the outgoing segment's at a
vertex) and its curvature zero. World frame (incision frame R_r), SI units; see
:mod:`qpucm.geometry.paths`.
"""

from __future__ import annotations

import bisect
import math
import os
from typing import IO, Any

import numpy as np

from qpucm.exceptions import ConfigError
from qpucm.geometry import word as _word
from qpucm.geometry.paths_base import _ZERO3, Path, Vec3, _frozen, _positive, _vec3
from qpucm.geometry.se3 import Array
from qpucm.inputs import read_bounded
from qpucm.kernels import paths as _kp

MAX_CSV_BYTES = 512 * 1024
"""Largest CSV file read by :func:`polyline_from_csv`, bytes (about 10,000 points)."""
_MIN_SEGMENT = 1e-12  # m: shorter polyline segments (duplicate points) are dropped
_VERTEX_SNAP = _kp.VERTEX_SNAP  # m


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
        with np.errstate(over="ignore", invalid="ignore"):
            seg = np.diff(pts, axis=0)
            lens = np.linalg.norm(seg, axis=1)
            total = float(lens.sum())
        if not math.isfinite(total):
            raise ConfigError(field, "points are too far apart: the length overflows")
        dirs = seg / lens[:, None]
        self.points: Array = pts
        self.points.flags.writeable = False
        self.length = total
        self._n = len(lens)
        self._cum: list[float] = [0.0, *np.cumsum(lens).tolist()]
        self._cum[-1] = self.length
        self._lens: list[float] = lens.tolist()
        self._starts: list[Vec3] = [(p[0], p[1], p[2]) for p in pts[:-1].tolist()]
        self._dirs: list[Vec3] = [(d[0], d[1], d[2]) for d in dirs.tolist()]
        self._k: list[Array] = [_frozen(d) for d in self._dirs]
        self._init_kernel()

    def _kernel_segment(self) -> tuple[Array, Array, Array]:
        """Kernel row (count: the number of segments n); data: cumulative lengths (n + 1),
        segment lengths (n), segment starts (n, 3) and unit directions (n, 3), world frame."""
        row = np.zeros(_kp.TABLE_WIDTH)
        row[_kp.C_KIND], row[_kp.C_LENGTH], row[_kp.C_COUNT] = (
            _kp.KIND_POLYLINE,
            self.length,
            self._n,
        )
        data = np.concatenate([self._cum, self._lens, np.ravel(self._starts), np.ravel(self._dirs)])
        return row, data, np.zeros(0)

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
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow is refused by the caller
        for i in range(1, len(pts)):
            if not np.linalg.norm(pts[i] - pts[keep[-1]]) <= _MIN_SEGMENT:
                keep.append(i)
    if len(keep) < 2:
        raise ConfigError(field, "zero length: all points coincide")
    return pts[keep]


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
    file: str | os.PathLike[str] | IO[str],
    units: str = "mm",
    *,
    field: str = "csv",
    max_bytes: int = MAX_CSV_BYTES,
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
        max_bytes: the largest file accepted (a file must be a regular file, checked on the
            opened file: a FIFO or a device is refused without being read).

    Returns:
        The polyline, in metres.

    Raises:
        ConfigError: unreadable, oversized or non-regular file, unknown units, a bad header or
            cell, a non-finite value, fewer than 2 points, or zero length.
    """
    return PolylinePath(csv_points(file, units, field=field, max_bytes=max_bytes), field=field)


def csv_points(
    file: str | os.PathLike[str] | IO[str],
    units: str = "mm",
    *,
    field: str = "csv",
    max_bytes: int = MAX_CSV_BYTES,
) -> Array:
    """The points (n, 3), m, of a CSV file in the format of :func:`polyline_from_csv`, each
    finite (n >= 2), not yet checked as a path."""
    if units not in _UNITS:
        raise ConfigError(field, f"unknown units {units!r}; allowed: {', '.join(_UNITS)}")
    name, text = _read_text(file, field, max_bytes)
    rows = _csv_rows(text, f"{field} ({name})")
    pts = np.array(rows, dtype=float).reshape(-1, 3) * _UNITS[units]
    if len(pts) < 2:
        raise ConfigError(field, f"{name}: needs at least 2 points, got {len(pts)}")
    return pts


def _read_text(
    file: str | os.PathLike[str] | IO[str], field: str, max_bytes: int
) -> tuple[str, str]:
    if hasattr(file, "read"):
        name = str(getattr(file, "name", "<stream>"))
        text = str(file.read(max_bytes + 1))
        if len(text) > max_bytes:
            raise ConfigError(field, f"{name!r} is larger than {max_bytes} characters")
        return name, text
    data = read_bounded(file, max_bytes, field)
    try:
        return str(file), data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ConfigError(field, f"cannot read {str(file)!r}: not UTF-8 ({exc.reason})") from None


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
