"""Start poses: where a run puts the tool before its first step (world frame, SI units).

An inside start puts the tool tip at a point (the path's start, offset) with the tool through
the incision centre O_r: five conditions, the tip's three coordinates and the two components
of the lateral vector ``d_rcm`` in the plane orthogonal to the tool, solved by Gauss-Newton
from the pose aligned with the insertion direction. An outside start puts the aligned tool's
tip at O_r, then offsets and tilts it.

The functions take geometry objects (a tool, an incision, poses and points) and nothing of a
scenario: :func:`qpucm.scenarios.parts.start_poses` reads a scenario's ``start:`` section
into them.
"""

from __future__ import annotations

import numpy as np

from qpucm.exceptions import GeometryError
from qpucm.geometry.incision import Incision
from qpucm.geometry.poses import aligned_pose
from qpucm.geometry.se3 import Array, Pose, orthogonal_basis, skew, so3_exp
from qpucm.geometry.tools import Tool, curvature_centre_error
from qpucm.kernels import geometry as kg
from qpucm.kernels import inside_qp as kq
from qpucm.kernels.linalg import kernel_array

__all__ = [
    "conditions",
    "keep_tip",
    "start_poses",
    "through_hole_pose",
]

#: Gauss-Newton iterations of :func:`through_hole_pose` before it gives up.
MAX_ITERATIONS = 200
#: The five conditions hold when their residual's norm is below this, m.
RESIDUAL_TOLERANCE_M = 1e-13
#: The largest rotation of one Gauss-Newton step, rad (a long step could swing the tool
#: through the hole onto another branch of the closest point).
MAX_TURN_RAD = 0.2


def through_hole_pose(tool: Tool, incision: Incision, tip_world: Array, guess: Pose) -> Pose:
    """Refine ``guess`` (world <- R_e) so that the tip of ``tool`` is at ``tip_world`` (3,),
    world, m, and the tool passes through the incision centre O_r.

    Gauss-Newton on the 5 conditions with their interaction matrices under the body twist
    of R_e (:func:`conditions`); the least-squares step leaves the sixth direction, the
    roll about the tool, where the guess has it.

    Raises:
        GeometryError: when no pose meets the conditions (the tip out of the tool's reach
            through O_r), or at the curvature-centre singularity.
    """
    pose = guess
    for _ in range(MAX_ITERATIONS):
        rhs, J = conditions(tool, incision, tip_world, pose)
        if np.linalg.norm(rhs) < RESIDUAL_TOLERANCE_M:
            return pose
        xi = np.linalg.lstsq(J, rhs, rcond=None)[0]
        scale = min(1.0, MAX_TURN_RAD / max(1e-12, float(np.linalg.norm(xi[3:]))))
        pose = pose.moved(xi * scale, 1.0)
    raise GeometryError(
        f"no start pose puts the tip at {np.round(tip_world * 1e3, 3).tolist()} mm with the "
        "tool through the incision centre; check start.tip_offset_mm and the tool"
    )


def conditions(tool: Tool, incision: Incision, tip_world: Array, pose: Pose) -> tuple[Array, Array]:
    """The conditions of :func:`through_hole_pose` at ``pose`` (world <- R_e) and their
    interaction matrix: ``(rhs (5,), J (5, 6))`` such that the body twist ``xi`` (6,),
    ``(v, omega)`` in R_e, with ``J xi = rhs`` meets them to first order.

    ``rhs`` is the tip's error ``R' (tip_world - tip)`` (R_e, m) and ``-B d``, the lateral
    vector ``d = O_r - p_t'`` (R_e, m) in the plane basis ``B`` (2, 3) orthogonal to the
    tool's tangent at its closest point p_t'. ``J`` stacks the tip's velocity matrix
    ``(I, -[tip]_x)`` (3, 6) and ``B L`` (2, 6), ``L`` the interaction matrix of d: the
    tool's snapshot and ``L`` are the control step's kernels'
    (:meth:`~qpucm.geometry.tools.Tool.snapshot_array`,
    :func:`qpucm.kernels.inside_qp.plane_geometry`).

    Raises:
        GeometryError: at the curvature-centre singularity.
    """
    R, p = kernel_array(pose.R), kernel_array(pose.p)
    snap = tool.snapshot_array(R, p, kernel_array(incision.centre))
    L, BL, g, pd = np.empty((3, 6)), np.empty((2, 6)), np.empty(6), np.empty(2)
    if kq.plane_geometry(snap, L, BL, g, pd):
        raise curvature_centre_error(float(snap[kg.THALES]))
    B = orthogonal_basis(snap[kg.CP + 4 : kg.CP + 7])
    tip_error = R.T @ (tip_world - snap[kg.TIP_W : kg.TIP_W + 3])
    tip_rate = np.hstack([np.eye(3), -skew(tool.tip)])
    return np.concatenate([tip_error, -B @ snap[kg.D_ : kg.D_ + 3]]), np.vstack([tip_rate, B @ L])


def start_poses(
    tool: Tool,
    incision: Incision,
    tip_offset: Array,
    tilt: Array,
    roll: float,
    path_start: Array | None = None,
) -> tuple[Pose, Pose]:
    """(home pose, start pose), both world <- R_e.

    Args:
        tool, incision: the tool and the incision.
        tip_offset: the tip's offset (3,), world, m: from ``path_start`` (an inside start),
            else from the incision centre O_r (an outside start).
        tilt: rotation vector (3,), world, rad, applied to the aligned orientation (about the
            tip).
        roll: rotation about the insertion direction of the aligned orientation, rad.
        path_start: where the path starts (3,), world, m, for an inside start; None for an
            outside one.

    The home pose centres a limited robot's workspace: the tool aligned with the insertion
    direction and passing through O_r, with the tip at the path's start (inside) or at O_r
    (outside). An inside start then tilts the tool about its tip; an outside start offsets
    and tilts the tip.
    """
    if path_start is not None:
        tip = path_start + tip_offset
        guess = aligned_pose(tool, incision.normal, tip, roll)
        home = through_hole_pose(tool, incision, tip, guess)
        start = Pose(so3_exp(tilt) @ home.R, home.p)
        return home, keep_tip(start, home, tool)
    home = aligned_pose(tool, incision.normal, incision.centre, roll)
    R = so3_exp(tilt) @ home.R
    tip = incision.centre + tip_offset
    return home, Pose(R, tip - R @ tool.tip)


def keep_tip(pose: Pose, ref: Pose, tool: Tool) -> Pose:
    """``pose`` (world <- R_e) translated so that the tip of ``tool`` is where ``ref``'s is."""
    return Pose(pose.R, ref.act(tool.tip) - pose.R @ tool.tip)
