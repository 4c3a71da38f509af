"""``build_qp``: a pure function from a state, tasks and constraints to an inspectable QP."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from qpucm.constraints.base import Bounds, Constraint, Rows
from qpucm.geometry.se3 import Array
from qpucm.qp.assemble import ShapeCache, assemble, merge_bounds
from qpucm.qp.objective import objective
from qpucm.solvers import QPProblem
from qpucm.tasks.objectives import Task
from qpucm.tasks.state import State


@dataclass(frozen=True)
class BuildOptions:
    """How the QP is stacked.

    Attributes:
        slack_weight: None for hard rows; otherwise every hard row gets a slack variable
            priced at this weight per (row unit)^2 (for the lateral rows, per mm^2).
        tiny: added to the Hessian's diagonal (keeps a level strictly convex).
    """

    slack_weight: float | None = None
    tiny: float = 0.0


@dataclass
class ConstraintRows:
    """The rows of a set of constraints at one state, and which constraint gave which."""

    rows: list[Rows] = field(default_factory=list)
    sources: list[Constraint] = field(default_factory=list)
    bounds: list[Bounds] = field(default_factory=list)

    @classmethod
    def of(cls, state: State, constraints: Sequence[Constraint]) -> ConstraintRows:
        out = cls()
        for c in constraints:
            r = c.rows(state)
            if isinstance(r, Bounds):
                out.bounds.append(r)
            else:
                out.rows.append(r)
                out.sources.append(c)
        return out

    def with_rows(self, rows: list[Rows]) -> ConstraintRows:
        """The same sources and bounds with other rows (corrected, or with keep rows)."""
        return ConstraintRows(rows, self.sources, self.bounds)


@dataclass
class QPBuild:
    """An inspectable QP: the problem the solver gets and where its pieces came from.

    Attributes:
        problem: the stacked :class:`~qpucm.solvers.QPProblem` over ``x`` (nx,) plus
            ``n_slack`` slack variables.
        n_slack: how many slack variables follow ``x``.
        constraints: the rows of each constraint, and the bounds.
        nx: the size of the decision vector.
    """

    problem: QPProblem
    n_slack: int
    constraints: ConstraintRows
    nx: int

    def __str__(self) -> str:
        p = self.problem
        lines = [f"QP over x ({self.nx},) + {self.n_slack} slack: {p.n_eq} eq, {p.n_in} ineq"]
        for r in self.constraints.rows:
            lines.append(f"  {r.name or '?'}: {len(r.v)} {r.kind} rows")
        for b in self.constraints.bounds:
            lines.append(f"  {b.name}: bounds on {len(b.lb)} variables")
        return "\n".join(lines)


def assemble_build(
    P: Array,
    c: Array,
    rows: ConstraintRows,
    options: BuildOptions,
    cache: ShapeCache | None = None,
) -> QPBuild:
    """A :class:`QPBuild` from an objective ``(P, c)`` and constraint rows."""
    nx = P.shape[0]
    lb, ub = merge_bounds(rows.bounds, nx)
    problem, ns = assemble(P, c, rows.rows, lb, ub, options.slack_weight, cache)
    return QPBuild(problem, ns, rows, nx)


def build_qp(
    state: State,
    tasks: Sequence[Task],
    constraints: Sequence[Constraint],
    options: BuildOptions | None = None,
) -> QPBuild:
    """The weighted QP ``min sum_i w_i ||A_i x - b_i||^2`` subject to the constraints' rows,
    at ``state``: pure (the only state it changes is the tasks' own, such as the path
    progress of the path-following law)."""
    options = options or BuildOptions()
    P, c = objective(tasks, state, options.tiny)
    return assemble_build(P, c, ConstraintRows.of(state, constraints), options)
