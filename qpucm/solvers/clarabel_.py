"""Native Clarabel backend (interior point), the one solver with second-order cones.

Clarabel solves ``min 1/2 x'Px + q'x  s.t.  b - M x in K``. We stack, in this order::

    A x == b               zero cone (m_eq)
    G x <= h               nonnegative cone, rows with finite h only
    x <= ub, -x <= -lb     nonnegative cone, finite bounds only
    ||F x + g|| <= r       one second-order cone (k + 1) per cone: s = [r; F x + g]

Rows with an infinite bound are dropped (Clarabel without presolve cannot take them), so
the signature that decides between a rebuild and an update includes which bounds are
finite. ``P`` (upper triangle) and ``M`` use dense CSC patterns, as for OSQP, so that a data
update (``DefaultSolver.update``) is possible; it skips Clarabel's setup but, being an
interior-point method, Clarabel does not warm start (``warm_start`` is False).

Default settings (override through ``make_solver("clarabel", **settings)``):

* ``tol_feas = 1e-10``, ``tol_gap_abs = 1e-10``, ``tol_gap_rel = 1e-10`` (Clarabel: 1e-8):
  near a switch of the active set (a row with a small multiplier and a small slack) an
  interior-point x is only accurate to ~sqrt(tolerance)/margin; 1e-10 kept |x - x*| below
  3e-8 on the control sequence, at ~0.5 extra iteration per step over 1e-9.
* ``presolve_enable = False`` and ``chordal_decomposition_enable = False`` (both needed for
  data updates), ``verbose = False``; the rest at Clarabel's defaults.
"""

from __future__ import annotations

import time
from typing import Any

import clarabel
import numpy as np

from qpucm.solvers.problem import (
    Array,
    Attempt,
    QPProblem,
    QPSolver,
    dense_csc,
    dense_triu_csc,
    merge_options,
)
from qpucm.solvers.tolerances import TOLERANCES

DEFAULTS: dict[str, object] = {
    **TOLERANCES["clarabel"],
    "presolve_enable": False,
    "chordal_decomposition_enable": False,
    "verbose": False,
}
_SETTINGS = clarabel.DefaultSettings()
_VALID = {
    k for k in dir(_SETTINGS) if not k.startswith("_") and not callable(getattr(_SETTINGS, k))
}
_FOUND = (clarabel.SolverStatus.Solved, clarabel.SolverStatus.AlmostSolved)


def _masks(problem: QPProblem) -> tuple[Array | None, Array | None, Array | None]:
    """Boolean masks of the finite rows of h, ub and lb (None when absent)."""
    h = None if problem.h is None else np.isfinite(problem.h)
    ub = None if problem.ub is None else np.isfinite(problem.ub)
    lb = None if problem.lb is None else np.isfinite(problem.lb)
    return h, ub, lb


def _signature(problem: QPProblem, masks: tuple[Array | None, ...]) -> tuple[Any, ...]:
    """What must not change for a data update: sizes, finite-row masks, cone sizes."""
    mask_bytes = tuple(None if m is None else m.tobytes() for m in masks)
    cones = tuple(c.F.shape[0] for c in problem.cones)
    return (problem.n, problem.n_eq, mask_bytes, cones)


def _blocks(problem: QPProblem, masks: tuple[Array | None, ...]) -> tuple[Array, Array]:
    """The stacked (M, b) of the conic form, M in Fortran order: the rows that never change
    for a signature (the box's, the cones' zero rows) written here, the rest by
    :func:`_refill`, which an update calls alone."""
    n = problem.n
    h_mask, ub_mask, lb_mask = masks
    n_ub = 0 if problem.ub is None or ub_mask is None else int(ub_mask.sum())
    n_lb = 0 if problem.lb is None or lb_mask is None else int(lb_mask.sum())
    at = problem.A.shape[0] if problem.A is not None and problem.b is not None else 0
    if problem.G is not None and problem.h is not None and h_mask is not None:
        at += int(h_mask.sum())
    n_rows = at + n_ub + n_lb + sum(1 + c.F.shape[0] for c in problem.cones)
    M, b = np.zeros((n_rows, n), order="F"), np.zeros(n_rows)
    eye = np.eye(n)
    if n_ub:
        M[at : at + n_ub] = eye[ub_mask]
    if n_lb:  # -eye, its zeros -0.0 as a stacking of -eye's rows holds them
        M[at + n_ub : at + n_ub + n_lb] = -eye[lb_mask]
    _refill(problem, masks, M, b)
    return M, b


def _refill(problem: QPProblem, masks: tuple[Array | None, ...], M: Array, b: Array) -> None:
    """Write the rows of :func:`_blocks` that change into its (M, b), in place, for a problem
    of the same signature (the box's and cones' zero rows are constant)."""
    h_mask, ub_mask, lb_mask = masks
    at = 0
    if problem.A is not None and problem.b is not None:
        at = problem.A.shape[0]
        M[:at] = problem.A
        b[:at] = problem.b
    if problem.G is not None and problem.h is not None and h_mask is not None:
        every = h_mask.all()  # the usual case: no row to drop, no fancy index
        G, h = (problem.G, problem.h) if every else (problem.G[h_mask], problem.h[h_mask])
        end = at + G.shape[0]
        M[at:end] = G
        b[at:end] = h
        at = end
    if problem.ub is not None and ub_mask is not None:
        end = at + int(ub_mask.sum())
        b[at:end] = problem.ub[ub_mask]
        at = end
    if problem.lb is not None and lb_mask is not None:
        end = at + int(lb_mask.sum())
        b[at:end] = -problem.lb[lb_mask]
        at = end
    for cone in problem.cones:
        k = cone.F.shape[0]
        b[at] = cone.radius
        M[at + 1 : at + 1 + k] = -cone.F
        b[at + 1 : at + 1 + k] = cone.g
        at += 1 + k


def _cones(problem: QPProblem, n_rows: int) -> list[Any]:
    """Clarabel cone list matching :func:`_blocks` (n_rows = total rows)."""
    n_soc = sum(c.F.shape[0] + 1 for c in problem.cones)
    n_nonneg = n_rows - problem.n_eq - n_soc
    cones: list[Any] = []
    if problem.n_eq:
        cones.append(clarabel.ZeroConeT(problem.n_eq))
    if n_nonneg:
        cones.append(clarabel.NonnegativeConeT(n_nonneg))
    cones.extend(clarabel.SecondOrderConeT(c.F.shape[0] + 1) for c in problem.cones)
    return cones


class ClarabelSolver(QPSolver):
    """Clarabel with dense patterns: one setup per signature, then data updates.

    Args:
        **settings: ``clarabel.DefaultSettings`` fields (``tol_feas``, ``max_iter``, ...).
    """

    name = "clarabel"
    supports_cones = True
    warm_start = False

    def __init__(self, **settings: object) -> None:
        super().__init__()
        self.options = merge_options(self.name, DEFAULTS, settings, _VALID)
        self._solver: Any = None
        self._signature: tuple[Any, ...] = ()
        # the set-up's stacked data (M Fortran-ordered), refilled in place by an update (the
        # signature fixes which rows it holds), and P's values in CSC order
        self._M: Array = np.zeros((0, 0), order="F")
        self._b: Array = np.zeros(0)
        self._triu_flat: Array = np.empty(0, int)
        self._Px: Array = np.empty(0)

    def reset(self) -> None:
        """Drop the Clarabel solver; the next solve runs a full setup."""
        self._solver = None

    def _settings(self) -> Any:
        settings = clarabel.DefaultSettings()
        for key, value in self.options.items():
            setattr(settings, key, value)
        return settings

    def _load(self, problem: QPProblem) -> Any:
        """Set up (new signature) or update the data (same signature)."""
        masks = _masks(problem)
        signature = _signature(problem, masks)
        self._reused = self._solver is not None and signature == self._signature
        if not self._reused:
            M, b = _blocks(problem, masks)
            self._signature = signature
            P, (rows, cols) = dense_triu_csc(problem.P)
            self._triu_flat, self._Px = rows * problem.n + cols, np.empty(rows.shape[0])
            self._M, self._b = M, b
            A = dense_csc(M.ravel(order="F"), M.shape[0], M.shape[1])
            cones = _cones(problem, M.shape[0])
            self._solver = clarabel.DefaultSolver(P, problem.q, A, b, cones, self._settings())
        else:
            _refill(problem, masks, self._M, self._b)
            # P's upper triangle in CSC order (P[rows, cols]) into the buffer kept for it
            np.take(problem.P, self._triu_flat, out=self._Px)
            self._solver.update(P=self._Px, q=problem.q, A=self._M.ravel(order="F"), b=self._b)
        return self._solver

    def _attempt(self, problem: QPProblem) -> Attempt:
        """The data update (setup time) and the solve (solve time); x a list."""
        t0 = time.perf_counter()
        solver = self._load(problem)
        t1 = time.perf_counter()
        result = solver.solve()
        t2 = time.perf_counter()
        # AlmostSolved (met the reduced tolerances) counts as found: the status says so, and
        # QPSolution.residual lets the caller refuse it (the QP controller does above 1e-6 mm).
        status = result.status  # each read makes a new object
        ok = status in _FOUND
        x = result.x if ok else None
        return ok, str(status), int(result.iterations), t1 - t0, t2 - t1, x
