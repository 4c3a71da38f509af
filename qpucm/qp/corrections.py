"""Second-order corrections of rows that are linear in the step.

A constraint's rows predict its quantity after the step to first order. After a solve, the
true quantity at the pose the step reaches replaces the prediction (the constraint's
``corrected`` method) and the QP is solved again, until the rows settle.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from qpucm.constraints.base import Rows
from qpucm.geometry.se3 import Array
from qpucm.qp.builder import ConstraintRows
from qpucm.tasks.state import State

#: Rows that move by less than this between two rounds have settled (mm): 1 % of the
#: 1e-3 mm the constraints are held to.
SETTLED_MM = 1e-5


def correctable(rows: ConstraintRows, state: State, x: Array) -> bool:
    """Whether any constraint can (and needs to) correct its rows for the step ``x``."""
    for c in rows.sources:
        if getattr(c, "corrected", None) is None:
            continue
        needs = getattr(c, "needs_correction", None)
        if needs is None or needs(state, x):
            return True
    return False


class Corrector:
    """One step's correction rounds: each round corrects the base rows for the last step
    and says whether they settled (the last solve already used them).

    A constraint with ``mismatch(state, x, after) -> Array`` and
    ``apply_mismatch(rows, mismatch) -> Rows`` settles when its mismatch (mm) moves by less
    than :data:`SETTLED_MM` (the first solve used a zero mismatch); one with only
    ``corrected(rows, state, x, after)`` settles when its rows do.
    """

    def __init__(self, base: ConstraintRows) -> None:
        self.base = base
        self.current = list(base.rows)
        self.seen: list[Array | None] = [None] * len(base.rows)

    def round(self, state: State, x: Array, after: State) -> tuple[list[Rows], bool]:
        """(the base rows corrected for the step ``x`` that reaches ``after``, settled)."""
        out: list[Rows] = []
        settled = True
        for i, (r, c) in enumerate(zip(self.base.rows, self.base.sources, strict=True)):
            mismatch = getattr(c, "mismatch", None)
            apply = getattr(c, "apply_mismatch", None)
            if mismatch is not None and apply is not None:
                mm = mismatch(state, x, after)
                prev = self.seen[i]
                moved = np.abs(mm - prev) if prev is not None else np.abs(mm)
                if float(np.max(moved)) >= SETTLED_MM:
                    settled = False
                self.seen[i] = mm
                out.append(apply(r, mm))
                continue
            fix: Callable[..., Rows] | None = getattr(c, "corrected", None)
            new = fix(r, state, x, after) if fix is not None else r
            now = self.current[i]
            if new is not now and len(new.v) and float(np.max(np.abs(new.v - now.v))) >= SETTLED_MM:
                settled = False
            out.append(new)
        return out, settled

    def accept(self, rows: list[Rows]) -> None:
        """The rows of the round whose solve was kept."""
        self.current = rows
