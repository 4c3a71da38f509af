"""The one-call API: build the weighted QP at a state and solve it."""

from __future__ import annotations

from collections.abc import Sequence

from qpucm.constraints.base import Constraint
from qpucm.exceptions import SolverError
from qpucm.geometry.se3 import Array
from qpucm.qp.builder import build_qp
from qpucm.qp.solved import accept
from qpucm.solvers import QPSolver, make_solver
from qpucm.tasks.objectives import Task
from qpucm.tasks.state import State


def solve(
    state: State,
    tasks: Sequence[Task],
    constraints: Sequence[Constraint],
    dt: float | None = None,
    solver: str | QPSolver = "daqp",
    residual_tolerance: float = 1e-6,
) -> Array:
    """The one-call form: the weighted QP at ``state`` solved once; returns ``x`` (nx,).

    Args:
        state: the state (``dt`` replaces its period when given, s).
        tasks: the objective's tasks; constraints: the hard constraints.
        solver: a backend name (``qpucm.solvers.available_solvers()``) or a solver object
            (which keeps its warm start between calls).
        residual_tolerance: the worst violation of a hard row accepted, in row units (mm).

    Raises:
        SolverError: no acceptable solution (infeasible, failed, or beyond the tolerance);
            its ``problem`` is the :class:`~qpucm.qp.builder.QPBuild` for debugging.
    """
    if dt is not None:
        state = State(state.instruments, float(dt), state.nx, state.t)
    backend = make_solver(solver) if isinstance(solver, str) else solver
    build = build_qp(state, tasks, constraints)
    out = accept(backend.solve(build.problem), build.nx, build.n_slack, residual_tolerance)
    if out.x is None:
        raise SolverError(f"QP {out.solution.status}", out.solution.status, build)
    return out.x
