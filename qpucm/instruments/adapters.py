"""One instrument's tasks and constraints in a QP over several instruments' joints.

A task or constraint of one instrument is written on a one-instrument state, its decision
vector that instrument's joint velocity (nv,). In the coupled QP the decision vector ``x``
(nx,) stacks every instrument's; :class:`TaskOn` and :class:`ConstraintOn` hand the wrapped
object the instrument's state alone (:meth:`State.alone`) and place its rows, Jacobian or
Hessian in the instrument's columns. Second-order corrections go through the same way: the
wrapped constraint gets its own state, its own share of ``x`` and its own state after the
step, and keeps the rows' (widened) matrix as it is.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from qpucm.constraints.base import Bounds, Constraint, Rows
from qpucm.geometry.se3 import Array
from qpucm.tasks.objectives import Task
from qpucm.tasks.state import State

#: The optional members of a constraint that the corrections and the monitor look for.
_CORRECTION_MEMBERS = ("corrected", "mismatch", "apply_mismatch", "needs_correction")


class TaskOn:
    """``task`` of instrument ``instrument`` on the stacked decision vector.

    Its Jacobian (k, nv) becomes (k, nx) with zeros outside the instrument's columns; a
    task's own Hessian ``(P, c)`` (nv, nv), (nv,) becomes a block of (nx, nx), (nx,)."""

    def __init__(self, task: Task, instrument: int) -> None:
        self.task = task
        self.instrument = instrument
        self.name = f"{getattr(task, 'name', type(task).__name__)}[{instrument}]"
        self.priority = int(getattr(task, "priority", 1))
        self.weight = float(getattr(task, "weight", 1.0))
        if getattr(task, "hessian", None) is not None:
            self.hessian = self._hessian

    def jacobian(self, state: State) -> Array:
        return state.widen(self.task.jacobian(state.alone(self.instrument)), self.instrument)

    def target(self, state: State) -> Array:
        return self.task.target(state.alone(self.instrument))

    def _hessian(self, state: State) -> tuple[Array, Array]:
        P_i, c_i = self.task.hessian(state.alone(self.instrument))  # type: ignore[attr-defined]
        cols = state.instruments[self.instrument].columns
        P, c = np.zeros((state.nx, state.nx)), np.zeros(state.nx)
        P[cols, cols] = P_i
        c[cols] = c_i
        return P, c


class ConstraintOn:
    """``constraint`` of instrument ``instrument`` on the stacked decision vector: its rows'
    matrix (k, nv) widened to (k, nx), its box bounds to (nx,) (infinite outside its
    columns), its corrections made on the instrument's own state and share of ``x``."""

    def __init__(self, constraint: Constraint, instrument: int, prefix: str = "") -> None:
        self.constraint = constraint
        self.instrument = instrument
        self.name = f"{prefix}{constraint.name}"
        self.row_unit = getattr(constraint, "row_unit", None)
        for member in _CORRECTION_MEMBERS:
            if getattr(constraint, member, None) is not None:
                setattr(self, member, getattr(self, f"_{member}"))

    def _own(self, state: State) -> State:
        return state.alone(self.instrument)

    def _share(self, state: State, x: Array) -> Array:
        return np.asarray(x)[state.instruments[self.instrument].columns]

    def rows(self, state: State) -> Rows | Bounds:
        got = self.constraint.rows(self._own(state))
        if isinstance(got, Bounds):
            cols = state.instruments[self.instrument].columns
            lb, ub = np.full(state.nx, -np.inf), np.full(state.nx, np.inf)
            lb[cols], ub[cols] = got.lb, got.ub
            return Bounds(lb, ub, self.name)
        M = state.widen(got.M, self.instrument)
        return Rows(got.kind, M, got.v, got.radius, got.name, got.shift, got.norm_shift)

    def margin(self, state: State) -> Any:
        return self.constraint.margin(self._own(state))

    def _corrected(self, rows: Rows, state: State, x: Array, after: State) -> Rows:
        c: Any = self.constraint
        return c.corrected(rows, self._own(state), self._share(state, x), self._own(after))

    def _mismatch(self, state: State, x: Array, after: State) -> Array:
        c: Any = self.constraint
        return c.mismatch(self._own(state), self._share(state, x), self._own(after))

    def _apply_mismatch(self, rows: Rows, mismatch: Array) -> Rows:
        c: Any = self.constraint
        return c.apply_mismatch(rows, mismatch)

    def _needs_correction(self, state: State, x: Array) -> bool:
        c: Any = self.constraint
        return bool(c.needs_correction(self._own(state), self._share(state, x)))
