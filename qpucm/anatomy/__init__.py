"""Anatomy around the tool: obstacles (primitives and triangle meshes), their prescribed
motions, the tool body as a chain of capsules, and tool-to-obstacle distances through coal.

Everything here is SI (m, rad, s) and in the world frame unless a name says otherwise; the
tool's own vectors are in its end-effector frame R_e (:mod:`qpucm.geometry.tools`).
"""

from __future__ import annotations

from qpucm.anatomy.distance import ObstacleDistance, tool_obstacle_distance
from qpucm.anatomy.mesh_io import MeshFileError, TriangleMesh, read_mesh
from qpucm.anatomy.meshes import vessel_mesh, write_stl
from qpucm.anatomy.motion import Breathing, Motion, Pulse
from qpucm.anatomy.obstacles import (
    BoxObstacle,
    CapsuleObstacle,
    CylinderObstacle,
    MeshObstacle,
    Obstacle,
    PlaneObstacle,
    SphereObstacle,
)
from qpucm.anatomy.tool_capsules import CapsuleChain, capsule_chain

__all__ = [
    "BoxObstacle",
    "Breathing",
    "CapsuleChain",
    "CapsuleObstacle",
    "CylinderObstacle",
    "MeshFileError",
    "MeshObstacle",
    "Motion",
    "Obstacle",
    "ObstacleDistance",
    "PlaneObstacle",
    "Pulse",
    "SphereObstacle",
    "TriangleMesh",
    "capsule_chain",
    "read_mesh",
    "tool_obstacle_distance",
    "vessel_mesh",
    "write_stl",
]
