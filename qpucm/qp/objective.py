"""The objective of one priority level: ``sum_i w_i ||A_i x - b_i||^2`` as ``(P, c)``."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from qpucm.geometry.se3 import Array
from qpucm.kernels.linalg import gram
from qpucm.tasks.objectives import Task
from qpucm.tasks.state import State


def task_cost(task: Task, state: State) -> tuple[Array, Array]:
    """``(P, c)`` (nx, nx), (nx,) of ``w ||A x - b||^2`` (``1/2 x'Px + c'x`` up to a constant,
    the factor 2 dropped on both); a task's own ``hessian`` is used when it has one."""
    hessian = getattr(task, "hessian", None)
    if hessian is not None:
        P, c = hessian(state)
        return P, c
    A = task.jacobian(state)
    b = task.target(state)
    At = A.T
    if task.weight == 1.0:  # A'A in the kernels' loops: the compiled step's floats
        return gram(A), -(At @ b)
    return task.weight * gram(A), -task.weight * (At @ b)


def objective(tasks: Sequence[Task], state: State, tiny: float = 0.0) -> tuple[Array, Array]:
    """``(P, c)`` of the tasks together, plus ``tiny * I`` (a level that must stay strictly
    convex for its solver, although lower levels will fix its free directions)."""
    P: Array | None = None
    c: Array | None = None
    for task in tasks:
        Pi, ci = task_cost(task, state)
        P = Pi if P is None else P + Pi
        c = ci if c is None else c + ci
    if P is None or c is None:
        P, c = np.zeros((state.nx, state.nx)), np.zeros(state.nx)
    if tiny:
        P = P + tiny * np.eye(state.nx)
    return P, c


def levels(tasks: Sequence[Task]) -> list[list[Task]]:
    """The tasks grouped by priority, highest priority (smallest number) first."""
    out: dict[int, list[Task]] = {}
    for t in tasks:
        out.setdefault(int(getattr(t, "priority", 1)), []).append(t)
    return [out[k] for k in sorted(out)]
