"""The forms of UCM walls beyond the main incision: a port's or a canal's stations over the
functions of :mod:`qpucm.kernels.ports`, which every engine runs (the reference step through
the forms' Python methods, the compiled step from its kernels).

A wall (:class:`~qpucm.constraints.port.UCMPort`, :class:`~qpucm.constraints.canal.Canal`)
takes, for each tool, one of two forms with the same methods (``rows``, ``laterals_of``,
``worst``, ``correct_rows``):

* :class:`StationsForm`, for a tool with kernel parameters (a straight or an arc tool): one
  :class:`~qpucm.constraints.kernel.KernelConstraint`, which the compiled step plugs in;
* :class:`SnapshotStations`, for a tool without them (a spline tool, whose closest point is
  its own Python code): the same kernels' station functions, on the snapshots that the
  tool's closest point gives (:meth:`qpucm.tasks.state.State.snapshot`). The compiled step
  does not run it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from qpucm.constraints.base import Rows
from qpucm.constraints.kernel import BuiltInForm, Forms, Wall, form_for, per_tool
from qpucm.constraints.lateral import THROUGH_TOLERANCE
from qpucm.geometry.incision import Incision
from qpucm.geometry.se3 import Array, Pose
from qpucm.geometry.tools import Tool
from qpucm.kernels import geometry as kg
from qpucm.kernels import ports as kports
from qpucm.kernels.linalg import kernel_array
from qpucm.tasks.state import State

#: A station: its centre (3,), world, m; its wall ``d_max`` and its polygon's ``rho``, m.
Station = tuple[Array, float, float]


class StationsForm(BuiltInForm):
    """The rows, margin and correction of ``stations`` for one tool (see the module).

    Args:
        wall: the port or the canal (its name, margin and precondition name the breaches).
        tool: the tool (R_e); it must have ``kernel_params``.
        stations: the stations, in row order (each ``len(normals)`` rows).
        normals: (m, 2) the facets' unit normals, plane coordinates.
        instrument: which instrument of the State passes through the wall.
    """

    def __init__(
        self, wall: Wall, tool: Tool, stations: Sequence[Station], normals: Array, instrument: int
    ) -> None:
        kernel = np.asarray(getattr(tool, "kernel_params"))  # noqa: B009 - not every Tool has it
        params = kports.station_params(kernel, tool.tip, list(stations), normals, THROUGH_TOLERANCE)
        n_rows = len(stations) * normals.shape[0]
        super().__init__(
            wall, tool, "ineq", n_rows, kports.rows, kports.margin, params, "lateral",
            correct=kports.correct, entry=kports.entry, instrument=instrument,
        )  # fmt: skip
        self.n_stations = len(stations)

    def laterals(self, pose: Pose) -> Array:
        """(N, 3) per station: ``||d_i||`` (m), through (1.0) or not (0.0), the closest
        point's arc length (m), at ``pose`` (world <- R_e)."""
        out = np.empty((self.n_stations, 3))
        kports.laterals(*self.pose_arrays(pose), self._values, out)
        return out

    def laterals_of(self, state: State) -> Array:
        """:meth:`laterals` at the pose of ``state``'s instrument."""
        return self.laterals(state.instruments[self.instrument].pose)

    def worst(self, state: State) -> tuple[int, float, float]:
        """``(k, ||d_k||, d_max_k)`` (m) of the station of least margin at ``state``."""
        return _worst(self.laterals_of(state), self._values)


class SnapshotStations:
    """The stations of ``wall`` for a tool without kernel parameters (see the module): the
    rows, laterals and corrections of :mod:`qpucm.kernels.ports` on the snapshots of
    ``incisions`` (one per station, in row order) that the State computes with the tool's
    own closest point. Its rows at the curvature-centre singularity raise the snapshot's
    GeometryError, as the main incision's rows do there.

    Args: as :class:`StationsForm`, and ``incisions``, the stations' holes (the snapshots'
    centres are theirs).
    """

    def __init__(
        self, wall: Wall, tool: Tool, incisions: Sequence[Incision], stations: Sequence[Station],
        normals: Array, instrument: int,
    ) -> None:  # fmt: skip
        # the tool's slots stay zeros: kg.snapshot, their only reader, is not called here
        tool_slots = np.zeros(kg.TOOL_SIZE)
        tip = np.asarray(tool.tip, dtype=np.float64)
        self._values = kports.station_params(
            tool_slots, tip, list(stations), normals, THROUGH_TOLERANCE
        )
        self.name, self.instrument = wall.name, instrument
        self.incisions = list(incisions)
        self.n_rows = len(stations) * normals.shape[0]

    def _snapshots(self, state: State) -> Array:
        """(N, SNAP_SIZE) the stations' snapshot arrays at ``state``."""
        at = state.instruments[self.instrument]
        return np.array([at.snapshot(inc).array for inc in self.incisions])

    def rows(self, state: State) -> Rows:
        """Every station's rows (N m ineq rows on ``x`` (nx,), mm), station 0 first."""
        inst = state.instruments[self.instrument]
        J = kernel_array(inst.J)
        M, v = np.empty((self.n_rows, J.shape[1])), np.empty(self.n_rows)
        kports.station_rows(self._snapshots(state), J, float(state.dt), self._values, M, v)
        if np.isnan(v).any():  # a station at the singularity: its snapshot says which
            for inc in self.incisions:
                inst.snapshot(inc).require_unique()
        return Rows("ineq", state.widen(M, self.instrument), v, name=self.name)

    def laterals_of(self, state: State) -> Array:
        """(N, 3) as :meth:`StationsForm.laterals`, at ``state``."""
        out = np.empty((len(self.incisions), 3))
        kports.station_laterals(self._snapshots(state), self._values, out)
        return out

    def worst(self, state: State) -> tuple[int, float, float]:
        """As :meth:`StationsForm.worst`."""
        return _worst(self.laterals_of(state), self._values)

    def correct_rows(self, rows: Rows, state: State, x: Array, after: State) -> Rows:
        """``rows`` (its own at ``state``) with each station's linearisation error of the
        step ``x`` (nx,), which reaches ``after``, removed."""
        inst = state.instruments[self.instrument]
        own = kernel_array(np.asarray(x, dtype=np.float64)[inst.columns])
        out = np.empty(self.n_rows)
        snaps, nxts = self._snapshots(state), self._snapshots(after)
        J, v = kernel_array(inst.J), kernel_array(rows.v)
        kports.station_correct(snaps, nxts, J, own, float(state.dt), self._values, v, out)
        return Rows("ineq", rows.M, out, name=self.name)


#: A wall's form for one tool.
WallForm = StationsForm | SnapshotStations


def _worst(lat: Array, params: Array) -> tuple[int, float, float]:
    k = int(kports.worst_station(lat, params))
    return k, float(lat[k, 0]), float(kports.d_max(params, k))


def station_form(
    wall: Wall, tool: Tool, stations: Sequence[Station], normals: Array, instrument: int,
    forms: Forms,
) -> StationsForm | None:  # fmt: skip
    """``wall``'s kernel form for ``tool`` (None when the tool has no kernel parameters),
    made once per tool (``forms``, the wall's cache)."""
    form = form_for(tool, forms, lambda: StationsForm(wall, tool, stations, normals, instrument))
    assert form is None or isinstance(form, StationsForm)
    return form


def wall_form(
    wall: Wall, tool: Tool, incisions: Sequence[Incision], stations: Sequence[Station],
    normals: Array, instrument: int, forms: Forms,
    snapshot_forms: dict[int, tuple[Tool, SnapshotStations]],
) -> WallForm:  # fmt: skip
    """``wall``'s form for ``tool``: its kernel form, or for a tool without kernel parameters
    its :class:`SnapshotStations`; each made once per tool (``forms``, ``snapshot_forms``)."""
    form = station_form(wall, tool, stations, normals, instrument, forms)
    if form is not None:
        return form
    return per_tool(
        tool,
        snapshot_forms,
        lambda: SnapshotStations(wall, tool, incisions, stations, normals, instrument),
    )
