"""The kernel form of UCM walls beyond the main incision: a port's or a canal's stations as
one :class:`~qpucm.constraints.kernel.KernelConstraint` over the functions of
:mod:`qpucm.kernels.ports`, which every engine runs (the reference step through the
constraint's Python methods, the compiled step from its kernels).

A wall (:class:`~qpucm.constraints.port.UCMPort`, :class:`~qpucm.constraints.canal.Canal`)
has a kernel form for each tool that has kernel parameters (a straight or an arc tool): a
spline tool keeps the objects' own formulas (:mod:`qpucm.tasks.geometry`), and the compiled
step does not run it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from qpucm.constraints.kernel import BuiltInForm, Forms, Wall, form_for
from qpucm.constraints.lateral import THROUGH_TOLERANCE
from qpucm.geometry.se3 import Array, Pose
from qpucm.geometry.tools import Tool
from qpucm.kernels import ports as kports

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


def station_form(
    wall: Wall, tool: Tool, stations: Sequence[Station], normals: Array, instrument: int,
    forms: Forms,
) -> StationsForm | None:  # fmt: skip
    """``wall``'s kernel form for ``tool`` (None when the tool has no kernel parameters),
    made once per tool (``forms``, the wall's cache)."""
    form = form_for(tool, forms, lambda: StationsForm(wall, tool, stations, normals, instrument))
    assert form is None or isinstance(form, StationsForm)
    return form
