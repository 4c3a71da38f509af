"""A canal (an ear canal, a nostril): the tool's body stays within radius r_k of a curved
centreline at N stations, each a :class:`~qpucm.constraints.port.UCMPort` on the tool's exact
closest point to that station's centre. Its rows, margin and correction are the kernels'
(:mod:`qpucm.kernels.ports`) for every tool (:mod:`qpucm.constraints.stations`); for a
straight or an arc tool they are one plug-in for every station (:meth:`Canal.kernel_form`),
which the compiled step runs too."""

from __future__ import annotations

import numpy as np

from qpucm.constraints.base import Margin, Rows
from qpucm.constraints.kernel import Forms
from qpucm.constraints.port import UCMPort
from qpucm.constraints.stations import (
    SnapshotStations,
    Station,
    StationsForm,
    WallForm,
    station_form,
    wall_form,
)
from qpucm.exceptions import ConfigError
from qpucm.geometry.paths import Path
from qpucm.geometry.se3 import Array
from qpucm.geometry.tools import Tool
from qpucm.tasks.state import State


def centreline_tangents(points: Array, field: str = "stations_mm") -> Array:
    """(N, 3) unit tangents of a centreline through ``points`` (N, 3), N >= 2, by finite
    differences: central inside, one-sided at both ends."""
    pts = np.asarray(points, float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 2 or not np.isfinite(pts).all():
        raise ConfigError(field, "must be a list of at least 2 finite [x, y, z]")
    diff = np.gradient(pts, axis=0)
    norms = np.linalg.norm(diff, axis=1)
    if np.any(norms < 1e-9):
        raise ConfigError(field, "consecutive stations must differ")
    return diff / norms[:, None]


class Canal:
    """UCM at N cross-sections of a canal, stacked into one set of ineq rows.

    Station k is the disc of centre ``centres[k]`` (world, m), normal ``normals[k]`` (the
    centreline's tangent) and radius ``radii[k]`` (m): the bound on the distance from the
    station's centre to the tool's closest point to it, as for a UCM wall.

    Args:
        centres: (N, 3) station centres, world, m.
        radii: (N,) bounds, m (> 0).
        normals: (N, 3) station normals, world; default :func:`centreline_tangents`.
        name: the canal's name; station k is ``"<name>@station k"``.
        facets: sides of each station's polygon (rows per station), >= 3.
    """

    def __init__(
        self,
        centres: Array,
        radii: Array,
        normals: Array | None = None,
        name: str = "canal",
        facets: int = 16,
    ) -> None:
        c = np.asarray(centres, float)
        n = centreline_tangents(c) if normals is None else np.asarray(normals, float)
        r = np.asarray(radii, float)
        if r.shape != (len(c),) or n.shape != c.shape:
            raise ConfigError(
                "radii_mm", f"need one radius and one normal per station ({len(c)} stations)"
            )
        if not (np.isfinite(r).all() and (r > 0.0).all()):
            raise ConfigError("radii_mm", "every radius must be a finite number > 0")
        self.name = name
        self.ports = [
            UCMPort.at(c[k], n[k], float(r[k]), f"{name}@station {k}", facets)
            for k in range(len(c))
        ]
        self._forms: Forms = {}
        self._snapshot_forms: dict[int, tuple[Tool, SnapshotStations]] = {}

    @classmethod
    def along(
        cls, path: Path, stations: Array, radii: Array, name: str = "canal", facets: int = 16
    ) -> Canal:
        """A canal whose centreline is ``path`` (world), with stations at its arc lengths
        ``stations`` (N,), m, and normals the path's tangents there."""
        s = np.asarray(stations, float)
        centres = np.array([path.point(float(v)) for v in s])
        normals = np.array([path.tangent(float(v)) for v in s])
        return cls(centres, radii, normals, name, facets)

    def _stations(self) -> list[Station]:
        return [(port.incision.centre, port.d_max, port.rho) for port in self.ports]

    def kernel_form(self, tool: Tool) -> StationsForm | None:
        """Every station as one plug-in for ``tool`` (None: no kernel parameters)."""
        return station_form(self, tool, self._stations(), self.ports[0].normals, 0, self._forms)

    def _form(self, state: State) -> WallForm:
        incisions = [port.incision for port in self.ports]
        return wall_form(
            self, state.main.tool, incisions, self._stations(), self.ports[0].normals, 0,
            self._forms, self._snapshot_forms,
        )  # fmt: skip

    def rows(self, state: State) -> Rows:
        """Every station's rows, station 0 first (N * facets ineq rows on x, mm)."""
        r = self._form(state).rows(state)
        return Rows("ineq", r.M, r.v, name=self.name)

    def margin(self, state: State) -> Margin:
        """The worst station's ``r_k - ||d_k||``, m (quantity ``"lateral@station k"``)."""
        k, d, b = self._form(state).worst(state)
        return Margin(self.name, f"lateral@station {k}", d, b, b - d, "m", "r")

    def corrected(self, rows: Rows, state: State, x: Array, after: State) -> Rows:
        """``rows`` with each station's linearisation error at the step ``x`` removed."""
        v = self._form(state).correct_rows(rows, state, x, after).v
        return Rows("ineq", rows.M, v, name=self.name)

    def precondition(self, state: State) -> str:
        """``""``, or the first station the tool does not pass through."""
        for port in self.ports:
            why = port.precondition(state)
            if why:
                return why
        return ""
