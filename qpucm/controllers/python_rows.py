"""The compiled step's constraints that have no kernel: a user's plain-Python constraints.

A constraint with the :class:`~qpucm.constraints.base.Constraint` protocol and no
second-order correction (no ``corrected``) joins the compiled step as it is: once a step,
its ``margin(state)`` is graded at the pose the robot reached and its ``rows(state)`` are
checked and written into the solver's rows after the built-ins' ones; the rest of the step
stays in the kernels. Its cost is its own Python time plus the bookkeeping here (the
benchmark ``qpucm bench``'s user-constraint rows measure both; ``benchmarks/python_plumbing.py``
the bookkeeping alone). Rows in the usual form (``eq`` or ``ineq`` of the block's layout,
float64 arrays of its shapes, no ``shift``) are checked and written in one pass
(:meth:`PythonRows.put`: a few identity and shape tests, then one compiled call,
:func:`~qpucm.kernels.inside_qp.finite_into`, that tests every value and copies the rows only
when all are finite); any other form goes through
:func:`~qpucm.constraints.base.usual_rows` or the full check, which accepts it or names its
fault, and :meth:`PythonRows.write` (``tests/test_python_plumbing.py`` holds the two ways to
the same block, exactly (==), and the same refusals).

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

import numpy as np

from qpucm.constraints.base import Constraint, Margin, Rows, checked, margin_fault, usual_rows
from qpucm.constraints.monitor import first_precondition
from qpucm.exceptions import RowsError
from qpucm.kernels.inside_qp import finite_into

if TYPE_CHECKING:
    from qpucm.geometry.se3 import Array
    from qpucm.tasks.state import State

#: A layout: each constraint's kind and row count, in the order of the constraints.
Layout = tuple[tuple[str, int], ...]

#: The kinds of the block, as the literals a constraint's code writes (PythonRows.put tests a
#: row's kind against them by identity first, then a ``str`` of the same text by value).
_KINDS = {"eq": "eq", "ineq": "ineq"}
_FLOAT64 = np.dtype(np.float64)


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
        # for put: each constraint with its kind, shapes and views (see _bind)
        self._flat: list[tuple[Constraint, str, tuple[int, int], tuple[int], Array, Array, Array]]
        self._flat = []
        self._flat_nx = -1  # the columns of x they were made for
        self._views_of: Array | None = None  # the block they view
        # the constraints that have a precondition, once (asked at each grading)
        self._preconditions = [
            c for c in self.constraints if getattr(c, "precondition", None) is not None
        ]

    # -- the rows ---------------------------------------------------------------------

    def rows(self, state: State) -> list[Rows]:
        """Each constraint's rows at ``state``, checked (kind, shapes, finiteness).

        Raises:
            RowsError: naming the constraint, the kind and the fault; a cone or a box
                cannot enter the compiled step's problem (see :meth:`fault`).
        """
        return self._rest(state, [])

    def put(self, state: State, A: Array, upper: Array, lower: Array) -> list[Rows] | None:
        """Each constraint's rows at ``state``, checked as :meth:`rows` checks them and
        written into the block ``A`` (k, nx), ``upper``, ``lower`` (k,) as :meth:`write`
        writes them, in one pass: None when every constraint's rows were in the usual form
        (kind ``eq`` or ``ineq`` of the block's layout, float64 ``M`` (n, nx) and ``v``
        (n,) of its row count, no ``shift``), all finite, and so written. Otherwise the
        checked rows of every constraint (the ones read so far, the rest then read), for
        the caller to :meth:`write` (and to make the block again when their layout is not
        its own); a constraint's ``rows`` is called once a step either way.

        Raises:
            RowsError: as :meth:`rows`; a row that is not finite is never written.
        """
        if self.layout is None:  # the first step: no block yet
            return self.rows(state)
        nx = state.nx
        if A is not self._views_of or nx != self._flat_nx:
            self._bind(A, upper, lower, nx)
        done: list[Rows] = []
        for c, kind, shape, vshape, A_i, upper_i, lower_i in self._flat:
            try:
                r = c.rows(state)
            except RowsError as err:  # Rows(...) refused a kind before the name was known
                raise err.naming(c.name) from err
            # the usual form, in a few identity and shape tests; the finiteness test and
            # the copy in one compiled call (which writes nothing when a value is not finite)
            if type(r) is Rows:
                rk, M, v = r.kind, r.M, r.v
                if (
                    (rk is kind or (type(rk) is str and rk == kind))  # a literal: kind itself
                    and r.shift is None
                    and type(M) is np.ndarray
                    and type(v) is np.ndarray
                    and M.dtype is _FLOAT64
                    and v.dtype is _FLOAT64
                    and M.shape == shape
                    and v.shape == vshape
                    and finite_into(M.ravel(), v, A_i, upper_i, lower_i)
                ):
                    done.append(r)
                    continue
            done.append(r if usual_rows(r, nx) else self._checked(c, r, nx))  # type: ignore[arg-type]
            return self._rest(state, done)
        return None

    def _rest(self, state: State, done: list[Rows]) -> list[Rows]:
        """``done``, the checked rows of the first constraints, with the others' rows at
        ``state``, read and checked."""
        nx = state.nx
        for c in self.constraints[len(done) :]:
            try:
                r = c.rows(state)
            except RowsError as err:  # Rows(...) refused a kind before the name was known
                raise err.naming(c.name) from err
            done.append(r if usual_rows(r, nx) else self._checked(c, r, nx))
        return done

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

    def _bind(self, A: Array, upper: Array, lower: Array, nx: int | None = None) -> None:
        """Each constraint's views of the block ``A``, ``upper``, ``lower`` (its lower bounds
        only for an equality), in the controller's order: for :meth:`write`, and for
        :meth:`put` with its rows' shapes on ``x`` (nx,) and ``A``'s rows flattened (each
        constraint's rows are whole rows of the C-ordered block: a view)."""
        self._views = [
            (kind, n, A[at], upper[at], lower[at] if kind == "eq" else None)
            for kind, n, at in self._places
        ]
        nx = A.shape[1] if nx is None else nx
        self._flat = [  # an inequality's lower bounds: its upper ones again (finite_into)
            (c, _KINDS.get(kind, ""), (n, nx), (n,), A_i.reshape(-1), upper_i,
             upper_i if lower_i is None else lower_i)
            for c, (kind, n, A_i, upper_i, lower_i) in zip(
                self.constraints, self._views, strict=True
            )
        ]  # fmt: skip
        if not A.flags.c_contiguous:  # reshape(-1) would copy: put would write a copy
            raise AssertionError("the Python block's matrix must be C-ordered")
        self._flat_nx = nx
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
            # the usual case, without margin_fault's general checks: a Margin of three floats
            # that are not NaN (finite or infinite)
            plain = type(m) is Margin
            if plain:
                v, value, bound = m.margin, m.value, m.bound
                plain = (
                    type(v) is float and type(value) is float and type(bound) is float
                    and v == v and value == value and bound == bound
                )  # fmt: skip
            if not plain:
                fault = margin_fault(c.name, m)
                if fault:
                    values[i] = math.nan
                    return fault
                v = float(m.margin)
            values[i] = v
            if v < -tolerance:
                breaches.append(m)
        return first_precondition(self._preconditions, state) if self._preconditions else ""

    def margins_after(self, state: State) -> list[Margin]:
        """Each constraint's true margin at ``state`` (a predicted pose)."""
        return [c.margin(state) for c in self.constraints]
