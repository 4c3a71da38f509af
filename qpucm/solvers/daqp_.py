"""Native DAQP backend (dual active-set), warm started from the previous active set.

DAQP solves ``min 1/2 x'Hx + f'x  s.t.  blower <= [I; A_tot] x <= bupper`` where the first
``n`` rows (when there is a box) are simple bounds and ``sense`` marks equalities (5). We
stack ``A_tot = [A; G]``, ``bupper = [ub; b; h]``, ``blower = [lb; b; -inf]`` into buffers
allocated once per dimension signature.

With ``warm_start=True`` (default) a ``daqp.Model`` workspace is set up once and later
calls ``update`` its data; DAQP then starts from the previous solve's working set. With
``warm_start=False`` every call is the stateless ``daqp.solve``.

Default settings (override through ``make_solver("daqp", **settings)``):

* ``primal_tol = 1e-9`` (DAQP's default is 1e-6): a constraint counts as satisfied when
  violated by less than this, so it bounds the residual of inactive rows. Active rows hold
  to machine precision.
* other settings at DAQP's defaults (``eps_prox = -1e-6``: regularise a singular H
  automatically; ``iter_limit = 10000``).
"""

from __future__ import annotations

import time
from typing import Any

import daqp
import numpy as np

from qpucm.solvers.problem import Array, QPProblem, QPSolution, QPSolver, merge_options
from qpucm.solvers.tolerances import TOLERANCES

DEFAULTS: dict[str, object] = dict(TOLERANCES["daqp"])
_VALID = set(daqp.Model().settings)
EXIT_FLAGS = {
    2: "SOFT_OPTIMAL",
    1: "OPTIMAL",
    -1: "INFEASIBLE",
    -2: "CYCLE",
    -3: "UNBOUNDED",
    -4: "ITERLIMIT",
    -5: "NONCONVEX",
    -6: "OVERDETERMINED_INITIAL",
    -7: "TIMELIMIT",
    -8: "UNSUPPORTED",
}
_EQUALITY = 5  # DAQP sense flags: ACTIVE (1) | IMMUTABLE (4)


def exit_status(flag: int) -> str:
    """DAQP's exit flag as a status string, e.g. ``"OPTIMAL"`` or ``"INFEASIBLE"``."""
    return EXIT_FLAGS.get(flag, f"EXIT_{flag}")


class DAQPSolver(QPSolver):
    """DAQP on stacked buffers; a persistent ``daqp.Model`` when warm starting.

    Args:
        warm_start: keep a ``daqp.Model`` and start from the previous working set.
        **settings: DAQP settings (``primal_tol``, ``iter_limit``, ``eps_prox``, ...).
    """

    name = "daqp"

    def __init__(self, warm_start: bool = True, **settings: object) -> None:
        super().__init__()
        self.warm_start = warm_start
        self.options = merge_options(self.name, DEFAULTS, settings, _VALID)
        self._model: Any = None
        self._signature: tuple[int, int, int, bool] = (-1, 0, 0, False)
        self._A: Array = np.empty((0, 0))
        self._upper: Array = np.empty(0)
        self._lower: Array = np.empty(0)
        self._sense: Any = np.empty(0, dtype=np.intc)
        self._last: tuple[Array, ...] = ()  # (H, f, A, upper, lower) of the last solve

    def reset(self) -> None:
        """Drop the DAQP workspace; the next solve sets it up again and starts cold."""
        self._model = None

    def _allocate(self) -> None:
        """Buffers for the current signature (bounds rows first, then A, then G)."""
        n, n_eq, n_in, has_box = self._signature
        n_box = n if has_box else 0
        m = n_box + n_eq + n_in
        self._A = np.zeros((n_eq + n_in, n))
        self._upper = np.full(m, np.inf)
        self._lower = np.full(m, -np.inf)
        self._sense = np.zeros(m, dtype=np.intc)
        self._sense[n_box : n_box + n_eq] = _EQUALITY

    def _fill(self, problem: QPProblem) -> None:
        """Copy the problem's rows into the stacked buffers."""
        n_eq, n_in = problem.n_eq, problem.n_in
        n_box = problem.n if problem.has_box else 0
        if problem.lb is not None:
            self._lower[:n_box] = problem.lb
        if problem.ub is not None:
            self._upper[:n_box] = problem.ub
        if n_eq:
            self._A[:n_eq] = problem.A
            self._upper[n_box : n_box + n_eq] = problem.b
            self._lower[n_box : n_box + n_eq] = problem.b
        if n_in:
            self._A[n_eq:] = problem.G
            self._upper[n_box + n_eq :] = problem.h

    def _load(self, problem: QPProblem) -> bool:
        """Fill the buffers; set up or update the Model. True if the data were accepted."""
        signature = (problem.n, problem.n_eq, problem.n_in, problem.has_box)
        fresh = signature != self._signature
        if fresh:
            self._signature = signature
            self._allocate()
        self._fill(problem)
        if not self.warm_start:
            return True
        P, q = problem.P, problem.q
        self._reused = self._model is not None and not fresh
        if not self._reused:
            self._model = daqp.Model()
            self._model.settings = self.options
            flag, _ = self._model.setup(P, q, self._A, self._upper, self._lower, self._sense)
        else:
            flag = self._update(P, q)
        self._last = (P.copy(), q.copy(), self._A.copy(), self._upper.copy(), self._lower.copy())
        return bool(flag >= 0)

    def _update(self, P: Array, q: Array) -> int:
        """Update what changed since the last solve: everything when H or A did; otherwise
        the linear term and the bounds (a refinement changes f alone, a correction the
        bounds), so that DAQP keeps its factorisation, as the compiled step does."""
        H0, f0, A0, u0, l0 = self._last
        # DAQP cannot update empty arrays: leave them out
        A = self._A if self._A.shape[0] else None
        upper = self._upper if self._upper.shape[0] else None
        lower = self._lower if self._lower.shape[0] else None
        if not (np.array_equal(P, H0) and np.array_equal(self._A, A0)):
            return int(self._model.update(H=P, f=q, A=A, bupper=upper, blower=lower))
        bounds = not (np.array_equal(self._upper, u0) and np.array_equal(self._lower, l0))
        if bounds:
            return int(self._model.update(f=q, bupper=upper, blower=lower))
        if not np.array_equal(q, f0):
            return int(self._model.update(f=q))
        return 0

    def _call(self, problem: QPProblem) -> tuple[Array, int, dict[str, Any]]:
        """The DAQP call proper: (x, exitflag, info)."""
        if self.warm_start:
            x, _, flag, info = self._model.solve()
        else:
            x, _, flag, info = daqp.solve(
                problem.P,
                problem.q,
                self._A,
                self._upper,
                self._lower,
                self._sense,
                **self.options,
            )
        return x, int(flag), info

    def _solve(self, problem: QPProblem) -> QPSolution:
        t0 = time.perf_counter()
        accepted = self._load(problem)
        t1 = time.perf_counter()
        if not accepted:
            return QPSolution.from_backend(problem, None, False, "SETUP_FAILED", 0, (t1 - t0, 0.0))
        x, flag, info = self._call(problem)
        t2 = time.perf_counter()
        ok = flag > 0
        return QPSolution.from_backend(
            problem,
            np.array(x) if ok else None,
            ok,
            exit_status(flag),
            int(info.get("iterations", -1)),
            (t1 - t0, t2 - t1),
        )
