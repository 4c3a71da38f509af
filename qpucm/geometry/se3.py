"""Small SE(3) helpers on plain numpy arrays.

Conventions used throughout qpucm:

* A pose ``Pose(R, p)`` maps coordinates from a child frame to its parent:
  ``x_parent = R @ x_child + p``. Robot poses are ``world <- end effector``.
* A twist is ``xi = (v, omega)`` (shape (6,)): the *body* twist of the end effector,
  expressed in the end-effector frame R_e, in m/s and rad/s (the paper's ``^e v_e``).
* ``pose.moved(xi, dt) = pose * exp(dt * xi)`` integrates a body twist exactly.

These run on tiny arrays on the hot path, so they avoid generic numpy machinery where a
closed form is shorter.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from qpucm.kernels.geometry import plane_basis

#: A numpy array of floats (the shape and unit are in each docstring). The dtype is float64
#: by construction, but numpy's stubs widen it on most linear-algebra results, so the alias
#: does not pin it.
Array = NDArray[Any]


def skew(x: Array) -> Array:
    """Skew matrix [x]_x (3, 3) such that ``skew(x) @ y == cross(x, y)``."""
    return np.array([[0.0, -x[2], x[1]], [x[2], 0.0, -x[0]], [-x[1], x[0], 0.0]])


def cross3(a: Array, b: Array) -> Array:
    """Cross product of two (3,) vectors; several times faster than ``np.cross`` on them."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _rodrigues(w0: float, w1: float, w2: float, a: float, b: float) -> Array:
    """``I + a [w]_x + b [w]_x^2`` (3, 3), entry by entry (``[w]_x^2 = w w' - |w|^2 I``)."""
    b01, b02, b12 = b * w0 * w1, b * w0 * w2, b * w1 * w2
    s0, s1, s2 = w0 * w0, w1 * w1, w2 * w2
    return np.array(
        [
            [1.0 - b * (s1 + s2), b01 - a * w2, b02 + a * w1],
            [b01 + a * w2, 1.0 - b * (s0 + s2), b12 - a * w0],
            [b02 - a * w1, b12 + a * w0, 1.0 - b * (s0 + s1)],
        ]
    )


def _exp_coefficients(theta: float) -> tuple[float, float, float]:
    """``(sin t / t, (1 - cos t) / t^2, (1 - sin t / t) / t^2)`` at ``t = theta``, with their
    limits (1, 1/2, 1/6) below 1e-9 rad."""
    if theta < 1e-9:
        return 1.0, 0.5, 1.0 / 6.0
    t2 = theta * theta
    a = math.sin(theta) / theta
    return a, (1.0 - math.cos(theta)) / t2, (1.0 - a) / t2


def orthogonal_basis(u: Array) -> Array:
    """(2, 3) orthonormal rows spanning the plane orthogonal to the unit vector ``u`` (3,):
    world x (or z when ``u`` is near x) made orthogonal to ``u``, then ``u x`` that
    (:func:`qpucm.kernels.geometry.plane_basis`, which the compiled step calls too)."""
    B = np.empty((2, 3))
    plane_basis(float(u[0]), float(u[1]), float(u[2]), B)
    return B


def so3_exp(w: Array) -> Array:
    """Rotation matrix exp([w]_x) for a rotation vector ``w`` (rad, shape (3,))."""
    w0, w1, w2 = float(w[0]), float(w[1]), float(w[2])
    a, b, _ = _exp_coefficients(math.sqrt(w0 * w0 + w1 * w1 + w2 * w2))
    return _rodrigues(w0, w1, w2, a, b)


def so3_log(R: Array) -> Array:
    """Rotation vector (rad, shape (3,)) of a rotation matrix ``R`` (angle < pi)."""
    c = max(-1.0, min(1.0, 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)))
    theta = math.acos(c)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if theta < 1e-9:
        return 0.5 * v
    return (theta / (2.0 * math.sin(theta))) * v


def se3_exp(xi: Array) -> tuple[Array, Array]:
    """exp of a twist ``xi = (v, w)`` (shape (6,)): returns ``(R, p)`` of the motion.

    ``R = I + a K + b K^2`` and ``p = V v`` with ``V = I + b K + c K^2``, ``K = [w]_x``; on
    plain floats (numpy's per-call cost on 3-vectors is larger than the arithmetic).
    """
    v0, v1, v2, w0, w1, w2 = np.asarray(xi, dtype=float).tolist()
    a, b, c = _exp_coefficients(math.sqrt(w0 * w0 + w1 * w1 + w2 * w2))
    return _rodrigues(w0, w1, w2, a, b), np.array(_exp_translation(v0, v1, v2, w0, w1, w2, b, c))


def se3_exp_floats(xi: Sequence[float]) -> tuple[list[float], list[float]]:
    """:func:`se3_exp` on and to plain floats: ``(R row-major (9), p (3))``."""
    v0, v1, v2, w0, w1, w2 = xi
    a, b, c = _exp_coefficients(math.sqrt(w0 * w0 + w1 * w1 + w2 * w2))
    b01, b02, b12 = b * w0 * w1, b * w0 * w2, b * w1 * w2
    s0, s1, s2 = w0 * w0, w1 * w1, w2 * w2
    R = [
        1.0 - b * (s1 + s2),
        b01 - a * w2,
        b02 + a * w1,
        b01 + a * w2,
        1.0 - b * (s0 + s2),
        b12 - a * w0,
        b02 - a * w1,
        b12 + a * w0,
        1.0 - b * (s0 + s1),
    ]
    return R, list(_exp_translation(v0, v1, v2, w0, w1, w2, b, c))


def _exp_translation(
    v0: float, v1: float, v2: float, w0: float, w1: float, w2: float, b: float, c: float
) -> tuple[float, float, float]:
    """``V v = v + b K v + c K^2 v`` with ``K = [w]_x``."""
    k0, k1, k2 = w1 * v2 - w2 * v1, w2 * v0 - w0 * v2, w0 * v1 - w1 * v0  # K v
    kk0, kk1, kk2 = w1 * k2 - w2 * k1, w2 * k0 - w0 * k2, w0 * k1 - w1 * k0  # K^2 v
    return v0 + b * k0 + c * kk0, v1 + b * k1 + c * kk1, v2 + b * k2 + c * kk2


@dataclass(frozen=True)
class Pose:
    """A rigid transform ``parent <- child``: ``x_parent = R @ x_child + p``.

    Attributes:
        R: rotation matrix, shape (3, 3).
        p: translation in metres, shape (3,), expressed in the parent frame.
    """

    R: Array
    p: Array

    @staticmethod
    def identity() -> Pose:
        return Pose(np.eye(3), np.zeros(3))

    @staticmethod
    def from_rotvec(rotvec: Array, p: Array) -> Pose:
        """Pose from a rotation vector (rad, (3,)) and a translation (m, (3,))."""
        return Pose(so3_exp(np.asarray(rotvec, float)), np.asarray(p, float).copy())

    def act(self, x: Array) -> Array:
        """Map a point (3,) from the child frame to the parent frame."""
        return self.R @ x + self.p

    def inverse_act(self, x: Array) -> Array:
        """Map a point (3,) from the parent frame to the child frame."""
        return self.R.T @ (x - self.p)

    def __mul__(self, other: Pose) -> Pose:
        return Pose(self.R @ other.R, self.R @ other.p + self.p)

    def inverse(self) -> Pose:
        return Pose(self.R.T, -self.R.T @ self.p)

    def moved(self, xi: Array, dt: float) -> Pose:
        """This pose after applying the body twist ``xi`` (6,) for ``dt`` seconds."""
        dR, dp = se3_exp(np.asarray(xi, float) * dt)
        R = self.R
        return Pose(R @ dR, R @ dp + self.p)

    def log_to(self, other: Pose) -> Array:
        """Body twist (6,) that moves this pose to ``other`` in one second (first order)."""
        rel = self.inverse() * other
        return np.concatenate([rel.p, so3_log(rel.R)])

    def as_matrix(self) -> Array:
        """Homogeneous matrix (4, 4)."""
        M = np.eye(4)
        M[:3, :3] = self.R
        M[:3, 3] = self.p
        return M


def look_rotation(axis_y: Array, hint_x: Array | None = None) -> Array:
    """Rotation matrix whose y column is ``axis_y`` (normalised) and whose x column is as
    close as possible to ``hint_x`` (default: world x, or world y if parallel)."""
    y = np.asarray(axis_y, float)
    y = y / np.linalg.norm(y)
    hx = np.array([1.0, 0.0, 0.0]) if hint_x is None else np.asarray(hint_x, float)
    if abs(float(hx @ y)) > 0.99 * np.linalg.norm(hx):
        hx = np.array([0.0, 1.0, 0.0]) if abs(y[1]) < 0.9 else np.array([0.0, 0.0, 1.0])
    x = hx - (hx @ y) * y
    x /= np.linalg.norm(x)
    z = np.cross(x, y)
    return np.column_stack([x, y, z])
