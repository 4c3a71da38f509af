"""What the RCM and UCM constraints share: the lateral vector d_rcm (see
:mod:`qpucm.tasks.lateral`), its true margin and the second-order correction of its rows.

Each constraint owns its incision and reads its own geometry from the state
(``state.snapshot(self.incision)``), so a second wall is a second instance. The constraints
themselves are in :mod:`qpucm.constraints.rcm`, :mod:`qpucm.constraints.ucm` and
:mod:`qpucm.constraints.alignment`.
"""

from __future__ import annotations

import math

import numpy as np

from qpucm.constraints.base import Margin, Rows
from qpucm.exceptions import ConfigError
from qpucm.geometry.incision import Incision
from qpucm.geometry.se3 import Array
from qpucm.kernels.linalg import dot
from qpucm.tasks.geometry import Snapshot
from qpucm.tasks.state import State
from qpucm.units import MM_PER_M

MM = MM_PER_M  # rows are in millimetres (1 m = 1e3 row units)
#: A closest point clamped at an end of the tool still counts as through the hole when the
#: hole's centre is within this distance of it, m (the tip entering the hole).
THROUGH_TOLERANCE = 5e-5
_EYE2 = np.eye(2)


def predicted_mismatch(snap: Snapshot, nxt: Snapshot, xi: Array, dt: float) -> tuple[Array, float]:
    """How far the linear predictions of the lateral rows are from the truth after a step:
    the one correction formula of every UCM and RCM row (the main incision's, a port's, a
    canal's stations, in both engines).

    The rows bound the R_e coordinates of d (``Snapshot.d``; ``plane_rate`` is the rate of
    those coordinates under the body twist, checked against finite differences of
    ``snapshot(pose).d`` in ``tests/test_tasks.py``), so the truth is ``nxt.d``, the R_e
    coordinates *after* the step, on the current plane basis. Its error is second order in
    the step (halving the step quarters it; a roll about the tool's axis leaves none of first
    order: ``tests/test_extra_constraints.py``). Rotating ``nxt.d`` back into the current
    R_e frame, as this function did until issue 25, adds the first-order term
    ``Te omega x d`` (2 um at 0.2 rad/s of roll, 1 mm off the centre, Te 0.01 s).

    Args:
        snap: the geometry now; nxt: at the pose the body twist ``xi`` (6,) leads to in
            ``dt`` s.

    Returns:
        ``m`` (2,), mm: the true in-plane lateral vector minus ``B (d + Te L xi)``, on the
        current plane basis ``B``; and ``m_norm``, mm: the true ``||d||`` minus its linear
        prediction ``||d|| + Te g xi`` (what the damper row bounds).
    """
    m = dot(snap.plane_basis, nxt.d) - (snap.plane_d + dt * dot(snap.plane_rate, xi))
    m_norm = nxt.lateral - (snap.lateral + dt * float(snap.norm_rate @ xi))
    return MM * m, MM * m_norm


def lateral_margin(name: str, snap: Snapshot, bound: float, bound_name: str) -> Margin:
    """The true margin ``bound - ||d_rcm||`` (m): ``||d_rcm||`` is the distance from O_r to
    the tool's exact closest point at the pose of ``snap``, in 3D (not its in-plane part, so
    a tool whose closest point is clamped at its tip is not graded as on the axis)."""
    return Margin(name, "lateral", snap.lateral, bound, bound - snap.lateral, "m", bound_name)


def through_precondition(
    snap: Snapshot, name: str, centre: str = "its centre", tolerance: float = THROUGH_TOLERANCE
) -> str:
    """``""``, or ``"tool not through <name>: ..."`` when the tool's point closest to the
    hole's centre is clamped at an end of the tool farther than ``tolerance`` (m): then the
    hole lies beyond the tool, even where its in-plane lateral error is zero."""
    cp = snap.closest
    if not cp.clamped or snap.lateral <= tolerance:
        return ""
    return not_through_message(cp.s, snap.lateral, name, centre)


def not_through_message(s: float, lateral: float, name: str, centre: str) -> str:
    """Why the tool is not through ``name``: its point closest to ``centre`` is the end at
    arc length ``s`` (m), ``lateral`` m from it."""
    end = "base" if s <= 0.0 else "tip"
    return (
        f"tool not through {name}: the tool's point closest to {centre} is its {end}, "
        f"{1e3 * lateral:.3f} mm from {centre}"
    )


def polygon_normals(facets: int, field: str = "facets") -> Array:
    """(m, 2) unit outward normals of a regular polygon of ``facets`` >= 3 sides."""
    if isinstance(facets, bool) or not isinstance(facets, int) or facets < 3:
        raise ConfigError(field, f"must be an integer >= 3, got {facets!r}")
    th = 2.0 * math.pi * np.arange(facets) / facets
    return np.column_stack([np.cos(th), np.sin(th)])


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
        return snap, snap.plane_d, dot(snap.plane_rate, state.main.J)

    def mismatch(self, state: State, x: Array, after: State) -> Array:
        """``(m0, m1, m_norm)``, mm: the linearisation error of the step ``x`` (the true
        in-plane lateral vector and ``||d||`` at ``after`` minus their linear predictions);
        the corrections have settled when it stops moving."""
        now, nxt = state.snapshot(self.incision), after.snapshot(self.incision)
        xi = dot(state.main.J, x)  # the products in the kernels' loops (qpucm.kernels.linalg)
        m, m_norm = predicted_mismatch(now, nxt, xi, state.dt)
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
        rate = dot(snap.lateral_jacobian, dot(state.main.J, x))
        d0, d1, d2 = (snap.d + state.dt * rate).tolist()
        return math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) >= 0.9 * self.bound

    def margin(self, state: State) -> Margin:
        """``d_max - ||d_rcm||`` at the state's pose, m (the wall, whatever the form)."""
        return lateral_margin(
            self.kind, state.snapshot(self.incision), self.incision.d_max, "d_max"
        )
