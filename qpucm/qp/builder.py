"""``build_qp``: a pure function from a state, tasks and constraints to an inspectable QP."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from qpucm.constraints.base import Bounds, Constraint, Rows, checked
from qpucm.exceptions import RowsError
from qpucm.geometry.se3 import Array
from qpucm.qp.assemble import KEEP_PREFIX, ShapeCache, assemble, merge_bounds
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
    nx: int | None = None  # the decision vector's size the rows were checked against

    @classmethod
    def of(cls, state: State, constraints: Sequence[Constraint]) -> ConstraintRows:
        """Each constraint's rows at ``state``, checked (:func:`~qpucm.constraints.base.checked`).

        Raises:
            RowsError: naming the first constraint whose rows cannot enter the QP (a kind
                outside the closed set, a wrong shape, a value that is not finite).
        """
        out = cls(nx=state.nx)
        for c in constraints:
            try:
                r = checked(c.rows(state), state.nx, c.name)
            except RowsError as err:  # Rows(...) refused a kind before the name was known
                raise err.naming(c.name) from err
            if isinstance(r, Bounds):
                out.bounds.append(r)
            else:
                out.rows.append(r)
                out.sources.append(c)
        return out

    def with_rows(self, rows: list[Rows]) -> ConstraintRows:
        """The same sources and bounds with other rows: corrections (checked where they are
        made, :class:`~qpucm.qp.corrections.Corrector`) or the lexicographic keep rows
        (made of a solution that was accepted, hence finite)."""
        return ConstraintRows(rows, self.sources, self.bounds, self.nx)


#: The unit of a constraint's rows when it does not state one (``row_unit``): qpucm's
#: convention (:mod:`qpucm.constraints`), the quantity's motion over one period Te.
DEFAULT_ROW_UNIT = "mm of motion over one step"
#: The unit of the objective: qpucm's tasks are velocities in mm/s (the tip's, the approach's,
#: the regulariser's, a rotation priced as a point's speed at the tool's length).
OBJECTIVE_UNIT = "(mm/s)^2: tasks in mm/s"
#: The unit of the box rows: those of x itself.
BOUNDS_UNIT = "x's units: joint velocity, m/s or rad/s a joint (ideal robot: twist, m/s, rad/s)"


@dataclass
class QPBuild:
    """An inspectable QP: the problem the solver gets and where its pieces came from.

    ``print(build)`` lists its blocks, each with its unit: the objective, each constraint's
    rows (its ``row_unit``, else :data:`DEFAULT_ROW_UNIT`), the bounds and the slack.

    Attributes:
        problem: the stacked :class:`~qpucm.solvers.QPProblem` over ``x`` (nx,) plus
            ``n_slack`` slack variables.
        n_slack: how many slack variables follow ``x``.
        constraints: the rows of each constraint, and the bounds.
        nx: the size of the decision vector.
        tasks: the names of the objective's tasks (empty when unknown).
        slack_weight: the price of a slack variable, per (row unit)^2 (None: no slack).
    """

    problem: QPProblem
    n_slack: int
    constraints: ConstraintRows
    nx: int
    tasks: tuple[str, ...] = ()
    slack_weight: float | None = None

    def __str__(self) -> str:
        p = self.problem
        tasks = ", ".join(self.tasks) or "its tasks"
        lines = [
            f"QP over x ({self.nx},) + {self.n_slack} slack: {p.n_eq} eq, {p.n_in} ineq",
            f"  objective: sum w ||A x - b||^2 of {tasks}, {OBJECTIVE_UNIT}",
        ]
        sources = self.constraints.sources
        for i, r in enumerate(self.constraints.rows):
            source = sources[i] if i < len(sources) else None
            name = r.name or getattr(source, "name", "") or "?"
            lines.append(f"  {name}: {len(r.v)} {r.kind} rows, {_row_unit(r, source)}")
        for b in self.constraints.bounds:
            lines.append(f"  {b.name}: bounds on {len(b.lb)} variables, {BOUNDS_UNIT}")
        if self.n_slack:
            price = f", priced at {self.slack_weight:g} per unit^2" if self.slack_weight else ""
            lines.append(f"  slack: {self.n_slack} variables, their rows' units{price}")
        return "\n".join(lines)


def _row_unit(rows: Rows, source: object) -> str:
    """The unit of ``rows`` for a printout: a keep row holds a level's tasks (mm/s)."""
    if source is None and rows.name.startswith(KEEP_PREFIX):
        return "mm/s (a higher level's tasks, kept)"
    unit = getattr(source, "row_unit", None)
    return unit if isinstance(unit, str) and unit else DEFAULT_ROW_UNIT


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
    return QPBuild(problem, ns, rows, nx, slack_weight=options.slack_weight)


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
    build = assemble_build(P, c, ConstraintRows.of(state, constraints), options)
    build.tasks = tuple(str(getattr(t, "name", type(t).__name__)) for t in tasks)
    return build
