"""The lexicographic hierarchy's second level on the compiled step
(:func:`qpucm.qp.lexicographic.solve_lexicographic`, the reference's sequence).

The first level is the step's own problem (path following plus ``LEVEL_TINY`` I under every
hard row: :func:`qpucm.kernels.inside_qp.objective`). The second minimises the regulariser
under the same rows and :data:`KEEP_ROWS` equalities ``A_pf x = A_pf x_1`` that keep the
first level's optimum ``x_1`` (``A_pf`` the path task's Jacobian, ``apf`` in ``W``). Its data
live in one float64 buffer ``two`` (:func:`two_offsets`), on which a second DAQP workspace
is set up (:class:`qpucm.controllers.compiled_solver.DAQPModel`). The kept rows are inserted
at row ``P[KEEP_AT]`` of the first level's ``A``: after its equalities, where the
reference's stacking puts them (equalities, then inequalities), so that both engines hand
DAQP the same problem in the same order.
"""

from __future__ import annotations

import numpy as np

from qpucm.kernels import daqp_c
from qpucm.kernels.jit import inline, njit
from qpucm.kernels.linalg import mat_vec
from qpucm.kernels.stack_arrays import CAPACITY, scratch
from qpucm.kernels.step_layout import BOX, KEEP_AT, NV, O_APF, O_BEST, O_LOW, _m, _v

Arr = np.ndarray  # the kernels' arrays (float64, C order), for short signatures

#: The rows that keep the first level's optimum: the path task's three.
KEEP_ROWS = 3


@njit
def two_offsets(nv: int, rows: int, n_box: int) -> tuple[int, int, int, int, int, int, int]:
    """Where the second level's data start in ``two``, for ``nv`` joints, ``rows`` rows of
    the first level's ``A`` and ``n_box`` box rows: H (nv, nv), f (nv,), x (nv,),
    A (rows + KEEP_ROWS, nv), upper, lower (n_box + rows + KEEP_ROWS,), and the size."""
    m = n_box + rows + KEEP_ROWS
    h, f = 0, nv * nv
    x = f + nv
    a = x + nv
    up = a + (rows + KEEP_ROWS) * nv
    lo = up + m
    return h, f, x, a, up, lo, lo + m


@njit
def fill_second_level(P: Arr, W: Arr, off: Arr, A: Arr, upper: Arr, lower: Arr, two: Arr) -> None:
    """:func:`second_level`'s whole data, for a backend solver (Python calls it after the
    first level's accepted solve)."""
    second_level(P, W, off, A, upper, lower, two, daqp_c.ALL)


@inline
def second_level(
    P: np.ndarray,
    W: np.ndarray,
    off: np.ndarray,
    A: np.ndarray,
    upper: np.ndarray,
    lower: np.ndarray,
    two: np.ndarray,
    changed: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The second level's ``(H, f, x, A, upper, lower)``, views of ``two``: the first
    level's rows (``A``, ``upper``, ``lower``, as the step's solve left them) with the kept
    rows at ``best`` (the first level's accepted solution); H the regulariser's Hessian and
    f zero when ``changed`` is :data:`qpucm.kernels.daqp_c.ALL` (a correction moves the
    bounds alone)."""
    nv, rows = int(P[NV]), A.shape[0]
    n_box = nv if P[BOX] != 0.0 else 0
    h, fo, xo, ao, uo, lo, end = two_offsets(nv, rows, n_box)
    m = n_box + rows + KEEP_ROWS
    H2, f2 = two[h:fo].reshape((nv, nv)), two[fo:xo]
    x2, A2 = two[xo:ao], two[ao:uo].reshape((rows + KEEP_ROWS, nv))
    u2, l2 = two[uo:lo], two[lo:end]
    at = int(P[KEEP_AT])
    apf = _m(W, off, O_APF, 3, nv)
    if changed == daqp_c.ALL:
        H2[:, :] = _m(W, off, O_LOW, nv, nv)
        f2[:] = 0.0
        A2[:at] = A[:at]
        A2[at : at + KEEP_ROWS] = apf
        A2[at + KEEP_ROWS :] = A[at:]
    kept = scratch(CAPACITY)[:KEEP_ROWS]
    mat_vec(apf, _v(W, off, O_BEST, nv), kept)  # linalg's loops, as the reference's dot
    first = n_box + at
    u2[:first], l2[:first] = upper[:first], lower[:first]
    u2[first : first + KEEP_ROWS] = kept
    l2[first : first + KEEP_ROWS] = kept
    u2[first + KEEP_ROWS : m] = upper[first:]
    l2[first + KEEP_ROWS : m] = lower[first:]
    return H2, f2, x2, A2, u2, l2
