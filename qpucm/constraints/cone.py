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

The rows, the margin and the correction are the kernels' (:mod:`qpucm.kernels.direction_cone`)
for every tool: for a straight or an arc tool as the plug-in the compiled step runs too
(:meth:`DirectionCone.kernel_form`), for a spline tool on the snapshot its own closest point
gives (:class:`SnapshotCone`).
"""

from __future__ import annotations

import math

import numpy as np

from qpucm.constraints.base import Margin, Rows
from qpucm.constraints.kernel import BuiltInForm, Forms, form_for, per_tool
from qpucm.constraints.lateral import THROUGH_TOLERANCE, polygon_normals, through_precondition
from qpucm.exceptions import ConfigError
from qpucm.geometry.incision import Incision
from qpucm.geometry.se3 import Array, Pose, orthogonal_basis
from qpucm.geometry.tools import Tool
from qpucm.kernels import direction_cone as kcone
from qpucm.kernels import geometry as kg
from qpucm.kernels.linalg import kernel_array
from qpucm.tasks.geometry import Snapshot
from qpucm.tasks.state import State

MRAD = 1e3  # rows in milliradians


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
        self._snapshot_forms: dict[int, tuple[Tool, SnapshotCone]] = {}

    def snapshot(self, state: State) -> Snapshot:
        return state.snapshot(self.incision, self.instrument)

    def kernel_form(self, tool: Tool) -> ConeForm | None:
        """This cone as a plug-in for ``tool`` (None for a tool without kernel parameters)."""
        form = form_for(tool, self._forms, lambda: ConeForm(self, tool))
        assert form is None or isinstance(form, ConeForm)
        return form

    def _form(self, state: State) -> ConeForm | SnapshotCone:
        tool = state.instruments[self.instrument].tool
        form = self.kernel_form(tool)
        if form is not None:
            return form
        return per_tool(tool, self._snapshot_forms, lambda: SnapshotCone(self, tool))

    def params(self, tool_slots: Array, tip: Array) -> Array:
        """The kernels' parameter vector of this cone for a tool of kernel parameters
        ``tool_slots`` and tip ``tip`` (R_e, m)
        (:func:`qpucm.kernels.direction_cone.cone_params`)."""
        inc = self.incision
        return kcone.cone_params(
            tool_slots, tip, inc.centre, inc.normal, self.plane, self.alpha, self.rho,
            self.normals, THROUGH_TOLERANCE,
        )  # fmt: skip

    def rows(self, state: State) -> Rows:
        """(m) ineq rows on ``x`` (nx,), mrad, with ``shift`` = the facet normals (m, 2)."""
        r = self._form(state).rows(state)
        return Rows("ineq", r.M, r.v, name=self.name, shift=self.normals)

    def margin(self, state: State) -> Margin:
        """``alpha - angle(u, n)``, rad, at ``state``'s pose (the cone, not the polygon)."""
        angle = float(self._form(state).angle_of(state)[0])
        return Margin(
            self.name, "axis angle", angle, self.alpha, self.alpha - angle, "rad", "alpha"
        )

    def corrected(self, rows: Rows, state: State, x: Array, after: State) -> Rows:
        """``rows`` with the prediction's error at the step ``x`` (nx,) removed: the true
        ``B_n u`` at ``after`` minus ``B_n (u + Te R A J x)``, mrad."""
        v = self._form(state).correct_rows(rows, state, x, after).v
        return Rows("ineq", rows.M, v, name=self.name, shift=rows.shift)

    def precondition(self, state: State) -> str:
        """``""``, or why the rows are not valid: the tool is not through the incision, or
        its axis there points out of the wall (``n . u <= 0``, where ``B_n u`` is blind)."""
        why = through_precondition(self.snapshot(state), self.name)
        if not why and float(self._form(state).angle_of(state)[1]) <= 0.0:
            why = f"tool axis points out of the wall at {self.name}"
        return why


class ConeForm(BuiltInForm):
    """The kernel form of a :class:`DirectionCone` for one tool (see the module)."""

    def __init__(self, cone: DirectionCone, tool: Tool) -> None:
        kernel = np.asarray(getattr(tool, "kernel_params"))  # noqa: B009 - not every Tool has it
        super().__init__(
            cone, tool, "ineq", len(cone.normals), kcone.rows, kcone.margin,
            cone.params(kernel, np.asarray(tool.tip, dtype=np.float64)), "axis angle", "rad",
            correct=kcone.correct, entry=kcone.entry, instrument=cone.instrument,
        )  # fmt: skip

    def angle(self, pose: Pose) -> Array:
        """(3,): the axis' angle to the normal (rad), ``n . u``, through (1.0) or not."""
        out = np.empty(3)
        kcone.angle(*self.pose_arrays(pose), self._values, out)
        return out

    def angle_of(self, state: State) -> Array:
        """:meth:`angle` at the pose of ``state``'s instrument."""
        return self.angle(state.instruments[self.instrument].pose)


class SnapshotCone:
    """A :class:`DirectionCone` for a tool without kernel parameters (a spline tool): the
    rows, angle and correction of :mod:`qpucm.kernels.direction_cone` on the snapshot the
    State computes with the tool's own closest point (the methods of :class:`ConeForm`). Its
    rows at the curvature-centre singularity raise the snapshot's GeometryError. The
    compiled step does not run it."""

    def __init__(self, cone: DirectionCone, tool: Tool) -> None:
        # the tool's slots stay zeros: kg.snapshot, their only reader, is not called here
        tip = np.asarray(tool.tip, dtype=np.float64)
        self._values = cone.params(np.zeros(kg.TOOL_SIZE), tip)
        self.cone, self.name, self.instrument = cone, cone.name, cone.instrument

    def _at(self, state: State) -> tuple[Array, Snapshot]:
        """The rotation (world <- R_e) and the snapshot at ``state``."""
        inst = state.instruments[self.instrument]
        return kernel_array(inst.pose.R), inst.snapshot(self.cone.incision)

    def rows(self, state: State) -> Rows:
        """The m rows on ``x`` (nx,), mrad."""
        R, snap = self._at(state)
        J = kernel_array(state.instruments[self.instrument].J)
        k = len(self.cone.normals)
        M, v = np.empty((k, J.shape[1])), np.empty(k)
        if not kcone.rows_at(R, snap.array, J, float(state.dt), self._values, M, v):
            snap.require_unique()
        return Rows("ineq", state.widen(M, self.instrument), v, name=self.name)

    def angle_of(self, state: State) -> Array:
        """(3,) as :meth:`ConeForm.angle`, at ``state``."""
        R, snap = self._at(state)
        out = np.empty(3)
        kcone.angle_at(R, snap.array, self._values, out)
        return out

    def correct_rows(self, rows: Rows, state: State, x: Array, after: State) -> Rows:
        """``rows`` (its own at ``state``) corrected for the step ``x`` (nx,) to ``after``."""
        (R, snap), (Rn, nxt) = self._at(state), self._at(after)
        inst = state.instruments[self.instrument]
        own = kernel_array(np.asarray(x, dtype=np.float64)[inst.columns])
        out = np.empty(len(rows.v))
        kcone.correct_at(
            R, snap.array, Rn, nxt.array, kernel_array(inst.J), own, float(state.dt),
            self._values, kernel_array(rows.v), out,
        )  # fmt: skip
        return Rows("ineq", rows.M, out, name=self.name)
