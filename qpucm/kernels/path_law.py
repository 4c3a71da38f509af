"""Kernels of the path-following law (eqs. 1-5): the tip's projection window, the law's
target velocity, and the compiled step's call of both around the path's projection
(:mod:`qpucm.kernels.paths`).

:class:`qpucm.tasks.path_following.PathFollowingTask` (the reference step, the paper's
controller) calls :func:`projection_window` and :func:`tip_law` around its path's own
projection; the compiled step calls :func:`path_target`. Vectors are in the world frame, m
and m/s, unless named for R_e.
"""

from __future__ import annotations

import math

import numpy as np

from qpucm.kernels import paths as kpaths
from qpucm.kernels.geometry import TIP_W
from qpucm.kernels.jit import njit
from qpucm.kernels.stack_arrays import scratch

Arr = np.ndarray  # the kernels' arrays (float64, C order), for short signatures


@njit
def path_target(
    table: np.ndarray,
    data: np.ndarray,
    state: np.ndarray,
    composite: int,
    snap: np.ndarray,
    R: np.ndarray,
    law: np.ndarray,
    last: np.ndarray,
    pp: np.ndarray,
    v_t: np.ndarray,
) -> int:
    """Project the tip on the path and set the law's target ``v_t`` (R_e, m/s) (eqs. 1-5,
    :meth:`qpucm.tasks.path_following.PathFollowingTask.target`).

    ``law`` = (s_prev, window, end tolerance, beta, v_tis, travel factor, min advance);
    ``last`` = (had a previous tip (0/1), the previous tip (3), world, m), moved on; ``pp``
    receives the projection (:data:`qpucm.kernels.paths.PROJECTION_SIZE`). Returns the
    projection's status (0: found).
    """
    x = scratch(3)
    for i in range(3):
        x[i] = snap[TIP_W + i]
    window = projection_window(x, last, law[1], law[5], law[6])
    status = kpaths.project(table, data, state, composite, x, law[0], window, law[2], pp)
    if status:
        return status
    last[0], last[1], last[2], last[3] = 1.0, x[0], x[1], x[2]
    d_pf, v_world = scratch(3), scratch(3)
    tip_law(x, pp, law[3], law[4], R, d_pf, v_world, v_t)
    return 0


@njit
def projection_window(x: Arr, last: Arr, window: float, travel: float, least: float) -> float:
    """How far ahead of the progress the tip ``x`` (3,), world, m, is projected: ``window``
    m, cut after the first projection to ``travel |x - last tip| + least`` so that the
    progress cannot jump across a near-reversal; ``last`` = (had a previous tip (0/1), the
    previous tip (3)) (:class:`qpucm.tasks.path_following.PathFollowingTask`)."""
    if last[0] == 0.0:
        return window
    d0, d1, d2 = x[0] - last[1], x[1] - last[2], x[2] - last[3]
    reach = travel * math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) + least
    return reach if reach < window else window


@njit
def tip_law(
    x: Arr, pp: Arr, beta: float, v_tis: float, R: Arr, d_pf: Arr, v_world: Arr, v_t: Arr
) -> float:
    """The path-following law (eqs. 1-4, notes item 1) at the tip ``x`` (3,), world, m, and
    its projection ``pp`` (:data:`qpucm.kernels.paths.PROJECTION_SIZE`: s, point, tangent):
    ``d_pf = x - p_p`` (m), ``v_world = alpha k_p + beta d_pf`` (m/s, world) and ``v_t =
    R' v_world`` (R_e); returns ``alpha = sqrt(v_tis^2 - ||beta d_pf||^2)``, 0 past it.
    ``R`` (3, 3): world <- R_e."""
    # numpy's floats in loops: its dot product of 3 and its transposed 3 x 3 product sum
    # in order (tests/test_kernels_linalg.py checks it)
    v_ret = scratch(3)
    for i in range(3):
        d_pf[i] = x[i] - pp[1 + i]
        v_ret[i] = beta * d_pf[i]
    n2 = v_ret[0] * v_ret[0] + v_ret[1] * v_ret[1] + v_ret[2] * v_ret[2]
    v2 = v_tis**2
    alpha = math.sqrt(v2 - n2) if n2 < v2 else 0.0
    for i in range(3):
        v_world[i] = alpha * pp[4 + i] + v_ret[i]
    y0, y1, y2 = v_world[0], v_world[1], v_world[2]
    for i in range(3):
        v_t[i] = R[0, i] * y0 + R[1, i] * y1 + R[2, i] * y2
    return alpha
