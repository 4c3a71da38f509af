"""The compiled step's persistent solver model: DAQP's workspace, set up once and updated in
place (a refinement updates the linear term only, a correction the bounds only).

It keeps the semantics of :class:`qpucm.solvers.daqp_.DAQPSolver`, which calls the same
functions of :mod:`qpucm.kernels.daqp_c` from Python behind :class:`qpucm.solvers.QPSolver`:
settings from :data:`qpucm.solvers.tolerances.TOLERANCES`, a failed solve that reused the
workspace is retried once from a fresh one, and a failure drops the workspace (the next
solve starts cold).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from qpucm.geometry.se3 import Array
from qpucm.kernels import control_step as kstep
from qpucm.kernels.daqp_c import N_MEM, SETUP_FAILED, Workspace
from qpucm.kernels.step_levels import KEEP_ROWS, two_offsets
from qpucm.solvers import QPProblem, QPSolver, make_solver
from qpucm.solvers.daqp_ import exit_status
from qpucm.solvers.problem import Attempt

_EQUALITY = 5  # DAQP sense flags: ACTIVE (1) | IMMUTABLE (4)
# the weighted QP's stand-in for the second level's workspace (never read)
_NO_MEM = np.zeros(N_MEM, dtype=np.int64)


class DAQPModel:
    """DAQP on the stacked data ``lower <= [I; A] x <= upper`` (box rows first), through
    the C bridge of :mod:`qpucm.kernels.daqp_c`, which the kernels call.

    Args:
        nv: size of x.
        n_rows: the built-in rows of ``A`` (the lateral rows), which the kernels fill.
        equality: those rows are equalities (RCM) rather than upper bounds (UCM).
        box: the first ``nv`` rows of ``upper``/``lower`` bound x itself.
        extra: one flag per row of a block after them (True: an equality): the plug-ins'
            rows, which the kernels fill, and the plain-Python constraints', which Python
            fills (:meth:`qpucm.controllers.compiled.CompiledStep._arrange_block`).
        keep_at: the lexicographic hierarchy: the row of ``A`` where the second level's
            kept rows go (:mod:`qpucm.kernels.step_levels`); None for the weighted QP.

    Attributes:
        H (nv, nv), f (nv,), A (n_rows + extra, nv), upper, lower (n_box + n_rows + extra,):
            the data, which the kernels fill and solve (:func:`qpucm.kernels.control_step.step`).
        x (nv,): the last solution. ws: the C workspace (its ``acc[0]``: seconds spent in
            DAQP in the current step). two, ws2, mem2: the second level's buffer, workspace
            (None for the weighted QP) and the kernels' handle of it.
    """

    name = "daqp"

    def __init__(
        self,
        nv: int,
        n_rows: int,
        equality: bool,
        box: bool,
        extra: Sequence[bool] = (),
        keep_at: int | None = None,
    ) -> None:
        self.n_box = nv if box else 0
        self.n_rows = n_rows
        k = n_rows + len(extra)
        m = self.n_box + k
        self.H = np.zeros((nv, nv))
        self.f = np.zeros(nv)
        self.A = np.zeros((k, nv))
        self.upper = np.full(m, np.inf)
        self.lower = np.full(m, -np.inf)
        self.sense = np.zeros(m, dtype=np.intc)
        end = self.n_box + n_rows
        if equality:
            self.sense[self.n_box : end] = _EQUALITY
        self.sense[end:] = [_EQUALITY if eq else 0 for eq in extra]
        self.x = np.zeros(nv)
        options = dict(make_solver("daqp").options)
        self.ws = Workspace(
            self.H, self.f, self.A, self.upper, self.lower, self.sense, self.x, self.n_box,
            options,
        )  # fmt: skip
        self.two: Array | None = None  # None: the kernels' weighted specialisation
        self.ws2: Workspace | None = None
        self.level_two: LevelTwo | None = None
        if keep_at is not None:
            self.two, self.ws2 = self._second_level(keep_at, options)
        self.mem2 = self.ws2.mem if self.ws2 is not None else _NO_MEM

    def _second_level(self, keep_at: int, options: dict[str, object]) -> tuple[Array, Workspace]:
        """The lexicographic second level's buffer and workspace
        (:mod:`qpucm.kernels.step_levels`): the kept rows are equalities at ``keep_at``."""
        nv, rows, nb = self.x.shape[0], self.A.shape[0], self.n_box
        h, f, x, a, up, lo, size = two_offsets(nv, rows, nb)
        two = np.zeros(size)
        two[up:lo], two[lo:size] = np.inf, -np.inf
        at = nb + keep_at
        sense = np.insert(self.sense, at, [_EQUALITY] * KEEP_ROWS).astype(np.intc)
        H, A = two[h:f].reshape(nv, nv), two[a:up].reshape(rows + KEEP_ROWS, nv)
        self.level_two = LevelTwo(H, two[f:x], A, two[up:lo], two[lo:size], two[x:a], nb,
                                  self.n_rows)  # fmt: skip
        ws = Workspace(H, two[f:x], A, two[up:lo], two[lo:size], sense, two[x:a], nb,
                       options)  # type: ignore[arg-type]  # fmt: skip
        return two, ws

    @property
    def solve_s(self) -> float:
        """Seconds spent in DAQP since the kernels last zeroed the count (a step's start)."""
        return float(self.ws.acc[0])

    def reset(self) -> None:
        """Drop the workspaces: the next solve sets them up again and starts cold."""
        self.ws.drop()
        if self.ws2 is not None:
            self.ws2.drop()


@dataclass
class LevelTwo:
    """The lexicographic second level's arrays, views of :attr:`DAQPModel.two`, as a
    :class:`SolverBackend` binds a model's: H (nv, nv), f, x (nv,), A (rows, nv), upper,
    lower (n_box + rows,), with ``n_rows`` built-in rows first."""

    H: Array
    f: Array
    A: Array
    upper: Array
    lower: Array
    x: Array
    n_box: int
    n_rows: int


def flag_status(flag: int) -> str:
    """The status of :func:`qpucm.kernels.daqp_c.solve`'s return value."""
    return "SETUP_FAILED" if flag == SETUP_FAILED else exit_status(flag)


def solve_outcome(out: Array, found: bool) -> tuple[str, int, float]:
    """(status, iterations, residual) of the kernels' last accepted solve in ``out``
    (:data:`qpucm.kernels.control_step.OUT_FLAG` on), or of their last failed one
    (``FAIL_FLAG`` on): DAQP's status, with why a solve DAQP found was not kept."""
    if found:
        flag, iterations, res = out[kstep.OUT_FLAG : kstep.FAIL_FLAG].tolist()
        return flag_status(int(flag)), int(iterations), res
    flag, res = int(out[kstep.FAIL_FLAG]), float(out[kstep.FAIL_RES])
    status = flag_status(flag)
    if flag > 0 and math.isinf(res):
        status = f"{status} (x not finite)"
    elif flag > 0:
        status = f"{status} but residual {res:.3g} mm"
    return status, int(out[kstep.FAIL_ITER]), res


class SolverBackend:
    """Any solver of :func:`qpucm.solvers.make_solver` on the compiled step's problem: the
    arrays of a :class:`DAQPModel`, which the kernels fill, handed to it as views (no
    stacking in Python: the solver's own adapter copies them into its data once).

    The rows of the model are, after the box: the built-in rows (``k_main``, equalities when
    ``equality``), then the extra block with the same kind first (``first`` rows of it) and
    the other kind after (:meth:`qpucm.controllers.python_rows.PythonRows.arrange`).

    Attributes:
        solver: the :class:`~qpucm.solvers.QPSolver`.
        problem: the views, as a :class:`~qpucm.solvers.QPProblem`.
        data: the model (or level) bound.
        run: the solver's lean solve of ``problem`` (:meth:`~qpucm.solvers.QPSolver.bind`):
            one solve of the data as the kernels left them, its
            :data:`~qpucm.solvers.problem.Attempt` (found, status, iterations, setup and
            solve seconds: the solver's own time, x: the backend's); None until
            :meth:`bind`. The step calls it through this attribute.
        post, post_args: :func:`qpucm.kernels.control_step.post` on ``data`` (its compiled
            entry point) and its arguments but the last (the op), set by the step at its first
            solve of ``data`` (None until then, and again after a :meth:`bind`).
    """

    def __init__(self, solver: QPSolver) -> None:
        self.solver = solver
        self.name = solver.name
        self.problem: QPProblem | None = None
        self.data: DAQPModel | LevelTwo | None = None
        self.run: Callable[[], Attempt] | None = None
        self.post: Callable[..., float] | None = None
        self.post_args: tuple[Any, ...] | None = None

    def bind(self, model: DAQPModel | LevelTwo, equality: bool, first: int) -> None:
        """Views of ``model``'s arrays: ``first`` extra rows of the built-ins' kind."""
        self.data, self.post, self.post_args = model, None, None
        nb, k = model.n_box, model.n_rows + first
        A, upper = model.A, model.upper
        same, other = (A[:k], upper[nb : nb + k]), (A[k:], upper[nb + k :])
        eq, ineq = (same, other) if equality else (other, same)
        G, h = ineq if ineq[0].shape[0] else (None, None)
        Aeq, b = eq if eq[0].shape[0] else (None, None)
        lb, ub = (model.lower[:nb], upper[:nb]) if nb else (None, None)
        self.problem = QPProblem.unchecked(model.H, model.f, G, h, Aeq, b, lb, ub, [])
        self.problem.checks_residual = False  # the kernels check every row they built
        self.run = self.solver.bind(self.problem)

    def reset(self) -> None:
        """The next solve starts cold."""
        self.solver.reset()
