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
    """

    kind: RowKind
    M: Array
    v: Array
    radius: float = 0.0
    name: str = ""
