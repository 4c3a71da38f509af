"""Kernels of the QP controller's inside-phase step: the objective, the lateral rows, their
second-order correction, the residual and the monitor's margins, on preallocated arrays.

They are the step's one copy of these formulas. The compiled step calls them from its
kernels; the reference objects call them from Python: the snapshot's derived quantities
(:class:`qpucm.tasks.geometry.Snapshot` through :func:`plane_geometry`), the RCM, UCM and
damper rows (:mod:`qpucm.constraints.rcm`, :mod:`qpucm.constraints.ucm`), their mismatch
and correction (:mod:`qpucm.constraints.lateral`, :meth:`qpucm.constraints.base.Rows.
corrected`), the objective's Jacobian and Hessian (:mod:`qpucm.tasks.objectives`), the
strokes (:mod:`qpucm.constraints.limits`) and the monitor's tests
(:mod:`qpucm.constraints.monitor`). The matrix products are the loops of
:mod:`qpucm.kernels.linalg` (numba's ``@`` calls BLAS, which costs more in the step and
rounds otherwise). Units: the objective's rows are in mm/s, the lateral rows in mm of motion
over the step (``mm`` = 1e3 per metre), everything else SI. ``J`` is the body Jacobian
(6, nv) of R_e; ``snap`` a snapshot vector of :mod:`qpucm.kernels.geometry`.
"""

from __future__ import annotations

import math

import numpy as np

from qpucm.kernels import geometry as kg
from qpucm.kernels.geometry import CP, D_, LAT, R_, THALES, lateral_jacobian, plane_basis
from qpucm.kernels.jit import inline, njit
from qpucm.kernels.linalg import gram_into, mat_mul, mat_vec, singular_range
from qpucm.kernels.stack_arrays import CAPACITY, scratch, scratch2

Arr = np.ndarray  # the kernels' arrays (float64, C order), for short signatures
TO_MM = 1e3
#: Tiny convexity added to every level but the last of the lexicographic sequence.
LEVEL_TINY = 1e-12
#: The closest point's arc length may change by at most this factor times the first-order
#: bound ``|dr| / (1 - d.kappa)``, plus ``CONTINUITY_SLACK`` m, between two steps.
CONTINUITY_FACTOR = 4.0
CONTINUITY_SLACK = 1e-5
#: Corrections have settled when the mismatch moves by less than this between two rounds,
#: mm: 1 % of the 1e-3 mm the constraints are held to.
SETTLED_MM = 1e-5


@njit
def path_jacobian(J: np.ndarray, tip: np.ndarray, A: np.ndarray) -> None:
    """``A = 1e3 (I, -[tip]_x) J`` (3, nv): the tip velocity in R_e, mm/s, from the joint
    velocities (``J`` (6, nv) the body Jacobian of R_e, ``tip`` (3,) in R_e, m; eq. 5): the
    path-following task's Jacobian in both engines
    (:class:`qpucm.tasks.objectives.PathFollowingObjective`)."""
    t0, t1, t2 = tip[0], tip[1], tip[2]
    Lpf = scratch2(3, 6)
    for i in range(3):
        for j in range(6):
            Lpf[i, j] = 0.0
    Lpf[0, 0] = Lpf[1, 1] = Lpf[2, 2] = 1.0
    Lpf[0, 4], Lpf[0, 5] = t2, -t1
    Lpf[1, 3], Lpf[1, 5] = -t2, t0
    Lpf[2, 3], Lpf[2, 4] = t1, -t0
    mat_mul(Lpf, J, A)
    A *= TO_MM  # in place, entry by entry


@njit
def regulariser_hessian(
    J: np.ndarray, D: np.ndarray, eps_twist: float, eps_joint: float, lower: np.ndarray
) -> None:
    """``lower = eps_twist (DJ)'(DJ) + 1e6 eps_joint I`` (nv, nv), ``D`` (6,) the twist's
    weights (mm/s per unit): the regulariser's Hessian in both engines
    (:class:`qpucm.tasks.objectives.Regularisation`)."""
    nv = J.shape[1]
    DJ = scratch(CAPACITY)[: 6 * nv].reshape((6, nv)) if 6 * nv <= CAPACITY else np.empty((6, nv))
    for i in range(6):
        for j in range(nv):
            DJ[i, j] = D[i] * J[i, j]
    gram_into(DJ, lower)
    lower *= eps_twist
    for j in range(nv):
        lower[j, j] += eps_joint * TO_MM * TO_MM


@njit
def objective(
    J: np.ndarray,
    tip: np.ndarray,
    v_t: np.ndarray,
    D: np.ndarray,
    eps_twist: float,
    eps_joint: float,
    H: np.ndarray,
    f: np.ndarray,
    lower: np.ndarray,
    A: np.ndarray,
    lexicographic: bool,
) -> None:
    """The objective ``(H (nv, nv), f (nv,))``, the regulariser's Hessian ``lower`` (nv, nv)
    alone and the path task's Jacobian ``A`` (3, nv).

    Path following: ``A`` (:func:`path_jacobian`) against ``b = 1e3 v_t`` (``v_t`` (3,) in
    R_e, m/s): ``A'A`` and ``-A'b``. Regulariser: :func:`regulariser_hessian`.
    ``H`` is path following plus the regulariser (the weighted QP), or, ``lexicographic``,
    path following plus :data:`LEVEL_TINY` I (the first level, :mod:`qpucm.qp.lexicographic`).
    """
    nv = J.shape[1]
    path_jacobian(J, tip, A)
    b0, b1, b2 = TO_MM * v_t[0], TO_MM * v_t[1], TO_MM * v_t[2]
    regulariser_hessian(J, D, eps_twist, eps_joint, lower)
    gram_into(A, H)
    if lexicographic:  # P + tiny I: the diagonal alone moves
        for j in range(nv):
            H[j, j] += LEVEL_TINY
    else:
        H += lower
    for j in range(nv):  # -(A' b): numpy sums a transposed product of 3 rows in order
        f[j] = -(A[0, j] * b0 + A[1, j] * b1 + A[2, j] * b2)


@njit
def plane_geometry(snap: Arr, L: Arr, BL: Arr, g: Arr, pd: Arr) -> int:
    """What every lateral row reads of the snapshot ``snap``: ``g`` (6,), the rate of
    ``||d||`` under the body twist (zeros at ``||d|| = 0``); ``L`` (3, 6), the interaction
    matrix of d_rcm; ``BL = B L`` (2, 6), the rate of ``pd = B d`` (2,), m, with ``B`` the
    plane basis (:func:`qpucm.kernels.geometry.plane_basis`). Returns 1, with only ``g`` and
    ``pd`` written, at the curvature-centre singularity (:func:`qpucm.kernels.geometry.singular`),
    0 otherwise. :class:`qpucm.tasks.geometry.Snapshot` reads its derived quantities here."""
    lat = snap[LAT]
    d = snap[D_ : D_ + 3]
    if lat < 1e-15:
        g[:] = 0.0
    else:
        # (d / ||d||) @ -(I, -[r]_x): world_point_rate_matrix
        r0, r1, r2 = snap[R_], snap[R_ + 1], snap[R_ + 2]
        W = scratch2(3, 6)
        for i in range(3):
            for j in range(6):
                W[i, j] = 0.0
        W[0, 0] = W[1, 1] = W[2, 2] = -1.0
        W[0, 4], W[0, 5] = -r2, r1
        W[1, 3], W[1, 5] = r2, -r0
        W[2, 3], W[2, 4] = -r1, r0
        u0, u1, u2 = d[0] / lat, d[1] / lat, d[2] / lat
        for c in range(6):  # (d / ||d||) W: numpy sums a vector-matrix product in order
            g[c] = u0 * W[0, c] + u1 * W[1, c] + u2 * W[2, c]
    B = scratch2(2, 3)
    plane_basis(snap[CP + 4], snap[CP + 5], snap[CP + 6], B)
    mat_vec(B, d, pd)
    if kg.singular(snap):
        return 1
    lateral_jacobian(snap, L)
    mat_mul(B, L, BL)
    return 0


@njit
def lateral_geometry(
    snap: np.ndarray,
    J: np.ndarray,
    L: np.ndarray,
    BL: np.ndarray,
    g: np.ndarray,
    pd: np.ndarray,
    M2: np.ndarray,
) -> int:
    """:func:`plane_geometry` and ``M2 = B L J`` (2, nv). Returns 1 at the curvature-centre
    singularity, 0 otherwise."""
    if plane_geometry(snap, L, BL, g, pd):
        return 1
    mat_mul(BL, J, M2)
    return 0


@njit
def damper_row(
    snap: Arr, J: Arr, dt: float, xi: float, bound: float, influence: float, L: Arr, BL: Arr,
    g: Arr, pd: Arr, A: Arr, v: Arr,
) -> int:  # fmt: skip
    """UCM's damper row ``1e3 Te g J x <= 1e3 xi (bound - ||d||)`` (``A`` (1, nv), ``v``
    (1,), mm) once ``||d||`` passes ``influence`` (m); below, the always-true row
    ``0 x <= 1`` (:class:`qpucm.constraints.ucm.UCMDamper`). Writes what the corrections
    read, as :func:`lateral_rows`. Returns 1 at the curvature-centre singularity, 2 for the
    always-true row, 0 for the damper's."""
    nv = J.shape[1]
    M2 = scratch(CAPACITY)[: 2 * nv].reshape((2, nv)) if 2 * nv <= CAPACITY else np.empty((2, nv))
    if lateral_geometry(snap, J, L, BL, g, pd, M2):
        return 1
    lat = snap[LAT]
    if lat <= influence:
        for j in range(nv):
            A[0, j] = 0.0
        v[0] = 1.0
        return 2
    mat_mul(g.reshape((1, 6)), J, A)  # linalg's loops, as the reference's dot
    A *= TO_MM * dt
    v[0] = TO_MM * (xi * (bound - lat))
    return 0


@njit
def lateral_rows(
    snap: np.ndarray,
    J: np.ndarray,
    dt: float,
    lam: float,
    normals: np.ndarray,
    rho: float,
    L: np.ndarray,
    BL: np.ndarray,
    g: np.ndarray,
    pd: np.ndarray,
    A: np.ndarray,
    v: np.ndarray,
) -> int:
    """The lateral rows ``A x (= or <=) v`` and what their corrections need.

    ``normals`` (m, 2) empty: RCM's two equality rows ``1e3 Te B L J x = -1e3 lambda Te B d``.
    Otherwise UCM's m facet rows ``1e3 Te N B L J x <= 1e3 (rho - N B d)``. Also writes
    ``L`` (3, 6) (the interaction matrix of d_rcm), ``BL = B L`` (2, 6), ``pd = B d`` (2,),
    m, and ``g`` (6,), the rate of ``||d||`` (zeros at ``||d|| = 0``). The products are
    :mod:`qpucm.kernels.linalg`'s loops, in the order of the reference objects
    (:class:`qpucm.tasks.geometry.Snapshot`, :mod:`qpucm.constraints.rcm`,
    :mod:`qpucm.constraints.ucm`, which take them through ``linalg.dot``), so that both
    round alike.

    Returns 1 at the curvature-centre singularity (:func:`qpucm.kernels.geometry.singular`), 0
    otherwise.
    """
    nv = J.shape[1]
    M2 = scratch(CAPACITY)[: 2 * nv].reshape((2, nv)) if 2 * nv <= CAPACITY else np.empty((2, nv))
    if lateral_geometry(snap, J, L, BL, g, pd, M2):
        return 1
    if normals.shape[0] == 0:
        A[:, :] = TO_MM * dt * M2
        v[:] = -TO_MM * lam * dt * pd
    else:
        mat_mul(normals, M2, A)
        A *= TO_MM * dt
        m = normals.shape[0]
        Npd = scratch(CAPACITY)[:m] if m <= CAPACITY else np.empty(m)
        mat_vec(normals, pd, Npd)
        for i in range(normals.shape[0]):
            v[i] = TO_MM * (rho - Npd[i])
    return 0


@njit
def corrected_rhs(v_base: np.ndarray, normals: np.ndarray, m: np.ndarray, out: np.ndarray) -> None:
    """``v - shift @ m[:2]`` (shift = I for RCM, N for UCM): the rows hold for the true
    lateral vector after the step (:meth:`qpucm.constraints.base.Rows.corrected`)."""
    if normals.shape[0] == 0:
        out[0] = v_base[0] - m[0]
        out[1] = v_base[1] - m[1]
    else:
        for i in range(normals.shape[0]):  # N m, summed in order as linalg.dot
            out[i] = v_base[i] - (normals[i, 0] * m[0] + normals[i, 1] * m[1])


@njit
def needs_correction(
    snap: np.ndarray, L: np.ndarray, J: np.ndarray, x: np.ndarray, dt: float, bound: float
) -> bool:
    """RCM (bound 0): always; UCM: when the linear prediction of ``||d||`` after the step
    reaches 90 % of the bound (:meth:`LateralConstraint.needs_correction`)."""
    if bound == 0.0:
        return True
    xi, rate = scratch(6), scratch(3)
    mat_vec(J, x, xi)
    mat_vec(L, xi, rate)
    d0, d1, d2 = snap[D_] + dt * rate[0], snap[D_ + 1] + dt * rate[1], snap[D_ + 2] + dt * rate[2]
    return math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) >= 0.9 * bound


@njit
def mismatch(
    snap: np.ndarray,
    nxt: np.ndarray,
    BL: np.ndarray,
    pd: np.ndarray,
    g: np.ndarray,
    J: np.ndarray,
    x: np.ndarray,
    dt: float,
    out: np.ndarray,
) -> None:
    """``(m0, m1, m_norm)``, mm: the true in-plane lateral vector and ``||d||`` at the
    snapshot ``nxt`` after the step minus their linear predictions: the R_e coordinates of
    d after the step on the current plane basis (:func:`qpucm.constraints.lateral.
    predicted_mismatch`, the same products in the same order)."""
    B = scratch2(2, 3)
    plane_basis(snap[CP + 4], snap[CP + 5], snap[CP + 6], B)
    xi = scratch(6)
    mat_vec(J, x, xi)
    seen, rate = scratch(2), scratch(2)
    mat_vec(B, nxt[D_ : D_ + 3], seen)
    mat_vec(BL, xi, rate)
    m_norm = nxt[LAT] - (snap[LAT] + dt * (g @ xi))  # a dot product: numpy's BLAS, as there
    out[0] = TO_MM * (seen[0] - (pd[0] + dt * rate[0]))
    out[1] = TO_MM * (seen[1] - (pd[1] + dt * rate[1]))
    out[2] = TO_MM * m_norm


@njit
def residual(
    A: np.ndarray,
    upper: np.ndarray,
    lower: np.ndarray,
    n_box: int,
    x: np.ndarray,
) -> float:
    """Worst violation (row units) of ``lower <= [I; A] x <= upper`` (the first ``n_box``
    rows are the box), floored at 0, +inf for a non-finite x
    (:meth:`qpucm.solvers.QPProblem.residual`)."""
    worst = box_violation(upper, lower, n_box, x)
    if worst == math.inf:
        return worst
    worst = row_violation(A, x, lower[n_box:], upper[n_box:], worst)
    return worst if worst > 0.0 else 0.0


@inline
def box_violation(upper: Arr, lower: Arr, n_box: int, x: Arr) -> float:
    """The worst violation of the box ``lower[:n_box] <= x <= upper[:n_box]``, floored at 0;
    +inf for a non-finite x (:func:`residual`'s first rows)."""
    total = 0.0
    for j in range(x.shape[0]):
        total += x[j]
    if not math.isfinite(total):
        return math.inf
    worst = 0.0
    for j in range(n_box):
        worst = max(worst, lower[j] - x[j], x[j] - upper[j])
    return worst


@njit
def row_violation(A: Arr, x: Arr, lower: Arr, upper: Arr, worst: float) -> float:
    """``max(worst, A x - upper, lower - A x)`` over the rows of ``A`` (k, n) at ``x`` (n,),
    a lower bound of -inf skipped: :func:`residual`'s rows and
    :meth:`qpucm.solvers.QPProblem.residual`'s (:func:`block_violation` over all of A)."""
    return block_violation(A, x, lower, upper, worst, 0, A.shape[0], 0, A.shape[1])


@inline
def block_violation(
    A: Arr, x: Arr, lower: Arr, upper: Arr, worst: float, r0: int, r1: int, c0: int, c1: int
) -> float:
    """:func:`row_violation` over rows ``r0:r1`` of ``A``, each product over its columns
    ``c0:c1`` alone (each row's ``A x`` summed over them in order, the loops of
    :func:`qpucm.kernels.linalg.mat_vec`): the other columns of those rows must hold zeros,
    whose products would add nothing (a joint problem's block:
    :func:`qpucm.kernels.joint_qp.residual`)."""
    for i in range(r0, r1):
        ax = 0.0
        for j in range(c0, c1):
            ax += A[i, j] * x[j]
        worst = max(worst, ax - upper[i])
        lo = lower[i]
        if lo > -np.inf:
            worst = max(worst, lo - ax)
    return worst


@njit
def stroke_bounds(
    q: np.ndarray,
    q_min: np.ndarray,
    q_max: np.ndarray,
    v_max: np.ndarray,
    dt: float,
    margin: float,
    lb: np.ndarray,
    ub: np.ndarray,
) -> None:
    """Bounds on qdot that keep ``q + dt qdot`` inside the strokes (less ``margin``) and
    ``|qdot| <= v_max``, in both engines
    (:func:`qpucm.constraints.limits.joint_velocity_bounds` calls it)."""
    for j in range(q.shape[0]):
        lo = max(-v_max[j], (q_min[j] + margin - q[j]) / dt)
        hi = min(v_max[j], (q_max[j] - margin - q[j]) / dt)
        lo2 = min(lo, max(hi, 0.0))
        hi2 = max(hi, min(lo2, 0.0))
        lb[j], ub[j] = lo2, hi2


@njit
def worst_stroke(q: np.ndarray, q_min: np.ndarray, q_max: np.ndarray) -> int:
    """Which stroke is nearest: ``2 j`` when it is joint j's ``q - q_min``, ``2 j + 1`` its
    ``q_max - q`` (the first joint of the smallest margin on each side; the upper side on a
    tie), -1 without joints (:meth:`qpucm.constraints.limits.JointStrokes.margin_at`)."""
    n = q.shape[0]
    if n == 0:
        return -1
    j_lo, j_hi = 0, 0
    for j in range(1, n):
        if q[j] - q_min[j] < q[j_lo] - q_min[j_lo]:
            j_lo = j
        if q_max[j] - q[j] < q_max[j_hi] - q[j_hi]:
            j_hi = j
    return 2 * j_lo if q[j_lo] - q_min[j_lo] < q_max[j_hi] - q[j_hi] else 2 * j_hi + 1


@njit
def stroke_margin(q: np.ndarray, q_min: np.ndarray, q_max: np.ndarray) -> float:
    """The worst joint's ``min(q - q_min, q_max - q)``, m or rad (inf without joints)."""
    code = worst_stroke(q, q_min, q_max)
    if code < 0:
        return np.inf
    j = code // 2
    return q[j] - q_min[j] if code % 2 == 0 else q_max[j] - q[j]


#: A joint velocity within this fraction of its bound counts as limited by it (a stroke:
#: within this fraction of its length) (:func:`limiter_codes`).
ACTIVE_FRACTION = 1e-6


@njit
def all_finite(x: np.ndarray) -> bool:
    """True when every entry of ``x`` (1-D) is finite (a loop: numpy's isfinite().all()
    allocates and costs more on a 7-vector)."""
    for v in x:
        if not math.isfinite(v):
            return False
    return True


@njit
def finite_into(M: np.ndarray, v: np.ndarray, A: np.ndarray, upper: np.ndarray,
                lower: np.ndarray) -> bool:  # fmt: skip
    """Rows into a block when every entry is finite: ``M`` (k nx,) into ``A`` (k nx,), ``v``
    (k,) into ``upper`` and ``lower`` (k,) (an inequality's caller passes ``upper`` again as
    ``lower``, whose -inf stays); False, nothing written, when an entry of ``M`` or ``v`` is
    not finite. The sizes are the caller's to match (a plain-Python constraint's rows into
    the compiled step's block: :meth:`qpucm.controllers.python_rows.PythonRows.put`)."""
    for a in M:
        if not math.isfinite(a):
            return False
    for a in v:
        if not math.isfinite(a):
            return False
    for i in range(M.shape[0]):
        A[i] = M[i]
    for i in range(v.shape[0]):
        upper[i] = v[i]
        lower[i] = v[i]
    return True


@njit
def advance(q: np.ndarray, qdot: np.ndarray, dt: float, out: np.ndarray) -> bool:
    """``out = q + dt * qdot`` (1-D, numpy's floats, element by element) when every entry of
    ``q`` and ``qdot`` is finite; False (``out`` untouched) when one is not."""
    if not (all_finite(q) and all_finite(qdot)):
        return False
    for i in range(q.shape[0]):
        out[i] = q[i] + dt * qdot[i]
    return True


@njit
def within_limits(
    q: np.ndarray,
    qdot: np.ndarray,
    dt: float,
    q_min: np.ndarray,
    q_max: np.ndarray,
    v_max: np.ndarray,
    speed_tol: float,
    stroke_tol: float,
) -> bool:
    """True when no joint passes its speed ``|qdot_j| > v_max_j (1 + speed_tol)`` or its
    stroke ``q_j + dt qdot_j`` beyond ``[q_min_j - stroke_tol, q_max_j + stroke_tol]`` (the
    drive's tests, :meth:`qpucm.robots.base.Drive.command`); q, qdot (nv,), dt s."""
    for j in range(q.shape[0]):
        if abs(qdot[j]) > v_max[j] * (1.0 + speed_tol):
            return False
        qn = q[j] + dt * qdot[j]
        if qn > q_max[j] + stroke_tol or qn < q_min[j] - stroke_tol:
            return False
    return True


@njit
def limiter_codes(
    q: np.ndarray,
    qdot: np.ndarray,
    q_min: np.ndarray,
    q_max: np.ndarray,
    v_max: np.ndarray,
    dt: float,
    tol: float,
    out: np.ndarray,
) -> int:
    """The joint bounds the command ``qdot`` reaches or passes at ``q`` (within the fraction
    ``tol`` of the bound), as codes ``4 j + c`` (c: 0 speed upper, 1 speed lower, 2 stroke
    upper, 3 stroke lower) in ``out`` (int64, >= 3 nv): the speeds first, then the upper and
    the lower strokes, each by joint; returns how many
    (:func:`qpucm.constraints.limits.limiting_joints`)."""
    n = 0
    nv = q.shape[0]
    for j in range(nv):
        if abs(qdot[j]) >= v_max[j] * (1.0 - tol):
            out[n] = 4 * j + (0 if qdot[j] > 0 else 1)
            n += 1
    for side in range(2):
        for j in range(nv):
            qn = q[j] + dt * qdot[j]
            reach = q_max[j] - q_min[j]
            if side == 0 and qn >= q_max[j] - tol * reach:
                out[n] = 4 * j + 2
                n += 1
            elif side == 1 and qn <= q_min[j] + tol * reach:
                out[n] = 4 * j + 3
                n += 1
    return n


@njit
def continuity_ok(snap: np.ndarray, prev: np.ndarray, factor: float, slack: float) -> bool:
    """The closest point moved continuously since ``prev`` = (s, r (3), thales) of the last
    step (:class:`qpucm.constraints.monitor.ConstraintMonitor`)."""
    e0 = snap[R_] - prev[1]
    e1 = snap[R_ + 1] - prev[2]
    e2 = snap[R_ + 2] - prev[3]
    dr = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    allowed = factor * dr / max(min(prev[4], snap[THALES]), 1e-6)
    return abs(snap[CP] - prev[0]) <= allowed + slack


@njit
def jacobian_ok(J: np.ndarray, rcond: float) -> int:
    """0 when ``J`` is usable, 1 when not finite, 2 when singular
    (:func:`qpucm.constraints.monitor.jacobian_problem`)."""
    for v in J.flat:
        if not math.isfinite(v):
            return 1
    big, small = singular_range(J)  # loops: LAPACK's SVD costs more on a (6, 7)
    if small < rcond * big or big == 0.0:
        return 2
    return 0


@njit
def reached(
    R: np.ndarray,
    p: np.ndarray,
    tool: np.ndarray,
    tip: np.ndarray,
    centre: np.ndarray,
    q: np.ndarray,
    q_min: np.ndarray,
    q_max: np.ndarray,
    prev: np.ndarray,
    through_tolerance: float,
    snap: np.ndarray,
    out: np.ndarray,
) -> int:
    """The monitor's figures at the reached pose ``world <- R_e = (R, p)``, in one call.

    Writes the snapshot ``snap`` and ``out = (||d||, the worst stroke margin)``, and moves
    ``prev`` = (had a previous step (0/1), s, r (3), thales) on. Returns 0, or 1 when the tool
    is not through the hole (closest point clamped at an end farther than
    ``through_tolerance`` m), 2 when the closest point jumped along the tool
    (:class:`qpucm.constraints.monitor.ConstraintMonitor`).
    """
    kg.snapshot(R, p, tool, tip, centre, snap)
    out[0] = snap[LAT]
    out[1] = stroke_margin(q, q_min, q_max) if q_min.shape[0] else np.inf
    clamped = snap[CP + 10] != 0.0
    jumped = (
        prev[0] != 0.0
        and not clamped
        and not continuity_ok(snap, prev[1:], CONTINUITY_FACTOR, CONTINUITY_SLACK)
    )
    out[2] = prev[1]
    prev[0] = 1.0
    prev[1] = snap[CP]
    prev[2], prev[3], prev[4] = snap[R_], snap[R_ + 1], snap[R_ + 2]
    prev[5] = snap[THALES]
    if clamped and snap[LAT] > through_tolerance:
        return 1
    if jumped:
        return 2
    return 0


@njit
def refine(c: np.ndarray, low: np.ndarray, x: np.ndarray, f: np.ndarray) -> None:
    """The weighted QP's next linear term after a kept solve ``x`` (nv,), its regulariser
    recentred on it (:func:`qpucm.qp.weighted.solve_weighted`): ``f = c - low @ x``, with
    ``c`` (nv,) the unrefined term and ``low`` (nv, nv) (low x summed in order)."""
    nv = c.shape[0]
    pulled = scratch(CAPACITY)[:nv] if nv <= CAPACITY else np.empty(nv)
    mat_vec(low, x, pulled)
    for i in range(nv):
        f[i] = c[i] - pulled[i]
