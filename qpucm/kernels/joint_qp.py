"""Kernels of the coupled QP of several instruments (:mod:`qpucm.instruments.compiled_coupled`):
the joint problem loaded from every instrument's block, its solves and refinements, and the
instruments' ``post`` around them (:func:`qpucm.kernels.control_step.post`), in one call where
the single step's :func:`qpucm.kernels.control_step.solve_step` makes them in its own.

The instruments' data come as ``blocks``, a numba typed list of one tuple an instrument, in
the order of their blocks: ``(P, W, off, x, f, H, A, upper, lower, c, mem, settings)``: its
step's vectors and offsets, its model's solution, linear term, Hessian, rows and bounds (the
box first when it has one), its unrefined linear term, and its own DAQP workspace's memory
and settings, on which its block is solved alone when a step splits (one list: each list
argument costs its unboxing at every call); with ``cols``,
``rows`` and ``n_box`` (int64, one an instrument: its first column of the joint ``x``, its
first row of the joint rows after the joint box, its own box's size). The joint problem is
``lower <= [I; A] x <= upper`` (the joint box first, ``n_box`` rows), solved by DAQP's C
functions on the workspace ``fn``, ``mem``, ``settings``, ``acc`` (:mod:`qpucm.kernels.daqp_c`).
``at``: the first pair row of ``A``, after every block's rows. ``out`` (OUT_SIZE,): the last
accepted solve's exit flag, iterations and residual, then the last failed one's, then the
split's fields (SPLIT on).
"""

from __future__ import annotations

import numpy as np

from qpucm.kernels import control_step as kstep
from qpucm.kernels import daqp_c, tool_pairs
from qpucm.kernels import inside_qp as kq
from qpucm.kernels.jit import inline, njit
from qpucm.kernels.step_layout import O_J, O_LOW, O_P, O_PM, O_R, O_RM, _m, _v

# the results of first (solve_step's, and NEEDS_ROUNDS for the rounds Python runs)
NOT_FOUND, SETTLED, NEEDS_ROUNDS = kstep.NOT_FOUND, kstep.SETTLED, kstep.NEEDS_ROUNDS
# out's fields: the single step's (the accepted solve's, then the failed one's)
OUT_FLAG, OUT_ITER, OUT_RES = kstep.OUT_FLAG, kstep.OUT_ITER, kstep.OUT_RES
FAIL_FLAG, FAIL_ITER, FAIL_RES = kstep.FAIL_FLAG, kstep.FAIL_ITER, kstep.FAIL_RES
#: out's fields beyond them: the joint problem's own. SPLIT: its solves may be split block
#: by block (1.0, the default) or not (0.0); SPLITTING: this step's are (:func:`first`);
#: NEAR: the last kept solve had a pair row within the tolerance of its bound (the next step
#: solves jointly); SPLIT_SOLVES, FALLBACKS: the groups kept block by block and the steps
#: whose split failed (a block's solve or residual, or a pair row), counted over the run.
SPLIT, SPLITTING, NEAR, SPLIT_SOLVES, FALLBACKS = 6, 7, 8, 9, 10
OUT_SIZE = 11


@njit
def load(H, f, A, upper, lower, blocks, cols, rows, n_box, box) -> None:
    """Every block's H, f, rows and bounds into the joint problem (``box``: its box size)."""
    for b in range(len(blocks)):
        _, _, _, _, fb, Hb, Ab, ub, lb, _, _, _ = blocks[b]
        c0, r0, nv, m = cols[b], rows[b], Hb.shape[0], Ab.shape[0]
        for i in range(nv):
            f[c0 + i] = fb[i]
            for j in range(nv):
                H[c0 + i, c0 + j] = Hb[i, j]
        for i in range(m):
            for j in range(nv):
                A[r0 + i, c0 + j] = Ab[i, j]
        if n_box[b]:
            for i in range(nv):
                upper[c0 + i], lower[c0 + i] = ub[i], lb[i]
    load_bounds(upper, lower, blocks, rows, n_box, box)


@njit
def load_bounds(upper, lower, blocks, rows, n_box, box) -> None:
    """Every block's row bounds into the joint problem (after the joint box, ``box`` rows)."""
    for b in range(len(blocks)):
        _, _, _, _, _, _, _, ub, lb, _, _, _ = blocks[b]
        nb, r0 = n_box[b], box + rows[b]
        for i in range(ub.shape[0] - nb):
            upper[r0 + i], lower[r0 + i] = ub[nb + i], lb[nb + i]


@njit
def _post(block, op: int) -> float:
    P, W, off, xb, fb, _, Ab, ub, lb, _, _, _ = block
    return kstep.post(P, W, off, xb, fb, Ab, ub, lb, op)


@njit
def residual(A, upper, lower, box, x, cols, rows, at) -> float:
    """:func:`qpucm.kernels.inside_qp.residual` of the joint problem with fewer products: each
    block's rows over its own columns (from ``cols[b]``; the others hold zeros), the pair rows
    (from row ``at``) over all; the dense one exactly (==, tests/test_joint_residual.py)."""
    worst = kq.box_violation(upper, lower, box, x)
    if worst == np.inf:
        return worst
    n, nb = x.shape[0], cols.shape[0]
    lo, up = lower[box:], upper[box:]
    for b in range(nb):
        c1, r1 = (cols[b + 1], rows[b + 1]) if b + 1 < nb else (n, at)
        worst = kq.block_violation(A, x, lo, up, worst, rows[b], r1, cols[b], c1)
    worst = _pair_violation(A, x, lower, upper, box, at, worst)
    return worst if worst > 0.0 else 0.0


@njit
def _split(blocks, cols, f, A, upper, lower, x, box, fn, acc, tol, at, changed, refinements,
           out) -> bool:  # fmt: skip
    """A group of joint solves (a solve and its ``refinements``) made block by block: every
    instrument's own problem on its own workspace (the block's ``mem`` and ``settings``: its
    rows alone, which its own solves this step left as ``changed`` says), its refinements
    after it as its own step's group makes them (one that fails ends that block's, which keeps
    its last solve), each block's last kept solve written to ``x``. Kept when every block's
    first solve was kept and the pair rows (from row ``at``) hold at the union: H is
    block-diagonal and the pair rows are the only rows across blocks, so that union is the
    joint optimum of the last linear terms (it solves a relaxation and is feasible). ``out``
    gets the blocks' least exit flag of their last kept solves, those solves' iterations
    summed and the worst residual; ``acc`` counts the longest block's solves (the seconds
    and iterations all the blocks'). False, every block's linear term back to its unrefined
    one and no ``best`` touched, when a block's first solve fails or a pair row is out: the
    caller solves the joint problem."""
    flag, last_iterations, worst, tried, longest, kept = 1 << 30, 0.0, 0.0, 0.0, 0.0, 0.0
    for b in range(len(blocks)):
        P, W, off, xb, fb, _, Ab, ub, lb, cb, mem_b, settings_b = blocks[b]
        nv, c0 = xb.shape[0], cols[b]
        n_box = nv if P[kstep.BOX] != 0.0 else 0
        low = _m(W, off, O_LOW, nv, nv)
        kept, got_b, it_b, res_b, step = 0.0, 0, 0.0, 0.0, changed
        for r in range(refinements + 1):
            got = daqp_c.solve(fn, mem_b, settings_b, acc, step)
            tried += 1.0
            res = kq.residual(Ab, ub, lb, n_box, xb) if got > 0 else np.inf
            if got <= 0 or not res <= tol:  # NaN too
                if got > 0 and np.isinf(res):
                    daqp_c.drop(fn, mem_b)
                break
            kept, got_b, it_b, res_b = kept + 1.0, got, float(mem_b[daqp_c.M_ITER]), res
            for i in range(nv):
                x[c0 + i] = xb[i]
            if r < refinements:
                kq.refine(cb, low, xb, fb)
            step = daqp_c.F_ONLY
        if kept == 0.0:  # this block's first solve failed
            break
        flag, worst, longest = min(flag, got_b), max(worst, res_b), max(longest, kept)
        last_iterations += it_b
    pair = _pair_violation(A, x, lower, upper, box, at, 0.0) if kept > 0.0 else np.inf
    if not pair <= tol:
        _unrefined(blocks, cols, f)
        acc[daqp_c.ACC_SOLVES] -= tried  # no solve of the joint problem
        return False
    acc[daqp_c.ACC_SOLVES] -= tried - longest
    out[OUT_FLAG], out[OUT_ITER], out[OUT_RES] = flag, last_iterations, max(worst, pair)
    return True


@njit
def _pair_violation(A, x, lower, upper, box, at, worst) -> float:
    """The pair rows' (rows ``at`` on of ``A``, full width) worst violation at ``x``, from
    ``worst`` (:func:`qpucm.kernels.inside_qp.block_violation`: below 0, the least slack)."""
    return kq.block_violation(A, x, lower[box:], upper[box:], worst, at, A.shape[0], 0,
                              x.shape[0])  # fmt: skip


@njit
def _unrefined(blocks, cols, f) -> None:
    """Every block's linear term back to its unrefined one, in the joint ``f`` too."""
    for b in range(len(blocks)):
        fb, cb, c0 = blocks[b][4], blocks[b][9], cols[b]
        for i in range(fb.shape[0]):
            fb[i] = cb[i]
            f[c0 + i] = cb[i]


@njit
def _joint_solve(
    blocks, cols, rows, n_box, H, f, A, upper, lower, x, box, fn, mem, settings, acc, tol, at,
    changed, out,
) -> bool:  # fmt: skip
    """The joint problem solved on the joint workspace, kept when its residual on the joint
    rows is within ``tol``: that residual is every block's and every pair row's worst (a
    block's rows hold zeros in the other columns, which add nothing to their products).
    A step that split its solves until now loads the joint problem first (its f and bounds
    the blocks' current ones) and solves it anew. ``out[NEAR]`` says whether a pair row
    is within ``tol`` of its bound at the solution kept."""
    if out[SPLITTING] != 0.0:  # the joint workspace holds an older step's problem
        out[SPLITTING] = 0.0
        out[FALLBACKS] += 1.0
        load(H, f, A, upper, lower, blocks, cols, rows, n_box, box)
        changed = daqp_c.ALL
    got = daqp_c.solve(fn, mem, settings, acc, changed)
    iterations = float(mem[daqp_c.M_ITER])
    if got <= 0:
        out[FAIL_FLAG], out[FAIL_ITER], out[FAIL_RES] = got, iterations, np.inf
        return False
    res = residual(A, upper, lower, box, x, cols, rows, at)
    if res > tol:
        if np.isinf(res):
            daqp_c.drop(fn, mem)
        out[FAIL_FLAG], out[FAIL_ITER], out[FAIL_RES] = got, iterations, res
        return False
    out[OUT_FLAG], out[OUT_ITER], out[OUT_RES] = got, iterations, res
    near = _pair_violation(A, x, lower, upper, box, at, -np.inf) >= -tol
    out[NEAR] = 1.0 if near else 0.0
    return True


@njit
def accepted(
    blocks, cols, rows, n_box, H, f, A, upper, lower, x, box, fn, mem, settings, acc, tol, at,
    changed, refine, out,
) -> bool:  # fmt: skip
    """One solve of the joint problem on the joint workspace after ``changed`` data
    (daqp_c.ALL, F_ONLY, BOUNDS; :func:`_joint_solve`). Kept, every instrument keeps its
    share of ``x`` (``post``'s KEEP, which does not compute its block's residual again: it
    sets its ``best`` and, to ``refine``, its next linear term, copied into the joint ``f``)."""
    if not _joint_solve(blocks, cols, rows, n_box, H, f, A, upper, lower, x, box, fn, mem,
                        settings, acc, tol, at, changed, out):  # fmt: skip
        return False
    _keep(blocks, cols, f, x, refine)
    return True


@njit
def _keep(blocks, cols, f, x, refine) -> None:
    """Every instrument keeps its share of ``x`` (``post``'s KEEP or KEEP_REFINE), its next
    linear term, to ``refine``, copied into the joint ``f``."""
    op = kstep.KEEP_REFINE if refine else kstep.KEEP
    for b in range(len(blocks)):
        block = blocks[b]
        xb, fb, c0 = block[3], block[4], cols[b]
        for i in range(xb.shape[0]):
            xb[i] = x[c0 + i]
        _post(block, op)
        if refine:
            for i in range(fb.shape[0]):
                f[c0 + i] = fb[i]


@njit
def group(
    blocks, cols, rows, n_box, H, f, A, upper, lower, x, box, fn, mem, settings, acc, tol, at,
    changed, refinements, out,
) -> bool:  # fmt: skip
    """A joint solve and its ``refinements`` (:func:`qpucm.kernels.control_step.group`):
    block by block (:func:`_split`) while the step splits (``out[SPLITTING]``); else, or when
    that fails, on the joint workspace, which ends the step's split. True when the first
    solve was kept."""
    if out[SPLITTING] != 0.0:
        if _split(blocks, cols, f, A, upper, lower, x, box, fn, acc, tol, at, changed,
                  refinements, out):  # fmt: skip
            out[SPLIT_SOLVES] += 1.0
            out[NEAR] = 0.0
            _keep(blocks, cols, f, x, False)
            return True
    if not accepted(blocks, cols, rows, n_box, H, f, A, upper, lower, x, box, fn, mem,
                    settings, acc, tol, at, changed, refinements > 0, out):  # fmt: skip
        return False
    for i in range(refinements):
        if not accepted(blocks, cols, rows, n_box, H, f, A, upper, lower, x, box, fn, mem,
                        settings, acc, tol, at, daqp_c.F_ONLY, i < refinements - 1,
                        out):  # fmt: skip
            break
    return True


@njit
def each(blocks, op, twist) -> None:
    """Every instrument's ``post`` with ``op`` (FORGET, RECORD) and, with ``twist``, its
    step's twist (:func:`qpucm.kernels.control_step.step_twist`)."""
    for b in range(len(blocks)):
        block = blocks[b]
        _post(block, op)
        if twist:
            kstep.step_twist(block[0], block[1], block[2])


@njit
def first(
    blocks, cols, rows, n_box, H, f, A, upper, lower, x, box, fn, mem, settings, acc, tol, at,
    refinements, corrections, out,
) -> int:  # fmt: skip
    """The step's first solves: the solve and its refinements, then SETTLED (no
    instrument's rows need a correction: every history forgotten, every twist taken),
    NEEDS_ROUNDS (the caller runs the correction rounds) or NOT_FOUND. The step splits its
    solves block by block (:func:`group`) when ``out[SPLIT]`` allows it and the last
    step's kept solve had no pair row near its bound; else the blocks are loaded into the
    joint problem first."""
    acc[daqp_c.ACC_SECONDS] = acc[daqp_c.ACC_SOLVES] = acc[daqp_c.ACC_ITERS] = 0.0
    out[SPLITTING] = 1.0 if out[SPLIT] != 0.0 and out[NEAR] == 0.0 else 0.0
    if out[SPLITTING] == 0.0:
        load(H, f, A, upper, lower, blocks, cols, rows, n_box, box)
    if not group(blocks, cols, rows, n_box, H, f, A, upper, lower, x, box, fn, mem, settings,
                 acc, tol, at, daqp_c.ALL, refinements, out):  # fmt: skip
        each(blocks, kstep.FORGET, False)
        return NOT_FOUND
    needs = False
    if corrections > 0:
        for b in range(len(blocks)):
            needs = _post(blocks[b], kstep.CHECK) != 0.0 or needs
    if not needs:
        each(blocks, kstep.FORGET, True)
        return SETTLED
    return NEEDS_ROUNDS


@njit
def again(
    blocks, cols, rows, n_box, H, f, A, upper, lower, x, box, fn, mem, settings, acc, tol, at,
    refinements, out,
) -> bool:  # fmt: skip
    """After a round that did not settle: every block's linear term back to its unrefined
    one, its corrected bounds loaded (into the joint problem unless the step splits), and
    the joint solves again (True: the first kept)."""
    _unrefined(blocks, cols, f)
    if out[SPLITTING] == 0.0:
        load_bounds(upper, lower, blocks, rows, n_box, box)
    return group(blocks, cols, rows, n_box, H, f, A, upper, lower, x, box, fn, mem, settings,
                 acc, tol, at, daqp_c.BOUNDS, refinements, out)  # fmt: skip


@njit
def begin_all(begins, modes, codes) -> int:
    """Every instrument's :func:`qpucm.kernels.control_step.begin` in its mode (``modes``,
    int64: SENSE_BUILD, or MONITOR after a failed kinematics), as its own step's call makes
    it (its solves' counts zeroed, ``acc[ACC_BEGUN]`` its end): ``begins`` holds one tuple an
    instrument, ``(P, W, off, q, legs, st, table, data, state, composite, plug, pio, H, f, A,
    upper, lower, fn, mem, acc, out, watch)``, the inputs already in its P (``out`` and
    ``watch``, its step's outcome and progress watch, are read by :func:`rounds` and
    :func:`summaries`: one list an instrument, as each list argument costs its unboxing at
    every call). Each code goes to ``codes``; returns their OR (0: nothing flagged, every
    problem built)."""
    flagged = 0
    for b in range(len(begins)):
        (P, W, off, q, legs, st, table, data, state, composite, plug, pio, H, f, A, upper,
         lower, fn, mem, acc, _, _) = begins[b]  # fmt: skip
        acc[daqp_c.ACC_SOLVES] = acc[daqp_c.ACC_ITERS] = 0.0
        code = kstep.begin(P, W, off, q, legs, st, table, data, state, composite, plug, pio,
                           H, f, A, upper, lower, modes[b])  # fmt: skip
        acc[kstep.ACC_BEGUN] = daqp_c.now_s(fn, mem)
        codes[b] = code
        flagged |= code
    return flagged


#: :func:`step`'s results beyond solve_step's: a begin flagged something (the caller grades
#: and builds on its path), a pair's centre lines touch (the caller writes the pair rows)
FLAGGED, TOUCH = 100, 101


@njit
def rounds(blocks, begins, cols, rows, n_box, H, f, A, upper, lower, x, box, fn, mem,
           settings, acc, tol, at, refinements, corrections, out, bad) -> int:  # fmt: skip
    """The correction rounds after :func:`first` said NEEDS_ROUNDS, for robots whose motion
    the kernels compute (:func:`qpucm.kernels.control_step.correct` on each instrument's
    ``begins`` tuple, :func:`begin_all`'s): every instrument's rows corrected (ROUND_ALL)
    until all settle, then every history recorded and every twist taken. SETTLED,
    UNSETTLED, or MOTION_FAILED and BAD_ROUND with the instrument's block in ``bad[0]``."""
    settled = False
    for _ in range(corrections):
        settled = True
        for b in range(len(begins)):
            (P, W, off, q, legs, st, _, _, _, _, plug, pio, _, _, _, up, lo, _, _, acc_b, out_b,
             watch) = begins[b]  # fmt: skip
            got = kstep.correct(P, W, off, q, legs, st, plug, pio, up, lo, acc_b, out_b, watch,
                                kstep.ROUND_ALL)  # fmt: skip
            if got < 0 or got == kstep.BAD_CORRECTION:
                bad[0] = b
                return kstep.MOTION_FAILED if got < 0 else kstep.BAD_ROUND
            settled = settled and got == kstep.SETTLED_ROUND
        if settled or not again(blocks, cols, rows, n_box, H, f, A, upper, lower, x, box, fn,
                                mem, settings, acc, tol, at, refinements, out):  # fmt: skip
            break
    each(blocks, kstep.RECORD, True)
    return SETTLED if settled else kstep.UNSETTLED


@inline
def _seen(block):  # type: ignore[no-untyped-def]
    """A block's instrument as its step sees it: R (3, 3), p (3,) (world <- R_e: the measured
    pose when ``P[MEASURED]``, else the pose at q) and its body Jacobian J (6, nv), views of
    its step's W."""
    P, W, off = block[0], block[1], block[2]
    measured = P[kstep.MEASURED] != 0.0
    R = _m(W, off, O_RM if measured else O_R, 3, 3)
    p = _v(W, off, O_PM if measured else O_P, 3)
    return R, p, _m(W, off, O_J, 6, int(P[kstep.NV]))


@njit
def pair_rows(blocks, pairs, cols, A, upper, at, box, dt) -> bool:
    """The pair rows of straight tools from row ``at`` of ``A`` (after the joint box, ``box``
    rows): ``pairs`` (n, 8) holds each pair's instruments a, b (their blocks), lengths and
    diameters (m), gain eta (1/s) and clearance (m); each instrument's pose and Jacobian are
    its step's (:func:`_seen`). False when a pair's centre lines touch (its normal is
    Python's)."""
    for j in range(pairs.shape[0]):
        a, b = int(pairs[j, 0]), int(pairs[j, 1])
        Ra, pa, Ja = _seen(blocks[a])
        Rb, pb, Jb = _seen(blocks[b])
        row_a, row_b = np.zeros(Ja.shape[1]), np.zeros(Jb.shape[1])
        v, _ = tool_pairs.straight_pair_row(
            Ra, pa, pairs[j, 2], pairs[j, 3], Ja, Rb, pb, pairs[j, 4], pairs[j, 5], Jb,
            pairs[j, 6], pairs[j, 7], dt, row_a, row_b,
        )  # fmt: skip
        if not np.isfinite(v):
            return False
        r = at + j
        A[r, :] = 0.0
        for i in range(row_a.shape[0]):
            A[r, cols[a] + i] += row_a[i]
        for i in range(row_b.shape[0]):
            A[r, cols[b] + i] += row_b[i]
        upper[box + r] = v
    return True


@njit
def step(begins, modes, codes, pairs, blocks, cols, rows, n_box, H, f, A, upper, lower, x, box,
         fn, mem, settings, acc, tol, at, dt, refinements, corrections, out,
         bad) -> int:  # fmt: skip
    """A coupled step of instruments whose kinematics are the kernels', every pair of straight
    tools, in one call: every instrument's begin (:func:`begin_all`), the pair rows
    (:func:`pair_rows`, from row ``at``), the first solves, the correction rounds and, when
    the step settled, every instrument's summary (:func:`summaries`). Returns FLAGGED or
    TOUCH (the caller goes on from there), or solve_step's result."""
    if begin_all(begins, modes, codes) != 0:
        return FLAGGED
    if not pair_rows(blocks, pairs, cols, A, upper, at, box, dt):
        return TOUCH
    got = first(blocks, cols, rows, n_box, H, f, A, upper, lower, x, box, fn, mem, settings,
                acc, tol, at, refinements, corrections, out)  # fmt: skip
    if got == NEEDS_ROUNDS:
        got = rounds(blocks, begins, cols, rows, n_box, H, f, A, upper, lower, x, box, fn,
                     mem, settings, acc, tol, at, refinements, corrections, out, bad)  # fmt: skip
    if got == SETTLED:
        summaries(begins, acc, out)
    return got


@njit
def summaries(begins, acc, out) -> None:
    """Every instrument's record figures and progress count of a settled step
    (:func:`qpucm.kernels.control_step.summary`), with the joint solves' seconds, count and
    iterations in its ``acc`` and the last accepted joint solve's flag, iterations and
    residual in its ``out`` (``begins``: :func:`begin_all`'s)."""
    for b in range(len(begins)):
        P, W, off, q, _, _, _, _, _, _, _, _, _, _, _, _, _, _, _, acc_b, out_b, watch = begins[b]
        out_b[OUT_FLAG : OUT_RES + 1] = out[OUT_FLAG : OUT_RES + 1]
        acc_b[daqp_c.ACC_SECONDS] = acc[daqp_c.ACC_SECONDS]
        acc_b[daqp_c.ACC_SOLVES] = acc[daqp_c.ACC_SOLVES]
        acc_b[daqp_c.ACC_ITERS] = acc[daqp_c.ACC_ITERS]
        kstep.summary(P, W, off, q, acc_b, out_b, watch, True)
