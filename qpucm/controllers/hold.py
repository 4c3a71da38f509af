"""A controller that keeps the robot where it is: an instrument held in place (a retractor, an
endoscope) among others that move (``hold: true`` in a scenario of several instruments).

It commands zero joint velocity every step; its monitor still grades its incision's lateral
constraint and its extra constraints at the pose reached, so a held tool is graded like the
others, and it is an obstacle to them (:mod:`qpucm.instruments`).
"""

from __future__ import annotations

import numpy as np

from qpucm.controllers.base import Controller, StepRecord
from qpucm.geometry.se3 import Array
from qpucm.tasks.geometry import Snapshot


class HoldStill(Controller):
    """Zero joint velocity, every step, in the inside phase; never done (the run of the
    others decides when it ends). Built like the other controllers; it has no path task, so
    no progress watch."""

    name = "hold"
    stops_on_breach = True

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.path_task = None  # nothing to follow: no progress to watch

    @classmethod
    def like(cls, other: Controller) -> HoldStill:
        """A holding controller of ``other``'s robot, tool, incision, gains, safety and
        extra constraints, in the inside phase."""
        return cls(
            other.robot,
            other.tool,
            other.incision,
            other.path,
            other.gains,
            phase="inside",
            safety=other.safety,
            constraints=other.extra_constraints,
        )

    def _step(self, q: Array, snap: Snapshot, t0: float, J: Array) -> StepRecord:
        nv = self.robot.nv
        region = "rcm" if self.incision.mode == "rcm" else self.ucm_region(snap.lateral)
        return StepRecord(np.zeros(nv), np.zeros(6), "inside", lateral=snap.lateral, region=region)
