"""Meshes generated in code (no downloads), and a binary STL writer for tests and scenarios."""

from __future__ import annotations

import math
import os
import struct
from pathlib import Path

import numpy as np

from qpucm.exceptions import ConfigError, OutputError
from qpucm.geometry.se3 import Array, Pose
from qpucm.geometry.tools import si_number

from .mesh_io import TriangleMesh, check_mesh


def _count(field: str, value: object, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ConfigError(field, f"must be an integer {lo} to {hi}, got {value!r}")
    return value


def vessel_mesh(
    centreline_radius_m: float = 0.02,
    radius_m: float = 1.5e-3,
    arc_angle_rad: float = math.pi / 2,
    n_around: int = 100,
    n_along: int = 100,
    pose_w: Pose | None = None,
) -> TriangleMesh:
    """A vessel: a torus segment, the tube of radius ``radius_m`` around a circular centre
    line of radius ``centreline_radius_m`` through ``arc_angle_rad``, open at both ends.

    In its own frame the centre line lies in the xy plane around the origin, from the +x axis
    towards +y; ``pose_w`` (world <- vessel, default identity) places it. The polygon of
    ``n_around`` vertices inscribed in each cross-section and ``n_along`` rings make
    ``2 * n_around * n_along`` triangles (20,000 by default), wound so that their normals
    point out of the tube.

    Returns:
        The mesh, in metres, in the world frame.

    Raises:
        ConfigError: naming ``vessel_mesh.<argument>`` and what is allowed (the tube's radius
            must be below the centre line's).
    """
    big = si_number("vessel_mesh.centreline_radius_m", centreline_radius_m, 1e-3, 2.0, "radius")
    small = si_number("vessel_mesh.radius_m", radius_m, 1e-5, 0.1, "vessel radius")
    if small >= big:
        raise ConfigError("vessel_mesh.radius_m", "must be below centreline_radius_m")
    angle = si_number(
        "vessel_mesh.arc_angle_rad", arc_angle_rad, 0.0, 2 * math.pi, "arc angle", "rad"
    )
    if angle <= 0.0:
        raise ConfigError("vessel_mesh.arc_angle_rad", "must be above 0 rad")
    around = _count("vessel_mesh.n_around", n_around, 3, 2000)
    along = _count("vessel_mesh.n_along", n_along, 1, 2000)
    theta = np.linspace(0.0, angle, along + 1)[:, None]
    phi = np.linspace(0.0, 2 * math.pi, around, endpoint=False)[None, :]
    ring = big + small * np.cos(phi)
    points = np.stack(
        [ring * np.cos(theta), ring * np.sin(theta), small * np.sin(phi) + 0.0 * theta], axis=-1
    ).reshape(-1, 3)
    rows, cols = np.meshgrid(np.arange(along), np.arange(around), indexing="ij")
    i, j = rows.ravel(), cols.ravel()
    p00, p01 = i * around + j, i * around + (j + 1) % around
    p10, p11 = p00 + around, p01 + around
    triangles = np.concatenate(
        [np.stack([p00, p10, p11], axis=1), np.stack([p00, p11, p01], axis=1)]
    )
    if pose_w is not None:
        points = points @ np.asarray(pose_w.R).T + np.asarray(pose_w.p)
    return TriangleMesh(points, triangles)


def write_stl(path: str | os.PathLike[str], mesh: TriangleMesh, unit_m: float = 1.0) -> Path:
    """Write ``mesh`` as a binary STL, coordinates divided by ``unit_m`` (1e-3: a file in
    mm), each facet with its unit normal ``(b - a) x (c - a)`` (zero when degenerate).

    Returns:
        The path written.

    Raises:
        OutputError: the file cannot be written.
    """
    check_mesh(mesh.vertices, mesh.triangles, "write_stl.mesh")
    corners = np.asarray(mesh.vertices, float)[np.asarray(mesh.triangles)] / float(unit_m)
    normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    length = np.linalg.norm(normal, axis=1, keepdims=True)
    normal = np.divide(normal, length, out=np.zeros_like(normal), where=length > 0.0)
    record = np.dtype([("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    rows = np.zeros(len(corners), dtype=record)
    rows["normal"], rows["v"] = normal, corners
    header = b"qpucm binary STL".ljust(80, b" ")
    target = Path(path)
    try:
        with target.open("wb") as fh:
            fh.write(header + struct.pack("<I", len(rows)) + rows.tobytes())
    except OSError as err:
        raise OutputError("", target, err) from None
    return target


def triangle_corners(mesh: TriangleMesh) -> Array:
    """(M, 3, 3) corners of each triangle, m."""
    return np.asarray(mesh.vertices, float)[np.asarray(mesh.triangles)]
