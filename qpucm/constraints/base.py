"""The rows a constraint contributes to the QP, its true margin, and the protocol."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal, Protocol

import numpy as np

from qpucm.geometry.se3 import Array
from qpucm.kernels.linalg import dot

if TYPE_CHECKING:
    from qpucm.tasks.state import State

RowKind = Literal["eq", "ineq", "cone"]


@dataclass(frozen=True)
class Rows:
    """Constraint rows on the joint velocity x (nv,).

    * ``eq``: ``M @ x == v``;
    * ``ineq``: ``M @ x <= v``;
    * ``cone``: ``||M @ x + v|| <= radius``.

    Attributes:
        kind: which of the three.
        M: (k, nv). v: (k,). radius: cone radius (same units as ``M @ x + v``).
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
        shifted = self.v - dot(self.shift, m)  # the kernels' loops (qpucm.kernels.linalg)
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


@dataclass(frozen=True)
class Bounds:
    """Box rows ``lb <= x <= ub`` on the decision vector (nx,), in x's own units."""

    lb: Array
    ub: Array
    name: str = "bounds"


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
    the pose ``x`` leads to (the QP's second-order correction); and ``active(state) -> bool``
    for a constraint that applies only in some phase.
    """

    name: str

    def rows(self, state: State) -> Rows | Bounds: ...

    def margin(self, state: State) -> Margin: ...
