"""A hexapod's GCS coordinates X Y Z U V W and the platform pose they stand for.

PI's hexapod controllers place the platform with six coordinates: translations X, Y, Z of the
pivot point along the axes of the platform frame at its zero position P0, and rotations U, V,
W about the pivot point, about axes that move with the platform, applied in the order
U -> V -> W: ``R = Rx(U) @ Ry(V) @ Rz(W)``. The pivot point ``c`` (SPI R S T) is fixed in the
platform frame P. A point ``x`` of the platform (P coordinates) is then at::

    P0 <- x  =  (X, Y, Z) + c + R @ (x - c)

so that, at zero rotation, the coordinates are the translation of P from P0, and a rotation
turns the platform about the pivot point without moving it.

Here everything is SI: coordinates are ``(X, Y, Z)`` in m and ``(U, V, W)`` in rad, the pivot
in m; the GCS wire speaks mm and degrees (:func:`to_wire`, :func:`from_wire`).
"""

from __future__ import annotations

import math

import numpy as np

from qpucm.geometry.se3 import Array, Pose
from qpucm.units import DEG_PER_RAD, M_PER_MM, MM_PER_M, RAD_PER_DEG

#: The GCS axis names of a hexapod, in the order of the coordinate vector.
AXES = ("X", "Y", "Z", "U", "V", "W")
#: The GCS names of the pivot point's coordinates in P.
PIVOT_AXES = ("R", "S", "T")


def rotation_uvw(u: float, v: float, w: float) -> Array:
    """``Rx(u) @ Ry(v) @ Rz(w)`` (3, 3), angles in rad."""
    cu, su, cv, sv, cw, sw = (
        math.cos(u), math.sin(u), math.cos(v), math.sin(v), math.cos(w), math.sin(w)
    )  # fmt: skip
    return np.array(
        [
            [cv * cw, -cv * sw, sv],
            [su * sv * cw + cu * sw, -su * sv * sw + cu * cw, -su * cv],
            [-cu * sv * cw + su * sw, cu * sv * sw + su * cw, cu * cv],
        ]
    )


def uvw_of(R: Array) -> tuple[float, float, float]:
    """The angles ``(u, v, w)`` in rad of ``R = Rx(u) @ Ry(v) @ Rz(w)`` (3, 3), with
    ``|v| <= pi/2`` (a hexapod's rotations are a few degrees: never near the gimbal lock)."""
    u = math.atan2(-R[1, 2], R[2, 2])
    v = math.atan2(R[0, 2], math.hypot(R[0, 0], R[0, 1]))
    w = math.atan2(-R[0, 1], R[0, 0])
    return u, v, w


def coordinates(relative: Pose, pivot_m: Array) -> Array:
    """The six coordinates (6,) (m, m, m, rad, rad, rad) of the platform at ``relative`` =
    ``P0 <- P``, with the pivot point ``pivot_m`` (3,) in P, m."""
    c = np.asarray(pivot_m, dtype=float)
    xyz = relative.p - c + relative.R @ c
    return np.array([*xyz, *uvw_of(relative.R)])


def relative_pose(coords: Array, pivot_m: Array) -> Pose:
    """``P0 <- P`` of the coordinates ``coords`` (6,) (m and rad) with the pivot point
    ``pivot_m`` (3,) in P, m: the inverse of :func:`coordinates`."""
    x = np.asarray(coords, dtype=float)
    c = np.asarray(pivot_m, dtype=float)
    R = rotation_uvw(float(x[3]), float(x[4]), float(x[5]))
    return Pose(R, x[:3] + c - R @ c)


def to_wire(coords: Array) -> list[float]:
    """SI coordinates (6,) -> the GCS values: X Y Z in mm, U V W in deg."""
    x = np.asarray(coords, dtype=float)
    return [*(x[:3] * MM_PER_M).tolist(), *(x[3:] * DEG_PER_RAD).tolist()]


def from_wire(values: Array) -> Array:
    """GCS values (6,) (X Y Z in mm, U V W in deg) -> SI coordinates (6,)."""
    x = np.asarray(values, dtype=float)
    return np.concatenate([x[:3] * M_PER_MM, x[3:] * RAD_PER_DEG])
