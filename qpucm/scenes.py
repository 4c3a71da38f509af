"""Scene factories shared by the tests, the benchmarks and the notebooks."""

from __future__ import annotations

import numpy as np

from qpucm.geometry.incision import Incision
from qpucm.geometry.se3 import Pose, look_rotation
from qpucm.geometry.tools import ArcTool, SplineTool, StraightTool, Tool


def make_tools() -> dict[str, Tool]:
    """One tool of each kind, sized like the paper's (m)."""
    arc = ArcTool(shaft_length=0.040, radius=0.016, arc_angle=np.pi / 3)
    spline_pts = np.array([arc.point(s) for s in np.linspace(0.0, arc.length, 25)])
    return {
        "straight": StraightTool(0.050),
        "arc": arc,
        "spline": SplineTool(spline_pts, samples=400),
    }


def pose_through_hole(tool: Tool, s: float, offset: np.ndarray, incision: Incision) -> Pose:
    """A pose where the incision centre sits at ``tool.point(s) + offset`` (offset in R_e,
    orthogonal-ish to the tangent), with a deterministic extra rotation."""
    R = look_rotation(np.array([0.2, -0.1, -1.0]))
    x_e = tool.point(s) + offset
    return Pose(R, incision.centre - R @ x_e)
