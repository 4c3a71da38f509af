"""The QP every solver backend takes, the solution it returns, and the solver interface.

The problem is written with the textbook letters of qpsolvers::

    minimise    1/2 x' P x + q' x
    subject to  G x <= h            (inequalities, m_in rows)
                A x == b            (equalities, m_eq rows)
                lb <= x <= ub       (box, either side may be None or hold +-inf)
                ||F_i x + g_i|| <= radius_i   (second-order cones, clarabel only)

``x`` (shape (n,)) is whatever the caller chose: joint velocities in rad/s or m/s, plus
slack variables. Units of each row are the caller's; solvers see plain numbers, so rows
should be scaled to O(1) so that the tolerances of :mod:`qpucm.solvers` (about 1e-9
absolute) are far below the margins that matter.

Arrays are used as given (no copies) when they are C-contiguous float64 ndarrays; anything
else (lists, int arrays) is converted once, when the problem is built.
"""

from __future__ import annotations

import functools
import math
import os
import sys
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from qpucm.exceptions import ConfigError
from qpucm.geometry.se3 import Array
from qpucm.kernels.inside_qp import row_violation
from qpucm.kernels.linalg import kernel_array


class quiet_stdout:  # noqa: N801 - used as a function: ``with quiet_stdout(): ...``
    """Silence file descriptor 1 around a backend call: OSQP's C code prints "Polishing not
    needed ..." to stdout even with ``verbose=False``, which would corrupt ``--json -``.

    A class rather than a generator context manager: it runs around every OSQP solve, and
    the generator's machinery costs more than the four system calls."""

    __slots__ = ("_saved",)

    def __enter__(self) -> None:
        sys.stdout.flush()
        # a fresh copy of fd 1 at each call: whoever owns fd 1 now (a test's capture) gets
        # it back, not the one of an earlier call
        self._saved = saved = os.dup(1)
        try:
            os.dup2(_DEVNULL, 1)
        except OSError:
            os.close(saved)
            raise

    def __exit__(self, *exc: object) -> None:
        saved = self._saved
        os.dup2(saved, 1)
        os.close(saved)


_DEVNULL = os.open(os.devnull, os.O_WRONLY)


__all__ = ["quiet_stdout", "Array", "QPProblem", "QPSolution", "QPSolver", "SecondOrderCone"]


@functools.cache
def _inf(n: int, sign: float) -> Array:
    """(n,) of ``sign * inf``, made once (the kernel only reads it)."""
    return np.full(n, sign * math.inf)


@functools.cache
def _eye(n: int) -> Array:
    """The (n, n) identity, made once (the kernel only reads it)."""
    return np.eye(n)


def _as_float_array(value: object, name: str, ndim: int) -> Array:
    """``value`` as a float64 ndarray of dimension ``ndim``, without a copy when possible."""
    if type(value) is np.ndarray and value.dtype == np.float64 and value.ndim == ndim:
        return value
    try:
        arr = np.ascontiguousarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ConfigError(name, f"not a float array ({exc})") from exc
    if arr.ndim != ndim:
        raise ConfigError(name, f"expected a {ndim}-D array, got shape {arr.shape}")
    return arr


def _check_rows(mat: Array | None, vec: Array | None, names: str, n: int) -> None:
    """Check that a constraint block ``mat`` (m, n) and its right-hand side ``vec`` (m,) agree."""
    if (mat is None) != (vec is None):
        raise ConfigError(names, "give both the matrix and the right-hand side, or neither")
    if mat is not None and vec is not None and (mat.shape[1] != n or vec.shape[0] != mat.shape[0]):
        raise ConfigError(names, f"shapes {mat.shape} and {vec.shape} do not fit n = {n}")


@dataclass
class SecondOrderCone:
    """The constraint ``||F @ x + g|| <= radius`` (Euclidean norm).

    Attributes:
        F: shape (k, n), in the caller's units per unit of x.
        g: shape (k,), in the caller's units.
        radius: the bound, same units as ``F @ x + g``, >= 0.
    """

    F: Array
    g: Array
    radius: float

    def __post_init__(self) -> None:
        self.F = _as_float_array(self.F, "cone.F", 2)
        self.g = _as_float_array(self.g, "cone.g", 1)
        if self.g.shape[0] != self.F.shape[0]:
            raise ConfigError("cone", f"F {self.F.shape} and g {self.g.shape} disagree")
        if not self.radius >= 0.0:
            raise ConfigError("cone.radius", f"must be >= 0, got {self.radius}")

    def violation(self, x: Array) -> float:
        """How far ``x`` (n,) lies outside the cone: ``max(0, ||F x + g|| - radius)``."""
        v = self.F @ x + self.g
        return max(0.0, math.sqrt(float(v @ v)) - self.radius)


@dataclass
class QPProblem:
    """``min 1/2 x'Px + q'x  s.t.  G x <= h,  A x == b,  lb <= x <= ub,  cones``.

    Attributes:
        P: cost matrix (n, n), symmetric positive semidefinite (definite for daqp).
        q: cost vector (n,).
        G, h: inequalities (m_in, n) and (m_in,); ``h`` may hold +inf. Both or neither.
        A, b: equalities (m_eq, n) and (m_eq,). Both or neither.
        lb, ub: box (n,) each; either may be None or hold -inf/+inf.
        cones: second-order cones (clarabel only).

    Raises:
        ConfigError: on inconsistent shapes; ``field`` names the offending letters.
    """

    P: Array
    q: Array
    G: Array | None = None
    h: Array | None = None
    A: Array | None = None
    b: Array | None = None
    lb: Array | None = None
    ub: Array | None = None
    cones: list[SecondOrderCone] = field(default_factory=list)
    #: The solutions' ``residual`` is this problem's (False: 0.0 for any finite x, for a
    #: caller that checks the rows itself, as the compiled step does in its kernels).
    checks_residual: bool = True

    def __post_init__(self) -> None:
        self.P = _as_float_array(self.P, "P", 2)
        self.q = _as_float_array(self.q, "q", 1)
        n = self.q.shape[0]
        if self.P.shape != (n, n):
            raise ConfigError("P", f"shape {self.P.shape} does not fit q of shape ({n},)")
        for name in ("G", "A"):
            if getattr(self, name) is not None:
                setattr(self, name, _as_float_array(getattr(self, name), name, 2))
        for name in ("h", "b", "lb", "ub"):
            if getattr(self, name) is not None:
                setattr(self, name, _as_float_array(getattr(self, name), name, 1))
        _check_rows(self.G, self.h, "G,h", n)
        _check_rows(self.A, self.b, "A,b", n)
        for name, bound in (("lb", self.lb), ("ub", self.ub)):
            if bound is not None and bound.shape[0] != n:
                raise ConfigError(name, f"shape {bound.shape} does not fit n = {n}")
        for cone in self.cones:
            if cone.F.shape[1] != n:
                raise ConfigError("cones", f"F of shape {cone.F.shape} does not fit n = {n}")

    @classmethod
    def unchecked(
        cls,
        P: Array,
        q: Array,
        G: Array | None,
        h: Array | None,
        A: Array | None,
        b: Array | None,
        lb: Array | None,
        ub: Array | None,
        cones: list[SecondOrderCone],
    ) -> QPProblem:
        """A problem built without the checks and conversions of ``__init__``.

        For a caller in a control loop that has validated a problem of exactly these shapes
        (float64 ndarrays) before: the check costs more than some solves.
        """
        self = cls.__new__(cls)
        self.P, self.q, self.G, self.h, self.A, self.b = P, q, G, h, A, b
        self.lb, self.ub, self.cones = lb, ub, cones
        self.checks_residual = True
        return self

    @property
    def n(self) -> int:
        """Number of variables."""
        return int(self.q.shape[0])

    @property
    def n_eq(self) -> int:
        """Number of equality rows (rows of A)."""
        return 0 if self.A is None else int(self.A.shape[0])

    @property
    def n_in(self) -> int:
        """Number of inequality rows (rows of G), box and cones excluded."""
        return 0 if self.G is None else int(self.G.shape[0])

    @property
    def has_box(self) -> bool:
        """True when at least one of lb, ub is given."""
        return self.lb is not None or self.ub is not None

    def residual(self, x: Array) -> float:
        """Worst hard-constraint violation at ``x`` (n,), >= 0, in the rows' own units.

        It is the max over ``G x - h``, ``|A x - b|``, ``lb - x``, ``x - ub`` and the cone
        violations, floored at 0; +inf if ``x`` holds a NaN or an inf. It works on Python
        floats after one matrix-vector product per block (cheaper than numpy's per-element
        calls at the step's sizes).
        """
        xs = x.tolist()
        if not math.isfinite(sum(xs)):
            return math.inf
        xk, worst = kernel_array(x), 0.0
        if self.G is not None and self.h is not None and self.h.shape[0]:
            h = kernel_array(self.h)
            worst = row_violation(kernel_array(self.G), xk, _inf(h.shape[0], -1.0), h, worst)
        if self.A is not None and self.b is not None and self.b.shape[0]:
            b = kernel_array(self.b)
            worst = row_violation(kernel_array(self.A), xk, b, b, worst)
        if self.lb is not None or self.ub is not None:
            n = xk.shape[0]
            lb = _inf(n, -1.0) if self.lb is None else kernel_array(self.lb)
            ub = _inf(n, 1.0) if self.ub is None else kernel_array(self.ub)
            worst = row_violation(_eye(n), xk, lb, ub, worst)  # I x is x, exactly
        for cone in self.cones:
            worst = max(worst, cone.violation(x))
        return float(worst) if worst > 0.0 else 0.0


@dataclass
class QPSolution:
    """What a solve returns. Solvers never raise on infeasible or failed problems.

    Attributes:
        x: the minimiser (n,), or None when ``found`` is False. Never NaN when found.
        found: True only when the backend reports an optimal solution and x is finite.
        status: the backend's own status string (e.g. ``"PROXQP_SOLVED"``, ``"solved"``).
        iterations: the backend's iteration count (-1 if the backend does not report it).
        setup_time_s: time (s) spent building or updating the backend's problem data.
        solve_time_s: time (s) spent in the backend's solve call only.
        residual: ``problem.residual(x)``, or +inf when there is no x.
    """

    x: Array | None
    found: bool
    status: str
    iterations: int
    setup_time_s: float
    solve_time_s: float
    residual: float

    @classmethod
    def from_backend(
        cls,
        problem: QPProblem,
        x: Array | None,
        ok: bool,
        status: str,
        iterations: int,
        times: tuple[float, float],
    ) -> QPSolution:
        """Assemble a solution; ``x`` is dropped unless ``ok`` and finite.

        Args:
            times: (setup_time_s, solve_time_s).
        """
        if not ok or x is None:
            residual = math.inf
        elif problem.checks_residual:
            residual = problem.residual(x)
        else:  # the caller checks the rows itself: only a non-finite x is refused here
            # (a sum of Python floats, as residual's: np.sum costs more than the rest here)
            residual = 0.0 if math.isfinite(sum(x.tolist())) else math.inf
        found = ok and math.isfinite(residual)
        if ok and not found:
            status = f"{status} (x not finite)"
        # positional: the keywords of a dataclass's call cost a visible share of a solve
        return cls(x if found else None, found, status, iterations, times[0], times[1], residual)


#: One attempt of a backend (:meth:`QPSolver._attempt`): found (the backend says solved;
#: x not checked for finiteness), its status, its iterations (-1: not reported), the setup
#: and solve seconds, and its x (the backend's own array or list, maybe a view; None when
#: not found).
Attempt = tuple[bool, str, int, float, float, Any]


class QPSolver(ABC):
    """A QP backend that keeps its state between calls.

    Successive ``solve`` calls on problems of the same dimensions update the backend's data
    instead of rebuilding it, and (where ``warm_start`` is True) start from the previous
    primal/dual solution. Anything else triggers a rebuild. When a solve that reused the
    state fails, the solver drops the state and retries once from scratch in the same call
    (a warm start from a far-away point can make ProxQP declare a feasible problem
    infeasible); the returned times and iterations then add up both attempts.

    A caller that refills one problem's arrays in place between solves (the compiled step)
    binds it once (:meth:`bind`) and solves it through the function bind returns, which
    builds no object; the caller checks x (finiteness, rows) itself, and :meth:`recover`
    goes on after a failure as :meth:`solve` would.

    Attributes:
        name: the name :func:`qpucm.solvers.make_solver` knows it by.
        supports_cones: True if problems may hold second-order cones.
        warm_start: True if successive solves start from the previous solution.
        options: the backend settings in force (defaults merged with the caller's).
        solves, iterations_total, unreported: since construction, the solve calls (of
            ``solve`` and of :meth:`bind`'s solve), the iterations they reported (summed) and
            how many reported none.
    """

    name: str = ""
    supports_cones: bool = False
    warm_start: bool = False

    def __init__(self) -> None:
        self.options: dict[str, object] = {}
        self._reused = False  # set by _solve: did this attempt reuse the backend's state?
        self.solves = self.iterations_total = self.unreported = 0
        self._bound: QPProblem | None = None  # bind's problem

    def _check_cones(self, problem: QPProblem) -> None:
        if problem.cones and not self.supports_cones:
            raise ConfigError(
                "solver",
                f"{self.name!r} does not support second-order cones "
                f"({len(problem.cones)} given); use make_solver('clarabel')",
            )

    def solve(self, problem: QPProblem) -> QPSolution:
        """Solve ``problem``; returns found=False with the backend's status on failure.

        Raises:
            ConfigError: if the problem holds cones and this solver does not support them.
        """
        self._check_cones(problem)
        # the usual solve in this one call (a control loop makes a few a step); a failure
        # goes on in _retry
        self._reused = False
        sol = self._solve(problem)
        if not sol.found:
            sol = self._retry(problem, sol)
        self._count(sol.iterations)
        return sol

    def _count(self, iterations: int) -> None:
        """Count one solve call and its ``iterations`` (-1: not reported)."""
        self.solves += 1
        if iterations >= 0:
            self.iterations_total += iterations
        else:
            self.unreported += 1

    def count(self, calls: int, iterations: int, unreported: int) -> None:
        """Count ``calls`` solve calls of :meth:`bind`'s solve, the ``iterations`` they
        reported (summed) and how many (``unreported``) reported none."""
        self.solves += calls
        self.iterations_total += iterations
        self.unreported += unreported

    def bind(self, problem: QPProblem) -> Callable[[], Attempt]:
        """The lean solve of ``problem``, whose arrays the caller refills in place between
        calls: one backend attempt on them as they are (:data:`Attempt`: found, status,
        iterations, setup and solve seconds, x), as :meth:`solve` makes it, through a
        ``functools.partial`` (no Python frame of its own). It builds no object and counts
        nothing: the caller copies x before the next solve (it may be the backend's memory),
        checks it (finiteness, rows: the compiled step's kernels), counts the calls
        (:meth:`count`) and, after a failure or an x that is not finite, goes on with
        :meth:`recover`. The seconds are what :meth:`solve` reports as ``setup_time_s`` and
        ``solve_time_s``: the adapter's window around the backend's own calls (data update
        and solve; for ``qpsolvers:`` names, around ``solve_problem``).

        Raises:
            ConfigError: if the problem holds cones and this solver does not support them.
        """
        self._check_cones(problem)
        self._bound = problem
        return functools.partial(self._attempt, problem)

    def recover(self, got: Attempt) -> QPSolution:
        """After :meth:`bind`'s solve returned ``got``, not kept: the solution :meth:`solve`
        would have returned (a failure, or an x that is not finite, retried from a fresh
        state when the attempt reused one; times and iterations adding up both attempts),
        counted as one solve call. A finite x is returned found: its rows are the caller's
        to judge."""
        problem = self._bound
        assert problem is not None
        found, status, iterations, setup_s, solve_s, x = got
        x = np.array(x) if found else None
        first = QPSolution.from_backend(problem, x, found, status, iterations, (setup_s, solve_s))
        sol = first if first.found else self._retry(problem, first)
        self._count(sol.iterations)
        return sol

    def _retry(self, problem: QPProblem, first: QPSolution) -> QPSolution:
        """After the failed solve ``first``: drop the state, and solve again from scratch when
        ``first`` reused it (the times and iterations then add up both attempts)."""
        reused = self._reused
        self.reset()
        if not reused:
            return first
        retry = self._solve(problem)
        if not retry.found:
            self.reset()
        retry.setup_time_s += first.setup_time_s
        retry.solve_time_s += first.solve_time_s
        retry.iterations += max(first.iterations, 0)
        return retry

    def _solve(self, problem: QPProblem) -> QPSolution:
        """Backend-specific solve of a problem the base class accepted; sets ``_reused``.
        By default one :meth:`_attempt`, its x copied (it may be the backend's memory)."""
        found, status, iterations, setup_s, solve_s, x = self._attempt(problem)
        x = np.array(x) if found else None
        return QPSolution.from_backend(problem, x, found, status, iterations, (setup_s, solve_s))

    def _attempt(self, problem: QPProblem) -> Attempt:
        """One backend solve of ``problem``, without objects (:data:`Attempt`); sets
        ``_reused``. An adapter that overrides :meth:`_solve` alone has no bound solves."""
        raise NotImplementedError(f"{type(self).__name__} has no bound solves")

    @abstractmethod
    def reset(self) -> None:
        """Forget the backend state: the next solve rebuilds and starts cold."""

    @staticmethod
    def unavailable() -> str:
        """Why this backend cannot run here although it imports ("" when it can):
        :func:`qpucm.solvers.available_solvers` leaves it out, and making it raises
        :class:`~qpucm.exceptions.SolverUnavailable`."""
        return ""

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, warm_start={self.warm_start})"


def merge_options(
    solver: str, defaults: dict[str, object], overrides: dict[str, object], valid: set[str]
) -> dict[str, object]:
    """``defaults`` updated with the caller's ``overrides``, every key checked against ``valid``.

    Raises:
        ConfigError: on an unknown key; the message lists the valid ones.
    """
    unknown = sorted(set(overrides) - valid)
    if unknown:
        raise ConfigError(
            f"solver.{unknown[0]}",
            f"unknown option(s) {unknown} for {solver!r}; valid: {', '.join(sorted(valid))}",
        )
    return {**defaults, **overrides}


def dense_csc(data: Array, rows: int, cols: int) -> Any:
    """CSC (rows, cols) with every entry structurally present, values = ``data`` (F order).

    OSQP and Clarabel get such dense patterns so that value updates never change structure.
    """
    import scipy.sparse as sp

    indices = np.tile(np.arange(rows, dtype=np.int64), cols)
    indptr = rows * np.arange(cols + 1, dtype=np.int64)
    return sp.csc_matrix((data, indices, indptr), shape=(rows, cols))


def dense_triu_csc(P: Array) -> tuple[Any, tuple[Array, Array]]:
    """Upper triangle of ``P`` (n, n) as a dense-pattern CSC, and the (row, col) index arrays
    that gather its values from a dense P in CSC order."""
    import scipy.sparse as sp

    n = P.shape[0]
    cols, rows = np.tril_indices(n)  # (col, row) with row <= col, sorted by column
    indptr = np.concatenate(([0], np.cumsum(np.arange(1, n + 1))))
    csc = sp.csc_matrix((P[rows, cols], rows, indptr), shape=(n, n))
    return csc, (rows, cols)
