"""Kernels of the UCM walls beyond the main incision: a port (a second wall, a membrane) and
a canal's stations, as one plug-in of the compiled step (:mod:`qpucm.kernels.plugins`).

One function set serves every engine: :class:`qpucm.constraints.port.UCMPort` and
:class:`qpucm.constraints.canal.Canal` call these functions for their rows, their margins and
their second-order corrections (through :class:`qpucm.constraints.kernel.KernelConstraint`),
and the compiled step calls the same functions through :data:`entry`, which numba caches on
disk with the other kernels.

Each station i is the polygon of m facets inscribed in the circle of radius ``d_max_i``
(less a margin) in the plane orthogonal to the tool at its point closest to the station's
centre: the rows of the main UCM (:func:`qpucm.kernels.inside_qp.lateral_rows`), on that
station's snapshot, ``1e3 Te N B L J x <= 1e3 (rho_i - N B d_i)`` (mm), corrected in the
rounds by the mismatch of :func:`qpucm.kernels.inside_qp.mismatch` (the one correction
formula of every lateral row).

``params`` (float64): the tool's kernel parameters (:data:`qpucm.kernels.geometry.TOOL_SIZE`,
R_e, m), the tip (3, R_e, m), then the number of stations N, the facets m and the through
tolerance (m), then per station its centre (3, world, m), ``d_max`` (m) and ``rho`` (m),
then the facet normals (m, 2) row-major: :func:`station_params` writes them.
"""

from __future__ import annotations

import math

import numpy as np

from qpucm.kernels import geometry as kg
from qpucm.kernels import inside_qp as kq
from qpucm.kernels import plugins as kplug
from qpucm.kernels.jit import njit

TOOL, TIP = 0, kg.TOOL_SIZE
N_AT, M_AT, TOL_AT = TIP + 3, TIP + 4, TIP + 5
FIRST = TIP + 6  # the first station's centre
STATION = 5  # centre (3), d_max, rho


def station_params(
    tool: np.ndarray, tip: np.ndarray, stations: list[tuple[np.ndarray, float, float]],
    normals: np.ndarray, through_tolerance: float,
) -> np.ndarray:  # fmt: skip
    """The parameter vector of the stations ``(centre (3,) world m, d_max m, rho m)`` for a
    tool of kernel parameters ``tool`` and tip ``tip`` (R_e, m), facets ``normals`` (m, 2)."""
    head = [*tool, *tip, len(stations), normals.shape[0], through_tolerance]
    body = [v for c, d_max, rho in stations for v in (*c, d_max, rho)]
    return np.array([*head, *body, *normals.ravel()], dtype=np.float64)


@njit
def _normals(params: np.ndarray) -> np.ndarray:
    n, m = int(params[N_AT]), int(params[M_AT])
    at = FIRST + STATION * n
    return params[at : at + 2 * m].reshape((m, 2))


@njit
def _snapshot(R: np.ndarray, p: np.ndarray, params: np.ndarray, i: int, snap: np.ndarray) -> None:
    """Station ``i``'s snapshot at the pose (R, p) (world <- R_e)."""
    at = FIRST + STATION * i
    kg.snapshot(R, p, params[TOOL:TIP], params[TIP : TIP + 3], params[at : at + 3], snap)


@njit
def rows(
    R: np.ndarray, p: np.ndarray, J: np.ndarray, q: np.ndarray, dt: float, params: np.ndarray,
    M: np.ndarray, v: np.ndarray,
) -> None:  # fmt: skip
    """Every station's m rows, station 0 first, into ``M`` (N m, nv) and ``v`` (N m,), mm;
    a station at the curvature-centre singularity writes NaN (the run stops: not finite)."""
    n, normals = int(params[N_AT]), _normals(params)
    m = normals.shape[0]
    snap = np.empty(kg.SNAP_SIZE)
    L, BL, g, pd = np.empty((3, 6)), np.empty((2, 6)), np.empty(6), np.empty(2)
    for i in range(n):
        _snapshot(R, p, params, i, snap)
        rho = params[FIRST + STATION * i + 4]
        A, b = M[i * m : (i + 1) * m], v[i * m : (i + 1) * m]
        if kq.lateral_rows(snap, J, dt, 0.0, normals, rho, L, BL, g, pd, A, b):
            A[:, :] = math.nan
            b[:] = math.nan


@njit
def laterals(R: np.ndarray, p: np.ndarray, params: np.ndarray, out: np.ndarray) -> None:
    """Per station (N, 3): ``||d_i||`` (m), whether the tool is through it (1.0, else 0.0:
    its closest point clamped at an end farther than the tolerance) and the closest point's
    arc length (m)."""
    snap = np.empty(kg.SNAP_SIZE)
    for i in range(int(params[N_AT])):
        _snapshot(R, p, params, i, snap)
        lat = snap[kg.LAT]
        out[i, 0] = lat
        out[i, 1] = 0.0 if snap[kg.CP + 10] != 0.0 and lat > params[TOL_AT] else 1.0
        out[i, 2] = snap[kg.CP]


@njit
def margin(R: np.ndarray, p: np.ndarray, q: np.ndarray, params: np.ndarray) -> float:
    """The worst station's ``d_max_i - ||d_i||`` (m); NaN when the tool is not through a
    station (its rows do not hold there: the caller names why)."""
    n = int(params[N_AT])
    lat = np.empty((n, 3))
    laterals(R, p, params, lat)
    worst = math.inf
    for i in range(n):
        if lat[i, 1] == 0.0:
            return math.nan
        gap = params[FIRST + STATION * i + 3] - lat[i, 0]
        worst = gap if gap < worst else worst
    return worst


@njit
def correct(
    R: np.ndarray, p: np.ndarray, J: np.ndarray, q: np.ndarray, dt: float, params: np.ndarray,
    M: np.ndarray, v: np.ndarray, Rn: np.ndarray, pn: np.ndarray, x: np.ndarray, out: np.ndarray,
) -> None:  # fmt: skip
    """``out`` (N m,): the bounds ``v`` with each station's linearisation error of the step
    ``x`` (nv,), from (R, p) to (Rn, pn), removed (:func:`qpucm.kernels.inside_qp.mismatch`,
    :func:`qpucm.kernels.inside_qp.corrected_rhs`)."""
    n, normals = int(params[N_AT]), _normals(params)
    m = normals.shape[0]
    snap, nxt = np.empty(kg.SNAP_SIZE), np.empty(kg.SNAP_SIZE)
    L, BL, g, pd = np.empty((3, 6)), np.empty((2, 6)), np.empty(6), np.empty(2)
    A, b, mm = np.empty((m, J.shape[1])), np.empty(m), np.empty(3)
    for i in range(n):
        _snapshot(R, p, params, i, snap)
        _snapshot(Rn, pn, params, i, nxt)
        rho = params[FIRST + STATION * i + 4]
        kq.lateral_rows(snap, J, dt, 0.0, normals, rho, L, BL, g, pd, A, b)
        kq.mismatch(snap, nxt, BL, pd, g, J, x, dt, mm)
        kq.corrected_rhs(v[i * m : (i + 1) * m], normals, mm, out[i * m : (i + 1) * m])


def _entry(io, params, dims, op):  # type: ignore[no-untyped-def]
    return kplug.dispatch(io, params, dims, op, rows, margin, correct)


#: The C entry point of the stations' plug-in (:func:`qpucm.kernels.plugins.dispatch`), as a
#: function that compiles it (or loads it from numba's cache) at its first call.
entry = kplug.cached_entry(_entry)
