"""Native DAQP backend (dual active-set), warm started from the previous working set.

DAQP solves ``min 1/2 x'Hx + f'x  s.t.  blower <= [I; A_tot] x <= bupper`` where the first
``n`` rows (when there is a box) are simple bounds and ``sense`` marks equalities (5). We
stack ``A_tot = [A; G]``, ``bupper = [ub; b; h]``, ``blower = [lb; b; -inf]`` into buffers
allocated once per dimension signature, with ``H`` and ``f`` copied beside them: DAQP's C
workspace points into these (:class:`qpucm.kernels.daqp_c.Workspace`), and every call to
DAQP is one of :mod:`qpucm.kernels.daqp_c`'s, the functions the compiled step's kernels call,
here called from Python.

With ``warm_start=True`` (default) the workspace is set up once and later solves update what
changed since the last one: everything when H or A did; else the bounds and f; else f alone;
nothing when nothing did. DAQP then starts from the previous working set. With
``warm_start=False`` every solve sets a fresh workspace up as ``daqp.solve`` does, solves it
and frees it: each solve starts cold. The solutions, flags and iterations are those of
``daqp.Model`` (warm) and of ``daqp.solve`` (cold) exactly (==)
(``tests/test_solvers_daqp.py``).

Default settings (override through ``make_solver("daqp", **settings)``; the names are
:data:`qpucm.kernels.daqp_c.SETTINGS` but the soft constraints' weights):

* ``primal_tol = 1e-9`` (DAQP's default is 1e-6): a constraint counts as satisfied when
  violated by less than this, so it bounds the residual of inactive rows. Active rows hold
  to machine precision.
* other settings at DAQP's defaults (``eps_prox = -1e-6``: regularise a singular H
  automatically; ``iter_limit = 10000``).
"""

from __future__ import annotations

import time

import numpy as np

from qpucm.exceptions import ConfigError, SolverUnavailable
from qpucm.kernels import daqp_c
from qpucm.solvers.problem import Array, QPProblem, QPSolution, QPSolver, merge_options
from qpucm.solvers.tolerances import TOLERANCES

DEFAULTS: dict[str, object] = dict(TOLERANCES["daqp"])
#: The settings the bridge sets: any of them may be given.
VALID = {n for n, _, _ in daqp_c.SETTINGS} - set(daqp_c.UNSUPPORTED_SETTINGS)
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


def _checked(settings: dict[str, object]) -> dict[str, object]:
    """The defaults with the caller's DAQP ``settings``, each one the bridge sets to a number.

    Raises:
        ConfigError: naming the setting (``solver.<name>``) and what is allowed.
    """
    for key in daqp_c.UNSUPPORTED_SETTINGS:
        if key in settings:
            raise ConfigError(
                f"solver.{key}",
                f"'daqp' does not set {key} (the soft constraints' weights, which qpucm never "
                f"uses); valid: {', '.join(sorted(VALID))}",
            )
    options = merge_options("daqp", DEFAULTS, settings, VALID)
    for key, value in settings.items():
        try:
            float(value)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            raise ConfigError(f"solver.{key}", f"must be a number, got {value!r}") from None
    return options


class DAQPSolver(QPSolver):
    """DAQP on stacked buffers, through :mod:`qpucm.kernels.daqp_c`; one persistent C
    workspace when warm starting.

    Args:
        warm_start: keep the workspace and start from the previous working set.
        **settings: DAQP settings (``primal_tol``, ``iter_limit``, ``eps_prox``, ...).

    Raises:
        SolverUnavailable: when the bridge cannot run here (:func:`unavailable` says why).
        ConfigError: on a setting it does not set, or one that is not a number.
    """

    name = "daqp"

    def __init__(self, warm_start: bool = True, **settings: object) -> None:
        super().__init__()
        why = self.unavailable()
        if why:
            from qpucm.solvers import available_solvers, install_hint

            raise SolverUnavailable(self.name, why, available_solvers(), install_hint(self.name))
        self.warm_start = warm_start
        self.options = _checked(settings)
        self._ws: daqp_c.Workspace | None = None
        self._signature: tuple[int, int, int, bool] = (-1, 0, 0, False)
        self._H: Array = np.empty((0, 0))
        self._f: Array = np.empty(0)
        self._x: Array = np.empty(0)
        self._A: Array = np.empty((0, 0))
        self._upper: Array = np.empty(0)
        self._lower: Array = np.empty(0)
        self._last: tuple[Array, Array, Array] = (self._A, self._upper, self._lower)

    @staticmethod
    def unavailable() -> str:
        """Why DAQP cannot run here ("" when it can): :func:`qpucm.kernels.daqp_c.availability`."""
        return daqp_c.availability()

    def reset(self) -> None:
        """Free the C workspace; the next solve sets it up again and starts cold."""
        if self._ws is not None:
            self._ws.drop()

    def _allocate(self) -> None:
        """Buffers and a workspace for the current signature (bounds rows first, then A,
        then G); the previous workspace is freed."""
        self.reset()
        n, n_eq, n_in, has_box = self._signature
        n_box = n if has_box else 0
        m = n_box + n_eq + n_in
        self._H, self._f, self._x = np.zeros((n, n)), np.zeros(n), np.zeros(n)
        self._A = np.zeros((n_eq + n_in, n))
        self._upper = np.full(m, np.inf)
        self._lower = np.full(m, -np.inf)
        sense = np.zeros(m, dtype=np.intc)
        sense[n_box : n_box + n_eq] = _EQUALITY
        self._ws = daqp_c.Workspace(
            self._H, self._f, self._A, self._upper, self._lower, sense, self._x, n_box,
            self.options,
        )  # fmt: skip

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

    def _load(self, problem: QPProblem, ws: daqp_c.Workspace) -> int:
        """Fill the buffers; set up or update the workspace: DAQP's flag (< 0: refused)."""
        P, q = problem.P, problem.q
        if not self.warm_start:
            self._fill(problem)
            self._H[:], self._f[:] = P, q
            return ws.setup(daqp_c.INIT_STATELESS)
        self._reused = ws.set_up
        # what changed, read before the buffers take the new data (H and f are the last's)
        H_same, f_same = np.array_equal(P, self._H), np.array_equal(q, self._f)
        self._fill(problem)
        self._H[:], self._f[:] = P, q
        A0, u0, l0 = self._last
        self._last = (self._A.copy(), self._upper.copy(), self._lower.copy())
        if not self._reused:
            return ws.setup(daqp_c.INIT_MODEL)
        # everything when H or A changed; otherwise the linear term and the bounds (a
        # refinement changes f alone, a correction the bounds), so that DAQP keeps its
        # factorisation, as the compiled step does
        if not (H_same and np.array_equal(self._A, A0)):
            return ws.update(daqp_c.ALL)
        if not (np.array_equal(self._upper, u0) and np.array_equal(self._lower, l0)):
            return ws.update(daqp_c.BOUNDS)
        return 0 if f_same else ws.update(daqp_c.F_ONLY)

    def _solve(self, problem: QPProblem) -> QPSolution:
        t0 = time.perf_counter()
        signature = (problem.n, problem.n_eq, problem.n_in, problem.has_box)
        if signature != self._signature:
            self._signature = signature
            self._allocate()
        ws = self._ws
        assert ws is not None
        flag = self._load(problem, ws)
        t1 = time.perf_counter()
        if flag < 0:  # a stateless setup's flag is daqp.solve's exit flag
            status = exit_status(flag) if not self.warm_start else "SETUP_FAILED"
            return QPSolution.from_backend(problem, None, False, status, 0, (t1 - t0, 0.0))
        flag = ws.solve_once()
        t2 = time.perf_counter()
        if not self.warm_start:
            ws.drop()
        ok = flag > 0
        return QPSolution.from_backend(
            problem,
            np.array(self._x) if ok else None,
            ok,
            exit_status(flag),
            ws.iterations,
            (t1 - t0, t2 - t1),
        )
