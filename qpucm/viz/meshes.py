"""Mesh and transform helpers of the meshcat scene, all in metres.

Meshes are ``(vertices (n, 3) float32 in the node's frame, faces (m, 3) uint32)``; transforms
are homogeneous matrices (4, 4) ``parent <- node``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from qpucm.exceptions import ConfigError
from qpucm.geometry.se3 import Array, Pose, look_rotation

if TYPE_CHECKING:
    from qpucm.geometry.incision import Incision


def tube_mesh(
    points: Array, radius: float, sides: int = 12, closed: bool = False, caps: bool = True
) -> tuple[Array, Array]:
    """A tube of ``radius`` m around the polyline ``points`` (n, 3).

    The cross-sections are carried along the curve by parallel transport (no twist), so a
    curved tool is a smooth bent tube. ``closed`` joins the last point to the first (rings);
    ``caps`` closes the two ends of an open tube with flat discs.

    Returns:
        ``(vertices (n * sides [+2], 3), faces (m, 3))``.

    Raises:
        ConfigError: fewer than two distinct points, or a radius that is not positive.
    """
    pts = np.asarray(points, float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ConfigError("tube", f"points must be (n, 3), got shape {pts.shape}")
    keep = np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-12])
    pts = pts[keep]
    if closed and len(pts) > 2 and np.linalg.norm(pts[0] - pts[-1]) < 1e-12:
        pts = pts[:-1]
    if len(pts) < 2 or not radius > 0.0:
        raise ConfigError("tube", f"needs >= 2 distinct points and radius > 0, got {radius!r}")
    n = len(pts)
    if closed:
        tang = np.roll(pts, -1, axis=0) - np.roll(pts, 1, axis=0)
    else:
        tang = np.gradient(pts, axis=0)
    tang /= np.linalg.norm(tang, axis=1, keepdims=True)
    # Parallel transport of a normal along the tangents.
    normals = np.empty_like(pts)
    seed = np.cross(tang[0], [1.0, 0.0, 0.0])
    if np.linalg.norm(seed) < 0.1:
        seed = np.cross(tang[0], [0.0, 1.0, 0.0])
    normals[0] = seed / np.linalg.norm(seed)
    for i in range(1, n):
        v = normals[i - 1] - (normals[i - 1] @ tang[i]) * tang[i]
        nv = np.linalg.norm(v)
        normals[i] = v / nv if nv > 1e-9 else normals[i - 1]
    binormals = np.cross(tang, normals)
    ang = 2.0 * np.pi * np.arange(sides) / sides
    ring = np.cos(ang)[None, :, None] * normals[:, None, :] + (
        np.sin(ang)[None, :, None] * binormals[:, None, :]
    )
    verts = (pts[:, None, :] + radius * ring).reshape(-1, 3)
    segs = n if closed else n - 1
    row = np.arange(segs)[:, None]
    col = np.arange(sides)[None, :]
    a = row * sides + col
    b = row * sides + (col + 1) % sides
    c = ((row + 1) % n) * sides + col
    d = ((row + 1) % n) * sides + (col + 1) % sides
    faces = np.concatenate([np.stack([a, c, b], -1), np.stack([b, c, d], -1)]).reshape(-1, 3)
    if caps and not closed:
        first, last = len(verts), len(verts) + 1
        verts = np.vstack([verts, pts[0], pts[-1]])
        k = np.arange(sides)
        cap0 = np.stack([np.full(sides, first), (k + 1) % sides, k], -1)
        cap1 = np.stack(
            [np.full(sides, last), (n - 1) * sides + k, (n - 1) * sides + (k + 1) % sides], -1
        )
        faces = np.vstack([faces, cap0, cap1])
    return verts.astype(np.float32), faces.astype(np.uint32)


def annulus_mesh(r_in: float, r_out: float, thickness: float, n: int = 96) -> tuple[Array, Array]:
    """A flat ring (washer) in the local xy plane, ``z`` from ``-thickness/2`` to ``+thickness/2``.

    Returns ``(vertices (4n, 3), faces (8n, 3))``, in m.
    """
    if not 0.0 < r_in < r_out or not thickness > 0.0:
        raise ConfigError("wall", f"needs 0 < hole ({r_in!r}) < plate ({r_out!r}) radius")
    ang = 2.0 * np.pi * np.arange(n) / n
    c, s = np.cos(ang), np.sin(ang)
    h = 0.5 * thickness
    rings = [(r_in, -h), (r_out, -h), (r_out, h), (r_in, h)]  # bottom in/out, top out/in
    verts = np.concatenate([np.stack([r * c, r * s, np.full(n, z)], -1) for r, z in rings])
    k = np.arange(n)
    kn = (k + 1) % n
    faces = []
    for q in range(4):  # the four walls: bottom, outer, top, inner
        p0, p1 = q * n, ((q + 1) % 4) * n
        faces.append(np.stack([p0 + k, p0 + kn, p1 + k], -1))
        faces.append(np.stack([p0 + kn, p1 + kn, p1 + k], -1))
    return verts.astype(np.float32), np.concatenate(faces).astype(np.uint32)


def incision_frame(incision: Incision) -> Pose:
    """Pose ``world <- W`` of the wall frame.

    Origin O_r; z against the insertion normal (out of the body, "up" for a wall whose normal
    is world -z); x the world x axis projected on the wall (world y if x is normal to it);
    y = z x x. For the built-in scenarios W is the world frame moved to O_r, and (x_W, y_W)
    are the coordinates of the view "from above".
    """
    z = -np.asarray(incision.normal, float)
    x = np.array([1.0, 0.0, 0.0]) - z[0] * z
    if np.linalg.norm(x) < 1e-6:
        x = np.array([0.0, 1.0, 0.0]) - z[1] * z
    x /= np.linalg.norm(x)
    return Pose(np.column_stack([x, np.cross(z, x), z]), np.asarray(incision.centre, float))


def matrix(R: Array | None = None, p: Array | Sequence[float] | None = None) -> Array:
    """Homogeneous matrix (4, 4) from a rotation (3, 3) and a translation (3,)."""
    M = np.eye(4)
    if R is not None:
        M[:3, :3] = R
    if p is not None:
        M[:3, 3] = p
    return M


def segment_matrix(a: Array, b: Array) -> Array:
    """Transform (4, 4) placing a meshcat cylinder (local y axis, centred) from ``a`` to ``b``."""
    d = np.asarray(b, float) - np.asarray(a, float)
    return matrix(look_rotation(d), 0.5 * (np.asarray(a, float) + np.asarray(b, float)))
