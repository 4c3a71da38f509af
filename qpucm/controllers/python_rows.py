"""The compiled step's constraints that have no kernel: a user's plain-Python constraints.

A constraint with the :class:`~qpucm.constraints.base.Constraint` protocol and no
second-order correction (no ``corrected``) joins the compiled step as it is: once a step,
its ``margin(state)`` is graded at the pose the robot reached and its ``rows(state)`` are
checked and written into the solver's rows after the built-ins' ones; the rest of the step
stays in the kernels. Its cost is its own Python time plus the bookkeeping here (the
benchmark ``qpucm bench``'s user-constraint rows measure both; ``benchmarks/python_plumbing.py``
the bookkeeping alone). Rows in the usual form (``eq`` or ``ineq``, float64 arrays of the
right shapes) are checked by :func:`~qpucm.constraints.base.usual_rows`, at a fraction of the
cost; any other form goes through the full check, which accepts it or names its fault.

Rows are ``eq`` or ``ineq`` (:class:`~qpucm.constraints.base.Rows`); a cone or a box
(:class:`~qpucm.constraints.base.Bounds`) has no place in the compiled step's problem:
:meth:`PythonRows.layout` says so, and the ``auto`` engine then runs the reference step.
The block keeps one kind together (the built-ins' kind first), so that a solver that takes
equalities and inequalities apart gets each as one slice of the stacked arrays.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

from qpucm.constraints.base import Constraint, Margin, Rows, checked, margin_fault, usual_rows
from qpucm.constraints.monitor import first_precondition
from qpucm.exceptions import RowsError

if TYPE_CHECKING:
    from qpucm.geometry.se3 import Array
    from qpucm.tasks.state import State

#: A layout: each constraint's kind and row count, in the order of the constraints.
Layout = tuple[tuple[str, int], ...]


def needs_reference(constraints: Sequence[Constraint]) -> str:
    """Why these constraints cannot join the compiled step (``""`` when they can): a
    second-order correction (``corrected``) needs the reference step's correction rounds."""
    for c in constraints:
        if callable(getattr(c, "corrected", None)):
            return f"constraint {c.name!r} (it has a second-order correction, corrected())"
    return ""


class PythonRows:
    """The plain-Python constraints of one compiled step (see the module).

    Args:
        constraints: the extra constraints, in the controller's order.
        equality_first: the built-in rows before this block are equalities (RCM): this
            block's equalities come first, then its inequalities (UCM: the other way).

    Attributes:
        layout: the kinds and row counts the solver's block was made for (None before the
            first inside step).
        values: each constraint's last graded margin (SI; NaN before the first).
        breaches: the margins of the last grading that are breaches.
    """

    def __init__(self, constraints: Sequence[Constraint], equality_first: bool) -> None:
        self.constraints = list(constraints)
        self.names = [c.name for c in self.constraints]
        self.equality_first = equality_first
        self.layout: Layout | None = None
        self.values = [math.nan] * len(self.constraints)
        self.breaches: list[Margin] = []
        self._order: list[int] = []  # the constraints in block order
        self._places: list[tuple[str, int, slice]] = []  # each constraint's kind, rows, slice
        self._views: list[tuple[str, int, Array, Array, Array | None]] = []  # see _bind
        self._views_of: Array | None = None  # the block they view

    # -- the rows ---------------------------------------------------------------------

    def rows(self, state: State) -> list[Rows]:
        """Each constraint's rows at ``state``, checked (kind, shapes, finiteness).

        Raises:
            RowsError: naming the constraint, the kind and the fault; a cone or a box
                cannot enter the compiled step's problem (see :meth:`fault`).
        """
        nx = state.nx
        out = []
        for c in self.constraints:
            try:
                r = c.rows(state)
            except RowsError as err:  # Rows(...) refused a kind before the name was known
                raise err.naming(c.name) from err
            out.append(r if usual_rows(r, nx) else self._checked(c, r, nx))
        return out

    def _checked(self, c: Constraint, r: object, nx: int) -> Rows:
        """``r``, what ``c.rows`` returned, through the full check (its fault named), when it
        is not in the usual form (:func:`~qpucm.constraints.base.usual_rows`)."""
        try:
            got = checked(r, nx, c.name)
        except RowsError as err:
            raise err.naming(c.name) from err
        if not isinstance(got, Rows) or got.kind == "cone":
            kind = "bounds" if not isinstance(got, Rows) else "cone"
            raise RowsError(c.name, kind, self.fault(kind))
        return got

    @staticmethod
    def fault(kind: str) -> str:
        """Why rows of ``kind`` cannot enter the compiled step."""
        return f"the compiled step takes eq and ineq rows; {kind} rows need qp.engine: reference"

    def layout_of(self, rows: Sequence[Rows]) -> Layout:
        """The layout of ``rows`` (one per constraint)."""
        return tuple((r.kind, int(r.M.shape[0])) for r in rows)

    def arrange(self, layout: Layout) -> tuple[int, int]:
        """Take ``layout`` as the block's: the constraints' block order and rows; returns
        (equality rows, inequality rows) of the block."""
        first = "eq" if self.equality_first else "ineq"
        self._order = sorted(range(len(layout)), key=lambda i: layout[i][0] != first)
        places: list[tuple[str, int, slice]] = [("", 0, slice(0))] * len(layout)
        at = 0
        for i in self._order:
            kind, n = layout[i]
            places[i] = (kind, n, slice(at, at + n))
            at += n
        self._places = places
        self._views_of = None  # bound at the first write
        self.layout = layout
        n_eq = sum(n for kind, n in layout if kind == "eq")
        return n_eq, at - n_eq

    def senses(self) -> list[bool]:
        """For each row of the block, in block order: True for an equality."""
        assert self.layout is not None
        return [self.layout[i][0] == "eq" for i in self._order for _ in range(self.layout[i][1])]

    def write(self, rows: Sequence[Rows], A: Array, upper: Array, lower: Array) -> bool:
        """``rows`` into the block when they have its layout (kinds and row counts): ``A``
        (k, nx) its rows' matrix, ``upper``, ``lower`` (k,) their bounds (an inequality's
        lower bound stays -inf); False when they do not (the block must be made again for
        :meth:`layout_of` ``rows``, and written again: part of it may be written)."""
        if self.layout is None:
            return False
        if A is not self._views_of:  # a new block: each constraint's views of it, once
            self._bind(A, upper, lower)
        for r, (kind, n, A_i, upper_i, lower_i) in zip(rows, self._views, strict=True):
            v = r.v
            if r.kind != kind or v.shape[0] != n:
                return False
            A_i[...] = r.M  # into a view: cheaper than a slice assignment, every step
            upper_i[...] = v
            if lower_i is not None:
                lower_i[...] = v
        return True

    def _bind(self, A: Array, upper: Array, lower: Array) -> None:
        """Each constraint's views of the block ``A``, ``upper``, ``lower`` (its lower bounds
        only for an equality), in the controller's order."""
        self._views = [
            (kind, n, A[at], upper[at], lower[at] if kind == "eq" else None)
            for kind, n, at in self._places
        ]
        self._views_of = A

    # -- the margins ------------------------------------------------------------------

    def grade(self, state: State, tolerance: float) -> str:
        """Each constraint's true margin at ``state`` (the reached pose): ``values`` and
        ``breaches`` (below ``-tolerance``); the reason to stop when a margin cannot be
        graded (not a :class:`Margin`, or NaN), else ``""``. A constraint's own
        ``precondition(state)``, when it has one, is asked too."""
        self.breaches = breaches = []
        values = self.values
        for i, c in enumerate(self.constraints):
            m = c.margin(state)
            if not _plain(m):
                fault = margin_fault(c.name, m)
                if fault:
                    values[i] = math.nan
                    return fault
            values[i] = v = float(m.margin)
            if v < -tolerance:
                breaches.append(m)
        return first_precondition(self.constraints, state)

    def margins_after(self, state: State) -> list[Margin]:
        """Each constraint's true margin at ``state`` (a predicted pose)."""
        return [c.margin(state) for c in self.constraints]


def _plain(m: object) -> bool:
    """``m`` is a :class:`Margin` of three finite-or-infinite floats (the usual case, without
    :func:`margin_fault`'s general checks)."""
    if type(m) is not Margin:
        return False
    a, b, c = m.margin, m.value, m.bound
    return (
        type(a) is float and type(b) is float and type(c) is float and a == a and b == b and c == c
    )
