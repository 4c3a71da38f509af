"""One QP over every instrument's joints: each instrument keeps its own tasks, RCM or UCM
rows, path progress, phase and monitor; the tool-to-tool clearances couple them.

The decision vector ``x`` (nx,) stacks the joint velocities of the instruments still moving,
in the scenario's order (:class:`~qpucm.tasks.state.State`). Each instrument's controller (a
:class:`~qpucm.controllers.qp.QPController`) supplies its phase's tasks and constraints, wrapped
onto ``x`` (:mod:`qpucm.instruments.adapters`); the coupled controller adds one
:class:`~qpucm.constraints.clearance.ToolClearance` row per pair of tools, solves once
(the same weighted or lexicographic QP, refinements and second-order corrections as one
instrument's, :class:`~qpucm.qp.stepper.StepSolver`) and hands each instrument its share.
An instrument that has ended (end of path, or stopped) stays where it is: its tool is still
an obstacle to the others (its rows' columns are empty).

Safety is shared: when any instrument must stop (a breach of its own constraints, a failed
precondition, an unusable Jacobian), when a pair of tools is closer than its clearance at
the poses reached, or when the QP fails, every instrument stops, with the reason naming the
instrument or pair.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from time import perf_counter
from typing import Any

import numpy as np

from qpucm.constraints.base import Constraint, Margin
from qpucm.controllers.base import StepRecord, StepStart
from qpucm.controllers.qp import QPController
from qpucm.exceptions import ConfigError, GeometryError, RowsError
from qpucm.geometry.se3 import Array, Pose
from qpucm.instruments.adapters import ConstraintOn, TaskOn
from qpucm.qp.builder import ConstraintRows
from qpucm.qp.solved import Solved
from qpucm.qp.stepper import StepSolver, refuse
from qpucm.tasks.objectives import Task
from qpucm.tasks.state import InstrumentState, State

_NO_COLUMNS = np.zeros((6, 0))  # an instrument that no longer moves: no joint velocity


@dataclass
class Held:
    """An instrument at one step: its configuration ``q`` (nq,) and its pose (world <- R_e);
    ``moving`` False once its run has ended (it stays at ``q``). ``measured``: the pose its
    camera gave this step (world <- R_e), which the QP sees in place of ``pose``; None
    without a camera (the monitor always grades ``forward(q)``)."""

    q: Array
    pose: Pose
    moving: bool
    measured: Pose | None = None


class CoupledQP:
    """The coupled QP of several instruments.

    Args:
        controllers: one :class:`QPController` per instrument, in the scenario's order (their
            own solvers are not used: the coupled QP solves for all).
        names: the instruments' names.
        pairs: the tool-to-tool clearance constraints, on the state of every instrument
            (index i: the i-th controller), each with ``rows``, ``margin`` and ``name``.
        tolerance: a pair's margin below ``-tolerance`` (m) at the poses reached is a breach.
    """

    name = "qp"

    def __init__(
        self,
        controllers: Sequence[QPController],
        names: Sequence[str],
        pairs: Sequence[Constraint],
        tolerance: float,
    ) -> None:
        self.controllers = list(controllers)
        self.names = list(names)
        self.pairs = list(pairs)
        self.tolerance = tolerance
        moving = [c for c in self.controllers if isinstance(c, QPController)]
        if not moving:
            raise ConfigError("instruments", "a coupled QP needs one instrument that moves")
        self.options = moving[0].options  # the scenario's qp section, shared
        self.stepper = StepSolver(self.options)
        self._wrapped: dict[tuple[int, int], Any] = {}  # (id(object), column block) -> wrapper
        self._records: dict[int, StepRecord] = {}
        self._q: dict[int, Array] = {}
        self._set_up()

    def _set_up(self) -> None:
        """The engine's own set-up (none here: the reference parts of each controller)."""

    @property
    def solver_name(self) -> str:
        return self.options.solver

    def reset(self) -> None:
        self.stepper.reset()
        self._records.clear()

    # -- one step for all --------------------------------------------------------------

    def step_all(self, held: Sequence[Held], pair_breach: Margin | None, k: int) -> None:
        """Compute step ``k``'s command of every moving instrument (read back with
        :meth:`record_of`). ``pair_breach``: a tool pair breached at the poses reached
        (graded by the run), which stops every instrument."""
        t0 = perf_counter()
        moving = [i for i, h in enumerate(held) if h.moving]
        starts = {i: self.controllers[i].begin_step(held[i].q, held[i].measured) for i in moving}
        why = self._why_stop(starts, pair_breach, k)
        if why:
            self._finish(
                held, starts, {i: self.controllers[i].halt_record(why) for i in moving}, t0
            )
            return
        done = {i: self.controllers[i]._advance_phase(starts[i].snap) for i in moving}
        t_geo = perf_counter()
        state = self._state(held, starts)
        before = self.stepper.counts()
        try:  # the rows, and the solves with their correction rounds (which check theirs)
            tasks, constraints = self._problem(state, moving, done)
            rows = ConstraintRows.of(state, constraints)
            t_rows = perf_counter() - t_geo
            got = self._solve(state, held, tasks, rows)
        except GeometryError as err:
            self._stop_all(held, starts, str(err), "geometry", t0)
            return
        except RowsError as err:  # never dropped, never solved: every instrument stops
            self._stop_all(held, starts, f"{err} at step {k}; robot stopped", "bad rows", t0)
            return
        records = self._records_of(state, starts, done, got, t0, t_geo, t_rows)
        self._count(records, before)
        self._finish(held, starts, records, t0)

    def record_of(self, i: int, q: Array) -> StepRecord:
        """Instrument ``i``'s record of the last :meth:`step_all` (``q``: its configuration
        then, checked: the instrument's loop must not have moved it since)."""
        seen = self._q.get(i)
        if seen is None or not np.array_equal(q, seen):
            raise RuntimeError(f"instrument {self.names[i]}: step asked at another q")
        return self._records.pop(i)

    # -- pieces --------------------------------------------------------------------------

    def _why_stop(self, starts: dict[int, StepStart], pair: Margin | None, k: int) -> str:
        for i, pre in starts.items():
            if pre.why:
                return f"{self.names[i]}: {pre.why}"
        if pair is not None:
            return pair.describe(k, self.tolerance)
        return ""

    def _state(self, held: Sequence[Held], starts: dict[int, StepStart]) -> State:
        """The state of every instrument at the poses the controllers see; the moving ones
        own consecutive columns of ``x``."""
        out, col = [], 0
        dt, t = self.controllers[0].dt, 0.0
        for i, h in enumerate(held):
            ctrl = self.controllers[i]
            if i in starts:
                pre = starts[i]
                nv = ctrl.robot.nv
                cols, J, pose = slice(col, col + nv), pre.J, pre.snap.pose
                col += nv
                t = ctrl.clock_s
            else:
                cols, J, pose = slice(col, col), _NO_COLUMNS, h.pose
            out.append(
                InstrumentState(ctrl.tool, h.q, pose, ctrl.robot.jacobian, cols, self.names[i], J)
            )
        return State(tuple(out), dt, col, t)

    def _problem(
        self, state: State, moving: list[int], done: dict[int, bool]
    ) -> tuple[list[Task], list[Constraint]]:
        """Every moving instrument's tasks and constraints on ``x``, then the pairs' rows;
        ``done`` gains each instrument whose path projection reached its end."""
        tasks: list[Task] = []
        constraints: list[Constraint] = []
        for i in moving:
            ctrl = self.controllers[i]
            own = state.alone(i)
            if ctrl.phase == "inside" and ctrl.path_objective is not None:
                done[i] = done[i] or ctrl.path_objective.path_target(own).projection.at_end
            tasks += [self._wrap(TaskOn, t, i) for t in ctrl.tasks()]
            constraints += [self._wrap(ConstraintOn, c, i) for c in ctrl.constraints()]
        return tasks, [*constraints, *self.pairs]

    def _wrap(self, kind: Any, obj: Any, i: int) -> Any:
        """One wrapper per object and instrument, kept between steps (the corrections'
        history is keyed by the constraint object)."""
        key = (id(obj), i)
        got = self._wrapped.get(key)
        if got is None or (got.task if kind is TaskOn else got.constraint) is not obj:
            prefix = f"{self.names[i]}."
            got = kind(obj, i) if kind is TaskOn else kind(obj, i, prefix)
            self._wrapped[key] = got
        return got

    def _solve(
        self, state: State, held: Sequence[Held], tasks: list[Task], rows: ConstraintRows
    ) -> Solved:
        inside = any(self.controllers[i].phase == "inside" for i, h in enumerate(held) if h.moving)
        got = self.stepper.solve(state, tasks, rows, inside, lambda x: self._after(state, x))
        best = got.solved
        if best.x is not None and not got.settled:
            ahead = self._predicted_breach(state, best.x)
            if ahead is not None:
                refuse(best, ahead)
        return best

    def _after(self, state: State, x: Array) -> State:
        """Every instrument's state one period after the command ``x``."""
        out = []
        for i, inst in enumerate(state.instruments):
            pose = inst.pose
            if inst.columns.stop > inst.columns.start:
                ctrl = self.controllers[i]
                pose = ctrl._after(state.alone(i), inst.q, np.asarray(x)[inst.columns]).main.pose
            out.append(
                InstrumentState(inst.tool, inst.q, pose, inst.jacobian, inst.columns, inst.name)
            )
        return State(tuple(out), state.dt, state.nx, state.t + state.dt)

    def _predicted_breach(self, state: State, x: Array) -> str | None:
        """The first hard constraint breached where ``x`` leads (an instrument's own, or a
        pair), as a message; None when they all hold."""
        after = self._after(state, x)
        for i, inst in enumerate(state.instruments):
            if inst.columns.stop == inst.columns.start:
                continue
            ctrl = self.controllers[i]
            for c in (ctrl.lateral, *ctrl.extra_constraints):
                m = c.margin(after.alone(i))
                if ctrl.breached(m):
                    return f"{self.names[i]}: {m.describe(None, ctrl.monitor.tolerance)}"
        for pair in self.pairs:
            m = pair.margin(after)
            if m.margin < -self.tolerance:
                return m.describe(None, self.tolerance)
        return None

    def _records_of(
        self,
        state: State,
        starts: dict[int, StepStart],
        done: dict[int, bool],
        got: Solved,
        t0: float,
        t_geo: float,
        t_rows: float,
    ) -> dict[int, StepRecord]:
        sol = got.solution
        if got.x is None:
            why = f"QP {sol.status} (solver {self.options.solver}); robot stopped"
            return {i: self._stopped(i, why, sol.status, sol.iterations) for i in starts}
        t_end = perf_counter()
        build = t_rows + got.build_s
        times = (t_geo - t0, build, t_end - t_geo - build)
        out = {}
        for i, pre in starts.items():
            cols = state.instruments[i].columns
            mine = Solved(np.array(got.x[cols]), sol, got.slack, got.build_s)
            out[i] = self.controllers[i].command_record(mine, pre.J, pre.snap, done[i], times)
        return out

    def _stopped(self, i: int, reason: str, status: str, iterations: int = 0) -> StepRecord:
        rec = self.controllers[i].halt_record(reason)
        rec.solver_status, rec.iterations, rec.residual = status, iterations, math.inf
        return rec

    def _stop_all(
        self,
        held: Sequence[Held],
        starts: dict[int, StepStart],
        reason: str,
        status: str,
        t0: float,
    ) -> None:
        self._finish(held, starts, {i: self._stopped(i, reason, status) for i in starts}, t0)

    def _finish(
        self,
        held: Sequence[Held],
        starts: dict[int, StepStart],
        records: dict[int, StepRecord],
        t0: float,
    ) -> None:
        for i, pre in starts.items():
            ctrl = self.controllers[i]
            self._records[i] = ctrl.end_step(held[i].q, pre, records[i], t0)
            self._q[i] = held[i].q

    def _count(self, records: dict[int, StepRecord], before: tuple[int, int, int]) -> None:
        """Each record's solves: the coupled QP's since ``before``."""
        solves, iterations = self.stepper.since(before)
        for rec in records.values():
            rec.solves, rec.iterations_total = solves, iterations


class Member:
    """One instrument's controller as its simulation loop sees it: every attribute is the
    controller's, but :meth:`step` returns the instrument's share of the coupled QP's
    solve (:meth:`CoupledQP.step_all` ran it for every instrument first)."""

    def __init__(self, controller: QPController, coupled: CoupledQP, index: int) -> None:
        object.__setattr__(self, "_controller", controller)
        object.__setattr__(self, "_coupled", coupled)
        object.__setattr__(self, "_index", index)

    def step(self, q: Array, measured_pose: Pose | None = None) -> StepRecord:
        return self._coupled.record_of(self._index, q)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._controller, name)

    def __setattr__(self, name: str, value: Any) -> None:  # dt, clock_s: the controller's
        setattr(self._controller, name, value)
