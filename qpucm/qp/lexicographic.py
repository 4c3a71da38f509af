"""The lexicographic sequence: one QP per priority level, each keeping the levels above."""

from __future__ import annotations

from collections.abc import Sequence
from time import perf_counter

import numpy as np

from qpucm.constraints.base import Rows
from qpucm.kernels.inside_qp import LEVEL_TINY
from qpucm.kernels.linalg import dot
from qpucm.qp.assemble import KEEP_PREFIX
from qpucm.qp.builder import BuildOptions, ConstraintRows
from qpucm.qp.objective import objective
from qpucm.qp.solved import Solved
from qpucm.qp.weighted import solve_once
from qpucm.solvers import QPSolver
from qpucm.tasks.objectives import Task
from qpucm.tasks.state import State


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
        got = solve_once(solvers[k], cost, level_rows, options, residual_tolerance)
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
        keep.append(Rows("eq", A, dot(A, got.x), name=f"{KEEP_PREFIX}level-{k + 1}"))
    assert best is not None  # at least one level, and its failure returned above
    best.build_s = t_build
    return best
