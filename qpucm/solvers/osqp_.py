"""Native OSQP (1.x API) backend: set up once, then update and warm start.

OSQP solves ``min 1/2 x'Px + q'x  s.t.  l <= M x <= u``. We stack::

    M = [A; G; I]      l = [b; -inf; lb]      u = [b; h; ub]

(the identity rows only when there is a box). Both ``P`` (upper triangle) and ``M`` are
passed as CSC matrices with a *dense* sparsity pattern, explicit zeros included, so that
every later step only overwrites their values (``update(Px=..., Ax=...)``): the KKT
structure never changes and OSQP never re-runs its symbolic setup. ``M`` lives in a
Fortran-ordered buffer whose flat view is exactly the CSC value array, so an update is a
block copy of A and G into the buffer, with no stacking. OSQP then warm starts from its
previous primal/dual iterate (``warm_starting``).

Default settings (override through ``make_solver("osqp", **settings)``):

* ``eps_abs = 1e-5``, ``eps_rel = 1e-5`` with ``polishing = True`` and
  ``polish_refine_iter = 5``: ADMM only has to find the active set, then polishing solves
  the reduced KKT system exactly, so the residual is ~1e-15 (polishing succeeded on every
  factory problem and every step of the control sequence). Should polishing fail, the
  iterations continue, warm, to ``refine_eps = 1e-9`` (see :class:`OSQPSolver`); OSQP also
  skips polishing when no row is active (and prints "Polishing not needed" to stdout,
  even with ``verbose = False``), where the same refinement applies. Tighter ADMM
  tolerances (1e-6) cost ~1.5x the time for no gain once polished.
* ``adaptive_rho_interval = 25``, ``check_termination = 10``, ``max_iter = 20000``,
  ``verbose = False``: fewer iterations on warm-started steps than OSQP's 50 / 25.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import osqp

from qpucm.solvers.problem import (
    Array,
    Attempt,
    QPProblem,
    QPSolver,
    dense_csc,
    dense_triu_csc,
    merge_options,
    quiet_stdout,
)
from qpucm.solvers.tolerances import TOLERANCES

DEFAULTS: dict[str, object] = {**TOLERANCES["osqp"], "verbose": False}
_VALID = {
    k for k in osqp.OSQP().ext.OSQPSettings.__dict__ if not k.startswith("_") and k != "device"
} | {"solver_type"}
_SOLVED = osqp.SolverStatus.OSQP_SOLVED
#: The status texts by status value, as OSQP gave them (a getter's string costs a visible
#: share of a solve's Python; the text of a value never changes).
_TEXTS: dict[int, str] = {}
_INFTY = 1e30  # OSQP_INFTY: OSQP treats bounds beyond it as infinite
_EXT_API = ("update_data_vec", "update_data_mat", "solve", "info", "solution")


class OSQPSolver(QPSolver):
    """OSQP with a fixed dense pattern: one setup per dimension signature, then updates.

    Args:
        warm_start: start each solve from the previous primal/dual iterate.
        fast_path: after the (public) setup, update and solve through the compiled solver
            object behind ``osqp.OSQP`` (its ``_solver`` attribute in osqp 1.x). The Python
            wrapper's ``update`` and ``solve`` do more work per call (clipping
            copies, a derivative cache, an info namespace); the data and the results are the
            same. Falls back to the public API when the attribute is missing.
        refine_eps: when polishing is on but did not happen (OSQP skips it when no
            constraint is active, or it failed), continue ADMM from where it stopped down
            to this ``eps_abs = eps_rel`` so that x is accurate anyway; None to disable.
        **settings: OSQP settings (``eps_abs``, ``polishing``, ``rho``, ...).
    """

    name = "osqp"

    def __init__(
        self,
        warm_start: bool = True,
        fast_path: bool = True,
        refine_eps: float | None = 1e-9,
        **settings: object,
    ) -> None:
        super().__init__()
        self.warm_start = warm_start
        self.fast_path = fast_path
        self.refine_eps = refine_eps
        self.options = merge_options(self.name, DEFAULTS, settings, _VALID)
        self._solver: osqp.OSQP | None = None
        self._ext: Any = None  # the compiled solver when fast_path, else None
        self._signature: tuple[int, int, int, bool] = (0, 0, 0, False)
        self._M: Array = np.empty((0, 0), order="F")
        self._l: Array = np.empty(0)
        self._u: Array = np.empty(0)
        self._triu_flat: Array = np.empty(0, int)  # P's upper triangle, CSC order, in P.flat
        self._Px: Array = np.empty(0)  # P's values in CSC order, refilled at each update
        self._Ax: Array = np.empty(0)  # the flat (CSC value) view of M

    def reset(self) -> None:
        """Drop the OSQP workspace; the next solve runs a full setup and starts cold."""
        self._solver = None
        self._ext = None

    def _fill(self, problem: QPProblem) -> None:
        """Copy A, G, b, h and the box into the stacked buffers (M, l, u), clipped to
        OSQP's infinity (1e30) as its Python wrapper would."""
        n_eq, n_in = problem.n_eq, problem.n_in
        end = n_eq + n_in
        if n_eq:
            self._M[:n_eq] = problem.A
            self._l[:n_eq] = problem.b
            self._u[:n_eq] = problem.b
        if n_in:
            self._M[n_eq:end] = problem.G
            self._u[n_eq:end] = problem.h
        if problem.lb is not None:
            self._l[end:] = problem.lb
        if problem.ub is not None:
            self._u[end:] = problem.ub
        np.maximum(self._l, -_INFTY, out=self._l)
        np.minimum(self._u, _INFTY, out=self._u)

    def _setup(self, problem: QPProblem) -> None:
        """Allocate the buffers for a new signature and run OSQP's full setup."""
        n, n_eq, n_in, has_box = self._signature
        m = n_eq + n_in + (n if has_box else 0)
        self._M = np.zeros((m, n), order="F")
        if has_box:
            self._M[n_eq + n_in :] = np.eye(n)
        self._l = np.full(m, -_INFTY)
        self._u = np.full(m, _INFTY)
        self._fill(problem)
        P, (rows, cols) = dense_triu_csc(problem.P)
        self._triu_flat = rows * n + cols
        self._Px = np.empty(rows.shape[0])
        self._Ax = self._M.ravel(order="F")  # a view: M is Fortran-ordered
        M = dense_csc(self._Ax, m, n)
        solver = osqp.OSQP()
        settings = {**self.options, "warm_starting": self.warm_start}
        solver.setup(P, problem.q, M, self._l, self._u, **settings)
        self._solver = solver
        ext = getattr(solver, "_solver", None) if self.fast_path else None
        self._ext = ext if all(hasattr(ext, a) for a in _EXT_API) else None

    def _update(self, problem: QPProblem) -> None:
        """Overwrite q, l, u and the values of P and M (same pattern)."""
        self._fill(problem)
        # P's upper triangle gathered into a buffer kept between solves (take on the flat
        # view, C order: P[rows, cols]'s values, without a fancy index's allocations)
        Px, Ax = self._Px, self._Ax
        np.take(problem.P, self._triu_flat, out=Px)
        if self._ext is not None:
            self._ext.update_data_vec(q=problem.q, l=self._l, u=self._u)
            self._ext.update_data_mat(P_x=Px, P_i=None, A_x=Ax, A_i=None)
        elif self._solver is not None:
            # a copy: the wrapper may keep what it is given, and Px is refilled next time
            self._solver.update(q=problem.q, l=self._l, u=self._u, Px=Px.copy(), Ax=Ax)

    def _load(self, problem: QPProblem) -> None:
        """Setup (new signature) or update the values (same signature)."""
        signature = (problem.n, problem.n_eq, problem.n_in, problem.has_box)
        self._reused = self._solver is not None and signature == self._signature
        if self._reused:
            self._update(problem)
        else:
            self._signature = signature
            self._setup(problem)

    def _run(self) -> tuple[Any, Any]:
        """Solve; returns (info, x) where info has status, status_val and iter."""
        if self._ext is not None:
            with quiet_stdout():
                self._ext.solve()
            return self._ext.info, self._ext.solution.x
        with quiet_stdout():
            result = self._solver.solve(raise_error=False)  # type: ignore[union-attr]
        return result.info, result.x

    def _refine(self) -> tuple[Any, Any, int]:
        """Continue ADMM to ``refine_eps`` (warm) after a solve that was not polished;
        returns (info, x, iterations of the first pass)."""
        info, x = self._run()
        first = int(info.iter)
        polished = info.status_polish == 1 or not self.options.get("polishing")
        if info.status_val != _SOLVED or polished or self.refine_eps is None:
            return info, x, 0
        solver = self._solver
        if solver is None:
            return info, x, 0
        eps = (self.options["eps_abs"], self.options["eps_rel"])
        solver.update_settings(eps_abs=self.refine_eps, eps_rel=self.refine_eps)
        info, x = self._run()
        solver.update_settings(eps_abs=eps[0], eps_rel=eps[1])
        return info, x, first

    def _attempt(self, problem: QPProblem) -> Attempt:
        """The data loaded, the solve and its refinement: their window is the time (setup:
        the load; solve: the rest, the solution read included)."""
        t0 = time.perf_counter()
        self._load(problem)
        t1 = time.perf_counter()
        info, x, extra = self._refine()
        t2 = time.perf_counter()
        val = info.status_val
        ok = val == _SOLVED
        text = _TEXTS.get(val)
        if text is None:
            text = _TEXTS[val] = str(info.status)
        return ok, text, int(info.iter) + extra, t1 - t0, t2 - t1, x if ok else None
