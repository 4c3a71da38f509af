"""RCM, UCM and alignment constraints on the lateral vector d_rcm (see qpucm.tasks.lateral).

Each constraint owns its incision and reads its own geometry from the state
(``state.snapshot(self.incision)``), so a second wall is a second instance.
"""

from __future__ import annotations

import math

import numpy as np

from qpucm.constraints.base import Margin, Rows
from qpucm.exceptions import ConfigError
from qpucm.geometry.incision import Incision
from qpucm.geometry.se3 import Array, orthogonal_basis
from qpucm.tasks.alignment import AlignmentTask
from qpucm.tasks.geometry import Snapshot
from qpucm.tasks.lateral import LateralTask
from qpucm.tasks.state import State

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


class LateralConstraint:
    """What the RCM and UCM rows share: the incision, its geometry in a state, the
    second-order correction of rows that are affine in the predicted lateral vector."""

    name = "lateral"
    kind = "ucm"  # the Margin's constraint name

    def __init__(self, incision: Incision) -> None:
        self.incision = incision

    def _plane(self, state: State) -> tuple[Snapshot, Array, Array]:
        """(snapshot, B d (2,), B L_d J (2, nv)): d_rcm and its rate in the plane
        orthogonal to the tool at p_t'."""
        snap = state.snapshot(self.incision)
        return snap, snap.plane_d, snap.plane_rate @ state.main.J

    def mismatch(self, state: State, x: Array, after: State) -> Array:
        """``(m0, m1, m_norm)``, mm: the linearisation error of the step ``x`` (the true
        in-plane lateral vector and ``||d||`` at ``after`` minus their linear predictions);
        the corrections have settled when it stops moving."""
        now, nxt = state.snapshot(self.incision), after.snapshot(self.incision)
        m, m_norm = predicted_mismatch(now, nxt, state.main.J, x, state.dt)
        return np.array([m[0], m[1], m_norm])

    def apply_mismatch(self, rows: Rows, mismatch: Array) -> Rows:
        """``rows`` with the linear prediction corrected by :meth:`mismatch`."""
        return rows.corrected(mismatch[:2], float(mismatch[2]))

    def corrected(self, rows: Rows, state: State, x: Array, after: State) -> Rows:
        """``rows`` with the linearisation error of the step ``x`` removed: the true lateral
        vector at ``after`` replaces its linear prediction."""
        return self.apply_mismatch(rows, self.mismatch(state, x, after))

    bound = math.inf  # the bound the rows hold ||d|| under, m (UCM: d_max - margin)

    def needs_correction(self, state: State, x: Array) -> bool:
        """UCM: not while the linear prediction of ||d|| after the step stays below 90 % of
        the bound, where a second-order error (nanometres to micrometres a step) cannot
        reach it. RCM (bound 0): always."""
        if self.bound == 0.0:
            return True
        snap = state.snapshot(self.incision)
        d0, d1, d2 = (snap.d + state.dt * (snap.lateral_jacobian @ (state.main.J @ x))).tolist()
        return math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) >= 0.9 * self.bound

    def margin(self, state: State) -> Margin:
        """``d_max - ||d_rcm||`` at the state's pose, m (the wall, whatever the form)."""
        return lateral_margin(
            self.kind, state.snapshot(self.incision), self.incision.d_max, "d_max"
        )


class RCMEquality(LateralConstraint):
    """RCM: ``B (d + Te dd/dt) = (1 - lambda Te) B d`` — the two in-plane rows of d_rcm decay
    at the rate lambda (the QP counterpart of eq. 40, on the true lateral vector)."""

    name = "rcm"
    kind = "rcm"

    def __init__(self, incision: Incision, lam: float) -> None:
        super().__init__(incision)
        self.lam = lam
        self.bound = 0.0

    def rows(self, state: State) -> Rows:
        dt = state.dt
        _, d2, M2 = self._plane(state)
        return Rows(
            "eq", state.widen(MM * dt * M2), -MM * self.lam * dt * d2, name=self.name, shift=_EYE2
        )

    def margin(self, state: State) -> Margin:
        """``-||d_rcm||``: the tool must pass through O_r (bound 0, m)."""
        return lateral_margin(self.kind, state.snapshot(self.incision), 0.0, "bound")


class UCMPolyhedral(LateralConstraint):
    """UCM (a): ``n_i . (d + Te dd/dt) <= rho`` for the m facets of the polygon inscribed
    in the circle of radius ``d_max - margin`` in the plane orthogonal to the tool."""

    name = "ucm-polyhedral"

    def __init__(self, incision: Incision, facets: int = 16, margin: float = 0.0) -> None:
        super().__init__(incision)
        if facets < 3:
            raise ConfigError("qp.facets", f"must be >= 3, got {facets}")
        self.bound = incision.d_max - margin
        self.rho = self.bound * math.cos(math.pi / facets)
        th = 2.0 * math.pi * np.arange(facets) / facets
        self.normals = np.column_stack([np.cos(th), np.sin(th)])  # (m, 2) in plane coordinates

    def rows(self, state: State) -> Rows:
        _, d2, M2 = self._plane(state)
        N = self.normals
        M = state.widen(MM * state.dt * (N @ M2))
        return Rows("ineq", M, MM * (self.rho - N @ d2), name=self.name, shift=N)


class UCMDamper(LateralConstraint):
    """UCM (b), a velocity damper / discrete barrier on ``||d||``:
    ``d||d||/dt <= xi (d_max - margin - ||d||) / Te`` once ``||d||`` passes ``influence``."""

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
        snap = state.snapshot(self.incision)
        if snap.lateral <= self.influence:
            # Inactive, but kept as an always-true row: the QP's size never changes, so
            # solvers keep their warm start.
            return Rows("ineq", np.zeros((1, state.nx)), np.array([1.0]), name=self.name)
        g = LateralTask.norm_rate_row(snap) @ state.main.J
        h = self.xi * (self.bound - snap.lateral)
        M = state.widen(MM * state.dt * g[None, :])
        return Rows("ineq", M, np.array([MM * h]), name=self.name, norm_shift=True)


class UCMCone(LateralConstraint):
    """UCM (c), the exact second-order cone ``||B (d + Te dd/dt)|| <= d_max - margin``."""

    name = "ucm-soc"

    def __init__(self, incision: Incision, margin: float = 0.0) -> None:
        super().__init__(incision)
        self.radius = self.bound = incision.d_max - margin

    def rows(self, state: State) -> Rows:
        _, d2, M2 = self._plane(state)
        M = state.widen(MM * state.dt * M2)
        return Rows("cone", M, MM * d2, MM * self.radius, self.name, shift=_EYE2)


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


class AlignmentEquality:
    """Outside phase: the two rows of e_rcm orthogonal to the chord decay at the rate lambda
    (the QP counterpart of the primary task of eq. 46), in milliradians per period."""

    name = "alignment"

    def __init__(self, incision: Incision, lam: float) -> None:
        self.incision = incision
        self.lam = lam
        self.task = AlignmentTask()

    def rows(self, state: State) -> Rows:
        snap = state.snapshot(self.incision)
        e = self.task.error(snap)
        c = snap.closest.point
        B = orthogonal_basis(c / np.linalg.norm(c))  # e_rcm is orthogonal to the chord
        M = B @ (self.task.jacobian(snap) @ state.main.J)
        dt = state.dt
        return Rows("eq", state.widen(MM * dt * M), -MM * self.lam * dt * (B @ e), name=self.name)

    def margin(self, state: State) -> Margin:
        """Alignment is a task of the outside phase, not a safety bound: always held."""
        return Margin(self.name, "alignment", 0.0, math.inf, math.inf, "rad", "none")
