"""The simulator's ground truth at the true pose, in one call
(:class:`qpucm.simulation.simulator.Probe`): the snapshot, the RCM angle and the path error,
with the floats of the Python code they replace (``snapshot``,
:meth:`qpucm.tasks.alignment.AlignmentTask.chord_angle_deg`,
:meth:`qpucm.tasks.path_following.PathFollowingTask.project_tip`)."""

from __future__ import annotations

import math

import numpy as np

from qpucm.kernels import geometry as kg
from qpucm.kernels import paths as kpaths
from qpucm.kernels.jit import njit

#: ``out`` of :func:`measure`: lateral (m), angle (deg), path error (m), s (m), the path
#: point (3, world, m), the tip (3, world, m).
LATERAL, ANGLE, PF_ERROR, S_PATH, POINT, TIP = 0, 1, 2, 3, 4, 7
OUT_SIZE = 10
#: ``law`` of :func:`measure`: (project (0/1), s (m), window (m), end tolerance (m), travel
#: factor, min advance (m)); s moves on with each projection.
LAW_SIZE = 6
#: Below this |c|^2 (m^2) the chord O_e -> p_t' is undefined (the angle is NaN).
CHORD_MIN2 = 1e-18


@njit
def chord_angle_deg(snap) -> float:
    """The angle between the chord O_e -> p_t' and O_r (deg), NaN when the chord is undefined
    (:meth:`qpucm.tasks.alignment.AlignmentTask.chord_angle_deg`)."""
    c0, c1, c2 = snap[kg.CP + 1], snap[kg.CP + 2], snap[kg.CP + 3]
    if c0 * c0 + c1 * c1 + c2 * c2 < CHORD_MIN2:
        return math.nan
    r0, r1, r2 = snap[kg.R_], snap[kg.R_ + 1], snap[kg.R_ + 2]
    x0, x1, x2 = c1 * r2 - c2 * r1, c2 * r0 - c0 * r2, c0 * r1 - c1 * r0  # c x r
    cross = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    return math.degrees(math.atan2(cross, c0 * r0 + c1 * r1 + c2 * r2))


@njit
def measure(R, p, tool, tip, centre, snap, table, data, state, composite, law, last, pp, out):
    """The truth at ``world <- R_e = (R, p)`` into ``out`` (:data:`OUT_SIZE`); the tip is
    projected on the path when ``law[0]`` is 1 (else the path figures are NaN and s is 0).

    ``snap`` (:data:`qpucm.kernels.geometry.SNAP_SIZE`) and ``pp``
    (:data:`qpucm.kernels.paths.PROJECTION_SIZE`) receive the snapshot and the projection;
    ``last`` = (had a previous tip (0/1), the tip (3), world, m) moves on with ``law[1]``.
    Returns the projection's status (0: found or not projected)."""
    kg.snapshot(R, p, tool, tip, centre, snap)
    out[LATERAL] = snap[kg.LAT]
    out[ANGLE] = chord_angle_deg(snap)
    x0, x1, x2 = snap[kg.TIP_W], snap[kg.TIP_W + 1], snap[kg.TIP_W + 2]
    out[TIP], out[TIP + 1], out[TIP + 2] = x0, x1, x2
    if law[0] == 0.0:
        out[PF_ERROR], out[S_PATH] = math.nan, 0.0
        out[POINT : POINT + 3] = math.nan
        return 0
    window = law[2]
    if last[0] != 0.0:
        d0, d1, d2 = x0 - last[1], x1 - last[2], x2 - last[3]
        reach = law[4] * math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) + law[5]
        window = reach if reach < window else window
    x = np.array((x0, x1, x2))
    status = kpaths.project(table, data, state, composite, x, law[1], window, law[3], pp)
    if status:
        return status
    law[1] = pp[0]
    last[0], last[1], last[2], last[3] = 1.0, x0, x1, x2
    e0, e1, e2 = x0 - pp[1], x1 - pp[2], x2 - pp[3]  # d_pf, world
    out[PF_ERROR] = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    out[S_PATH] = pp[0]
    out[POINT], out[POINT + 1], out[POINT + 2] = pp[1], pp[2], pp[3]
    return 0
