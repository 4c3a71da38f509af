"""The compiled step's kernels: ``begin`` (kinematics, monitor, path target, objective,
rows), ``solve_step`` (the solves through DAQP's C bridge, the refinements or the
lexicographic levels (:mod:`qpucm.kernels.step_levels`) and the correction rounds: ``group``
and ``post`` after each solve, ``correct`` per round), and
``correct`` alone for the pose a step leads to (the refusal of a predicted breach) and for
the rounds of a robot whose kinematics is Python's.

They call the kernels of :mod:`qpucm.kernels.inside_qp`, :mod:`qpucm.kernels.geometry`,
:mod:`qpucm.kernels.paths`, :mod:`qpucm.kernels.hexapod_state` and the plug-ins'
(:mod:`qpucm.kernels.plugins`): the commands agree with the reference objects' to 1e-8
relative (``tests/test_compiled_step.py``). Data: two float64 vectors laid out by
:class:`qpucm.kernels.step_layout.Layout`, ``P`` (parameters) and ``W`` (the step's
workspace), with the offsets ``off`` (int64); matrices are row-major views. Units as in
:mod:`qpucm.kernels.inside_qp`.
"""

from __future__ import annotations

import numpy as np

from qpucm.kernels import daqp_c
from qpucm.kernels import geometry as kg
from qpucm.kernels import hexapod_state as hs
from qpucm.kernels import inside_qp as kq
from qpucm.kernels import path_law as kpl
from qpucm.kernels import plugins as kplug
from qpucm.kernels import progress as kp
from qpucm.kernels.jit import inline, njit
from qpucm.kernels.linalg import mat_mul, mat_vec
from qpucm.kernels.paths import PROJECTION_SIZE
from qpucm.kernels.se3 import se3_exp_scaled
from qpucm.kernels.stack_arrays import CAPACITY, scratch_int
from qpucm.kernels.step_levels import second_level

# the step's data by name (:mod:`qpucm.kernels.step_layout`), packed: one name a line is 70
# isort: off
# fmt: off
from qpucm.kernels.step_layout import (
    BOUND, BOUND_MON, BOX, CHECK_J, COND_MAX, D_CRI, D_MIN, DT, EPS_J, EPS_T, EXTERNAL,
    HEXAPOD, IDEAL, KIND, LAM, LIMITS, MEASURED, NV, O_BEST, O_BL, O_C, O_CENTRE, O_D, O_DIAG,
    O_DP, O_DR, O_FIG, O_G, O_HIST, O_J, O_L, O_LAST, O_LAW, O_LOW, O_MM, O_NORMALS, O_NXT,
    O_P, O_PD, O_PM, O_PN, O_PP, O_PREV, O_QMAX, O_QMIN, O_R, O_RM, O_RN, O_SEEN, O_SEENM,
    O_TIP, O_TOOL, O_TRUTH, O_TWIST, O_VBASE, O_VMAX, O_VT, PLUG_CORR, RCM, RCOND, RES_TOL,
    RHO, SEED, STROKE_M, T_NOW, THROUGH, TOL, K, LEX, O_APF, DAMPER, XI, INFLUENCE, O_DAMPING,
    _m, _v,
)
# fmt: on
# isort: on

Arr = np.ndarray  # the kernels' arrays (float64, C order), for short signatures


# step's modes: begin's three, then the solves alone; then the two halves of a FULL step
# around the Python of constraints that have no kernel (:class:`qpucm.controllers.
# python_rows.PythonRows`): the kinematics and the monitor, then the problem and its solves;
# then FULL without its solves, for another solver (one call before the backend's solves)
FULL, MONITOR, BUILD, SOLVE, SENSE, BUILD_SOLVE, SENSE_BUILD = 0, 1, 2, 3, 4, 5, 6
ACCEPT, ACCEPT_REFINE, SETTLE, FORGET, RECORD, CHECK, KEEP, KEEP_REFINE = range(8)  # post's ops
MOTION, ROUND, ROUND_RECORD, ROUND_ALL, SETTLE_ROUND, SETTLE_RECORD = range(6)  # correct's ops
UNSETTLED_ROUND, SETTLED_ROUND, BAD_CORRECTION = 0, 1, 2  # its results (or -a motion's status)

# begin's codes (bits)
NOT_THROUGH, JUMPED, LATERAL_LOW, STROKE_LOW, JACOBIAN_BAD, KIN_FAILED = 1, 2, 4, 8, 16, 32
PATH_FAILED, THALES = 64, 128
#: a plug-in's margin below its tolerance (or NaN); a plug-in's rows not finite (its index
#: in ``W[off[O_DIAG] + 1]``) (:mod:`qpucm.kernels.plugins`)
PLUG_LOW, BAD_PLUG = 256, 512


# begin, solve_step and summary are kernels of their own, not inlined into step: the compile
# helper (kernels.precompile) builds solve_step and summary while this process builds begin,
# and three functions optimise faster than their sum as one (benchmarks/cold_start_profile.py)
@njit
def begin(
    P: Arr, W: Arr, off: Arr, q: Arr, legs: Arr | None, st: Arr, table: Arr, data: Arr, state: Arr,
    composite: int, plug: Arr, pio: Arr, H: Arr, f: Arr, A: Arr, upper: Arr, lower: Arr, mode: int,
) -> int:  # fmt: skip
    """Kinematics, the monitor at the reached pose, then (when nothing is wrong) the path
    target, the objective, the lateral rows with the seed, and the strokes' bounds.

    ``mode`` :data:`FULL`; :data:`MONITOR` (kinematics as given, no problem built); or
    :data:`BUILD` (the problem alone, after a monitor code that did not stop the robot).
    :data:`SENSE` is FULL's kinematics and monitor alone, :data:`BUILD_SOLVE` FULL's rest,
    :data:`SENSE_BUILD` FULL without its solves (another solver's step: one call, not a
    SENSE and a BUILD). One entry point for them, so that numba compiles the call graph
    once. Returns 0, or the codes (bits) of what the caller must look at."""
    if mode != BUILD and mode != BUILD_SOLVE:
        sensed = mode == FULL or mode == SENSE or mode == SENSE_BUILD
        out = monitor(P, W, off, q, legs, st, sensed, plug, pio)
        if out or mode == MONITOR or mode == SENSE:
            return out
    return build(P, W, off, q, table, data, state, composite, plug, pio, H, f, A, upper, lower)


@inline
def monitor(
    P: Arr, W: Arr, off: Arr, q: Arr, legs: Arr | None, st: Arr, kinematics: bool, plug: Arr,
    pio: Arr,
) -> int:  # fmt: skip
    """Kinematics (unless given) and the monitor's codes at the reached pose (the
    plug-ins' margins too)."""
    nv = int(P[NV])
    R, p, J = _m(W, off, O_R, 3, 3), _v(W, off, O_P, 3), _m(W, off, O_J, 6, nv)
    kind = int(P[KIND]) if kinematics else EXTERNAL
    if kind == IDEAL:
        R[:, :] = q[3:12].reshape((3, 3))
        p[:] = q[:3]
        J[:, :] = np.eye(6)
    elif kind == HEXAPOD:
        if legs is None:  # see _NO_HEXAPOD
            return KIN_FAILED
        status = hs.fk_jacobian(legs, q, st, R, p, J, P[COND_MAX])
        if status != hs.OK:
            W[off[O_DIAG]] = status
            return KIN_FAILED
    truth, fig = _v(W, off, O_TRUTH, kg.SNAP_SIZE), _v(W, off, O_FIG, 3)
    lim = int(P[LIMITS]) * nv
    code = kq.reached(
        R, p, _v(P, off, O_TOOL, kg.TOOL_SIZE), _v(P, off, O_TIP, 3), _v(P, off, O_CENTRE, 3), q,
        _v(P, off, O_QMIN, lim), _v(P, off, O_QMAX, lim), _v(W, off, O_PREV, 6), P[THROUGH],
        truth, fig,
    )  # fmt: skip
    out = NOT_THROUGH if code == 1 else (JUMPED if code == 2 else 0)
    if P[BOUND_MON] - fig[0] < -P[TOL]:
        out |= LATERAL_LOW
    if lim and fig[1] < -P[TOL]:
        out |= STROKE_LOW
    if P[CHECK_J] != 0.0 and kq.jacobian_ok(J, P[RCOND]) != 0:
        out |= JACOBIAN_BAD
    if plug.shape[0] and kplug.margins_low(plug, pio, R, p, J, q, P[DT], P[TOL]):
        out |= PLUG_LOW
    if P[MEASURED] != 0.0:
        kg.snapshot(
            _m(W, off, O_RM, 3, 3), _v(W, off, O_PM, 3), _v(P, off, O_TOOL, kg.TOOL_SIZE),
            _v(P, off, O_TIP, 3), _v(P, off, O_CENTRE, 3), _v(W, off, O_SEEN, kg.SNAP_SIZE),
        )  # fmt: skip
    return out


@inline
def build(
    P: Arr, W: Arr, off: Arr, q: Arr, table: Arr, data: Arr, state: Arr, composite: int,
    plug: Arr, pio: Arr, H: Arr, f: Arr, A: Arr, upper: Arr, lower: Arr,
) -> int:  # fmt: skip
    """The path target, the objective, the lateral rows (right-hand side seeded), the
    plug-ins' rows, the bounds; 0, PATH_FAILED, THALES (the curvature-centre singularity)
    or BAD_PLUG. ``A``, ``upper``, ``lower``: all the QP's rows (the lateral ones first)."""
    nv, k = int(P[NV]), int(P[K])
    J = _m(W, off, O_J, 6, nv)
    snap = _v(W, off, O_SEEN if P[MEASURED] != 0.0 else O_TRUTH, kg.SNAP_SIZE)
    Rs = _m(W, off, O_RM if P[MEASURED] != 0.0 else O_R, 3, 3)
    v_t = _v(W, off, O_VT, 3)
    status = kpl.path_target(
        table, data, state, composite, snap, Rs, _v(P, off, O_LAW, 7), _v(W, off, O_LAST, 4),
        _v(W, off, O_PP, PROJECTION_SIZE), v_t,
    )  # fmt: skip
    if status:
        return PATH_FAILED
    c, low = _v(W, off, O_C, nv), _m(W, off, O_LOW, nv, nv)
    kq.objective(
        J, _v(P, off, O_TIP, 3), v_t, _v(P, off, O_D, 6), P[EPS_T], P[EPS_J], H, c, low,
        _m(W, off, O_APF, 3, nv), P[LEX] != 0.0,
    )  # fmt: skip
    f[:] = c
    m = 0 if P[RCM] != 0.0 or P[DAMPER] != 0.0 else k
    normals = _m(P, off, O_NORMALS, m, 2)
    v_base = _v(W, off, O_VBASE, k)
    L, BL = _m(W, off, O_L, 3, 6), _m(W, off, O_BL, 2, 6)
    g, pd = _v(W, off, O_G, 6), _v(W, off, O_PD, 2)
    if P[DAMPER] != 0.0:
        got = kq.damper_row(
            snap, J, P[DT], P[XI], P[BOUND], P[INFLUENCE], L, BL, g, pd, A[:k], v_base
        )
        W[off[O_DAMPING]] = 1.0 if got == 0 else 0.0
        if got == 1:
            return THALES
    elif kq.lateral_rows(snap, J, P[DT], P[LAM], normals, P[RHO], L, BL, g, pd, A[:k], v_base):
        return THALES
    n_box = nv if P[BOX] != 0.0 else 0
    if plug.shape[0]:
        ps = _v(W, off, O_PM if P[MEASURED] != 0.0 else O_P, 3)
        bad = kplug.write_rows(plug, pio, Rs, ps, J, q, P[DT], A, upper, lower, n_box)
        if bad >= 0:
            W[off[O_DIAG] + 1] = bad
            return BAD_PLUG
    if n_box:
        kq.stroke_bounds(
            q, _v(P, off, O_QMIN, nv), _v(P, off, O_QMAX, nv), _v(P, off, O_VMAX, nv), P[DT],
            P[STROKE_M], lower[:n_box], upper[:n_box],
        )  # fmt: skip
    hist = _v(W, off, O_HIST, 7)  # (count, m (3), previous m (3))
    seen = _v(W, off, O_SEENM, 4)  # (has, m (3)): the mismatch the rows are corrected by
    seen[0] = 0.0
    if hist[0] > 0.0 and P[SEED] != 0.0:
        seen[0] = 1.0
        if hist[0] == 1.0:
            seen[1:4] = hist[1:4]
        else:
            seen[1:4] = 2.0 * hist[1:4] - hist[4:7]
    set_rhs(P, W, off, upper, lower, seen[0] != 0.0)
    return 0


@inline
def set_rhs(P: Arr, W: Arr, off: Arr, upper: Arr, lower: Arr, fix: bool) -> None:
    """The lateral rows' right-hand side, corrected by the seen mismatch when ``fix``."""
    nv, k = int(P[NV]), int(P[K])
    n_box = nv if P[BOX] != 0.0 else 0
    v_base = _v(W, off, O_VBASE, k)
    rows = upper[n_box : n_box + k]
    if fix and P[DAMPER] != 0.0:  # the damper's row on ||d||: its norm's mismatch
        rows[0] = v_base[0] - (_v(W, off, O_SEENM, 4)[3] if W[off[O_DAMPING]] != 0.0 else 0.0)
    elif fix:
        m = 0 if P[RCM] != 0.0 else k
        kq.corrected_rhs(v_base, _m(P, off, O_NORMALS, m, 2), _v(W, off, O_SEENM, 4)[1:4], rows)
    else:
        rows[:] = v_base
    if P[RCM] != 0.0:
        lower[n_box : n_box + k] = rows


@njit
def post(
    P: Arr, W: Arr, off: Arr, x: Arr, f: Arr, A: Arr, upper: Arr, lower: Arr, op: int,
) -> float:  # fmt: skip
    """After a solve. :data:`ACCEPT`/:data:`ACCEPT_REFINE`: the residual of ``x`` (row units;
    +inf when not finite); within tolerance, ``best = x`` and, to refine, the next linear
    term ``f = c - low @ x``. :data:`KEEP`/:data:`KEEP_REFINE`: the same, returning 0.0, for
    an ``x`` whose residual (a joint one) the caller found within tolerance. :data:`SETTLE`:
    1.0 when the rows need correcting for ``best`` (always with a correcting plug-in,
    ``P[PLUG_CORR]``, as :func:`qpucm.qp.corrections.correctable` says), else 0.0 and the
    step settles: the history forgotten, its twist taken (:func:`step_twist`). :data:`CHECK`:
    SETTLE's answer alone (a coupled step settles when no instrument needs a correction).
    :data:`FORGET`/:data:`RECORD`: the mismatch history
    (:class:`qpucm.qp.corrections.MismatchHistory`)."""
    nv = int(P[NV])
    if op == SETTLE or op == CHECK:
        needs = needs_correcting(P, W, off)
        if not needs and op == SETTLE:
            record_history(W, off, False)
            step_twist(P, W, off)
        return 1.0 if needs else 0.0
    if op == FORGET or op == RECORD:
        record_history(W, off, op == RECORD)
        return 0.0
    keep = op == KEEP or op == KEEP_REFINE
    res = 0.0 if keep else kq.residual(A, upper, lower, nv if P[BOX] != 0.0 else 0, x)
    if not res <= P[RES_TOL]:  # NaN too
        return res
    _v(W, off, O_BEST, nv)[:] = x
    if op == ACCEPT_REFINE or op == KEEP_REFINE:
        kq.refine(_v(W, off, O_C, nv), _m(W, off, O_LOW, nv, nv), x, f)
    return res


@inline
def needs_correcting(P: Arr, W: Arr, off: Arr) -> bool:
    """Whether the rows need correcting for ``best`` (always with a correcting plug-in,
    ``P[PLUG_CORR]``): :func:`post`'s SETTLE and CHECK."""
    nv = int(P[NV])
    snap = _v(W, off, O_SEEN if P[MEASURED] != 0.0 else O_TRUTH, kg.SNAP_SIZE)
    J, best = _m(W, off, O_J, 6, nv), _v(W, off, O_BEST, nv)
    return P[PLUG_CORR] != 0.0 or kq.needs_correction(
        snap, _m(W, off, O_L, 3, 6), J, best, P[DT], P[BOUND]
    )


@inline
def motion(
    P: np.ndarray, W: np.ndarray, off: np.ndarray, q: np.ndarray, legs: Arr | None, st: Arr
) -> int:
    """The snapshot ``nxt`` at the pose the step ``best`` reaches (dR, dp: R_e now <- after;
    from the caller for EXTERNAL robots); the hexapod's status."""
    nv = int(P[NV])
    x = _v(W, off, O_BEST, nv)
    dR, dp = _m(W, off, O_DR, 3, 3), _v(W, off, O_DP, 3)
    kind = int(P[KIND])
    if kind == IDEAL:
        se3_exp_scaled(x, P[DT], dR, dp)
    elif kind == HEXAPOD:
        if legs is None:  # see _NO_HEXAPOD
            return hs.BAD_Q
        status = hs.step_motion(legs, q, x, P[DT], st, dR, dp, P[COND_MAX])
        if status != hs.OK:
            W[off[O_DIAG]] = status
            return status
    measured = P[MEASURED] != 0.0
    R = _m(W, off, O_RM if measured else O_R, 3, 3)
    p = _v(W, off, O_PM if measured else O_P, 3)
    Rn, pn = _m(W, off, O_RN, 3, 3), _v(W, off, O_PN, 3)
    mat_mul(R, dR, Rn)  # (R, p) (dR, dp) in loops, as QPController._after takes it
    mat_vec(R, dp, pn)
    for i in range(3):
        pn[i] += p[i]
    kg.snapshot(
        Rn, pn, _v(P, off, O_TOOL, kg.TOOL_SIZE), _v(P, off, O_TIP, 3), _v(P, off, O_CENTRE, 3),
        _v(W, off, O_NXT, kg.SNAP_SIZE),
    )  # fmt: skip
    return 0


@njit
def correct(
    P: Arr, W: Arr, off: Arr, q: Arr, legs: Arr | None, st: Arr, plug: Arr, pio: Arr,
    upper: Arr, lower: Arr, acc: Arr, out: Arr, watch: Arr, op: int,
) -> int:  # fmt: skip
    """:data:`MOTION`: the snapshot after the step ``best`` (:func:`motion`). :data:`ROUND`:
    then a round: the mismatch of ``best`` and the plug-ins' corrections, settled when none
    moved by 1e-5 mm (:data:`SETTLED_ROUND`), else every row corrected; with
    :data:`ROUND_RECORD`, settled also leaves the history, the twist, ``out``'s
    :func:`summary` and the progress watch as a FULL step does; with :data:`ROUND_ALL`, the
    rows are corrected even when they settled (a coupled step's next solve takes every
    instrument's corrected rows when one has not settled, as :class:`qpucm.qp.corrections.
    Corrector` gives them). :data:`SETTLE_ROUND`, :data:`SETTLE_RECORD`: post's SETTLE first
    (a backend's first round, one call): when no correction is needed, SETTLED_ROUND with the
    history forgotten and the twist taken (and, SETTLE_RECORD, ``out``'s summary and the
    progress watch), no motion made; else ROUND or ROUND_RECORD. :data:`BAD_CORRECTION`: a
    plug-in's correction is not finite (its index in ``W[off[O_DIAG] + 1]``). A failed
    hexapod motion returns ``-status``."""
    if op == SETTLE_ROUND or op == SETTLE_RECORD:
        if not needs_correcting(P, W, off):
            record_history(W, off, False)
            step_twist(P, W, off)
            if op == SETTLE_RECORD:
                summary(P, W, off, q, acc, out, watch, True)
            return SETTLED_ROUND
        op = ROUND if op == SETTLE_ROUND else ROUND_RECORD
    status = motion(P, W, off, q, legs, st)
    if status:
        return -status
    if op == MOTION:
        return 0
    nv = int(P[NV])
    measured = P[MEASURED] != 0.0
    snap = _v(W, off, O_SEEN if measured else O_TRUTH, kg.SNAP_SIZE)
    mm = _v(W, off, O_MM, 3)
    J, best = _m(W, off, O_J, 6, nv), _v(W, off, O_BEST, nv)
    kq.mismatch(
        snap, _v(W, off, O_NXT, kg.SNAP_SIZE), _m(W, off, O_BL, 2, 6), _v(W, off, O_PD, 2),
        _v(W, off, O_G, 6), J, best, P[DT], mm,
    )  # fmt: skip
    n_box = nv if P[BOX] != 0.0 else 0
    plugged = 0.0
    if P[PLUG_CORR] != 0.0:  # at the pose the rows were built at (build's Rs, ps)
        plugged = kplug.correct_rows(
            plug, pio, _m(W, off, O_RM if measured else O_R, 3, 3),
            _v(W, off, O_PM if measured else O_P, 3), J, q, P[DT], _m(W, off, O_RN, 3, 3),
            _v(W, off, O_PN, 3), best, upper, n_box,
        )  # fmt: skip
        if plugged < 0.0:
            W[off[O_DIAG] + 1] = -1.0 - plugged
            return BAD_CORRECTION
    seen = _v(W, off, O_SEENM, 4)
    moved = plugged  # the largest |mm - seen| (|mm| without a seen one), in loops: array
    for i in range(3):  # expressions cost seconds of compiling
        d = abs(mm[i] - seen[1 + i]) if seen[0] != 0.0 else abs(mm[i])
        moved = d if d > moved else moved
    settled = moved < kq.SETTLED_MM
    seen[0] = 1.0
    for i in range(3):
        seen[1 + i] = mm[i]
    if not settled or op == ROUND_ALL:
        set_rhs(P, W, off, upper, lower, True)
        if P[PLUG_CORR] != 0.0:
            kplug.apply_corrections(plug, pio, upper, lower, n_box)
    elif op == ROUND_RECORD:
        record_history(W, off, True)
        step_twist(P, W, off)
        summary(P, W, off, q, acc, out, watch, True)
    return SETTLED_ROUND if settled else UNSETTLED_ROUND


@inline
def record_history(W: np.ndarray, off: np.ndarray, keep: bool) -> None:
    """The mismatch history after a step: the last settled mismatch (and the one before),
    or nothing when the step had no corrections
    (:class:`qpucm.qp.corrections.MismatchHistory`)."""
    hist, seen = _v(W, off, O_HIST, 7), _v(W, off, O_SEENM, 4)
    if not keep or seen[0] == 0.0:
        hist[0] = 0.0
        return
    if hist[0] > 0.0:
        hist[4:7] = hist[1:4]
        hist[0] = 2.0
    else:
        hist[0] = 1.0
    hist[1:4] = seen[1:4]


# -- the solves, with DAQP's C bridge ------------------------------------------------------

# out: the last accepted solve (flag, iterations, residual), then the failed one; after a
# FULL step that solved, its summary (:func:`summary`)
OUT_FLAG, OUT_ITER, OUT_RES, FAIL_FLAG, FAIL_ITER, FAIL_RES = range(6)
OUT_S, OUT_AT_END, OUT_TIP, OUT_LATERAL = 6, 7, 8, 11  # the tip: 3
OUT_ENTERED, OUT_BEGUN, OUT_SOLVE_S, OUT_LIMITERS = 12, 13, 14, 15
OUT_SOLVES, OUT_ITERS = 16, 17  # the step's solves and their iterations
OUT_STALLED = 18  # 1.0 when the step that summary counted in the progress watch stalled
OUT_REGION = 19  # the UCM region of the lateral distance seen (REGIONS), or RCM
OUT_SIZE = 20  # then the limiter codes (out_size)
#: OUT_REGION's names (:meth:`qpucm.controllers.base.Controller.ucm_region`).
REGIONS = ("free", "safe", "critical", "dangerous", "rcm")


def out_size(nv: int) -> int:
    """The length of ``out`` for ``nv`` joints: :data:`OUT_SIZE`, then up to 3 nv codes of
    :func:`qpucm.kernels.inside_qp.limiter_codes`."""
    return OUT_SIZE + 3 * nv


# solve_step's results
NOT_FOUND, SETTLED, UNSETTLED, NEEDS_ROUNDS, MOTION_FAILED, BAD_ROUND = 0, 1, 2, 3, 4, 5


@njit
def group(
    P: Arr, W: Arr, off: Arr, H: Arr, f: Arr, A: Arr, upper: Arr, lower: Arr, x: Arr, fn: Arr,
    mem: Arr, settings: Arr, acc: Arr, two: Arr | None, mem2: Arr, out: Arr, changed: int,
    refinements: int,
) -> bool:  # fmt: skip
    """The weighted QP after ``changed`` data (:data:`qpucm.kernels.daqp_c.ALL`, ``BOUNDS``)
    and its ``refinements`` (:func:`qpucm.qp.weighted.solve_weighted`: the regulariser
    recentred on the last accepted solution, the linear term alone updated); or, with
    ``P[LEX]``, the lexicographic levels: the first, then the second on ``two`` with DAQP's
    workspace ``mem2`` (:mod:`qpucm.kernels.step_levels`; a failed second level keeps the
    first's solution, as the reference does). ``out`` holds the last accepted solve and the
    failed one; True when the first was accepted."""
    lex = P[LEX] != 0.0
    if not _accepted(P, W, off, f, A, upper, lower, x, fn, mem, settings, acc, out, changed,
                     refinements > 0 and not lex):  # fmt: skip
        return False
    if two is not None:  # None for the weighted QP: numba prunes the levels' code
        if lex:
            H2, f2, x2, A2, u2, l2 = second_level(P, W, off, A, upper, lower, two, changed)
            _accepted(P, W, off, f2, A2, u2, l2, x2, fn, mem2, settings, acc, out, changed,
                      False)  # fmt: skip
            return True
    for i in range(refinements):
        if not _accepted(P, W, off, f, A, upper, lower, x, fn, mem, settings, acc, out,
                         daqp_c.F_ONLY, i < refinements - 1):  # fmt: skip
            break
    return True


@inline
def _accepted(
    P: Arr, W: Arr, off: Arr, f: Arr, A: Arr, upper: Arr, lower: Arr, x: Arr, fn: Arr, mem: Arr,
    settings: Arr, acc: Arr, out: Arr, changed: int, refine: bool,
) -> bool:  # fmt: skip
    """One solve, kept when DAQP found it within the residual tolerance
    (:func:`qpucm.qp.solved.accept`); a non-finite x drops the workspace."""
    flag = daqp_c.solve(fn, mem, settings, acc, changed)
    iterations = float(mem[daqp_c.M_ITER])
    if flag <= 0:
        out[FAIL_FLAG], out[FAIL_ITER], out[FAIL_RES] = flag, iterations, np.inf
        return False
    res = post(P, W, off, x, f, A, upper, lower, ACCEPT_REFINE if refine else ACCEPT)
    if res <= P[RES_TOL]:
        out[OUT_FLAG], out[OUT_ITER], out[OUT_RES] = flag, iterations, res
        return True
    if np.isinf(res):
        daqp_c.drop(fn, mem)
    out[FAIL_FLAG], out[FAIL_ITER], out[FAIL_RES] = flag, iterations, res
    return False


@njit
def solve_step(
    P: Arr, W: Arr, off: Arr, q: Arr, legs: Arr | None, st: Arr, plug: Arr, pio: Arr, H: Arr,
    f: Arr, A: Arr, upper: Arr, lower: Arr, x: Arr, fn: Arr, mem: Arr, settings: Arr, acc: Arr,
    two: Arr | None, mem2: Arr, out: Arr, watch: Arr, refinements: int, corrections: int,
) -> int:  # fmt: skip
    """The step's solves with second-order corrections, the lateral rows' seeded by the last
    two steps' mismatches (:meth:`qpucm.controllers.qp.QPController._solve`). Returns
    :data:`NOT_FOUND` (``out``'s failed solve is the outcome), :data:`SETTLED`,
    :data:`UNSETTLED` (the rounds ran out: the caller checks the predicted margin),
    :data:`NEEDS_ROUNDS` (an EXTERNAL robot: the caller runs the rounds),
    :data:`MOTION_FAILED` or :data:`BAD_ROUND` (:func:`correct`'s BAD_CORRECTION)."""
    if not group(P, W, off, H, f, A, upper, lower, x, fn, mem, settings, acc, two, mem2, out,
                 daqp_c.ALL, refinements):  # fmt: skip
        out[OUT_FLAG], out[OUT_ITER], out[OUT_RES] = out[FAIL_FLAG], out[FAIL_ITER], out[FAIL_RES]
        record_history(W, off, False)
        return NOT_FOUND
    if corrections <= 0:
        record_history(W, off, False)
        step_twist(P, W, off)
        return SETTLED
    if post(P, W, off, x, f, A, upper, lower, SETTLE) == 0.0:
        return SETTLED
    if int(P[KIND]) == EXTERNAL:
        return NEEDS_ROUNDS
    settled = False
    nv = int(P[NV])
    for _ in range(corrections):
        status = correct(P, W, off, q, legs, st, plug, pio, upper, lower, acc, out, watch, ROUND)
        if status < 0:
            return MOTION_FAILED
        if status == BAD_CORRECTION:
            return BAD_ROUND
        settled = status == SETTLED_ROUND
        if settled:
            break
        f[:] = _v(W, off, O_C, nv)
        if not group(P, W, off, H, f, A, upper, lower, x, fn, mem, settings, acc, two, mem2,
                     out, daqp_c.BOUNDS, refinements):  # fmt: skip
            break
    record_history(W, off, True)
    step_twist(P, W, off)
    return SETTLED if settled else UNSETTLED


@njit
def step_twist(P: np.ndarray, W: np.ndarray, off: np.ndarray) -> None:
    """``twist = J @ best`` (6,), the body twist of the step (:func:`qpucm.kernels.linalg.
    mat_vec`, as the reference step takes it)."""
    nv = int(P[NV])
    mat_vec(_m(W, off, O_J, 6, nv), _v(W, off, O_BEST, nv), _v(W, off, O_TWIST, 6))


#: step's result when it solved: SOLVED | solve_step's result; else begin's codes
SOLVED = 1 << 10
# acc (daqp_c.ACC_*): the solve seconds, the end of the first part, the solves and their
# iterations (daqp_c.solve adds to all but the second)
ACC_SOLVE, ACC_BEGUN = daqp_c.ACC_SECONDS, daqp_c.ACC_STAMP


@njit
def step(
    P: Arr, W: Arr, off: Arr, q: Arr, legs: Arr | None, st: Arr, table: Arr, data: Arr, state: Arr,
    composite: int, plug: Arr, pio: Arr, H: Arr, f: Arr, A: Arr, upper: Arr, lower: Arr, x: Arr,
    fn: Arr, mem: Arr, settings: Arr, acc: Arr, two: Arr | None, mem2: Arr, out: Arr, watch: Arr,
    refinements: int, corrections: int, mode: int, dt: float, cond_max: float, t_now: float,
    measured: float, s_prev: float,
) -> int:  # fmt: skip
    """The step's one entry point (numba compiles its call graph once). :data:`FULL`:
    :func:`begin` and, when it flags nothing, :func:`solve_step`; :data:`MONITOR`,
    :data:`BUILD` or :data:`SENSE_BUILD`: begin alone; :data:`SOLVE`: solve_step alone;
    :data:`SENSE` then :data:`BUILD_SOLVE`: a FULL step in two calls. Returns begin's codes
    (nothing solved), or :data:`SOLVED` | solve_step's result; ``acc[ACC_BEGUN]`` is begin's end
    (``time.perf_counter``'s clock), ``acc[ACC_SOLVE]`` the solve seconds, then the solves
    and iterations (zeroed but in SOLVE). A FULL step that settled counts itself in the
    progress watch ``watch`` (:func:`summary`). Scalar inputs, written to ``P`` first: the
    period ``dt`` (s), ``cond_max``, ``t_now`` (s), ``measured`` (1.0: ``Rm``, ``pm`` in
    ``W``) and the path's ``s_prev`` (m)."""
    P[DT], P[COND_MAX], P[T_NOW], P[MEASURED] = dt, cond_max, t_now, measured
    P[off[O_LAW]] = s_prev
    if mode != SOLVE:
        acc[daqp_c.ACC_SOLVES] = acc[daqp_c.ACC_ITERS] = 0.0
        code = begin(P, W, off, q, legs, st, table, data, state, composite, plug, pio, H, f, A,
                     upper, lower, mode)  # fmt: skip
        acc[ACC_BEGUN] = daqp_c.now_s(fn, mem)
        if code != 0 or (mode != FULL and mode != BUILD_SOLVE):
            return code
    acc[ACC_SOLVE] = 0.0
    got = solve_step(P, W, off, q, legs, st, plug, pio, H, f, A, upper, lower, x, fn, mem,
                     settings, acc, two, mem2, out, watch, refinements, corrections)  # fmt: skip
    summary(P, W, off, q, acc, out, watch, got == SETTLED and mode != SOLVE)
    return SOLVED | got


@njit
def summary(
    P: Arr, W: Arr, off: Arr, q: Arr, acc: Arr, out: Arr, watch: Arr, count: bool
) -> None:  # fmt: skip
    """The record's figures, in ``out`` (one ``tolist``): the path's s and at-end, the last tip
    (world, m), the lateral distance seen and at the reached pose (m), begin's end, the solve
    seconds, the UCM region, and the joint bounds the command ``best`` reaches (their count,
    then the codes). With ``count`` (a step that settled), the step is counted in the
    progress watch ``watch`` (:mod:`qpucm.kernels.progress`) at ``P[T_NOW]`` s, and
    ``out[OUT_STALLED]`` says whether it stalled."""
    nv = int(P[NV])
    pp, last = _v(W, off, O_PP, PROJECTION_SIZE), _v(W, off, O_LAST, 4)
    snap = _v(W, off, O_SEEN if P[MEASURED] != 0.0 else O_TRUTH, kg.SNAP_SIZE)
    out[OUT_S], out[OUT_AT_END] = pp[0], pp[10]
    out[OUT_TIP : OUT_TIP + 3] = last[1:4]
    out[OUT_LATERAL], out[OUT_ENTERED] = snap[kg.LAT], W[off[O_FIG]]
    out[OUT_BEGUN], out[OUT_SOLVE_S] = acc[ACC_BEGUN], acc[ACC_SOLVE]
    out[OUT_SOLVES], out[OUT_ITERS] = acc[daqp_c.ACC_SOLVES], acc[daqp_c.ACC_ITERS]
    lat = snap[kg.LAT]
    if P[RCM] != 0.0:
        out[OUT_REGION] = 4.0
    else:  # ucm_region's comparisons: NaN is "dangerous"
        out[OUT_REGION] = (
            0.0 if lat <= P[D_MIN] else (1.0 if lat <= P[BOUND_MON] else (
                2.0 if lat <= P[D_CRI] else 3.0))
        )  # fmt: skip
    n = 0
    codes = (
        scratch_int(CAPACITY)[: 3 * nv] if 3 * nv <= CAPACITY else np.empty(3 * nv, dtype=np.int64)
    )
    if P[LIMITS] != 0.0:
        n = kq.limiter_codes(
            q, _v(W, off, O_BEST, nv), _v(P, off, O_QMIN, nv), _v(P, off, O_QMAX, nv),
            _v(P, off, O_VMAX, nv), P[DT], kq.ACTIVE_FRACTION, codes,
        )  # fmt: skip
        for i in range(n):
            out[OUT_SIZE + i] = codes[i]
    out[OUT_LIMITERS] = n
    stalled = kp.update(watch, pp[0], P[T_NOW], codes, n) if count else False
    out[OUT_STALLED] = 1.0 if stalled else 0.0
