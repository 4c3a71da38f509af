"""The compiled step's persistent solver model: DAQP's workspace, set up once and updated in
place (a refinement updates the linear term only, a correction the bounds only).

It keeps the semantics of :class:`qpucm.solvers.daqp_.DAQPSolver` behind
:class:`qpucm.solvers.QPSolver`: settings from :data:`qpucm.solvers.tolerances.TOLERANCES`,
a failed solve that reused the workspace is retried once from a fresh one, and a failure
drops the workspace (the next solve starts cold).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from qpucm.kernels.daqp_c import SETUP_FAILED, Workspace
from qpucm.solvers import QPProblem, QPSolution, QPSolver, make_solver
from qpucm.solvers.daqp_ import exit_status

_EQUALITY = 5  # DAQP sense flags: ACTIVE (1) | IMMUTABLE (4)


class DAQPModel:
    """DAQP on the stacked data ``lower <= [I; A] x <= upper`` (box rows first), through
    the C bridge of :mod:`qpucm.kernels.daqp_c` (the calls ``daqp.Model`` makes).

    Args:
        nv: size of x.
        n_rows: the built-in rows of ``A`` (the lateral rows), which the kernels fill.
        equality: those rows are equalities (RCM) rather than upper bounds (UCM).
        box: the first ``nv`` rows of ``upper``/``lower`` bound x itself.
        extra: one flag per row of a block after them (True: an equality): the plug-ins'
            rows, which the kernels fill, and the plain-Python constraints', which Python
            fills (:meth:`qpucm.controllers.compiled.CompiledStep._arrange_block`).

    Attributes:
        H (nv, nv), f (nv,), A (n_rows + extra, nv), upper, lower (n_box + n_rows + extra,):
            the data, which the kernels fill and solve (:func:`qpucm.kernels.control_step.step`).
        x (nv,): the last solution. ws: the C workspace (its ``acc[0]``: seconds spent in
            DAQP in the current step).
    """

    name = "daqp"

    def __init__(
        self, nv: int, n_rows: int, equality: bool, box: bool, extra: Sequence[bool] = ()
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

    @property
    def solve_s(self) -> float:
        """Seconds spent in DAQP since the kernels last zeroed the count (a step's start)."""
        return float(self.ws.acc[0])

    def reset(self) -> None:
        """Drop the workspace: the next solve sets it up again and starts cold."""
        self.ws.drop()


def flag_status(flag: int) -> str:
    """The status of :func:`qpucm.kernels.daqp_c.solve`'s return value."""
    return "SETUP_FAILED" if flag == SETUP_FAILED else exit_status(flag)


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
    """

    def __init__(self, solver: QPSolver) -> None:
        self.solver = solver
        self.name = solver.name
        self.problem: QPProblem | None = None

    def bind(self, model: DAQPModel, equality: bool, first: int) -> None:
        """Views of ``model``'s arrays: ``first`` extra rows of the built-ins' kind."""
        nb, k = model.n_box, model.n_rows + first
        A, upper = model.A, model.upper
        same, other = (A[:k], upper[nb : nb + k]), (A[k:], upper[nb + k :])
        eq, ineq = (same, other) if equality else (other, same)
        G, h = ineq if ineq[0].shape[0] else (None, None)
        Aeq, b = eq if eq[0].shape[0] else (None, None)
        lb, ub = (model.lower[:nb], upper[:nb]) if nb else (None, None)
        self.problem = QPProblem.unchecked(model.H, model.f, G, h, Aeq, b, lb, ub, [])
        self.problem.checks_residual = False  # the kernels check every row they built

    def solve(self) -> QPSolution:
        """One solve of the bound problem (its data as the kernels left them)."""
        assert self.problem is not None
        return self.solver.solve(self.problem)

    def reset(self) -> None:
        """The next solve starts cold."""
        self.solver.reset()
