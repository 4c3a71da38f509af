"""Obstacles of the anatomy: primitives and triangle meshes, in the world frame, SI.

Each obstacle has a ``name``, a required ``clearance_m`` (the tool body must stay that far
from it), an optional prescribed :class:`~qpucm.anatomy.motion.Motion`, and a coal geometry
placed at its rest pose ``world <- obstacle``. Every constructor checks its arguments and
raises a :class:`~qpucm.exceptions.ConfigError` naming the argument and what is allowed.

* :class:`PlaneObstacle`: a wall, the half-space behind a plane (the tool stays on the side
  its normal points to; a signed distance, negative behind the wall).
* :class:`SphereObstacle`, :class:`CapsuleObstacle`, :class:`CylinderObstacle`,
  :class:`BoxObstacle`: solids (signed distances, negative inside).
* :class:`MeshObstacle`: a triangle surface (STL or OBJ, or generated). Its distance is to the
  surface, unsigned: a tool inside a closed mesh is measured to the wall around it.
"""

from __future__ import annotations

import os
from functools import cached_property
from typing import Any

import coal
import numpy as np

from qpucm.exceptions import ConfigError, quote
from qpucm.geometry.se3 import Array, so3_exp
from qpucm.geometry.tools import si_number

from .mesh_io import TriangleMesh, read_mesh
from .motion import Motion
from .tool_capsules import rotation_to_z

#: Plausible obstacle sizes (radii, half sides, lengths), m: 1 um to 2 m.
SIZE_M = (1e-6, 2.0)
#: Plausible clearances, m: 0 to 100 mm.
CLEARANCE_M = (0.0, 0.1)
#: Plausible coordinates, m: within 10 m of the world origin.
REACH_M = 10.0


def _vector(field: str, value: Any, what: str = "a point in m") -> Array:
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        v = np.full(1, np.nan)
    if v.shape != (3,) or not np.isfinite(v).all():
        raise ConfigError(field, f"must be 3 finite numbers ({what}), got {quote(value)}")
    return v


def _point(field: str, value: Any) -> Array:
    p = _vector(field, value)
    if np.abs(p).max() > REACH_M:
        raise ConfigError(
            field, f"{quote(value)} is more than {REACH_M:g} m from the origin (mm given as m?)"
        )
    return p


def _direction(field: str, value: Any) -> Array:
    d = _vector(field, value, "a direction")
    if np.linalg.norm(d) < 1e-12:
        raise ConfigError(field, "must not be the zero vector (a direction)")
    return d / np.linalg.norm(d)


def _size(field: str, value: Any, what: str) -> float:
    return si_number(field, value, *SIZE_M, what)


class Obstacle:
    """An obstacle at its rest pose (the base of every kind; not built directly).

    Attributes:
        name: non-empty. clearance_m: m. motion: the prescribed motion (``Motion()``: none).
        geometry: the coal geometry in the obstacle's frame.
        rotation: (3, 3) world <- obstacle at rest. position: (3,) m, world, at rest.
    """

    kind = "obstacle"

    def __init__(
        self,
        name: str,
        geometry: coal.CollisionGeometry,
        rotation: Array,
        position: Array,
        clearance_m: float,
        motion: Motion | None,
    ) -> None:
        label = f"{type(self).__name__}"
        if not isinstance(name, str) or not name.strip():
            raise ConfigError(f"{label}.name", f"must be a non-empty string, got {quote(name)}")
        if motion is not None and not isinstance(motion, Motion):
            raise ConfigError(f"{label}.motion", f"must be a Motion, got {type(motion).__name__}")
        self.name = name
        self.clearance_m = si_number(f"{label}.clearance_m", clearance_m, *CLEARANCE_M, "clearance")
        self.motion = motion if motion is not None else Motion()
        self.geometry = geometry
        self.rotation = np.array(rotation, dtype=float)
        self.position = np.array(position, dtype=float)

    def transform(self, t_s: float) -> coal.Transform3s:
        """coal's pose world <- obstacle at time ``t_s``: the rest pose, translated."""
        if not self.motion.translates:  # the rest pose, built once
            return self._rest_transform
        return coal.Transform3s(self.rotation, self.position + self.motion.translation(t_s))

    @cached_property
    def _rest_transform(self) -> coal.Transform3s:
        return coal.Transform3s(self.rotation, self.position)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r}, clearance_m={self.clearance_m:g})"


class PlaneObstacle(Obstacle):
    """The half-space behind the plane through ``point_m`` with unit ``normal`` (world),
    which points to the free side: ``{x : normal . (x - point_m) <= 0}`` is solid."""

    kind = "plane"

    def __init__(
        self,
        name: str,
        point_m: Array,
        normal: Array,
        clearance_m: float = 0.0,
        motion: Motion | None = None,
    ) -> None:
        p = _point("PlaneObstacle.point_m", point_m)
        n = _direction("PlaneObstacle.normal", normal)
        # coal's Halfspace(n, d) is the solid {x : n . x <= d}, here in world coordinates
        # at rest; a translation moves it with the obstacle's transform.
        super().__init__(
            name, coal.Halfspace(n, float(n @ p)), np.eye(3), np.zeros(3), clearance_m, motion
        )
        self.point_m, self.normal = p, n


class SphereObstacle(Obstacle):
    """A ball of ``radius_m`` around ``centre_m`` (world)."""

    kind = "sphere"

    def __init__(
        self,
        name: str,
        centre_m: Array,
        radius_m: float,
        clearance_m: float = 0.0,
        motion: Motion | None = None,
    ) -> None:
        c = _point("SphereObstacle.centre_m", centre_m)
        r = _size("SphereObstacle.radius_m", radius_m, "sphere radius")
        # a capsule of zero length: coal's sphere-to-triangle distance fails on the tool's
        # degenerate chord triangles, its capsule-to-triangle distance does not
        super().__init__(name, coal.Capsule(r, 0.0), np.eye(3), c, clearance_m, motion)
        self.centre_m, self.radius_m = c, r


class CapsuleObstacle(Obstacle):
    """Every point within ``radius_m`` of the segment ``point_a_m -> point_b_m`` (world)."""

    kind = "capsule"

    def __init__(
        self,
        name: str,
        point_a_m: Array,
        point_b_m: Array,
        radius_m: float,
        clearance_m: float = 0.0,
        motion: Motion | None = None,
    ) -> None:
        a = _point("CapsuleObstacle.point_a_m", point_a_m)
        b = _point("CapsuleObstacle.point_b_m", point_b_m)
        r = _size("CapsuleObstacle.radius_m", radius_m, "capsule radius")
        length = float(np.linalg.norm(b - a))
        if length < SIZE_M[0]:
            raise ConfigError("CapsuleObstacle.point_b_m", "must differ from point_a_m by 1 um+")
        axis = (b - a) / length
        super().__init__(
            name, coal.Capsule(r, length), rotation_to_z(axis), (a + b) / 2, clearance_m, motion
        )
        self.point_a_m, self.point_b_m, self.radius_m = a, b, r


class CylinderObstacle(Obstacle):
    """A solid cylinder of ``radius_m`` and ``length_m`` centred on ``centre_m``, along the
    unit ``axis`` (world), with flat ends."""

    kind = "cylinder"

    def __init__(
        self,
        name: str,
        centre_m: Array,
        axis: Array,
        radius_m: float,
        length_m: float,
        clearance_m: float = 0.0,
        motion: Motion | None = None,
    ) -> None:
        c = _point("CylinderObstacle.centre_m", centre_m)
        u = _direction("CylinderObstacle.axis", axis)
        r = _size("CylinderObstacle.radius_m", radius_m, "cylinder radius")
        length = _size("CylinderObstacle.length_m", length_m, "cylinder length")
        geometry = coal.Cylinder(r, length)
        super().__init__(name, geometry, rotation_to_z(u), c, clearance_m, motion)
        self.centre_m, self.axis, self.radius_m, self.length_m = c, u, r, length


class BoxObstacle(Obstacle):
    """A box of full sides ``size_m`` (3,) centred on ``centre_m``, its edges along the
    columns of ``exp(rotvec_rad)`` (world)."""

    kind = "box"

    def __init__(
        self,
        name: str,
        centre_m: Array,
        size_m: Array,
        rotvec_rad: Array | None = None,
        clearance_m: float = 0.0,
        motion: Motion | None = None,
    ) -> None:
        c = _point("BoxObstacle.centre_m", centre_m)
        sides = _vector("BoxObstacle.size_m", size_m, "full sides in m")
        for k, side in enumerate(sides):
            _size(f"BoxObstacle.size_m[{k}]", float(side), "box side")
        w = np.zeros(3) if rotvec_rad is None else _vector("BoxObstacle.rotvec_rad", rotvec_rad)
        if np.linalg.norm(w) > 2 * np.pi:
            raise ConfigError("BoxObstacle.rotvec_rad", "its angle exceeds 2 pi rad: degrees?")
        geometry = coal.Box(*sides.tolist())
        super().__init__(name, geometry, so3_exp(w), c, clearance_m, motion)
        self.centre_m, self.size_m = c, sides


class MeshObstacle(Obstacle):
    """A triangle surface, its vertices in the world frame at rest (m), as a coal
    ``BVHModelOBBRSS``.

    Attributes:
        mesh: the :class:`TriangleMesh`. face_normals: (M, 3) unit normals
            ``(b - a) x (c - a)`` (world, at rest; zero on degenerate triangles).
    """

    kind = "mesh"

    def __init__(
        self,
        name: str,
        mesh: TriangleMesh,
        clearance_m: float = 0.0,
        motion: Motion | None = None,
    ) -> None:
        if not isinstance(mesh, TriangleMesh):
            raise ConfigError("MeshObstacle.mesh", f"must be a TriangleMesh, got {quote(mesh)}")
        if np.abs(mesh.vertices).max() > REACH_M:
            raise ConfigError(
                "MeshObstacle.mesh", f"has a vertex beyond {REACH_M:g} m: a file in mm read as m?"
            )
        model = coal.BVHModelOBBRSS()
        vertices = np.asarray(mesh.vertices, float)
        triangles = np.asarray(mesh.triangles, dtype=np.int64)
        model.beginModel(len(triangles), len(vertices))
        model.addVertices(vertices)
        model.addTriangles(triangles)
        model.endModel()
        super().__init__(name, model, np.eye(3), np.zeros(3), clearance_m, motion)
        self.mesh = mesh
        corners = vertices[triangles]
        normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
        length = np.linalg.norm(normal, axis=1, keepdims=True)
        self.face_normals = np.divide(normal, length, out=np.zeros_like(normal), where=length > 0)

    @classmethod
    def from_file(
        cls,
        name: str,
        path: str | os.PathLike[str],
        unit_m: float = 1.0,
        clearance_m: float = 0.0,
        motion: Motion | None = None,
    ) -> MeshObstacle:
        """The mesh of an STL or OBJ file whose numbers are in ``unit_m`` metres (1e-3: mm).

        Raises:
            MeshFileError: the file is missing, too large or broken.
        """
        return cls(name, read_mesh(path, unit_m), clearance_m, motion)
