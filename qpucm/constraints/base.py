"""The rows a constraint contributes to the QP, its true margin, and the protocol."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal, Protocol, TypeGuard, get_args

import numpy as np

from qpucm.exceptions import RowsError
from qpucm.geometry.se3 import Array
from qpucm.kernels.inside_qp import all_finite, corrected_rhs
from qpucm.kernels.linalg import dot, kernel_array

if TYPE_CHECKING:
    from qpucm.tasks.state import State

RowKind = Literal["eq", "ineq", "cone"]
#: The kinds of rows, a closed set: anything else is refused (never dropped from the QP).
ROW_KINDS: tuple[RowKind, ...] = get_args(RowKind)
KIND_FAULT = f"not a kind of row (allowed: {', '.join(ROW_KINDS)})"


@dataclass(frozen=True)
class Rows:
    """Constraint rows on the decision vector x (nx,): the joint velocity (nv,), m/s or
    rad/s, for one instrument.

    * ``eq``: ``M @ x == v``;
    * ``ineq``: ``M @ x <= v``;
    * ``cone``: ``||M @ x + v|| <= radius``.

    A row bounds where something will be after one period Te. qpucm's lateral rows (RCM,
    UCM, walls, canals) are in millimetres of motion over that step: ``M`` in mm per unit of
    x (Te included), ``v`` and ``radius`` in mm, so a solver's tolerance reads in mm.

    Attributes:
        kind: which of the three.
        M: (k, nx), row units per unit of x. v: (k,), row units. radius: cone radius
            (same units as ``M @ x + v``).
        name: the constraint's name, for records.
        shift: (k, 2) or None. Lateral rows are affine in the predicted in-plane lateral
            vector ``p(x) = B (d + Te L J x)`` (mm). When the true prediction differs from the
            linear one by ``m`` (2,), the same rows hold for the truth after
            ``v -= shift @ m`` (eq, ineq) or ``v += m`` (cone, ``shift`` = identity).
    """

    kind: RowKind
    M: Array
    v: Array
    radius: float = 0.0
    name: str = ""
    shift: Array | None = None
    norm_shift: bool = False

    def __post_init__(self) -> None:
        if not _is_kind(self.kind):  # the earliest place: the shapes are checked per step
            raise RowsError(self.name, self.kind, KIND_FAULT)

    def fault(self, nx: int, base: Rows | None = None) -> str:
        """Why these rows cannot enter a QP over ``x`` (nx,), or ``""``: a kind outside
        :data:`ROW_KINDS`, ``M`` not (k, nx), ``v`` not (k,), ``shift`` not (k, 2), a value
        that is not finite (a row holds a number: an infinite one is refused too), a cone
        radius < 0 or infinite. ``base``: rows already checked of which these are a
        correction; when they share its ``M``, kind, radius and ``shift``, only ``v`` is
        checked (a correction moves ``v`` alone: the per-step cost stays one array)."""
        if not _is_kind(self.kind):  # built by hand, past the constructor
            return KIND_FAULT
        M, v, shift = self.M, self.v, self.shift
        same = (
            base is not None
            and M is base.M
            and shift is base.shift
            and self.kind == base.kind
            and self.radius == base.radius
        )
        if not same:
            if not _numeric(M) or M.ndim != 2 or M.shape[1] != nx:
                return f"{_described('M', M)}, expected a (k, {nx}) float array (k rows on x)"
            k = M.shape[0]
            if shift is not None and (not _numeric(shift) or shift.shape != (k, 2)):
                return f"{_described('shift', shift)}, expected ({k}, 2) or None"
        k = M.shape[0]
        if not _numeric(v) or v.shape != (k,):
            return f"{_described('v', v)}, expected ({k},): one per row of M"
        for label, a in (("v", v),) if same else (("M", M), ("v", v), ("shift", shift)):
            bad = _first_not_finite(a)
            if bad:
                return f"{label} holds {bad}"
        r = self.radius
        if not same and self.kind == "cone" and not (_real(r) and 0.0 <= float(r) < math.inf):
            return f"radius is {r!r}, expected a finite number >= 0"
        return ""

    @property
    def A(self) -> Array:
        """(k, nv): the rows' matrix in the ``lower <= A x <= upper`` view (``M``)."""
        return self.M

    @property
    def lower(self) -> Array:
        """(k,): ``v`` for ``eq``, ``-inf`` for ``ineq`` (a cone has no such view)."""
        if self.kind == "cone":
            raise ValueError(f"{self.name or 'cone'}: a cone has no lower/upper form")
        return self.v if self.kind == "eq" else np.full(len(self.v), -np.inf)

    @property
    def upper(self) -> Array:
        """(k,): ``v`` for ``eq`` and ``ineq``."""
        if self.kind == "cone":
            raise ValueError(f"{self.name or 'cone'}: a cone has no lower/upper form")
        return self.v

    def corrected(self, m: Array, m_norm: float) -> Rows:
        """These rows with the linear prediction corrected by ``m`` (2,), mm, or, for rows on
        ``||d||`` (``norm_shift``), by ``m_norm``: true ``||d||`` after the step minus its
        linear prediction, mm."""
        if self.norm_shift:
            return Rows(self.kind, self.M, self.v - m_norm, self.radius, self.name, None, True)
        if self.shift is None:
            return self
        if self.kind == "cone":
            return Rows(
                self.kind, self.M, self.v + dot(self.shift, m), self.radius, self.name, self.shift
            )
        shifted = np.empty(len(self.v))  # the compiled step's own correction
        corrected_rhs(kernel_array(self.v), kernel_array(self.shift), kernel_array(m), shifted)
        return Rows(self.kind, self.M, shifted, self.radius, self.name, self.shift)


@dataclass(frozen=True)
class Margin:
    """The true signed margin of one hard constraint at a state: ``>= 0`` holds.

    Attributes:
        constraint: the constraint's name (``"ucm"``, ``"rcm"``, ``"stroke"``...).
        quantity: what is bounded (``"lateral"``, ``"q[3]"``...).
        value: the quantity at the state, SI (m, or rad for a revolute stroke).
        bound: its bound, same unit.
        margin: the signed distance to the bound (``bound - value`` for an upper bound,
            ``value - bound`` for a lower one), same unit: negative when breached.
        unit: ``"m"`` or ``"rad"``.
        bound_name: how the bound is called in messages (``"d_max"``, ``"q_max"``...).
    """

    constraint: str
    quantity: str
    value: float
    bound: float
    margin: float
    unit: str = "m"
    bound_name: str = "bound"

    def describe(self, step: int | None, tolerance: float = 0.0) -> str:
        """One line, e.g. ``UCM breached: lateral 1.3200 mm > d_max 1.2500 mm at step 412``
        (with the tolerance when it is what was passed, as for RCM's bound 0)."""
        scale, unit = (1e3, "mm") if self.unit == "m" else (180.0 / math.pi, "deg")
        sign = ">" if self.value > self.bound else "<"
        tol = f" (tolerance {scale * tolerance:.4g} {unit})" if self.bound == 0.0 else ""
        return (
            f"{self.constraint.upper()} breached: {self.quantity} {scale * self.value:.4f} "
            f"{unit} {sign} {self.bound_name} {scale * self.bound:.4f} {unit}{tol}"
            + ("" if step is None else f" at step {step}")
        )


def margin_fault(constraint: str, m: object) -> str:
    """Why ``m``, what ``constraint``'s ``margin(state)`` returned, cannot be graded, or
    ``""``: not a :class:`Margin`, or a margin, value or bound that is NaN (or not a number).
    An infinite margin is allowed (a bound that is never near, such as alignment's)."""
    if not isinstance(m, Margin):
        return (
            f"constraint {constraint!r}: margin(state) returned {type(m).__name__}; it must "
            "return a qpucm.Margin(constraint, quantity, value, bound, margin), SI"
        )
    for label in ("margin", "value", "bound"):
        x = getattr(m, label)
        if not _real(x) or math.isnan(x):
            return (
                f"constraint {constraint!r}: margin(state) returned {label} {x!r}, expected a "
                "number (SI); the constraint cannot be graded"
            )
    return ""


@dataclass(frozen=True)
class Bounds:
    """Box rows ``lb <= x <= ub`` on the decision vector (nx,), in x's own units."""

    lb: Array
    ub: Array
    name: str = "bounds"

    def fault(self, nx: int) -> str:
        """Why this box cannot enter a QP over ``x`` (nx,), or ``""``: ``lb`` or ``ub`` not
        (nx,), or holding NaN (an infinite bound is no bound, and allowed)."""
        for label, a in (("lb", self.lb), ("ub", self.ub)):
            if not _numeric(a) or a.shape != (nx,):
                return f"{_described(label, a)}, expected ({nx},): one per variable"
            if np.isnan(a).any():
                return f"{label} holds nan at entry {int(np.flatnonzero(np.isnan(a))[0])}"
        return ""


def checked(rows: object, nx: int, constraint: str, base: Rows | None = None) -> Rows | Bounds:
    """``rows`` (what ``constraint``'s ``rows(state)`` returned, or its correction of the
    checked rows ``base``) when they can enter a QP over ``x`` (nx,).

    Raises:
        RowsError: naming the constraint, the kind and the fault; an object that is neither
            :class:`Rows` nor :class:`Bounds` is refused too (it would be dropped).
    """
    if base is None and usual_rows(rows, nx):
        return rows  # the usual case, checked in full at a fraction of the cost
    if not isinstance(rows, (Rows, Bounds)):
        fault = (
            f"returned {type(rows).__name__}; it must return a qpucm.Rows(kind, M, v) "
            f"(kinds: {', '.join(ROW_KINDS)}) or a qpucm.Bounds(lb, ub)"
        )
        raise RowsError(constraint, None, fault)
    fault = rows.fault(nx) if isinstance(rows, Bounds) else rows.fault(nx, base)
    if fault:
        raise RowsError(constraint, "bounds" if isinstance(rows, Bounds) else rows.kind, fault)
    return rows


#: The kinds :func:`usual_rows` takes (a cone's radius needs the full check).
_LINEAR_KINDS = ("eq", "ineq")
_FLOAT64 = np.dtype(np.float64)


def usual_rows(rows: object, nx: int) -> TypeGuard[Rows]:
    """``rows`` are :class:`Rows` in the usual form and can enter a QP over ``x`` (nx,): kind
    ``eq`` or ``ineq``, ``M`` a float64 ndarray (k, nx), ``v`` float64 (k,), ``shift`` None
    or float64 (k, 2), every value finite. A sufficient test, a few attribute reads and one
    compiled loop per array: False sends the rows to :meth:`Rows.fault`, which accepts
    them or names their fault (so a message never depends on this shortcut)."""
    if type(rows) is not Rows:  # a subclass may hold anything: the full check
        return False
    kind, M, v, shift = rows.kind, rows.M, rows.v, rows.shift
    if type(kind) is not str or kind not in _LINEAR_KINDS:
        return False
    if type(M) is not np.ndarray or type(v) is not np.ndarray:
        return False
    if M.dtype is not _FLOAT64 or v.dtype is not _FLOAT64:  # e.g. big-endian: the full check
        return False
    shape = M.shape
    if len(shape) != 2 or shape[1] != nx or v.shape != (shape[0],):
        return False
    if shift is not None and not (
        type(shift) is np.ndarray
        and shift.dtype is _FLOAT64
        and shift.shape == (shape[0], 2)
        and all_finite(shift.ravel())
    ):
        return False
    return bool(all_finite(M.ravel()) and all_finite(v))


def _is_kind(kind: object) -> bool:
    return isinstance(kind, str) and kind in ROW_KINDS


def _real(x: object) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool)


def _numeric(a: object) -> bool:
    """``a`` is an ndarray of floats or integers (what a solver can take without guessing)."""
    return isinstance(a, np.ndarray) and a.dtype.kind in "fiu"


def _described(label: str, a: object) -> str:
    """``a``'s shape and dtype for a message (``"M has shape (3, 5) float64"``), or its
    type (``"M is a list"``)."""
    if isinstance(a, np.ndarray):
        return f"{label} has shape {a.shape} {a.dtype}"
    return f"{label} is a {type(a).__name__}"


def _first_not_finite(a: Array | None) -> str:
    """``"nan at row 2"`` (``"... column 1"`` for a matrix) of ``a``'s first value that is
    not finite, or ``""``."""
    if a is None or a.dtype.kind != "f":
        return ""
    if a.dtype == np.float64 and all_finite(a.ravel()):  # numpy's isfinite().all(): 4x
        return ""
    if np.isfinite(a).all():
        return ""
    where = np.argwhere(~np.isfinite(a))[0]
    cell = f"row {where[0]}" + (f", column {where[1]}" if len(where) > 1 else "")
    return f"{a[tuple(where)]} at {cell}"


class Constraint(Protocol):
    """A hard constraint of the QP. Rows act on the decision vector ``x`` (nx,) of the
    :class:`~qpucm.tasks.state.State` (``x = qdot`` for one instrument).

    * ``rows(state)``: its :class:`Rows` (or :class:`Bounds`) for one step of length
      ``state.dt`` (s). Lateral rows are in mm of motion over the step (see
      :mod:`qpucm.constraints`).
    * ``margin(state)``: its true :class:`Margin` at ``state``'s pose (the monitor passes
      the pose the robot reached, never the solver's linearised prediction).

    A constraint may also define ``corrected(rows, state, x, after) -> Rows``: the same rows
    with their linearisation error at the step ``x`` removed, ``after`` being the state at
    the pose ``x`` leads to (the QP's second-order correction); ``active(state) -> bool``
    for a constraint that applies only in some phase; and ``row_unit`` (str), the unit of
    its rows in ``print(build)`` (default: mm of motion over one step).

    Both controllers check what they read, every inside step: rows of a kind outside
    :data:`ROW_KINDS`, of a wrong shape or holding a value that is not finite, or a margin
    that is not a :class:`Margin` or is NaN, stop the run with a reason that names the
    constraint (see :meth:`Rows.fault`, :func:`margin_fault`).
    """

    name: str

    def rows(self, state: State) -> Rows | Bounds: ...

    def margin(self, state: State) -> Margin: ...
