"""What tasks and constraints see at one control step: the :class:`State`.

A state holds one or more *instruments* (a robot carrying a tool). The QP's decision vector
``x`` (nx,) stacks the joint velocities of every instrument: instrument i owns the columns
``instruments[i].columns``. Today's scenarios have one instrument, so ``x = qdot`` (nv,);
the layout lets two robots, two tools and shaft-to-shaft rows share one QP later.

Tasks and constraints ask the state for the geometry of *their own* incision
(:meth:`State.snapshot`), so two walls, a canal of several stations or a cone at a second
port are several objects over one state, with nothing of theirs in the controller.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from qpucm.geometry.incision import Incision
from qpucm.geometry.se3 import Array, Pose
from qpucm.geometry.tools import Tool
from qpucm.tasks.geometry import Snapshot, snapshot


@dataclass
class InstrumentState:
    """One robot with its tool at one instant.

    Attributes:
        tool: the tool, in R_e.
        q: configuration (nq,), m or rad (the ideal robot's holds a pose: see
            :class:`~qpucm.robots.ideal.IdealRobot`).
        pose: ``world <- R_e``: what the controller sees (a measured pose, or ``forward(q)``).
        jacobian: ``q -> J`` (6, nv), the body Jacobian of R_e (evaluated once, lazily).
        columns: this instrument's joint velocities in the decision vector ``x``.
        name: a label for messages.
    """

    tool: Tool
    q: Array
    pose: Pose
    jacobian: Callable[[Array], Array]
    columns: slice
    name: str = "instrument"
    _J: Array | None = field(default=None, repr=False)
    _snaps: dict[int, tuple[Incision, Snapshot]] = field(default_factory=dict, repr=False)

    @property
    def J(self) -> Array:
        """(6, nv) body Jacobian ``xi_e = J qdot`` at ``q`` (twist ``(v, omega)`` in R_e)."""
        if self._J is None:
            self._J = self.jacobian(self.q)
        return self._J

    def snapshot(self, incision: Incision) -> Snapshot:
        """The geometry of this tool relative to ``incision`` (computed once per state)."""
        hit = self._snaps.get(id(incision))
        if hit is not None and hit[0] is incision:
            return hit[1]
        snap = snapshot(self.pose, self.tool, incision)
        self._snaps[id(incision)] = (incision, snap)
        return snap


@dataclass
class State:
    """Everything a task or constraint may read at one step (SI units).

    Attributes:
        instruments: one :class:`InstrumentState` per robot and tool.
        dt: the control period Te, s, over which rows are linearised.
        nx: size of the decision vector ``x`` (the sum of the instruments' nv).
        t: the time of this state since the run began, s (a moving obstacle's rows and
            margin read it; 0 for a state built outside a run).
    """

    instruments: tuple[InstrumentState, ...]
    dt: float
    nx: int
    t: float = 0.0
    _alone: dict[int, State] = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def single(
        cls,
        tool: Tool,
        q: Array,
        pose: Pose,
        jacobian: Callable[[Array], Array] | Array,
        dt: float,
        nv: int | None = None,
        t: float = 0.0,
    ) -> State:
        """The state of one instrument; ``jacobian`` is ``q -> J`` or ``J`` (6, nv) itself."""
        J0 = jacobian if isinstance(jacobian, np.ndarray) else None
        n = nv if nv is not None else (J0.shape[1] if J0 is not None else len(q))
        fn = (lambda _q: J0) if J0 is not None else jacobian
        inst = InstrumentState(tool, q, pose, fn, slice(0, n), _J=J0)  # type: ignore[arg-type]
        return cls((inst,), float(dt), n, float(t))

    @property
    def main(self) -> InstrumentState:
        """The first instrument (the only one in today's scenarios)."""
        return self.instruments[0]

    def snapshot(self, incision: Incision, instrument: int = 0) -> Snapshot:
        """The geometry of instrument ``instrument``'s tool relative to ``incision``."""
        return self.instruments[instrument].snapshot(incision)

    def alone(self, instrument: int) -> State:
        """The state of instrument ``instrument`` by itself: its decision vector is its own
        joint velocity (nv,), as a one-instrument task or constraint expects (built once per
        state; it shares the instrument's Jacobian and snapshots)."""
        got = self._alone.get(instrument)
        if got is None:
            inst = self.instruments[instrument]
            nv = inst.columns.stop - inst.columns.start
            own = InstrumentState(
                inst.tool, inst.q, inst.pose, inst.jacobian, slice(0, nv), inst.name,
                inst._J, inst._snaps,
            )  # fmt: skip
            got = self._alone[instrument] = State((own,), self.dt, nv, self.t)
        return got

    def widen(self, M: Array, instrument: int = 0) -> Array:
        """Rows ``M`` (k, nv) on one instrument's joint velocities as rows (k, nx) on ``x``."""
        cols = self.instruments[instrument].columns
        if cols.start == 0 and cols.stop == self.nx:
            return M
        out = np.zeros((M.shape[0], self.nx))
        out[:, cols] = M
        return out
