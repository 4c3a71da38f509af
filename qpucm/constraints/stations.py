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

from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np

from qpucm.constraints.base import Margin
from qpucm.constraints.kernel import KernelConstraint
from qpucm.constraints.lateral import THROUGH_TOLERANCE
from qpucm.geometry.se3 import Array, Pose
from qpucm.geometry.tools import Tool
from qpucm.kernels import ports as kports
from qpucm.tasks.state import State


class Wall(Protocol):
    """What a kernel form reads of its wall: its name, its margin and its precondition."""

    name: str

    def margin(self, state: State) -> Margin: ...
    def precondition(self, state: State) -> str: ...


#: A station: its centre (3,), world, m; its wall ``d_max`` and its polygon's ``rho``, m.
Station = tuple[Array, float, float]


class StationsForm(KernelConstraint):
    """The rows, margin and correction of ``stations`` for one tool (see the module).

    Args:
        name: the wall's name (rows, margins, messages).
        stations: the stations, in row order (each ``len(normals)`` rows).
        normals: (m, 2) the facets' unit normals, plane coordinates.
        tool: the tool (R_e); it must have ``kernel_params``.
        instrument: which instrument of the State passes through the wall.
        grade: ``(state, margin m) -> Margin``: the wall's own margin at a state
            (messages of breaches); ``why``: ``state -> str``, its precondition.
    """

    def __init__(
        self,
        name: str,
        stations: Sequence[Station],
        normals: Array,
        tool: Tool,
        instrument: int,
        grade: Callable[[State], Margin],
        why: Callable[[State], str],
    ) -> None:
        kernel = np.asarray(getattr(tool, "kernel_params"))  # noqa: B009 - not every Tool has it
        params = kports.station_params(kernel, tool.tip, list(stations), normals, THROUGH_TOLERANCE)
        n_rows = len(stations) * normals.shape[0]
        super().__init__(
            name, "ineq", n_rows, kports.rows, kports.margin, params, "lateral",
            correct=kports.correct, entry=kports.entry, instrument=instrument,
        )  # fmt: skip
        self.tool, self.n_stations = tool, len(stations)
        self._grade, self._why = grade, why

    def laterals(self, pose: Pose) -> Array:
        """(N, 3) per station: ``||d_i||`` (m), through (1.0) or not (0.0), the closest
        point's arc length (m), at ``pose`` (world <- R_e)."""
        out = np.empty((self.n_stations, 3))
        R = np.require(pose.R, dtype=np.float64, requirements=["C", "W"])
        p = np.require(pose.p, dtype=np.float64, requirements=["C", "W"])
        kports.laterals(R, p, self._values, out)
        return out

    def graded_at(self, R: Array, p: Array, q: Array, m: float) -> Margin:
        """The wall's own margin at the pose (R, p) (a breach's message), as the
        reference monitor grades it."""
        return self._grade(self._state(R, p, q))

    def why_not_graded(self, R: Array, p: Array, q: Array) -> str:
        """Why the margin at (R, p) is not a number: the wall's precondition."""
        return self._why(self._state(R, p, q)) or f"{self.name}: margin not a number"

    def _state(self, R: Array, p: Array, q: Array) -> State:
        J = np.zeros((6, 0))  # a margin and a precondition read the pose alone
        pose = Pose(np.array(R, dtype=float), np.array(p, dtype=float))
        return State.single(self.tool, np.asarray(q), pose, J, 0.0, nv=0)


def station_form(
    wall: Wall, tool: Tool, stations: Sequence[Station], normals: Array,
    instrument: int, forms: dict[int, tuple[Tool, StationsForm | None]],
) -> StationsForm | None:  # fmt: skip
    """``wall``'s kernel form for ``tool`` (None when the tool has no kernel parameters),
    made once per tool (``forms``, the wall's cache)."""
    hit = forms.get(id(tool))
    if hit is not None and hit[0] is tool:
        return hit[1]
    form = None
    if getattr(tool, "kernel_params", None) is not None:
        form = StationsForm(
            wall.name,
            stations,
            normals,
            tool,
            instrument,
            wall.margin,
            wall.precondition,  # type: ignore[attr-defined]
        )
    forms[id(tool)] = (tool, form)
    return form
