"""Any backend of qpsolvers, by name (``"qpsolvers:<backend>"``). Stateless.

Each call builds a ``qpsolvers.Problem`` and calls ``qpsolvers.solve_problem``, which sets the
backend up from scratch: no update, no warm start. It is the reference path the native
adapters are measured against, and the way to reach backends qpucm has no native adapter
for (quadprog, piqp, highs, ...).

Default settings per backend, chosen to match the native adapters so that comparisons are
fair (override through ``make_solver("qpsolvers:osqp", eps_abs=...)``):

* proxqp: ``eps_abs = 1e-9``, ``eps_rel = 0``, duality-gap check at 1e-9 (qpsolvers calls
  ``proxqp.dense.solve``, which takes no ``eps_primal_inf``);
* osqp: ``eps_abs = eps_rel = 1e-5``, ``polishing = True``, ``polish_refine_iter = 5``,
  ``adaptive_rho_interval = 25``, ``check_termination = 10``, ``max_iter = 20000``;
* daqp: ``primal_tol = 1e-9``;
* clarabel: ``tol_feas = tol_gap_abs = tol_gap_rel = 1e-10``;
* any other backend: its own defaults (through qpsolvers).

Timing: ``solve_time_s`` is qpsolvers' own ``solve_time`` (the backend call);
``setup_time_s`` is everything else in the call (building the Problem, qpsolvers' conversion
and the backend setup), so their sum is the wall time of the call.
"""

from __future__ import annotations

import contextlib
import time
import warnings
from typing import Any

import qpsolvers

from qpucm.solvers.problem import Attempt, QPProblem, QPSolver, quiet_stdout
from qpucm.solvers.tolerances import TOLERANCES

BACKEND_DEFAULTS = TOLERANCES  # the native adapters' values: a like-for-like comparison
_BACKEND_ERRORS = (qpsolvers.QPError, ValueError, TypeError, ArithmeticError, RuntimeError)


def _report(found: bool, extras: dict[str, Any], texts: dict[Any, str]) -> tuple[str, int]:
    """(status, iterations) from a qpsolvers Solution's extras: the backend's status string
    when qpsolvers passes it on, else found/not found, and its iteration count, -1 if the
    backend hides it. ``texts`` keeps the strings of the statuses seen (one backend's: an
    enum's ``name`` is a slow property of pybind11's)."""
    if not extras:  # a backend that passes nothing on (daqp): no lookups
        return ("found" if found else "not found"), -1
    info = extras.get("info")
    status = extras.get("status", getattr(info, "status", None))
    iterations = -1
    for attr in ("iter", "iterations", "iter_count"):
        value = getattr(info, attr, None)
        if isinstance(value, int):
            iterations = value
            break
    if status is None:
        return ("found" if found else "not found"), iterations
    try:
        return texts[status], iterations
    except (KeyError, TypeError):  # not seen yet, or not a key
        text = str(getattr(status, "name", status))
    with contextlib.suppress(TypeError):
        texts[status] = text
    return text, iterations


class QpsolversSolver(QPSolver):
    """One qpsolvers backend, called through ``qpsolvers.solve_problem`` every time.

    Args:
        backend: a name in ``qpsolvers.available_solvers``.
        **settings: passed to the backend by qpsolvers (unchecked here; a bad one makes
            the solve fail with found=False and the error as status).
    """

    supports_cones = False
    warm_start = False

    def __init__(self, backend: str, **settings: object) -> None:
        super().__init__()
        self.backend = backend
        self.name = f"qpsolvers:{backend}"
        self.options = {**BACKEND_DEFAULTS.get(backend, {}), **settings}
        self._texts: dict[Any, str] = {}  # the statuses' strings (_report)

    def reset(self) -> None:
        """Nothing to forget: every call sets the backend up from scratch."""

    def _attempt(self, problem: QPProblem) -> Attempt:
        """One ``solve_problem`` (see the module for its times); a backend's error is a
        failure with the error as status."""
        p = problem
        t0 = time.perf_counter()
        qp = qpsolvers.Problem(p.P, p.q, p.G, p.h, p.A, p.b, p.lb, p.ub)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                options: dict[str, Any] = self.options
                with quiet_stdout():
                    result = qpsolvers.solve_problem(qp, solver=self.backend, **options)
        except _BACKEND_ERRORS as exc:
            wall = time.perf_counter() - t0
            return False, f"{type(exc).__name__}: {exc}", -1, wall, 0.0, None
        wall = time.perf_counter() - t0
        solve_time = float(result.solve_time or 0.0)
        x = result.x
        found = bool(result.found) and x is not None
        status, iterations = _report(found, result.extras, self._texts)
        setup = wall - solve_time if wall > solve_time else 0.0
        return found, status, iterations, setup, solve_time, x if found else None
