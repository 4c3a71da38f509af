"""Second-order corrections of rows that are linear in the step.

A constraint's rows predict its quantity after the step to first order. After a solve, the
true quantity at the pose the step reaches replaces the prediction (the constraint's
``corrected`` method) and the QP is solved again, until the rows settle.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from qpucm.constraints.base import Constraint, Rows, checked
from qpucm.exceptions import RowsError
from qpucm.geometry.se3 import Array
from qpucm.kernels.inside_qp import SETTLED_MM
from qpucm.qp.builder import ConstraintRows
from qpucm.tasks.state import State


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

    def __init__(self, base: ConstraintRows, seed: dict[int, Array] | None = None) -> None:
        self.base = base
        seed = seed or {}
        self.seen: list[Array | None] = [seed.get(id(c)) for c in base.sources]
        self.current = [  # the seeded rows, checked as a round's are
            self._checked(_apply(c, r, m), c, r) if m is not None else r
            for r, c, m in zip(base.rows, base.sources, self.seen, strict=True)
        ]

    def first_rows(self) -> ConstraintRows:
        """The rows of the first solve: the base rows, corrected by the seed where given."""
        return self.base.with_rows(self.current)

    def mismatches(self) -> dict[int, Array]:
        """The last mismatch of each constraint that has one, by ``id(constraint)``."""
        return {
            id(c): m for c, m in zip(self.base.sources, self.seen, strict=True) if m is not None
        }

    def round(self, state: State, x: Array, after: State) -> tuple[list[Rows], bool]:
        """(the base rows corrected for the step ``x`` that reaches ``after``, settled)."""
        out: list[Rows] = []
        settled = True
        for i, (r, c) in enumerate(zip(self.base.rows, self.base.sources, strict=True)):
            try:
                new, moved = self._corrected(i, r, c, state, x, after)
            except RowsError as err:  # a correction's Rows(...) refused its kind
                raise err.naming(c.name) from err
            settled = settled and not moved
            out.append(new)
        return out, settled

    def _corrected(
        self, i: int, r: Rows, c: Constraint, state: State, x: Array, after: State
    ) -> tuple[Rows, bool]:
        """(constraint ``c``'s base rows ``r`` corrected for the step, checked; whether they
        moved by :data:`SETTLED_MM` or more since the last round)."""
        mismatch = getattr(c, "mismatch", None)
        apply = getattr(c, "apply_mismatch", None)
        if mismatch is not None and apply is not None:
            mm = mismatch(state, x, after)
            prev = self.seen[i]
            moved = np.abs(mm - prev) if prev is not None else np.abs(mm)
            self.seen[i] = mm
            return self._checked(apply(r, mm), c, r), bool(float(np.max(moved)) >= SETTLED_MM)
        fix: Callable[..., Rows] | None = getattr(c, "corrected", None)
        new = self._checked(fix(r, state, x, after), c, r) if fix is not None else r
        now = self.current[i]
        return new, bool(
            new is not now and len(new.v) and float(np.max(np.abs(new.v - now.v))) >= SETTLED_MM
        )

    def _checked(self, rows: Rows, c: Constraint, base: Rows) -> Rows:
        """``rows``, a correction of ``c``'s ``base`` rows, when they still fit the QP."""
        nx = self.base.nx
        if nx is None:  # rows assembled by hand: nothing to check them against
            return rows
        got = checked(rows, nx, c.name, base)
        if not isinstance(got, Rows):
            raise RowsError(c.name, "bounds", "a correction must return Rows, not Bounds")
        return got

    def accept(self, rows: list[Rows]) -> None:
        """The rows of the round whose solve was kept."""
        self.current = rows


def _apply(c: object, rows: Rows, mismatch: Array) -> Rows:
    apply = getattr(c, "apply_mismatch", None)
    return apply(rows, mismatch) if apply is not None else rows


class MismatchHistory:
    """The last two steps' settled mismatches of each constraint, extrapolated into the seed
    of the next step's first solve: the linearisation error changes little from one step to
    the next, so the corrections start close to where they end (fewer solves a step)."""

    def __init__(self) -> None:
        self._last: dict[int, tuple[Array, Array | None]] = {}

    def clear(self) -> None:
        self._last.clear()

    def last(self, constraint: object) -> tuple[Array, Array | None] | None:
        """``constraint``'s last settled mismatch and the one before (or None), mm."""
        return self._last.get(id(constraint))

    def seed(self) -> dict[int, Array]:
        """``2 m_k - m_{k-1}`` (or ``m_k`` after one step), mm, by ``id(constraint)``."""
        return {k: m if prev is None else 2.0 * m - prev for k, (m, prev) in self._last.items()}

    def record(self, mismatches: dict[int, Array]) -> None:
        self._last = {k: (m, self._last.get(k, (None, None))[0]) for k, m in mismatches.items()}
