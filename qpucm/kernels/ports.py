"""Kernels of the UCM walls beyond the main incision: a port (a second wall, a membrane) and
a canal's stations, as one plug-in of the compiled step (:mod:`qpucm.kernels.plugins`).

One function set serves every engine: :class:`qpucm.constraints.port.UCMPort` and
:class:`qpucm.constraints.canal.Canal` call these functions for their rows, their margins and
their second-order corrections (through :class:`qpucm.constraints.kernel.KernelConstraint`),
and the compiled step calls the same functions through :data:`entry`, which numba caches on
disk with the other kernels. Each pose function (``rows``, ``laterals``, ``correct``)
computes the stations' snapshots and calls its snapshot function (``station_rows``,
``station_laterals``, ``station_correct``), which a tool without kernel parameters (a
spline) calls on the snapshots its own closest point gives
(:class:`qpucm.constraints.stations.SnapshotStations`).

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
def _snapshots(R: np.ndarray, p: np.ndarray, params: np.ndarray) -> np.ndarray:
    """(N, SNAP_SIZE) every station's snapshot at the pose (R, p) (world <- R_e)."""
    snaps = np.empty((int(params[N_AT]), kg.SNAP_SIZE))
    for i in range(snaps.shape[0]):
        _snapshot(R, p, params, i, snaps[i])
    return snaps


@njit
def station_rows(
    snaps: np.ndarray, J: np.ndarray, dt: float, params: np.ndarray, M: np.ndarray,
    v: np.ndarray,
) -> None:  # fmt: skip
    """Every station's m rows at its snapshot ``snaps[i]`` (N, SNAP_SIZE), station 0 first,
    into ``M`` (N m, nv) and ``v`` (N m,), mm; a station at the curvature-centre singularity
    writes NaN (the run stops: not finite)."""
    normals = _normals(params)
    m = normals.shape[0]
    L, BL, g, pd = np.empty((3, 6)), np.empty((2, 6)), np.empty(6), np.empty(2)
    for i in range(snaps.shape[0]):
        rho = params[FIRST + STATION * i + 4]
        A, b = M[i * m : (i + 1) * m], v[i * m : (i + 1) * m]
        if kq.lateral_rows(snaps[i], J, dt, 0.0, normals, rho, L, BL, g, pd, A, b):
            A[:, :] = math.nan
            b[:] = math.nan


@njit
def rows(
    R: np.ndarray, p: np.ndarray, J: np.ndarray, q: np.ndarray, dt: float, params: np.ndarray,
    M: np.ndarray, v: np.ndarray,
) -> None:  # fmt: skip
    """:func:`station_rows` at the pose (R, p) (world <- R_e)."""
    station_rows(_snapshots(R, p, params), J, dt, params, M, v)


@njit
def station_laterals(snaps: np.ndarray, params: np.ndarray, out: np.ndarray) -> None:
    """Per station (N, 3), from its snapshot ``snaps[i]``: ``||d_i||`` (m), whether the tool
    is through it (1.0, else 0.0: :func:`qpucm.kernels.geometry.through`) and the closest
    point's arc length (m)."""
    for i in range(snaps.shape[0]):
        out[i, 0] = snaps[i, kg.LAT]
        out[i, 1] = 1.0 if kg.through(snaps[i], params[TOL_AT]) else 0.0
        out[i, 2] = snaps[i, kg.CP]


@njit
def laterals(R: np.ndarray, p: np.ndarray, params: np.ndarray, out: np.ndarray) -> None:
    """:func:`station_laterals` at the pose (R, p) (world <- R_e)."""
    station_laterals(_snapshots(R, p, params), params, out)


@njit
def d_max(params: np.ndarray, i: int) -> float:
    """Station ``i``'s wall ``d_max_i`` (m)."""
    return params[FIRST + STATION * i + 3]


@njit
def gap(lat: np.ndarray, params: np.ndarray, i: int) -> float:
    """Station ``i``'s ``d_max_i - ||d_i||`` (m) in the laterals ``lat`` (N, 3)."""
    return d_max(params, i) - lat[i, 0]


@njit
def worst_station(lat: np.ndarray, params: np.ndarray) -> int:
    """The station of least :func:`gap` in the laterals ``lat`` (N, 3), the first of equals."""
    worst, at = math.inf, 0
    for i in range(lat.shape[0]):
        g = gap(lat, params, i)
        if g < worst:
            worst, at = g, i
    return at


@njit
def margin(R: np.ndarray, p: np.ndarray, q: np.ndarray, params: np.ndarray) -> float:
    """The worst station's :func:`gap` (m); NaN when the tool is not through a station (its
    rows do not hold there: the caller names why)."""
    lat = np.empty((int(params[N_AT]), 3))
    laterals(R, p, params, lat)
    for i in range(lat.shape[0]):
        if lat[i, 1] == 0.0:
            return math.nan
    return gap(lat, params, worst_station(lat, params))


@njit
def station_correct(
    snaps: np.ndarray, nxts: np.ndarray, J: np.ndarray, x: np.ndarray, dt: float,
    params: np.ndarray, v: np.ndarray, out: np.ndarray,
) -> None:  # fmt: skip
    """``out`` (N m,): the bounds ``v`` with each station's linearisation error of the step
    ``x`` (nv,), from the snapshots ``snaps`` to ``nxts`` (N, SNAP_SIZE), removed
    (:func:`qpucm.kernels.inside_qp.mismatch`, :func:`qpucm.kernels.inside_qp.corrected_rhs`)."""
    normals = _normals(params)
    m = normals.shape[0]
    L, BL, g, pd = np.empty((3, 6)), np.empty((2, 6)), np.empty(6), np.empty(2)
    A, b, mm = np.empty((m, J.shape[1])), np.empty(m), np.empty(3)
    for i in range(snaps.shape[0]):
        rho = params[FIRST + STATION * i + 4]
        kq.lateral_rows(snaps[i], J, dt, 0.0, normals, rho, L, BL, g, pd, A, b)
        kq.mismatch(snaps[i], nxts[i], BL, pd, g, J, x, dt, mm)
        kq.corrected_rhs(v[i * m : (i + 1) * m], normals, mm, out[i * m : (i + 1) * m])


@njit
def correct(
    R: np.ndarray, p: np.ndarray, J: np.ndarray, q: np.ndarray, dt: float, params: np.ndarray,
    M: np.ndarray, v: np.ndarray, Rn: np.ndarray, pn: np.ndarray, x: np.ndarray, out: np.ndarray,
) -> None:  # fmt: skip
    """:func:`station_correct` of the step ``x`` (nv,) from the pose (R, p) to (Rn, pn)."""
    snaps, nxts = _snapshots(R, p, params), _snapshots(Rn, pn, params)
    station_correct(snaps, nxts, J, x, dt, params, v, out)


def _entry(io, params, dims, op):  # type: ignore[no-untyped-def]
    return kplug.dispatch(io, params, dims, op, rows, margin, correct)


#: The C entry point of the stations' plug-in (:func:`qpucm.kernels.plugins.dispatch`), as a
#: function that compiles it (or loads it from numba's cache) at its first call.
entry = kplug.cached_entry(_entry)
