"""Constraints plugged into the compiled step as compiled functions: a table of C function
addresses, called from the kernels without a return to Python.

A plug-in (:class:`qpucm.constraints.kernel.KernelConstraint`) is a pair of numba functions,
its rows and its true margin, behind one C entry point ``int f(double *io, double *params,
int64 *dims, int op)`` (a ``numba.cfunc``): ``op`` :data:`OP_ROWS` writes its rows into
``io``, :data:`OP_MARGIN` its margin. Called through an address held in an array (as
:mod:`qpucm.kernels.daqp_c` calls DAQP), a plug-in is data to the kernels: adding one
compiles its own two functions, never the step again, and the step stays cached.

The table ``plug`` (int64, one row per plug-in, :data:`WIDTH` columns) holds the entry
point's address, the addresses of the plug-in's ``io`` region, parameters and dims, where
its ``io`` region starts in the float64 buffer ``pio``, the first of its rows in the QP's
rows ``A`` (whose first rows are the lateral ones), its row count, whether they are
equalities, then the dims themselves: nv, nq, k, the number of parameters.

``io`` (float64): ``R`` (3, 3) row-major and ``p`` (3,), the pose ``world <- R_e`` (m);
``J`` (6, nv) row-major, the body Jacobian of R_e at q; ``q`` (nq,); ``dt`` (s); the
margin (SI); ``M`` (k, nv) row-major and ``v`` (k,), the rows ``M x <= v`` (or ``==``).
"""

from __future__ import annotations

import math

import numpy as np

from qpucm.kernels import daqp_c
from qpucm.kernels.jit import inline

#: The table's columns.
(PL_FN, PL_IO, PL_PAR, PL_DIMS, PL_AT, PL_ROW, PL_K, PL_EQ,
 PL_NV, PL_NQ, PL_NK, PL_NPAR) = range(12)  # fmt: skip
WIDTH = 12
#: The entry point's operations.
OP_ROWS, OP_MARGIN = 0, 1
#: Offsets in an io region (then J, q, dt, the margin, M and v: :func:`io_offsets`).
IO_R, IO_P, IO_J = 0, 9, 12


def io_offsets(nv: int, nq: int, k: int) -> tuple[int, int, int, int, int, int]:
    """Offsets in an io region of (q, dt, margin, M, v) and its size, for nv joint
    velocities, nq joint values and k rows."""
    q = IO_J + 6 * nv
    dt = q + nq
    margin = dt + 1
    M = margin + 1
    v = M + k * nv
    return q, dt, margin, M, v, v + k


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
    oq = at + IO_J + 6 * nv
    for a in range(nq):
        pio[oq + a] = q[a]
    pio[oq + nq] = dt
    return daqp_c.call_i_pppi(plug[i, PL_FN], plug[i, PL_IO], plug[i, PL_PAR], plug[i, PL_DIMS], op)


@inline
def margin_of(plug: np.ndarray, pio: np.ndarray, i: int) -> float:
    """Plug-in ``i``'s margin, as its last OP_MARGIN call wrote it."""
    nv, nq = plug[i, PL_NV], plug[i, PL_NQ]
    return pio[plug[i, PL_AT] + IO_J + 6 * nv + nq + 1]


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
        nv, nq, k = plug[i, PL_NV], plug[i, PL_NQ], plug[i, PL_K]
        om = plug[i, PL_AT] + IO_J + 6 * nv + nq + 2
        ov = om + k * nv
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
