"""A cone of directions: the tool's axis at the incision stays within alpha of the wall's
normal, which protects the tissue around the port.

The axis is the unit tangent ``t`` (R_e) of the tool at its point closest to O_r; in the
world it is ``u = R t``. The angle between u and the wall normal n (world) is at most alpha
exactly when the component of u in the plane orthogonal to n, ``p = B_n u`` (2,), has
``||p|| <= sin(alpha)`` (and ``n . u > 0``, which :meth:`DirectionCone.precondition` checks).

Rate of u under the body twist ``xi = (v, omega)`` of R_e: ``dR/dt = R [omega]_x`` turns the
tangent, and on a curved tool the closest point also slides along the tool, which turns it
by ``kappa ds/dt`` (``kappa`` = :attr:`ToolPoint.curvature`, ``ds/dt = t . dp_t'/dt`` from
:func:`~qpucm.tasks.geometry.closest_point_rate_matrix`)::

    du/dt = R (omega x t + kappa (t' C xi)) = R A xi,   A = (0, -[t]_x) + kappa t' C

Rows: the polyhedral form of the UCM, on p instead of d: ``a_i . B_n (u + Te R A J x) <=
sin(alpha) cos(pi / m)`` for the m facets of the polygon inscribed in the circle of radius
sin(alpha). Written on the cosine ``n . u >= cos(alpha)`` instead, the linear prediction's
second-order error is divided by sin(alpha): a step that moves u by beta along the cone's
rim leaves it by ``beta^2 / (2 tan(alpha))`` (2e-4 rad for beta = 6 mrad at alpha = 5 deg),
where the in-plane form errs by at most ``beta^2 / 2`` and, along the rim, inwards. Rows are
in milliradians (``1e3 p``: p is the sine of the tilt, in rad near the axis).

For a straight or an arc tool the rows, the margin and the correction are the kernels'
(:mod:`qpucm.kernels.direction_cone`, through :meth:`DirectionCone.kernel_form`), which the
compiled step runs too; a spline tool takes the formulas here.
"""

from __future__ import annotations

import math

import numpy as np

from qpucm.constraints.base import Margin, Rows
from qpucm.constraints.kernel import BuiltInForm, Forms, form_for
from qpucm.constraints.lateral import THROUGH_TOLERANCE, polygon_normals, through_precondition
from qpucm.exceptions import ConfigError
from qpucm.geometry.incision import Incision
from qpucm.geometry.se3 import Array, Pose, orthogonal_basis, skew
from qpucm.geometry.tools import Tool
from qpucm.kernels import direction_cone as kcone
from qpucm.tasks.geometry import Snapshot, closest_point_rate_matrix
from qpucm.tasks.state import State

MRAD = 1e3  # rows in milliradians


def axis_rate_matrix(snap: Snapshot) -> Array:
    """(3, 6) matrix A with ``dt/dt = A xi`` in R_e: the rate of the tool's tangent at its
    point closest to O_r, seen in the R_e frame of this instant (so ``d(R t)/dt = R A xi``),
    under the body twist ``xi`` (6,). No sliding term when the point is clamped."""
    t = snap.closest.tangent
    A = np.zeros((3, 6))
    A[:, 3:] = -skew(t)  # omega x t
    if not snap.closest.clamped:
        A += np.outer(snap.closest.curvature, t @ closest_point_rate_matrix(snap))
    return A


def tool_axis(snap: Snapshot) -> Array:
    """``u = R t`` (3,), world: the tool's unit tangent at its point closest to O_r."""
    return np.asarray(snap.pose.R @ snap.closest.tangent)


class DirectionCone:
    """``angle(u, n) <= alpha`` at the incision, as m facets on ``B_n u`` (see the module).

    Args:
        incision: the hole (its centre O_r and its normal n are read).
        alpha: half-angle of the cone, rad, in (0, pi/2).
        name: in rows, margins and messages.
        facets: sides of the polygon, >= 3.
        instrument: which instrument of the :class:`State`.
    """

    row_unit = "mrad over one step"  # 1e3 B_n u after the step (QPBuild's printout)

    def __init__(
        self,
        incision: Incision,
        alpha: float,
        name: str = "cone",
        facets: int = 16,
        instrument: int = 0,
    ) -> None:
        if not (math.isfinite(alpha) and 0.0 < alpha < 0.5 * math.pi):
            raise ConfigError(
                f"{name}.alpha_deg", f"must be in (0, 90), got {math.degrees(alpha):g}"
            )
        self.incision = incision
        self.alpha = float(alpha)
        self.name = name
        self.normals = polygon_normals(facets, f"{name}.facets")  # (m, 2)
        self.rho = math.sin(alpha) * math.cos(math.pi / facets)
        self.plane = orthogonal_basis(incision.normal)  # B_n (2, 3), world
        self.instrument = instrument
        self._forms: Forms = {}

    def snapshot(self, state: State) -> Snapshot:
        return state.snapshot(self.incision, self.instrument)

    def kernel_form(self, tool: Tool) -> ConeForm | None:
        """This cone as a plug-in for ``tool`` (None for a tool without kernel parameters)."""
        form = form_for(tool, self._forms, lambda: ConeForm(self, tool))
        assert form is None or isinstance(form, ConeForm)
        return form

    def _form(self, state: State) -> ConeForm | None:
        return self.kernel_form(state.instruments[self.instrument].tool)

    def rate_matrix(self, snap: Snapshot) -> Array:
        """(2, 6) ``d(B_n u)/dt`` per unit body twist."""
        return self.plane @ (snap.pose.R @ axis_rate_matrix(snap))

    def rows(self, state: State) -> Rows:
        """(m) ineq rows on ``x`` (nx,), mrad, with ``shift`` = the facet normals (m, 2)."""
        form = self._form(state)
        if form is not None:
            r = form.rows(state)
            return Rows("ineq", r.M, r.v, name=self.name, shift=self.normals)
        snap = self.snapshot(state)
        J = state.instruments[self.instrument].J
        N = self.normals
        M = MRAD * state.dt * (N @ (self.rate_matrix(snap) @ J))
        v = MRAD * (self.rho - N @ (self.plane @ tool_axis(snap)))
        return Rows("ineq", state.widen(M, self.instrument), v, name=self.name, shift=N)

    def margin(self, state: State) -> Margin:
        """``alpha - angle(u, n)``, rad, at ``state``'s pose (the cone, not the polygon)."""
        form = self._form(state)
        if form is not None:
            angle = form.angle(state.instruments[self.instrument].pose)[0]
        else:
            c = float(self.incision.normal @ tool_axis(self.snapshot(state)))
            angle = math.acos(max(-1.0, min(1.0, c)))
        return Margin(
            self.name, "axis angle", angle, self.alpha, self.alpha - angle, "rad", "alpha"
        )

    def corrected(self, rows: Rows, state: State, x: Array, after: State) -> Rows:
        """``rows`` with the prediction's error at the step ``x`` (nx,) removed: the true
        ``B_n u`` at ``after`` minus ``B_n (u + Te R A J x)``, mrad."""
        form = self._form(state)
        if form is not None:
            v = form.correct_rows(rows, state, x, after).v
            return Rows("ineq", rows.M, v, name=self.name, shift=rows.shift)
        snap = self.snapshot(state)
        inst = state.instruments[self.instrument]
        xi = inst.J @ np.asarray(x)[inst.columns]
        predicted = self.plane @ tool_axis(snap) + state.dt * (self.rate_matrix(snap) @ xi)
        m = self.plane @ tool_axis(self.snapshot(after)) - predicted
        return rows.corrected(MRAD * m, 0.0)

    def precondition(self, state: State) -> str:
        """``""``, or why the rows are not valid: the tool is not through the incision, or
        its axis there points out of the wall (``n . u <= 0``, where ``B_n u`` is blind)."""
        snap = self.snapshot(state)
        why = through_precondition(snap, self.name)
        if not why and float(self.incision.normal @ tool_axis(snap)) <= 0.0:
            why = f"tool axis points out of the wall at {self.name}"
        return why


class ConeForm(BuiltInForm):
    """The kernel form of a :class:`DirectionCone` for one tool (see the module)."""

    def __init__(self, cone: DirectionCone, tool: Tool) -> None:
        inc = cone.incision
        kernel = np.asarray(getattr(tool, "kernel_params"))  # noqa: B009 - not every Tool has it
        params = kcone.cone_params(
            kernel, tool.tip, inc.centre, inc.normal, cone.plane, cone.alpha, cone.rho,
            cone.normals, THROUGH_TOLERANCE,
        )  # fmt: skip
        super().__init__(
            cone, tool, "ineq", len(cone.normals), kcone.rows, kcone.margin, params,
            "axis angle", "rad", correct=kcone.correct, entry=kcone.entry,
            instrument=cone.instrument,
        )  # fmt: skip

    def angle(self, pose: Pose) -> Array:
        """(3,): the axis' angle to the normal (rad), ``n . u``, through (1.0) or not."""
        out = np.empty(3)
        kcone.angle(*self.pose_arrays(pose), self._values, out)
        return out
