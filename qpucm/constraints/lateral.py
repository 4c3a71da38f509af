"""RCM, UCM and alignment constraints on the lateral vector d_rcm (see qpucm.tasks.lateral)."""

from __future__ import annotations

import math

import numpy as np

from qpucm.constraints.base import Margin, Rows
from qpucm.exceptions import ConfigError
from qpucm.geometry.se3 import Array, orthogonal_basis
from qpucm.tasks.alignment import AlignmentTask
from qpucm.tasks.geometry import Snapshot
from qpucm.tasks.lateral import LateralTask

MM = 1e3  # rows in millimetres
_EYE2 = np.eye(2)
UCM_FORMS = ("polyhedral", "damper", "soc")


def predicted_mismatch(
    snap: Snapshot, nxt: Snapshot, J: Array, x: Array, dt: float
) -> tuple[Array, float]:
    """How far the linear predictions of the lateral rows are from the truth after the step.

    ``snap`` is the geometry now, ``nxt`` at the pose the step ``x`` (nv,) leads to.

    Returns:
        ``m`` (2,), mm: the true in-plane lateral vector minus ``B (d + Te L J x)``, both in
        the current R_e frame and plane basis; and ``m_norm``, mm: the true ``||d||`` minus
        its linear prediction ``||d|| + Te g J x`` (what the damper row bounds).
    """
    xi = J @ x
    d_next = snap.pose.R.T @ (nxt.pose.R @ nxt.d)  # in R_e(now)
    m = snap.plane_basis @ d_next - (snap.plane_d + dt * (snap.plane_rate @ xi))
    m_norm = nxt.lateral - (snap.lateral + dt * float(snap.norm_rate @ xi))
    return MM * m, MM * m_norm


def lateral_margin(name: str, snap: Snapshot, bound: float, bound_name: str) -> Margin:
    """The true margin ``bound - ||d_rcm||`` (m): ``||d_rcm||`` is the distance from O_r to
    the tool's exact closest point at the pose of ``snap``, in 3D (not its in-plane part, so
    a tool whose closest point is clamped at its tip is not graded as on the axis)."""
    return Margin(name, "lateral", snap.lateral, bound, bound - snap.lateral, "m", bound_name)


def _plane_rows(snap: Snapshot, J: Array) -> tuple[Array, Array]:
    """(B d (2,), B L_d J (2, nv)): d_rcm and its rate in the plane orthogonal to the tool."""
    return snap.plane_d, snap.plane_rate @ J


class RCMEquality:
    """RCM: ``B (d + Te dd/dt) = (1 - lambda Te) B d`` — the two in-plane rows of d_rcm decay
    at the rate lambda (the QP counterpart of eq. 40, on the true lateral vector)."""

    name = "rcm"

    def __init__(self, lam: float) -> None:
        self.lam = lam

    def rows(self, snap: Snapshot, J: Array, dt: float) -> Rows:
        d2, M2 = _plane_rows(snap, J)
        return Rows("eq", MM * dt * M2, -MM * self.lam * dt * d2, name=self.name, shift=_EYE2)

    def margin(self, snap: Snapshot, q: Array) -> Margin:
        """``-||d_rcm||``: the tool must pass through O_r (bound 0, m)."""
        return lateral_margin(self.name, snap, 0.0, "bound")


class UCMPolyhedral:
    """UCM (a): ``n_i . (d + Te dd/dt) <= rho`` for the m facets of the polygon inscribed
    in the circle of radius ``d_max - margin`` in the plane orthogonal to the tool."""

    name = "ucm-polyhedral"

    def __init__(self, d_max: float, facets: int = 16, margin: float = 0.0) -> None:
        if facets < 3:
            raise ConfigError("qp.facets", f"must be >= 3, got {facets}")
        self.d_max = d_max  # the wall: the true bound, whatever the margin and the facets
        self.rho = (d_max - margin) * math.cos(math.pi / facets)
        th = 2.0 * math.pi * np.arange(facets) / facets
        self.normals = np.column_stack([np.cos(th), np.sin(th)])  # (m, 2) in plane coordinates

    def rows(self, snap: Snapshot, J: Array, dt: float) -> Rows:
        d2, M2 = _plane_rows(snap, J)
        N = self.normals
        return Rows("ineq", MM * dt * (N @ M2), MM * (self.rho - N @ d2), name=self.name, shift=N)

    def margin(self, snap: Snapshot, q: Array) -> Margin:
        """``d_max - ||d_rcm||``, m: the wall, not the inscribed polygon."""
        return lateral_margin("ucm", snap, self.d_max, "d_max")


class UCMDamper:
    """UCM (b), a velocity damper / discrete barrier on ``||d||``:
    ``d||d||/dt <= xi (d_max - margin - ||d||) / Te`` once ``||d||`` passes ``influence``."""

    name = "ucm-damper"

    def __init__(self, d_max: float, influence: float, xi: float = 0.5, margin: float = 0.0):
        if not 0.0 < xi <= 1.0:
            raise ConfigError("qp.damper_xi", f"must be in (0, 1], got {xi}")
        self.d_max = d_max
        self.bound = d_max - margin
        self.influence = influence
        self.xi = xi

    def rows(self, snap: Snapshot, J: Array, dt: float) -> Rows:
        if snap.lateral <= self.influence:
            # Inactive, but kept as an always-true row: the QP's size never changes, so
            # solvers keep their warm start.
            return Rows("ineq", np.zeros((1, J.shape[1])), np.array([1.0]), name=self.name)
        g = LateralTask.norm_rate_row(snap) @ J
        h = self.xi * (self.bound - snap.lateral)
        return Rows(
            "ineq", MM * dt * g[None, :], np.array([MM * h]), name=self.name, norm_shift=True
        )

    def margin(self, snap: Snapshot, q: Array) -> Margin:
        """``d_max - ||d_rcm||``, m."""
        return lateral_margin("ucm", snap, self.d_max, "d_max")


class UCMCone:
    """UCM (c), the exact second-order cone ``||B (d + Te dd/dt)|| <= d_max - margin``."""

    name = "ucm-soc"

    def __init__(self, d_max: float, margin: float = 0.0) -> None:
        self.d_max = d_max
        self.radius = d_max - margin

    def rows(self, snap: Snapshot, J: Array, dt: float) -> Rows:
        d2, M2 = _plane_rows(snap, J)
        return Rows("cone", MM * dt * M2, MM * d2, MM * self.radius, self.name, shift=_EYE2)

    def margin(self, snap: Snapshot, q: Array) -> Margin:
        """``d_max - ||d_rcm||``, m."""
        return lateral_margin("ucm", snap, self.d_max, "d_max")


def make_ucm_constraint(
    form: str, d_max: float, d_min: float, facets: int, xi: float, margin: float
) -> UCMPolyhedral | UCMDamper | UCMCone:
    """The UCM constraint of the chosen form (``polyhedral``, ``damper`` or ``soc``)."""
    if form == "polyhedral":
        return UCMPolyhedral(d_max, facets, margin)
    if form == "damper":
        return UCMDamper(d_max, d_min, xi, margin)
    if form == "soc":
        return UCMCone(d_max, margin)
    raise ConfigError("qp.ucm_form", f"{form!r}; allowed: {', '.join(UCM_FORMS)}")


class AlignmentEquality:
    """Outside phase: the two rows of e_rcm orthogonal to the chord decay at the rate lambda
    (the QP counterpart of the primary task of eq. 46), in milliradians per period."""

    name = "alignment"

    def __init__(self, lam: float) -> None:
        self.lam = lam
        self.task = AlignmentTask()

    def rows(self, snap: Snapshot, J: Array, dt: float) -> Rows:
        e = self.task.error(snap)
        c = snap.closest.point
        B = orthogonal_basis(c / np.linalg.norm(c))  # e_rcm is orthogonal to the chord
        M = B @ (self.task.jacobian(snap) @ J)
        return Rows("eq", MM * dt * M, -MM * self.lam * dt * (B @ e), name=self.name)

    def margin(self, snap: Snapshot, q: Array) -> Margin:
        """Alignment is a task of the outside phase, not a safety bound: always held."""
        return Margin(self.name, "alignment", 0.0, math.inf, math.inf, "rad", "none")
