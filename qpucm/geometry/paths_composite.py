"""Concatenation of reference paths: :class:`CompositePath` (continuity checked).

World frame (incision frame R_r), SI units; see :mod:`qpucm.geometry.paths`.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence

import numpy as np

from qpucm.exceptions import ConfigError, GeometryError
from qpucm.geometry.paths_base import KernelTable, Path
from qpucm.geometry.se3 import Array
from qpucm.kernels import paths as _kp

CONTINUITY_TOLERANCE = 1e-9
"""Largest gap (m) allowed between consecutive segments of a :class:`CompositePath`."""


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
        self._init_kernel()

    def _init_kernel(self) -> None:
        """One kernel row per segment (when every segment has one), at its arc length offset.

        A spiral segment's ``(s, phi)`` cache is copied: the composite's projection and the
        segment object's own calls keep separate caches from here on (a cache only skips a
        Newton inversion of the arc length; no test compares the two caches' contents).
        """
        if not self._has_compiled_form():
            return
        rows = []
        for seg, off in zip(self.segments, self._off, strict=False):
            part = seg._kernel_segment() if seg.kernel_table() is not None else None
            if part is None:
                return  # a user-defined segment: the generic Python projection
            row = part[0].copy()
            row[_kp.C_OFFSET] = off
            rows.append((row, part[1], part[2]))
        table, data, state = _kp.assemble(rows)
        if _kp.path_length(table, 1) != self.length:  # the kernel re-adds the last offset
            return
        self._kernel = KernelTable(table, data, state, 1)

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
