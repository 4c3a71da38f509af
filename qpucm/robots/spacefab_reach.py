"""The reach of the SpaceFAB hexapod: pure-axis travel from home and cond(J_a) over its
workspace box (the figures of robots/spacefab/README.md).

Run ``python -m qpucm.robots.spacefab_reach`` for the reach table and the cond(J_a) range
(about 5 s).
"""

from __future__ import annotations

import math

import numpy as np

from qpucm.exceptions import GeometryError, UnreachablePose
from qpucm.geometry.se3 import Pose
from qpucm.robots.spacefab import SpaceFab

AXES = ("tx", "ty", "tz", "rx", "ry", "rz")


def platform_displaced(robot: SpaceFab, axis: int, amount: float) -> Pose:
    """Pose world <- R_e after moving the platform from home by ``amount`` (m or rad)
    along/about axis ``axis`` (0-5 = tx, ty, tz, rx, ry, rz) of the home platform frame,
    rotations about the platform centre."""
    delta = np.zeros(6)
    delta[axis] = amount
    move = Pose.from_rotvec(delta[3:], delta[:3])
    P_home = robot.base_pose * robot.home_in_base * robot.geometry.mount.inverse()
    return P_home * move * robot.geometry.mount


def _reachable(robot: SpaceFab, axis: int, amount: float) -> bool:
    pose = platform_displaced(robot, axis, amount)
    try:
        robot.inverse(pose)
        robot.actuator_jacobian(pose)
    except (UnreachablePose, GeometryError):
        return False
    return True


def pure_axis_reach(robot: SpaceFab, axis: int, sign: float, tol: float = 1e-7) -> float:
    """Largest displacement (m or rad, >= 0) from home along ``sign * axis`` that keeps every
    actuator in its stroke and every leg away from its singularity (scan, then bisection)."""
    step = 0.5e-3 if axis < 3 else math.radians(0.25)
    lo = 0.0
    while lo < 1.0 and _reachable(robot, axis, sign * (lo + step)):
        lo += step
    hi = lo + step
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _reachable(robot, axis, sign * mid) else (lo, mid)
    return lo


def reach_table(robot: SpaceFab) -> dict[str, tuple[float, float]]:
    """``{axis: (reach towards -, reach towards +)}`` in mm (translations) or deg."""
    table = {}
    for k, name in enumerate(AXES):
        scale = 1e3 if k < 3 else 180.0 / math.pi
        table[name] = (
            pure_axis_reach(robot, k, -1.0) * scale,
            pure_axis_reach(robot, k, 1.0) * scale,
        )
    return table


def workspace_condition(robot: SpaceFab, n: int = 7) -> tuple[float, float, int, int]:
    """cond(J_a) over an ``n``-per-axis grid of the 6-D workspace box (``workspace``
    half-ranges around home): ``(min, max, poses within the strokes, poses in the grid)``;
    poses beyond the strokes are skipped."""
    ws = robot.workspace
    grid = np.linspace(-1.0, 1.0, n)
    conds = []
    for idx in np.ndindex(*(n,) * 6):
        c = grid[list(idx)]
        pose = ws.home * Pose.from_rotvec(c[3:] * ws.rotation_rad, c[:3] * ws.translation_m)
        try:
            robot.inverse(pose)
            conds.append(robot.condition_number(pose))
        except (UnreachablePose, GeometryError):
            continue
    return min(conds), max(conds), len(conds), n**6


def _main() -> None:  # python -m qpucm.robots.spacefab_reach
    robot = SpaceFab()
    print("pure-axis reach (mm / deg), towards - and +:")
    for name, (neg, pos) in reach_table(robot).items():
        print(f"  {name}: -{neg:.2f} / +{pos:.2f}")
    lo, hi, inside, total = workspace_condition(robot)
    print(f"cond(J_a) over the 7^6 workspace grid: {lo:.1f} .. {hi:.1f}")
    print(f"  ({inside} of {total} grid poses within the strokes)")


if __name__ == "__main__":
    _main()
