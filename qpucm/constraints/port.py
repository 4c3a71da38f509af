"""A UCM wall at its own incision: the skin, an inner membrane, one station of a canal.

:class:`UCMPort` is the polyhedral UCM of :class:`~qpucm.constraints.lateral.UCMPolyhedral`
on the State protocol, owning its :class:`~qpucm.geometry.incision.Incision`: a second wall
is a second instance, with nothing of it in the controller. Rows are in mm of motion over
one step, on ``x`` (nx,). The rows, the margin and the correction are the kernels'
(:mod:`qpucm.kernels.ports`), for every tool (:mod:`qpucm.constraints.stations`); for a
straight or an arc tool they are the plug-in the compiled step runs
(:meth:`UCMPort.kernel_form`).
"""

from __future__ import annotations

import math

from qpucm.constraints.base import Margin, Rows
from qpucm.constraints.kernel import Forms
from qpucm.constraints.lateral import polygon_normals, through_precondition
from qpucm.constraints.stations import (
    SnapshotStations,
    Station,
    StationsForm,
    WallForm,
    station_form,
    wall_form,
)
from qpucm.exceptions import ConfigError
from qpucm.geometry.incision import Incision
from qpucm.geometry.se3 import Array
from qpucm.geometry.tools import Tool
from qpucm.tasks.geometry import Snapshot
from qpucm.tasks.state import State


class UCMPort:
    """UCM at its own incision: ``n_i . B (d + Te dd/dt) <= rho`` for the m facets of the
    polygon inscribed in the circle of radius ``d_max - margin`` in the plane orthogonal to
    the tool at its point closest to the incision's centre (all in R_e).

    Args:
        incision: the hole (centre, normal, ``d_max`` > 0, m); its mode is not read.
        name: the wall's name, in rows, margins and messages (``"membrane"``).
        facets: sides of the polygon, >= 3.
        margin: how far inside the wall the polygon's circle lies, m (0 <= margin < d_max).
        instrument: which instrument of the :class:`State` passes through it.
    """

    def __init__(
        self,
        incision: Incision,
        name: str = "port",
        facets: int = 16,
        margin: float = 0.0,
        instrument: int = 0,
    ) -> None:
        if not (math.isfinite(incision.d_max) and incision.d_max > 0.0):
            raise ConfigError(f"{name}.d_max_mm", f"must be > 0, got {incision.d_max * 1e3:g}")
        if not 0.0 <= margin < incision.d_max:
            raise ConfigError(f"{name}.margin_mm", f"must be in [0, d_max), got {margin * 1e3:g}")
        self.incision = incision
        self.name = name
        self.d_max = incision.d_max  # the wall: the true bound, whatever margin and facets
        self.normals = polygon_normals(facets, f"{name}.facets")  # (m, 2), plane coordinates
        self.rho = (incision.d_max - margin) * math.cos(math.pi / facets)
        self.instrument = instrument
        self._forms: Forms = {}
        self._snapshot_forms: dict[int, tuple[Tool, SnapshotStations]] = {}

    @classmethod
    def at(
        cls, centre: Array, normal: Array, d_max: float, name: str = "port", facets: int = 16
    ) -> UCMPort:
        """A port at ``centre`` (world, m) with wall normal ``normal`` and bound ``d_max``
        (m); the incision's d_min and d_cri (the paper controller's) are not used."""
        return cls(Incision(centre, normal, "ucm", 0.0, d_max, 1.2 * d_max), name, facets)

    @property
    def size(self) -> int:
        """Number of rows."""
        return len(self.normals)

    def snapshot(self, state: State) -> Snapshot:
        return state.snapshot(self.incision, self.instrument)

    def _station(self) -> list[Station]:
        return [(self.incision.centre, self.d_max, self.rho)]

    def kernel_form(self, tool: Tool) -> StationsForm | None:
        """This wall as a plug-in for ``tool`` (None for a tool without kernel parameters)."""
        return station_form(self, tool, self._station(), self.normals, self.instrument, self._forms)

    def _form(self, state: State) -> WallForm:
        tool = state.instruments[self.instrument].tool
        return wall_form(
            self, tool, [self.incision], self._station(), self.normals, self.instrument,
            self._forms, self._snapshot_forms,
        )  # fmt: skip

    def rows(self, state: State) -> Rows:
        """(m) ineq rows on ``x`` (nx,), mm, with ``shift`` = the facet normals (m, 2)."""
        r = self._form(state).rows(state)
        return Rows("ineq", r.M, r.v, name=self.name, shift=self.normals)

    def margin(self, state: State) -> Margin:
        """``d_max - ||d||``, m, at ``state``'s pose (the wall, not the inscribed polygon)."""
        _, lat, bound = self._form(state).worst(state)
        return Margin(self.name, "lateral", lat, bound, bound - lat, "m", "d_max")

    def corrected(self, rows: Rows, state: State, x: Array, after: State) -> Rows:
        """``rows`` with the linearisation error of the step ``x`` removed
        (:func:`qpucm.kernels.inside_qp.mismatch`); ``after`` is the state at the pose ``x``
        leads to."""
        v = self._form(state).correct_rows(rows, state, x, after).v
        return Rows("ineq", rows.M, v, name=self.name, shift=rows.shift)

    def precondition(self, state: State) -> str:
        """``""``, or why the rows are not valid (the tool is not through this port)."""
        return through_precondition(self.snapshot(state), self.name)
