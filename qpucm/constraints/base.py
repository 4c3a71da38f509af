"""The rows a constraint contributes to the QP."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from qpucm.geometry.se3 import Array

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
