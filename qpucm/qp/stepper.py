"""One control step's solve: the weighted or lexicographic QP, its refinements, and the
second-order corrections of its rows, with the solvers' warm starts kept between steps.

The QP controller (one instrument) and the coupled controller of several instruments
(:mod:`qpucm.instruments.coupled`) both solve through a :class:`StepSolver`: they differ in
the state, tasks and rows they hand it and in how they predict the state after a step.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from time import perf_counter
from typing import Protocol

from qpucm.geometry.se3 import Array
from qpucm.qp.assemble import ShapeCache
from qpucm.qp.builder import BuildOptions, ConstraintRows
from qpucm.qp.corrections import Corrector, MismatchHistory, correctable
from qpucm.qp.lexicographic import solve_lexicographic
from qpucm.qp.objective import levels, objective
from qpucm.qp.solved import Solved
from qpucm.qp.weighted import solve_weighted
from qpucm.solvers import QPSolver, make_solver
from qpucm.tasks.objectives import Task
from qpucm.tasks.state import State


class StepOptions(Protocol):
    """What a step's solve reads of the controller's options
    (:class:`~qpucm.controllers.qp.QPOptions` has them all)."""

    @property
    def solver(self) -> str: ...
    @property
    def hierarchy(self) -> str: ...
    @property
    def refinements(self) -> int: ...
    @property
    def corrections(self) -> int: ...
    @property
    def seed_corrections(self) -> bool: ...
    @property
    def on_infeasible(self) -> str: ...
    @property
    def slack_weight(self) -> float: ...
    @property
    def residual_tolerance(self) -> float: ...


#: ``after(x) -> State``: the state at the pose the decision ``x`` (nx,) reaches in one period.
After = Callable[[Array], State]


@dataclass
class StepSolved:
    """A step's solve: the kept solution and whether its rows' corrections settled (when
    they did not, the caller checks the true margins where the step leads)."""

    solved: Solved
    settled: bool


class StepSolver:
    """The solvers of a QP step (three: the lexicographic levels each keep a warm start),
    its objective's cache, and the history that seeds each step's corrections.

    Args:
        options: the controller's options (:class:`StepOptions`).
    """

    def __init__(self, options: StepOptions) -> None:
        self.options = options
        self.solvers: list[QPSolver] = [make_solver(options.solver) for _ in range(3)]
        slack = options.slack_weight if options.on_infeasible == "slack" else None
        self.build_options = BuildOptions(slack_weight=slack)
        self.cache = ShapeCache()
        self.history = MismatchHistory()  # seeds each step's corrections
        self._cost: tuple[Array, Array] | None = None  # this step's weighted objective
        self._lower: Array | None = None

    def reset(self) -> None:
        self.history.clear()
        for s in self.solvers:
            s.reset()

    def counts(self) -> tuple[int, int, int]:
        """(solves, iterations, solves that reported none) of these solvers so far."""
        solvers = self.solvers
        return (
            sum(s.solves for s in solvers),
            sum(s.iterations_total for s in solvers),
            sum(s.unreported for s in solvers),
        )

    def since(self, before: tuple[int, int, int]) -> tuple[int, int]:
        """(solves, their iterations summed) since ``before`` (a :meth:`counts`); the
        iterations are -1 when a solve since then reported none."""
        solves, iterations, unreported = self.counts()
        return solves - before[0], iterations - before[1] if unreported == before[2] else -1

    def solve(
        self, state: State, tasks: list[Task], rows: ConstraintRows, inside: bool, after: After
    ) -> StepSolved:
        """The step, with second-order corrections of the rows in the inside phase
        (:mod:`qpucm.qp.corrections`); ``after`` predicts the state a solution leads to."""
        o = self.options
        t = perf_counter()
        if o.hierarchy == "weighted":
            self._cost = objective(tasks, state)
            # the Hessian of the tasks below path following, which refinements recentre
            lower = [t for t in tasks if t.priority > 1] if o.refinements else []
            self._lower = objective(lower, state)[0] if lower else None
        inside = inside and o.corrections > 0
        seed = self.history.seed() if inside and o.seed_corrections else {}
        corrector = Corrector(rows, seed)
        extra_build = perf_counter() - t
        best = self.solve_once(state, tasks, corrector.first_rows())
        settled = True
        if best.x is None or not inside or not correctable(rows, state, best.x):
            self.history.clear()
        else:
            settled = False
            for _ in range(o.corrections):
                t = perf_counter()
                assert best.x is not None
                fixed, settled = corrector.round(state, best.x, after(best.x))
                extra_build += perf_counter() - t
                if settled:  # the last solve already used these rows
                    break
                got = self.solve_once(state, tasks, rows.with_rows(fixed))
                extra_build += got.build_s
                if got.x is None:  # keep the first-order step rather than stop on a correction
                    break
                best = got
                corrector.accept(fixed)
            self.history.record(corrector.mismatches())
        best.build_s += extra_build
        return StepSolved(best, settled)

    def solve_once(self, state: State, tasks: list[Task], rows: ConstraintRows) -> Solved:
        o = self.options
        if o.hierarchy == "lexicographic":
            return solve_lexicographic(
                self.solvers, state, levels(tasks), rows, self.build_options, o.residual_tolerance
            )
        assert self._cost is not None
        return solve_weighted(
            self.solvers[0],
            self._cost,
            rows,
            self.build_options,
            o.residual_tolerance,
            self.cache,
            self._lower,
            o.refinements,
        )


def refuse(solved: Solved, breach: str) -> None:
    """Turn ``solved`` into a refusal: the step it keeps is predicted to breach a hard
    constraint (``breach``, a :meth:`~qpucm.constraints.base.Margin.describe` line); the
    robot stops before the breach rather than after it."""
    solved.solution.status = "step refused, " + breach.replace("breached", "would be breached")
    solved.x = None
