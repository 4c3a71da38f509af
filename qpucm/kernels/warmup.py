"""Compile (or load from the cache) every kernel of the compiled step once per process,
before the first step, so that no step pays for a compilation (the notice that kernels
are being compiled comes from :mod:`qpucm.kernels.jit`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from qpucm.kernels import geometry as kg
from qpucm.kernels import qpstep as kq
from qpucm.kernels.jit import JIT_ENABLED

_done = False
_extra_done = False


def warm_up(extra: Callable[[], None] | None = None) -> float:
    """Compile or load the kernels (once per process), and ``extra`` (a caller's dry run of
    its own kernels); the seconds it took."""
    global _done, _extra_done
    if _done or not JIT_ENABLED:
        if extra is not None and JIT_ENABLED and not _extra_done:
            extra()
            _extra_done = True
        _done = True
        return 0.0
    import time

    t0 = time.perf_counter()
    if extra is None:
        _call_all()
    if extra is not None:
        extra()
        _extra_done = True
    _done = True
    return time.perf_counter() - t0


def _call_all() -> None:
    """Call each kernel with the argument types of the compiled step."""
    R, p, J6, J7 = np.eye(3), np.zeros(3), np.eye(6), np.zeros((6, 7))
    tool = np.zeros(kg.TOOL_SIZE)
    tool[0], tool[1] = kg.ARC, 0.05
    tool[2], tool[3], tool[4] = 0.04, 0.01, 1.0
    tool[5:8] = (0.0, 0.0, 1.0)
    tool[8:11] = (0.0, 0.04, 0.01)
    tool[11:14] = (1.0, 0.0, 0.0)
    snap = np.zeros(kg.SNAP_SIZE)
    kg.snapshot(R, p, tool, p, np.array([0.0, 0.03, 0.0]), snap)
    out = np.zeros(kg.POINT_SIZE)
    kg.closest_point(tool, 0.0, 0.0, 0.0, out)
    for J in (J6, J7):
        nv = J.shape[1]
        H, f, lo = np.zeros((nv, nv)), np.zeros(nv), np.zeros((nv, nv))
        kq.objective(J, p, p, np.ones(6), 1e-4, 1e-9, H, f, lo)
        L, BL, pd, g = np.zeros((3, 6)), np.zeros((2, 6)), np.zeros(2), np.zeros(6)
        for normals in (np.zeros((0, 2)), np.ones((4, 2))):
            k = max(2, normals.shape[0])
            A, v = np.zeros((k, nv)), np.zeros(k)
            kq.lateral_rows(snap, J, 0.01, 1.0, normals, 1e-3, L, BL, g, pd, A, v)
            kq.corrected_rhs(v, normals, np.zeros(3), v)
            kq.residual(A, np.zeros(nv + k), np.zeros(nv + k), nv, f)
        x = np.zeros(nv)
        kq.needs_correction(snap, L, J, x, 0.01, 1e-3)
        kq.mismatch(snap, snap, R, R, BL, pd, g, J, x, 0.01, np.zeros(3))
        kq.stroke_bounds(x, x, x, x, 0.01, 0.0, x, x)
        kq.stroke_margin(x, x, x)
        kq.limiter_codes(x, x, x, x, x, 0.01, np.zeros(3 * nv, dtype=np.int64))
        kq.jacobian_ok(J, 1e-9)
    kq.continuity_ok(snap, np.zeros(5), 4.0, 1e-5)
    for lim in (np.zeros(0), np.zeros(6), np.zeros(7)):
        qq = np.zeros(max(lim.shape[0], 6))
        kq.reached(R, p, tool, p, p, qq, lim, lim, np.zeros(6), 5e-5, snap, np.zeros(3))
