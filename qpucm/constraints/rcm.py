"""RCM: the tool body passes through the incision centre (a bilateral, equality constraint)."""

from __future__ import annotations

from qpucm.constraints.base import Margin, Rows
from qpucm.constraints.lateral import (
    _EYE2,
    _NO_FACETS,
    LateralConstraint,
    lateral_margin,
    lateral_rows,
)
from qpucm.geometry.incision import Incision
from qpucm.tasks.state import State


class RCMEquality(LateralConstraint):
    """RCM: ``B (d + Te dd/dt) = (1 - lambda Te) B d`` — the two in-plane rows of d_rcm decay
    at the rate lambda (the QP counterpart of eq. 40, on the true lateral vector)."""

    name = "rcm"
    kind = "rcm"

    def __init__(self, incision: Incision, lam: float) -> None:
        super().__init__(incision)
        self.lam = lam
        self.bound = 0.0

    def rows(self, state: State) -> Rows:
        snap = state.snapshot(self.incision)
        A, v = lateral_rows(snap, self._J(state), state.dt, self.lam, _NO_FACETS, 0.0)
        return Rows("eq", state.widen(A), v, name=self.name, shift=_EYE2)

    def margin(self, state: State) -> Margin:
        """``-||d_rcm||``: the tool must pass through O_r (bound 0, m)."""
        return lateral_margin(self.kind, state.snapshot(self.incision), 0.0, "bound")
