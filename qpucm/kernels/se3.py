"""SE(3) kernels on float64 arrays: exp of a body twist, composition, inverse.

A pose is a pair ``R`` (3, 3), ``p`` (3,) mapping child coordinates to the parent's
(``x_parent = R @ x_child + p``); a twist is ``xi = (v, omega)`` (6,), m and rad, in the
child frame. The formulas and their order of operations are those of
:func:`qpucm.geometry.se3.se3_exp_floats` and ``_compose`` of the hexapod, so the results
agree with them to the last bit or two: to 1e-15 in R and p, as
``tests/test_kernels_hexapod.py`` asserts. Every kernel reads all its inputs before it
writes an output, so an output may be one of the inputs.
"""

from __future__ import annotations

import math

import numpy as np

from qpucm.kernels.jit import njit


@njit
def exp_coefficients(theta: float) -> tuple[float, float, float]:
    """``(sin t / t, (1 - cos t) / t^2, (1 - sin t / t) / t^2)`` at ``t = theta`` (rad), with
    their limits (1, 1/2, 1/6) below 1e-9 rad."""
    if theta < 1e-9:
        return 1.0, 0.5, 1.0 / 6.0
    t2 = theta * theta
    a = math.sin(theta) / theta
    return a, (1.0 - math.cos(theta)) / t2, (1.0 - a) / t2


@njit
def rodrigues(w0: float, w1: float, w2: float, a: float, b: float, R_out) -> None:
    """``R_out = I + a [w]_x + b [w]_x^2`` (3, 3), entry by entry
    (:func:`qpucm.geometry.se3._rodrigues`)."""
    b01, b02, b12 = b * w0 * w1, b * w0 * w2, b * w1 * w2
    s0, s1, s2 = w0 * w0, w1 * w1, w2 * w2
    R_out[0, 0] = 1.0 - b * (s1 + s2)
    R_out[0, 1] = b01 - a * w2
    R_out[0, 2] = b02 + a * w1
    R_out[1, 0] = b01 + a * w2
    R_out[1, 1] = 1.0 - b * (s0 + s2)
    R_out[1, 2] = b12 - a * w0
    R_out[2, 0] = b02 - a * w1
    R_out[2, 1] = b12 + a * w0
    R_out[2, 2] = 1.0 - b * (s0 + s1)


@njit
def se3_exp(xi, R_out, p_out) -> None:
    """``(R_out, p_out) = exp(xi)``: ``R = I + a K + b K^2``, ``p = v + b K v + c K^2 v`` with
    ``K = [omega]_x``; ``xi`` (6,) = (v m, omega rad), R_out (3, 3), p_out (3,)."""
    se3_exp_scaled(xi, 1.0, R_out, p_out)


@njit
def se3_exp_scaled(xi, dt, R_out, p_out) -> None:
    """``exp(dt * xi)`` into R_out (3, 3), p_out (3,); ``dt * xi`` rounded first, as
    :meth:`Pose.moved` does."""
    v0, v1, v2 = xi[0] * dt, xi[1] * dt, xi[2] * dt
    w0, w1, w2 = xi[3] * dt, xi[4] * dt, xi[5] * dt
    a, b, c = exp_coefficients(math.sqrt(w0 * w0 + w1 * w1 + w2 * w2))
    rodrigues(w0, w1, w2, a, b, R_out)
    k0, k1, k2 = w1 * v2 - w2 * v1, w2 * v0 - w0 * v2, w0 * v1 - w1 * v0  # K v
    kk0, kk1, kk2 = w1 * k2 - w2 * k1, w2 * k0 - w0 * k2, w0 * k1 - w1 * k0  # K^2 v
    p_out[0] = v0 + b * k0 + c * kk0
    p_out[1] = v1 + b * k1 + c * kk1
    p_out[2] = v2 + b * k2 + c * kk2


@njit
def compose(Ra, pa, Rb, pb, R_out, p_out) -> None:
    """``(R_out, p_out) = (Ra, pa) * (Rb, pb)``: ``R = Ra Rb``, ``p = Ra pb + pa``; every
    R (3, 3), every p (3,). The outputs may alias the inputs."""
    a0, a1, a2 = Ra[0, 0], Ra[0, 1], Ra[0, 2]
    a3, a4, a5 = Ra[1, 0], Ra[1, 1], Ra[1, 2]
    a6, a7, a8 = Ra[2, 0], Ra[2, 1], Ra[2, 2]
    b0, b1, b2 = Rb[0, 0], Rb[0, 1], Rb[0, 2]
    b3, b4, b5 = Rb[1, 0], Rb[1, 1], Rb[1, 2]
    b6, b7, b8 = Rb[2, 0], Rb[2, 1], Rb[2, 2]
    x, y, z = pb[0], pb[1], pb[2]
    p0 = a0 * x + a1 * y + a2 * z + pa[0]
    p1 = a3 * x + a4 * y + a5 * z + pa[1]
    p2 = a6 * x + a7 * y + a8 * z + pa[2]
    R_out[0, 0] = a0 * b0 + a1 * b3 + a2 * b6
    R_out[0, 1] = a0 * b1 + a1 * b4 + a2 * b7
    R_out[0, 2] = a0 * b2 + a1 * b5 + a2 * b8
    R_out[1, 0] = a3 * b0 + a4 * b3 + a5 * b6
    R_out[1, 1] = a3 * b1 + a4 * b4 + a5 * b7
    R_out[1, 2] = a3 * b2 + a4 * b5 + a5 * b8
    R_out[2, 0] = a6 * b0 + a7 * b3 + a8 * b6
    R_out[2, 1] = a6 * b1 + a7 * b4 + a8 * b7
    R_out[2, 2] = a6 * b2 + a7 * b5 + a8 * b8
    p_out[0], p_out[1], p_out[2] = p0, p1, p2


@njit
def inverse_compose(Ra, pa, Rb, pb, R_out, p_out) -> None:
    """``(R_out, p_out) = (Ra, pa)^-1 * (Rb, pb)``: ``R = Ra' Rb``, ``p = Ra' pb - Ra' pa``
    (the two products rounded apart, as ``Pose.inverse() * Pose`` does); shapes as
    :func:`compose`. The outputs may alias the inputs."""
    t0, t1, t2 = pa[0], pa[1], pa[2]
    x, y, z = pb[0], pb[1], pb[2]
    p = [0.0, 0.0, 0.0]
    for i in range(3):
        p[i] = (Ra[0, i] * x + Ra[1, i] * y + Ra[2, i] * z) - (
            Ra[0, i] * t0 + Ra[1, i] * t1 + Ra[2, i] * t2
        )
    R = [0.0] * 9
    for i in range(3):
        for j in range(3):
            R[3 * i + j] = Ra[0, i] * Rb[0, j] + Ra[1, i] * Rb[1, j] + Ra[2, i] * Rb[2, j]
    for i in range(3):
        for j in range(3):
            R_out[i, j] = R[3 * i + j]
        p_out[i] = p[i]


@njit
def so3_log_exp(R, R_out) -> None:
    """``R_out = exp(log(R))`` (3, 3): ``R`` re-orthonormalised through its rotation vector
    (:func:`qpucm.geometry.se3.so3_log`, then ``so3_exp``; angle < pi)."""
    c = max(-1.0, min(1.0, 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)))
    theta = math.acos(c)
    k = 0.5 if theta < 1e-9 else theta / (2.0 * math.sin(theta))
    w0, w1, w2 = k * (R[2, 1] - R[1, 2]), k * (R[0, 2] - R[2, 0]), k * (R[1, 0] - R[0, 1])
    a, b, _ = exp_coefficients(math.sqrt(w0 * w0 + w1 * w1 + w2 * w2))
    rodrigues(w0, w1, w2, a, b, R_out)


@njit
def ideal_integrate(q, qdot, dt, q_out) -> None:
    """The ideal robot's ``q_out = q * exp(dt * qdot)`` (12,): the pose (p (3), R row-major
    (9), world <- R_e) moved by the body twist ``qdot`` (6,) in R_e for ``dt`` s, its R
    re-orthonormalised (:meth:`qpucm.robots.ideal.IdealRobot.integrate`)."""
    R = q[3:12].copy().reshape((3, 3))
    dR, dp = np.empty((3, 3)), np.empty(3)
    se3_exp_scaled(qdot, dt, dR, dp)
    # numpy's products (BLAS), as Pose.moved takes them: the same trajectory to the bit,
    # exactly (==) over 3,000 steps (tests/test_simulator_kernels.py)
    q_out[:3] = R @ dp + q[:3]
    so3_log_exp(R @ dR, q_out[3:12].reshape((3, 3)))


@njit
def place(Rw, pw, MR, Mt, R_out, p_out) -> None:
    """``(R_out, p_out) = (Rw, pw) * (MR, Mt)`` with numpy's products (BLAS), the products
    ``Pose(Rw, pw) * Pose(MR, Mt)`` takes, in its order: the same floats (exactly (==),
    ``tests/test_kernels_hexapod.py``); R (3, 3), p (3,). Any memory layout."""
    R_out[:, :] = Rw @ MR
    p_out[:] = Rw @ Mt + pw


@njit
def motion_to(R0, p0, Rw, pw, MR, Mt, R1, p1, dR_out, dp_out) -> None:
    """The pose after, ``(R1, p1) = (Rw, pw) * (MR, Mt)`` (:func:`place`), and the motion
    ``(R0, p0)^-1 * (R1, p1)`` (now <- after), with numpy's products, as
    ``Pose.inverse() * Pose`` rounds them; shapes as :func:`place`."""
    place(Rw, pw, MR, Mt, R1, p1)
    Rt = R0.T
    dR_out[:, :] = Rt @ R1
    dp_out[:] = Rt @ p1 + (-Rt) @ p0
