"""The weighted QP: every task in one objective, optionally refined so that path following
comes first."""

from __future__ import annotations

from time import perf_counter

from qpucm.geometry.se3 import Array
from qpucm.kernels.linalg import dot
from qpucm.qp.assemble import ShapeCache
from qpucm.qp.builder import BuildOptions, ConstraintRows, assemble_build
from qpucm.qp.solved import Solved, accept
from qpucm.solvers import QPSolver


def solve_once(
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


def solve_weighted(
    solver: QPSolver,
    cost: tuple[Array, Array],
    rows: ConstraintRows,
    options: BuildOptions,
    residual_tolerance: float,
    cache: ShapeCache | None = None,
    lower: Array | None = None,
    refinements: int = 0,
) -> Solved:
    """The weighted QP, then ``refinements`` proximal re-solves: the lower-priority tasks
    (Hessian ``lower`` (nx, nx)) are centred on the last solution instead of on zero, with
    the same Hessian and rows, so each re-solve is warm. Where a hard row is active, the
    regulariser would otherwise bend the path-following target; with a fixed active set each
    re-solve multiplies that pull by ``eps c / (1 + eps c)`` (c the cost of the motion the row
    forces), so two give the lexicographic figure while the free directions keep the first
    solve's bounded motion."""
    got = solve_once(solver, cost, rows, options, residual_tolerance, cache)
    if lower is None:
        return got
    P, c = cost
    for _ in range(refinements):
        if got.x is None:
            break
        recentred = c - dot(lower, got.x)  # the kernels' loops (qpucm.kernels.linalg)
        again = solve_once(solver, (P, recentred), rows, options, residual_tolerance, cache)
        again.build_s += got.build_s
        if again.x is None:  # keep the regularised step rather than stop on a refinement
            break
        got = again
    return got
