"""UCM: the tool may move inside the hole but never past its wall, ``||d_rcm|| <= d_max``,
in three forms: polyhedral facets, a velocity damper, the exact second-order cone.

Each form reads ``d`` = d_rcm (3,) in R_e, m, and its in-plane part ``B d`` (2,) from the
state's snapshot of its incision; its rows are in mm of motion over one period Te (see
:class:`~qpucm.constraints.base.Rows`) and its margin, ``d_max - ||d_rcm||``, in m.
"""

from __future__ import annotations

import math

import numpy as np

from qpucm.constraints.base import Rows
from qpucm.constraints.lateral import (
    _EYE2,
    _NO_FACETS,
    MM,
    LateralConstraint,
    lateral_rows,
    polygon_normals,
)
from qpucm.exceptions import ConfigError
from qpucm.geometry.incision import Incision
from qpucm.kernels import inside_qp as kq
from qpucm.tasks.state import State

UCM_FORMS = ("polyhedral", "damper", "soc")


class UCMPolyhedral(LateralConstraint):
    """UCM (a): ``n_i . (d + Te dd/dt) <= rho`` for the m facets of the polygon inscribed
    in the circle of radius ``d_max - margin`` in the plane orthogonal to the tool.

    Args:
        incision: the hole (its ``d_max``, m). facets: m, sides of the polygon, >= 3.
        margin: how far inside d_max the polygon's circle lies, m (for sensing noise).
    """

    name = "ucm-polyhedral"

    def __init__(self, incision: Incision, facets: int = 16, margin: float = 0.0) -> None:
        super().__init__(incision)
        if facets < 3:
            raise ConfigError("qp.facets", f"must be >= 3, got {facets}")
        self.bound = incision.d_max - margin
        self.rho = self.bound * math.cos(math.pi / facets)
        self.normals = polygon_normals(facets, "qp.facets")  # (m, 2) in plane coordinates

    def rows(self, state: State) -> Rows:
        snap, N = state.snapshot(self.incision), self.normals
        A, v = lateral_rows(snap, self._J(state), state.dt, 0.0, N, self.rho)
        return Rows("ineq", state.widen(A), v, name=self.name, shift=N)


class UCMDamper(LateralConstraint):
    """UCM (b), a velocity damper / discrete barrier on ``||d||``:
    ``d||d||/dt <= xi (d_max - margin - ||d||) / Te`` once ``||d||`` passes ``influence``.

    Args:
        incision: the hole (its ``d_max``, m). influence: the distance ``||d||`` from which
            the row applies, m. xi: the fraction of the remaining margin allowed per step,
            in (0, 1]. margin: kept inside d_max, m.
    """

    name = "ucm-damper"

    def __init__(
        self, incision: Incision, influence: float, xi: float = 0.5, margin: float = 0.0
    ) -> None:
        super().__init__(incision)
        if not 0.0 < xi <= 1.0:
            raise ConfigError("qp.damper_xi", f"must be in (0, 1], got {xi}")
        self.bound = incision.d_max - margin
        self.influence = influence
        self.xi = xi

    def rows(self, state: State) -> Rows:
        """One row (the compiled step's :func:`qpucm.kernels.inside_qp.damper_row`). Below
        ``influence`` it is inactive, but kept as the always-true ``0 x <= 1``: the QP's
        size never changes, so solvers keep their warm start."""
        snap, J = state.snapshot(self.incision), self._J(state)
        A, v = np.empty((1, J.shape[1])), np.empty(1)
        L, BL, g, pd = np.empty((3, 6)), np.empty((2, 6)), np.empty(6), np.empty(2)
        got = kq.damper_row(
            snap.array, J, state.dt, self.xi, self.bound, self.influence, L, BL, g, pd, A, v
        )
        if got == 1:
            snap.require_unique()
        return Rows("ineq", state.widen(A), v, name=self.name, norm_shift=got == 0)


class UCMCone(LateralConstraint):
    """UCM (c), the exact second-order cone ``||B (d + Te dd/dt)|| <= d_max - margin``.

    Args:
        incision: the hole (its ``d_max``, m). margin: kept inside d_max, m.
    """

    name = "ucm-soc"

    def __init__(self, incision: Incision, margin: float = 0.0) -> None:
        super().__init__(incision)
        self.radius = self.bound = incision.d_max - margin

    def rows(self, state: State) -> Rows:
        """The cone ``||M x + c|| <= 1e3 radius`` (mm): ``M = 1e3 Te B L J`` (2, nx), RCM's
        two rows (:func:`qpucm.kernels.inside_qp.lateral_rows`), and ``c = 1e3 B d``."""
        snap = state.snapshot(self.incision)
        M, _ = lateral_rows(snap, self._J(state), state.dt, 0.0, _NO_FACETS, 0.0)
        return Rows(
            "cone", state.widen(M), MM * snap.plane_d, MM * self.radius, self.name, shift=_EYE2
        )


def make_ucm_constraint(
    form: str, incision: Incision, facets: int, xi: float, margin: float
) -> UCMPolyhedral | UCMDamper | UCMCone:
    """The UCM constraint of the chosen form (``polyhedral``, ``damper`` or ``soc``)."""
    if form == "polyhedral":
        return UCMPolyhedral(incision, facets, margin)
    if form == "damper":
        return UCMDamper(incision, incision.d_min, xi, margin)
    if form == "soc":
        return UCMCone(incision, margin)
    raise ConfigError("qp.ucm_form", f"{form!r}; allowed: {', '.join(UCM_FORMS)}")
