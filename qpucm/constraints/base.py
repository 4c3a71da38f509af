"""The rows a constraint contributes to the QP, its true margin, and the protocol."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal, Protocol

from qpucm.geometry.se3 import Array

if TYPE_CHECKING:
    from qpucm.tasks.geometry import Snapshot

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
                self.kind, self.M, self.v + self.shift @ m, self.radius, self.name, self.shift
            )
        return Rows(self.kind, self.M, self.v - self.shift @ m, self.radius, self.name, self.shift)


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


class Constraint(Protocol):
    """What a hard constraint of the QP provides (rows act on ``x = qdot``, (nv,)).

    * ``rows(snap, J, dt)``: its :class:`Rows` for one step of length ``dt`` (s), from the
      geometry ``snap`` (R_e frame) and the body Jacobian ``J`` (6, nv);
    * ``margin(snap, q)``: its true :class:`Margin` at the pose the robot reached (``snap``
      computed from ``forward(q)``, never from the solver's linearised rows).
    """

    name: str

    def rows(self, snap: Snapshot, J: Array, dt: float) -> Rows: ...

    def margin(self, snap: Snapshot, q: Array) -> Margin: ...
