"""Outside the hole: the tool's alignment with the incision as an equality constraint."""

from __future__ import annotations

import math

import numpy as np

from qpucm.constraints.base import Margin, Rows
from qpucm.constraints.lateral import MM
from qpucm.geometry.incision import Incision
from qpucm.geometry.se3 import orthogonal_basis
from qpucm.tasks.alignment import AlignmentTask
from qpucm.tasks.state import State


class AlignmentEquality:
    """Outside phase: the two rows of e_rcm orthogonal to the chord decay at the rate lambda
    (the QP counterpart of the primary task of eq. 46), in milliradians per period."""

    name = "alignment"
    row_unit = "mrad over one step"  # for printouts (QPBuild): not the lateral rows' mm

    def __init__(self, incision: Incision, lam: float) -> None:
        self.incision = incision
        self.lam = lam
        self.task = AlignmentTask()

    def rows(self, state: State) -> Rows:
        snap = state.snapshot(self.incision)
        e = self.task.error(snap)
        c = snap.closest.point
        B = orthogonal_basis(c / np.linalg.norm(c))  # e_rcm is orthogonal to the chord
        M = B @ (self.task.jacobian(snap) @ state.main.J)
        dt = state.dt
        return Rows("eq", state.widen(MM * dt * M), -MM * self.lam * dt * (B @ e), name=self.name)

    def margin(self, state: State) -> Margin:
        """Alignment is a task of the outside phase, not a safety bound: always held."""
        return Margin(self.name, "alignment", 0.0, math.inf, math.inf, "rad", "none")
