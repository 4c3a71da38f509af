"""Native ProxQP (proxsuite dense) backend, warm-started between calls.

ProxQP solves ``min 1/2 x'Hx + g'x  s.t.  A x = b,  l <= C x <= u,  l_box <= x <= u_box``.
Our ``G x <= h`` becomes ``-inf <= G x <= h`` and the box goes to ProxQP's own box
constraints. One ``proxqp.dense.QP`` is built per dimension signature
``(n, m_eq, m_in, has_box)``; later calls ``update`` its data and solve from the previous
primal/dual solution (``WARM_START_WITH_PREVIOUS_RESULT``).

Default settings (override any through ``make_solver("proxqp", **settings)``):

* ``eps_abs = 1e-9``, ``eps_rel = 0``: ProxQP's own default (1e-5) let a barrier row be
  crossed by ~0.5 mm in a probe; at 1e-9 the residual stays below 1e-8 on O(1) rows for a
  few extra (cheap, warm-started) iterations.
* ``check_duality_gap = True``, ``eps_duality_gap_abs = 1e-9``, ``eps_duality_gap_rel = 0``:
  without the gap test ProxQP can stop with primal and dual residuals at 1e-10 yet an
  active bound 2e-5 away from its value (complementarity not reached).
* ``eps_primal_inf = 1e-6`` (ProxQP: 1e-4): with the tight ``eps_abs``, the default let
  ProxQP declare 3 of 2,000 feasible control-loop problems primal infeasible; 1e-6 keeps
  real infeasibility detected in ~10 iterations (1e-8 can take ``max_iter``).
* ``max_iter = 10000``, ``verbose = False``.
* ``update_preconditioner = False`` (keyword of this adapter): keep the preconditioner of
  the first solve, as the data change slowly from step to step.
"""

from __future__ import annotations

import time

import numpy as np
from proxsuite import proxqp

from qpucm.solvers.problem import Array, Attempt, QPProblem, QPSolver, merge_options
from qpucm.solvers.tolerances import TOLERANCES

DEFAULTS: dict[str, object] = {
    **TOLERANCES["proxqp"],
    "eps_primal_inf": 1e-6,
    "max_iter": 10000,
    "verbose": False,
}
_VALID = {k for k in dir(proxqp.Settings()) if not k.startswith("_")}
_SOLVED = proxqp.QPSolverOutput.PROXQP_SOLVED
#: The statuses' names (an enum's ``name`` is a slow property of pybind11's).
_NAMES: dict[object, str] = {v: k for k, v in proxqp.QPSolverOutput.__members__.items()}
_SOLVED_NAME = _NAMES[_SOLVED]


class ProxQPSolver(QPSolver):
    """proxsuite's dense ProxQP, built once per dimension signature, then updated.

    Args:
        warm_start: start each solve from the previous primal/dual solution.
        update_preconditioner: recompute the preconditioner at every update.
        **settings: ``proxqp.Settings`` fields (``eps_abs``, ``max_iter``, ...).
    """

    name = "proxqp"

    def __init__(
        self, warm_start: bool = True, update_preconditioner: bool = False, **settings: object
    ) -> None:
        super().__init__()
        self.warm_start = warm_start
        self.update_preconditioner = update_preconditioner
        self.options = merge_options(self.name, DEFAULTS, settings, _VALID)
        self._qp: proxqp.dense.QP | None = None
        self._signature: tuple[int, int, int, bool] = (0, 0, 0, False)
        self._l_in: Array = np.empty(0)
        self._box_inf: tuple[Array, Array] = (np.empty(0), np.empty(0))

    def reset(self) -> None:
        """Drop the ProxQP instance; the next solve rebuilds it and starts cold."""
        self._qp = None

    def _build(self, problem: QPProblem) -> proxqp.dense.QP:
        """A fresh ProxQP instance for the problem's dimensions, with our settings."""
        n, n_eq, n_in, has_box = self._signature
        qp = proxqp.dense.QP(n, n_eq, n_in, has_box)
        for key, value in self.options.items():
            setattr(qp.settings, key, value)
        qp.settings.initial_guess = (
            proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            if self.warm_start
            else proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS
        )
        self._l_in = np.full(n_in, -np.inf)
        self._box_inf = (np.full(n, -np.inf), np.full(n, np.inf))
        return qp

    def _box(self, problem: QPProblem) -> tuple[Array | None, Array | None]:
        """(l_box, u_box) for ProxQP: None without a box, +-inf for a missing side."""
        if not problem.has_box:
            return None, None
        lb = self._box_inf[0] if problem.lb is None else problem.lb
        ub = self._box_inf[1] if problem.ub is None else problem.ub
        return lb, ub

    def _load(self, problem: QPProblem) -> proxqp.dense.QP:
        """Init (new signature) or update (same signature) the ProxQP data."""
        signature = (problem.n, problem.n_eq, problem.n_in, problem.has_box)
        qp = self._qp
        rebuild = qp is None or signature != self._signature
        self._reused = not rebuild
        if qp is None or rebuild:
            self._signature = signature
            qp = self._qp = self._build(problem)
        l_in = self._l_in if problem.n_in else None
        l_box, u_box = self._box(problem)
        p = problem
        if rebuild:
            qp.init(p.P, p.q, p.A, p.b, p.G, l_in, p.h, l_box, u_box)
        else:
            qp.update(p.P, p.q, p.A, p.b, p.G, l_in, p.h, l_box, u_box, self.update_preconditioner)
        return qp

    def _attempt(self, problem: QPProblem) -> Attempt:
        """The update (setup time) and the solve (solve time); x a view on ProxQP's memory."""
        t0 = time.perf_counter()
        qp = self._load(problem)
        t1 = time.perf_counter()
        qp.solve()
        t2 = time.perf_counter()
        results = qp.results  # each read of a proxsuite attribute makes a new Python object
        info = results.info
        status = info.status
        ok = status == _SOLVED
        name = _SOLVED_NAME if ok else (_NAMES.get(status) or status.name)
        return ok, name, info.iter, t1 - t0, t2 - t1, results.x if ok else None
