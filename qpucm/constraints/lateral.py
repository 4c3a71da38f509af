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
from qpucm.kernels import geometry as kg
from qpucm.kernels import inside_qp as kq
from qpucm.kernels.linalg import kernel_array
from qpucm.tasks.geometry import Snapshot
from qpucm.tasks.state import State
from qpucm.units import MM_PER_M

MM = MM_PER_M  # rows are in millimetres (1 m = 1e3 row units)
#: A closest point clamped at an end of the tool still counts as through the hole when the
#: hole's centre is within this distance of it, m (the tip entering the hole).
THROUGH_TOLERANCE = 5e-5
_EYE2 = np.eye(2)
_EYE6 = np.eye(6)
_NO_FACETS = np.empty((0, 2))  # lateral_rows: RCM's two rows


def predicted_mismatch(snap: Snapshot, nxt: Snapshot, xi: Array, dt: float) -> tuple[Array, float]:
    """How far the linear predictions of the lateral rows are from the truth after a step:
    the one correction formula of every UCM and RCM row (the main incision's, a port's, a
    canal's stations, in every engine: :func:`qpucm.kernels.inside_qp.mismatch`).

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
    out = mismatch_of(snap, nxt, _EYE6, kernel_array(xi), dt)
    return out[:2], float(out[2])


def mismatch_of(snap: Snapshot, nxt: Snapshot, J: Array, x: Array, dt: float) -> Array:
    """``(m0, m1, m_norm)`` (3,), mm, of the step ``x`` (nv,) through the body Jacobian
    ``J`` (6, nv) (:func:`predicted_mismatch`, the kernel's arguments)."""
    L, BL, g, pd = snap.plane_arrays()
    out = np.empty(3)
    kq.mismatch(snap.array, nxt.array, BL, pd, g, J, x, dt, out)
    return out


def lateral_rows(
    snap: Snapshot, J: Array, dt: float, lam: float, normals: Array, rho: float
) -> tuple[Array, Array]:
    """``(A (k, nv), v (k,))``, mm: RCM's two equality rows (``normals`` (0, 2), decay rate
    ``lam`` 1/s) or UCM's facet rows (``normals`` (m, 2), the polygon's ``rho``, m) at
    ``snap`` for the body Jacobian ``J`` (6, nv): the compiled step's kernel
    (:func:`qpucm.kernels.inside_qp.lateral_rows`). Raises GeometryError at the
    curvature-centre singularity."""
    k = normals.shape[0] or 2
    A, v = np.empty((k, J.shape[1])), np.empty(k)
    L, BL, g, pd = np.empty((3, 6)), np.empty((2, 6)), np.empty(6), np.empty(2)
    if kq.lateral_rows(snap.array, J, dt, lam, normals, rho, L, BL, g, pd, A, v):
        snap.require_unique()
    return A, v


def lateral_margin(name: str, snap: Snapshot, bound: float, bound_name: str) -> Margin:
    """The true margin ``bound - ||d_rcm||`` (m): ``||d_rcm||`` is the distance from O_r to
    the tool's exact closest point at the pose of ``snap``, in 3D (not its in-plane part, so
    a tool whose closest point is clamped at its tip is not graded as on the axis)."""
    return Margin(name, "lateral", snap.lateral, bound, bound - snap.lateral, "m", bound_name)


def through_precondition(
    snap: Snapshot, name: str, centre: str = "its centre", tolerance: float = THROUGH_TOLERANCE
) -> str:
    """``""``, or ``"tool not through <name>: ..."`` when the tool's point closest to the
    hole's centre is clamped at an end of the tool farther than ``tolerance`` (m)
    (:func:`qpucm.kernels.geometry.through`, the kernels' own test)."""
    if kg.through(snap.array, tolerance):
        return ""
    return not_through_message(snap.closest.s, snap.lateral, name, centre)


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

    def _J(self, state: State) -> Array:
        """(6, nv) the main instrument's body Jacobian, as the kernels take it."""
        return kernel_array(state.main.J)

    def mismatch(self, state: State, x: Array, after: State) -> Array:
        """``(m0, m1, m_norm)``, mm: the linearisation error of the step ``x`` (the true
        in-plane lateral vector and ``||d||`` at ``after`` minus their linear predictions);
        the corrections have settled when it stops moving."""
        now, nxt = state.snapshot(self.incision), after.snapshot(self.incision)
        own = kernel_array(np.asarray(x)[state.main.columns])
        return mismatch_of(now, nxt, self._J(state), own, state.dt)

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
        reach it. RCM (bound 0): always (:func:`qpucm.kernels.inside_qp.needs_correction`)."""
        snap = state.snapshot(self.incision)
        L = snap.plane_arrays()[0]
        own = kernel_array(np.asarray(x)[state.main.columns])
        return bool(kq.needs_correction(snap.array, L, self._J(state), own, state.dt, self.bound))

    def margin(self, state: State) -> Margin:
        """``d_max - ||d_rcm||`` at the state's pose, m (the wall, whatever the form)."""
        return lateral_margin(
            self.kind, state.snapshot(self.incision), self.incision.d_max, "d_max"
        )
