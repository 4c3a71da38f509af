"""Solving a built QP: the weighted form, the lexicographic sequence, and the one-call API."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from time import perf_counter

import numpy as np

from qpucm.constraints.base import Constraint, Rows
from qpucm.exceptions import SolverError
from qpucm.geometry.se3 import Array
from qpucm.qp.assemble import KEEP_PREFIX, ShapeCache
from qpucm.qp.builder import BuildOptions, ConstraintRows, assemble_build, build_qp
from qpucm.qp.objective import objective
from qpucm.solvers import QPSolution, QPSolver, make_solver
from qpucm.tasks.objectives import Task
from qpucm.tasks.state import State

#: Tiny convexity added to every level but the last of the lexicographic sequence.
LEVEL_TINY = 1e-12


@dataclass
class Solved:
    """The outcome of one solve.

    Attributes:
        x: the decision vector (nx,), or None when no acceptable solution was found.
        solution: the solver's last solution (status, iterations, residual, timings).
        slack: the size of the slack variables (0 without slack), in row units.
        build_s: time spent stacking the problem(s), s.
    """

    x: Array | None
    solution: QPSolution
    slack: float = 0.0
    build_s: float = 0.0


def accept(sol: QPSolution, nx: int, n_slack: int, residual_tolerance: float) -> Solved:
    """A solution is used only when found and within ``residual_tolerance`` of its rows."""
    if not sol.found or sol.x is None:
        return Solved(None, sol)
    if sol.residual > residual_tolerance:
        sol.status = f"{sol.status} but residual {sol.residual:.3g} mm"
        return Solved(None, sol)
    slack = float(np.linalg.norm(sol.x[nx:])) if n_slack else 0.0
    return Solved(sol.x[:nx].copy(), sol, slack)


def solve_weighted(
    solver: QPSolver,
    cost: tuple[Array, Array],
    rows: ConstraintRows,
    options: BuildOptions,
    residual_tolerance: float,
    cache: ShapeCache | None = None,
) -> Solved:
    """One QP: the objective ``cost = (P, c)`` under the rows."""
    t = perf_counter()
    build = assemble_build(cost[0], cost[1], rows, options, cache)
    t_build = perf_counter() - t
    out = accept(solver.solve(build.problem), build.nx, build.n_slack, residual_tolerance)
    out.build_s = t_build
    return out


def solve_lexicographic(
    solvers: Sequence[QPSolver],
    state: State,
    levels: Sequence[Sequence[Task]],
    rows: ConstraintRows,
    options: BuildOptions,
    residual_tolerance: float,
) -> Solved:
    """Level by level: each level's tasks are optimised under the hard rows and the rows
    ``A_k x = A_k x_k`` that keep every higher level's optimum. When a lower level fails,
    the last solved level's answer is used (lower levels only refine it)."""
    best: Solved | None = None
    keep: list[Rows] = []
    t_build = 0.0
    for k, tasks in enumerate(levels):
        t = perf_counter()
        last = k == len(levels) - 1
        cost = objective(tasks, state, 0.0 if last and k > 0 else LEVEL_TINY)
        level_rows = rows.with_rows(rows.rows + keep)
        t_build += perf_counter() - t
        got = solve_weighted(solvers[k], cost, level_rows, options, residual_tolerance)
        t_build += got.build_s
        if got.x is None:
            if best is None:
                got.build_s = t_build
                return got
            break
        if best is not None:
            got.slack = max(got.slack, best.slack)
        best = got
        A = np.vstack([t.jacobian(state) for t in tasks])
        keep.append(Rows("eq", A, A @ got.x, name=f"{KEEP_PREFIX}level-{k + 1}"))
    assert best is not None  # at least one level, and its failure returned above
    best.build_s = t_build
    return best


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
        state = State(state.instruments, float(dt), state.nx)
    backend = make_solver(solver) if isinstance(solver, str) else solver
    build = build_qp(state, tasks, constraints)
    out = accept(backend.solve(build.problem), build.nx, build.n_slack, residual_tolerance)
    if out.x is None:
        raise SolverError(f"QP {out.solution.status}", out.solution.status, build)
    return out.x
