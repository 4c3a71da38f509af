"""Poses that put a tool where a task wants it (world frame, SI units)."""

from __future__ import annotations

import math

import numpy as np

from qpucm.geometry.se3 import Array, Pose, so3_exp
from qpucm.geometry.tools import Tool

__all__ = ["aligned_pose", "rotation_between"]


def rotation_between(a: Array, b: Array) -> Array:
    """The smallest rotation matrix taking unit vector ``a`` (3,) onto unit vector ``b``."""
    axis = np.cross(a, b)
    s = float(np.linalg.norm(axis))
    c = float(a @ b)
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        ortho = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        return so3_exp(math.pi * ortho / np.linalg.norm(ortho))
    return so3_exp(axis / s * math.atan2(s, c))


def aligned_pose(tool: Tool, normal: Array, tip_world: Array, roll: float = 0.0) -> Pose:
    """Pose (world <- R_e) putting the tip at ``tip_world`` with its tangent along ``normal``."""
    R = so3_exp(roll * normal) @ rotation_between(tool.tangent(tool.length), normal)
    return Pose(R, tip_world - R @ tool.tip)
