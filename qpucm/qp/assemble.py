"""Stacking constraint rows into a :class:`~qpucm.solvers.QPProblem`, optionally with slack.

Rows of kind ``eq`` become ``A x = b``, ``ineq`` ``G x <= h``, ``cone`` second-order cones,
and :class:`~qpucm.constraints.base.Bounds` the box; a row of any other kind is refused
(:class:`~qpucm.exceptions.RowsError`), never dropped. With slack, every hard row (not the
``keep-`` rows that hold a higher level's optimum) gets a slack variable priced at
``slack_weight`` per unit squared.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from qpucm.constraints.base import KIND_FAULT, ROW_KINDS, Bounds, Rows
from qpucm.exceptions import RowsError
from qpucm.geometry.se3 import Array
from qpucm.qp.slack import with_slack
from qpucm.solvers import QPProblem, SecondOrderCone

KEEP_PREFIX = "keep-"


@dataclass
class ShapeCache:
    """The shapes of the last validated problem: a problem with the same shapes skips
    :class:`QPProblem`'s checks (they cost more than the arithmetic of a small QP)."""

    shapes: tuple[object, ...] | None = None


def merge_bounds(bounds: Sequence[Bounds], nx: int) -> tuple[Array | None, Array | None]:
    """The intersection of the boxes (None when there is none)."""
    if not bounds:
        return None, None
    if len(bounds) == 1:
        return bounds[0].lb, bounds[0].ub
    lb = np.full(nx, -np.inf)
    ub = np.full(nx, np.inf)
    for b in bounds:
        lb = np.maximum(lb, b.lb)
        ub = np.minimum(ub, b.ub)
    return lb, ub


def assemble(
    P: Array,
    c: Array,
    rows: Sequence[Rows],
    lb: Array | None,
    ub: Array | None,
    slack_weight: float | None = None,
    cache: ShapeCache | None = None,
) -> tuple[QPProblem, int]:
    """``(problem, number of slack variables)`` of these rows over ``x`` (nx,)."""
    nx = P.shape[0]
    eq = [r for r in rows if r.kind == "eq"]
    ineq = [r for r in rows if r.kind == "ineq"]
    cones = [SecondOrderCone(r.M, r.v, r.radius) for r in rows if r.kind == "cone"]
    if len(eq) + len(ineq) + len(cones) != len(rows):  # rows built past every check
        bad = next(r for r in rows if not (isinstance(r.kind, str) and r.kind in ROW_KINDS))
        raise RowsError(bad.name, bad.kind, KIND_FAULT)
    if slack_weight is None:
        return _plain(P, c, eq, ineq, lb, ub, cones, cache), 0
    n_eq = sum(len(r.v) for r in eq if not r.name.startswith(KEEP_PREFIX))
    n_in = sum(len(r.v) for r in ineq)
    ns = n_eq + n_in
    A = _stack([r.M for r in eq])
    b = np.concatenate([r.v for r in eq]) if eq else None
    G = _stack([r.M for r in ineq])
    h = np.concatenate([r.v for r in ineq]) if ineq else None
    if ns:
        P, c, A, G, lb, ub = with_slack(P, c, A, G, lb, ub, nx, n_eq, n_in, slack_weight)
        cones = [
            SecondOrderCone(np.hstack([k.F, np.zeros((len(k.g), ns))]), k.g, k.radius)
            for k in cones
        ]
    return QPProblem(P, c, G, h, A, b, lb, ub, cones), ns


def _plain(
    P: Array,
    c: Array,
    eq: list[Rows],
    ineq: list[Rows],
    lb: Array | None,
    ub: Array | None,
    cones: list[SecondOrderCone],
    cache: ShapeCache | None,
) -> QPProblem:
    A = eq[0].M if len(eq) == 1 else _stack([r.M for r in eq])
    b = eq[0].v if len(eq) == 1 else (np.concatenate([r.v for r in eq]) if eq else None)
    G = ineq[0].M if len(ineq) == 1 else _stack([r.M for r in ineq])
    h = ineq[0].v if len(ineq) == 1 else (np.concatenate([r.v for r in ineq]) if ineq else None)
    if cache is None:
        return QPProblem(P, c, G, h, A, b, lb, ub, cones)
    shapes = (
        *(_shape(a) for a in (P, c, G, h, A, b, lb, ub)),
        *((k.F.shape, k.g.shape) for k in cones),
    )
    if shapes == cache.shapes:
        return QPProblem.unchecked(P, c, G, h, A, b, lb, ub, cones)
    qp = QPProblem(P, c, G, h, A, b, lb, ub, cones)
    cache.shapes = shapes
    return qp


def _stack(blocks: list[Array]) -> Array | None:
    return np.vstack(blocks) if blocks else None


def _shape(a: Array | None) -> object:
    """What QPProblem's check of ``a`` depends on: its shape, for a float64 ndarray."""
    if a is None:
        return None
    if type(a) is not np.ndarray or a.dtype != np.float64:
        return object()  # equal to nothing: such a problem is always checked (and converted)
    return a.shape
