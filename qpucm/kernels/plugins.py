"""Constraints plugged into the compiled step as compiled functions: a table of C function
addresses, called from the kernels without a return to Python.

A plug-in (:class:`qpucm.constraints.kernel.KernelConstraint`) is a pair of numba functions,
its rows and its true margin, and optionally a third, its rows' second-order correction,
behind one C entry point ``int f(double *io, double *params, int64 *dims, int op)`` (a
``numba.cfunc``): ``op`` :data:`OP_ROWS` writes its rows into ``io``, :data:`OP_MARGIN` its
margin, :data:`OP_CORRECT` its rows' bounds corrected for the step ``x`` that reaches the
pose ``(Rn, pn)``: the kernels' correction rounds call it with the main rows' own. Called
through an address held in an array (as :mod:`qpucm.kernels.daqp_c` calls DAQP), a plug-in
is data to the kernels: adding one compiles its own functions, never the step again, and
the step stays cached.

The table ``plug`` (int64, one row per plug-in, :data:`WIDTH` columns) holds the entry
point's address, the addresses of the plug-in's ``io`` region, parameters and dims, where
its ``io`` region starts in the float64 buffer ``pio``, the first of its rows in the QP's
rows ``A`` (whose first rows are the lateral ones), its row count, whether they are
equalities, then the dims themselves: nv, nq, k, the number of parameters; last, whether it
corrects its rows (``PL_CORR``).

``io`` (float64): ``R`` (3, 3) row-major and ``p`` (3,), the pose ``world <- R_e`` (m);
``J`` (6, nv) row-major, the body Jacobian of R_e at q; ``q`` (nq,); ``dt`` (s); the
margin (SI); ``M`` (k, nv) row-major and ``v`` (k,), the rows ``M x <= v`` (or ``==``);
then, for a correction, ``Rn`` (3, 3) and ``pn`` (3,), the pose after the step, ``x``
(nv,), the step, and ``vc`` (k,), the corrected bounds (``v`` keeps the uncorrected ones:
every round corrects the rows of the step's start, as
:class:`qpucm.qp.corrections.Corrector` does).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any

import numba
import numpy as np
from numba import carray, types

from qpucm.kernels import daqp_c
from qpucm.kernels.jit import inline, njit

#: The table's columns.
(PL_FN, PL_IO, PL_PAR, PL_DIMS, PL_AT, PL_ROW, PL_K, PL_EQ,
 PL_NV, PL_NQ, PL_NK, PL_NPAR, PL_CORR) = range(13)  # fmt: skip
WIDTH = 13
#: The entry point's operations.
OP_ROWS, OP_MARGIN, OP_CORRECT = 0, 1, 2
#: Offsets in an io region (then J, q, dt, the margin, M and v: :func:`io_offsets`).
IO_R, IO_P, IO_J = 0, 9, 12


@njit
def io_offsets(nv: int, nq: int, k: int) -> tuple[int, int, int, int, int, int, int, int]:
    """Offsets in an io region of (q, dt, margin, M, v, after, vc) and its size, for nv joint
    velocities, nq joint values and k rows; ``after`` is where the correction's part
    starts (``Rn`` (9), ``pn`` (3), ``x`` (nv), then ``vc`` (k): :func:`after_offsets`).
    The layout's one statement: the entry points, the kernels and Python read it here."""
    q = IO_J + 6 * nv
    dt = q + nq
    margin = dt + 1
    M = margin + 1
    v = M + k * nv
    after = v + k
    vc = after + 12 + nv
    return q, dt, margin, M, v, after, vc, vc + k


#: The C signature of an entry point: ``int f(double *io, double *params, int64 *dims, int op)``.
ENTRY_SIGNATURE = types.int32(
    types.CPointer(types.float64), types.CPointer(types.float64),
    types.CPointer(types.int64), types.int32,
)  # fmt: skip


def cached_entry(body: Any) -> Callable[[], Any]:
    """A function that returns ``body`` (io, params, dims, op) as an entry point, compiled
    at its first call (not at import) and cached on disk by numba: a built-in plug-in's,
    whose body is a module-level function (a user's is a closure, compiled per process)."""

    @functools.cache
    def entry() -> Any:
        return numba.cfunc(ENTRY_SIGNATURE, cache=True)(body)

    return entry


@inline
def dispatch(io, params, dims, op, rows, margin, correct):  # type: ignore[no-untyped-def]
    """The body of an entry point: the views of ``io`` (:func:`io_offsets`) that ``rows``,
    ``margin`` or ``correct`` take for ``op`` (the functions are numba functions, passed
    as arguments: one body for a user's entry point and a built-in's)."""
    nv, nq, k, n_par = dims[0], dims[1], dims[2], dims[3]
    oq, odt, omg, om, ov, orn, ovc, size = io_offsets(nv, nq, k)
    buf = carray(io, (size,))
    par = carray(params, (max(n_par, 1),))[:n_par]
    R = buf[IO_R : IO_R + 9].reshape((3, 3))
    p = buf[IO_P : IO_P + 3]
    q = buf[oq : oq + nq]
    if op == OP_MARGIN:
        buf[omg] = margin(R, p, q, par)
        return 0
    J = buf[IO_J:oq].reshape((6, nv))
    M, v = buf[om:ov].reshape((k, nv)), buf[ov:orn]
    if op == OP_ROWS:
        rows(R, p, J, q, buf[odt], par, M, v)
        return 0
    Rn, pn = buf[orn : orn + 9].reshape((3, 3)), buf[orn + 9 : orn + 12]
    x, out = buf[orn + 12 : ovc], buf[ovc:size]
    correct(R, p, J, q, buf[odt], par, M, v, Rn, pn, x, out)
    return 0


@njit
def no_correction(R, p, J, q, dt, params, M, v, Rn, pn, x, out):  # type: ignore[no-untyped-def]
    """The correct function of a plug-in without one (never called: its ``PL_CORR`` is 0)."""
    out[:] = v


@inline
def after_offsets(plug: np.ndarray, i: int) -> tuple[int, int, int, int]:
    """Plug-in ``i``'s offsets in ``pio`` of ``Rn``, ``pn``, ``x`` and ``vc``."""
    at = plug[i, PL_AT]
    _, _, _, _, _, after, vc, _ = io_offsets(plug[i, PL_NV], plug[i, PL_NQ], plug[i, PL_K])
    return at + after, at + after + 9, at + after + 12, at + vc


@inline
def call(
    plug: np.ndarray, pio: np.ndarray, i: int, R: np.ndarray, p: np.ndarray, J: np.ndarray,
    q: np.ndarray, dt: float, op: int,
) -> int:  # fmt: skip
    """Plug-in ``i``'s entry point at the pose (R, p) (world <- R_e), J (6, nv), q, dt."""
    at = plug[i, PL_AT]
    nv, nq = plug[i, PL_NV], plug[i, PL_NQ]
    for a in range(3):
        for b in range(3):
            pio[at + IO_R + 3 * a + b] = R[a, b]
        pio[at + IO_P + a] = p[a]
    for a in range(6):
        for b in range(nv):
            pio[at + IO_J + a * nv + b] = J[a, b]
    oq, odt, _, _, _, _, _, _ = io_offsets(nv, nq, plug[i, PL_K])
    for a in range(nq):
        pio[at + oq + a] = q[a]
    pio[at + odt] = dt
    return daqp_c.call_i_pppi(plug[i, PL_FN], plug[i, PL_IO], plug[i, PL_PAR], plug[i, PL_DIMS], op)


@inline
def margin_of(plug: np.ndarray, pio: np.ndarray, i: int) -> float:
    """Plug-in ``i``'s margin, as its last OP_MARGIN call wrote it."""
    _, _, omg, _, _, _, _, _ = io_offsets(plug[i, PL_NV], plug[i, PL_NQ], plug[i, PL_K])
    return pio[plug[i, PL_AT] + omg]


@inline
def margins_low(
    plug: np.ndarray, pio: np.ndarray, R: np.ndarray, p: np.ndarray, J: np.ndarray,
    q: np.ndarray, dt: float, tolerance: float,
) -> bool:  # fmt: skip
    """Every plug-in's margin at the pose (R, p); True when one is below ``-tolerance`` or
    not a number (the caller then grades them in Python)."""
    low = False
    for i in range(plug.shape[0]):
        call(plug, pio, i, R, p, J, q, dt, OP_MARGIN)
        m = margin_of(plug, pio, i)
        if not m >= -tolerance:  # NaN too
            low = True
    return low


@inline
def write_rows(
    plug: np.ndarray, pio: np.ndarray, R: np.ndarray, p: np.ndarray, J: np.ndarray,
    q: np.ndarray, dt: float, A: np.ndarray, upper: np.ndarray, lower: np.ndarray, n_box: int,
) -> int:  # fmt: skip
    """Every plug-in's rows at the pose (R, p) into the QP's rows ``A`` (all of them, from
    the lateral ones on) and their bounds (after ``n_box`` box rows); returns -1, or the
    index of the first plug-in whose rows hold a value that is not finite (nothing of its
    rows is written then)."""
    for i in range(plug.shape[0]):
        call(plug, pio, i, R, p, J, q, dt, OP_ROWS)
        nv, k, at = plug[i, PL_NV], plug[i, PL_K], plug[i, PL_AT]
        _, _, _, om, ov, _, _, _ = io_offsets(nv, plug[i, PL_NQ], k)
        om, ov = at + om, at + ov
        for a in range(k * nv + k):
            if not math.isfinite(pio[om + a]):
                return i
        row = plug[i, PL_ROW]
        for r in range(k):
            for c in range(nv):
                A[row + r, c] = pio[om + r * nv + c]
            upper[n_box + row + r] = pio[ov + r]
            if plug[i, PL_EQ] != 0:
                lower[n_box + row + r] = pio[ov + r]
    return -1


@inline
def correct_rows(
    plug: np.ndarray, pio: np.ndarray, R: np.ndarray, p: np.ndarray, J: np.ndarray,
    q: np.ndarray, dt: float, Rn: np.ndarray, pn: np.ndarray, x: np.ndarray,
    upper: np.ndarray, n_box: int,
) -> float:  # fmt: skip
    """Every correcting plug-in's bounds corrected for the step ``x`` (nv,) from the pose
    (R, p) (the rows' own) to (Rn, pn), into its ``vc`` (not yet into the QP); returns how
    far they moved from the bounds the last solve used (``upper``'s, row units), or -1 -
    the index of the first plug-in whose corrected bounds are not finite."""
    moved = 0.0
    for i in range(plug.shape[0]):
        if plug[i, PL_CORR] == 0:
            continue
        orn, opn, ox, ovc = after_offsets(plug, i)
        for a in range(3):
            for b in range(3):
                pio[orn + 3 * a + b] = Rn[a, b]
            pio[opn + a] = pn[a]
        for a in range(x.shape[0]):
            pio[ox + a] = x[a]
        call(plug, pio, i, R, p, J, q, dt, OP_CORRECT)
        row = n_box + plug[i, PL_ROW]
        for r in range(plug[i, PL_K]):
            value = pio[ovc + r]
            if not math.isfinite(value):
                return -1.0 - i
            d = abs(value - upper[row + r])
            moved = d if d > moved else moved
    return moved


@inline
def apply_corrections(
    plug: np.ndarray, pio: np.ndarray, upper: np.ndarray, lower: np.ndarray, n_box: int
) -> None:
    """The corrected bounds of :func:`correct_rows` into the QP's bounds."""
    for i in range(plug.shape[0]):
        if plug[i, PL_CORR] == 0:
            continue
        ovc = after_offsets(plug, i)[3]
        row = n_box + plug[i, PL_ROW]
        for r in range(plug[i, PL_K]):
            upper[row + r] = pio[ovc + r]
            if plug[i, PL_EQ] != 0:
                lower[row + r] = pio[ovc + r]
