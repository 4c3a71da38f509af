"""Kinematics kernels of the 3-PPSR hexapod (:mod:`qpucm.robots.spacefab`).

The legs are packed in ``legs`` (3, 12), one row per leg::

    rx, ry, rz   revolute point R_i in R_e (m)
    ax, ay, az   revolute axis a_i in R_e (unit)
    cx, cy       stage centre in B (m)
    ux, uy       x-actuator axis u_i in B (the y-actuator is v_i = e_z x u_i)
    L            strut length (m)
    branch       assembly branch, +1.0 or -1.0

Poses are ``B <- R_e`` as ``R`` (3, 3), ``p`` (3,) (m); twists are body twists of R_e
``(v, omega)`` (6,) in R_e; ``q`` (6,) = ``(x_0, y_0, x_1, y_1, x_2, y_2)`` (m); ``J_a``
(6, 6) maps a body twist to actuator rates. Errors are status codes (see ``LEG_*``); the
robot turns them into its exceptions.
"""

from __future__ import annotations

import math

import numpy as np

from qpucm.kernels.jit import njit
from qpucm.kernels.linalg import singular_range
from qpucm.kernels.se3 import compose, se3_exp, se3_exp_scaled
from qpucm.kernels.stack_arrays import scratch, scratch2, scratch_int

#: Below this value of sin(angle between a strut and the stage normal, measured in the
#: stage plane) a leg is at a serial singularity (strut vertical, both IK branches meet).
LEG_SINGULARITY_MIN = 1e-3
#: Forward kinematics stops when every actuator residual is below this (m): 10 fm, a few
#: hundred ulps of a stroke. At 1e-11 the poses two runs reach differed by up to 1e-11 m
#: depending on where an iteration stopped, which moved the QP's corrections by 1e-6
#: relative; at 1e-14 the compiled and the reference steps' commands agree to 1e-8
#: relative (tests/test_compiled_step.py).
FK_TOL_M = 1e-14
#: Newton iterations of the forward kinematics before it gives up.
FK_MAX_IT = 30
#: Chord iterations of the motion over one period before the full Newton FK decides.
CHORD_MAX_IT = 6
#: Newton's step is scaled down to at most this translation (m) and rotation (rad).
_STEP_M = 0.02
_STEP_RAD = 0.2

#: Status of :func:`leg_ik` is ``kind + LEG_STRIDE * leg`` for a failing leg, 0 when ok.
LEG_OK = 0
LEG_VERTICAL_AXIS = 1  # a revolute axis is vertical
LEG_UNREACHABLE = 2  # the strut cannot reach the stage plane (its length is legs[leg, 10])
LEG_SINGULAR = 3  # the strut is almost vertical (ratio: :func:`leg_singularity_ratio`)
LEG_STRIDE = 4
#: Status of the iterations (:func:`newton_fk`, :func:`chord`) and of :func:`body_jacobian`.
OK = 0
FAILED = 1


@njit
def _leg_point(legs, i, R, p):
    """The sphere centre ``S`` of leg ``i`` at ``B <- R_e = (R, p)`` and what leads to it:
    ``(status, X, Y, Z, Ax, Ay, Az, n2, Sx, Sy)`` (R_i and a_i in B, |a_h|^2, S in B)."""
    rx, ry, rz = legs[i, 0], legs[i, 1], legs[i, 2]
    ax, ay, az = legs[i, 3], legs[i, 4], legs[i, 5]
    L, branch = legs[i, 10], legs[i, 11]
    X = R[0, 0] * rx + R[0, 1] * ry + R[0, 2] * rz + p[0]
    Y = R[1, 0] * rx + R[1, 1] * ry + R[1, 2] * rz + p[1]
    Z = R[2, 0] * rx + R[2, 1] * ry + R[2, 2] * rz + p[2]
    Ax = R[0, 0] * ax + R[0, 1] * ay + R[0, 2] * az
    Ay = R[1, 0] * ax + R[1, 1] * ay + R[1, 2] * az
    Az = R[2, 0] * ax + R[2, 1] * ay + R[2, 2] * az
    n2 = Ax * Ax + Ay * Ay
    if n2 < 1e-12:
        return LEG_VERTICAL_AXIS, X, Y, Z, Ax, Ay, Az, n2, 0.0, 0.0
    alpha = Az * Z / n2
    c2 = L * L - alpha * alpha * n2 - Z * Z
    if c2 < 0.0:
        return LEG_UNREACHABLE, X, Y, Z, Ax, Ay, Az, n2, 0.0, 0.0
    k = branch * math.sqrt(c2) / math.sqrt(n2)
    return LEG_OK, X, Y, Z, Ax, Ay, Az, n2, X + alpha * Ax + k * Ay, Y + alpha * Ay - k * Ax


@njit
def _leg_det(legs, i, X, Y, Ax, Ay, Sx, Sy):
    """``(m11, m12, m21, m22)`` of M (2, 2): the actuator directions u, v of leg ``i``
    against the constraint normals a and d = S - R (B)."""
    ux, uy = legs[i, 8], legs[i, 9]
    dbx, dby = Sx - X, Sy - Y
    return Ax * ux + Ay * uy, Ay * ux - Ax * uy, dbx * ux + dby * uy, dby * ux - dbx * uy


@njit
def leg_singularity_ratio(legs, leg, R, p) -> float:
    """``|det M| / (|a_h| L)`` of ``leg`` at ``(R, p)`` (for the message of LEG_SINGULAR)."""
    _, X, Y, _, Ax, Ay, _, n2, Sx, Sy = _leg_point(legs, leg, R, p)
    m11, m12, m21, m22 = _leg_det(legs, leg, X, Y, Ax, Ay, Sx, Sy)
    return abs(m11 * m22 - m12 * m21) / (math.sqrt(n2) * legs[leg, 10])


@njit
def leg_ik(legs, R, p, q_out, Ja_out, want_jac) -> int:
    """Closed-form IK at ``B <- R_e = (R, p)``: ``q_out`` (6,) and, when ``want_jac``, the
    rows of ``Ja_out`` (6, 6). Legs in order; the first failing one decides the status
    (``kind + LEG_STRIDE * leg``; the outputs are then partly written)."""
    for i in range(3):
        status, X, Y, Z, Ax, Ay, Az, n2, Sx, Sy = _leg_point(legs, i, R, p)
        if status != LEG_OK:
            return status + LEG_STRIDE * i
        ux, uy = legs[i, 8], legs[i, 9]
        ex, ey = Sx - legs[i, 6], Sy - legs[i, 7]
        q_out[2 * i] = ex * ux + ey * uy
        q_out[2 * i + 1] = ey * ux - ex * uy
        if want_jac:
            m11, m12, m21, m22 = _leg_det(legs, i, X, Y, Ax, Ay, Sx, Sy)
            det = m11 * m22 - m12 * m21
            if abs(det) < LEG_SINGULARITY_MIN * math.sqrt(n2) * legs[i, 10]:
                return LEG_SINGULAR + LEG_STRIDE * i
            _leg_rows(legs, i, R, p, Sx - X, Sy - Y, -Z, Sx, Sy, m11, m12, m21, m22, Ja_out)
    return LEG_OK


@njit
def _leg_rows(legs, i, R, p, dbx, dby, dbz, Sx, Sy, m11, m12, m21, m22, Ja_out):
    """Rows 2i, 2i+1 of J_a: d and s = S - O_e in R_e; rows [(a, s x a); (d, s x d)]
    (wrench lines through S), combined by M^-1."""
    ax, ay, az = legs[i, 3], legs[i, 4], legs[i, 5]
    sbx, sby, sbz = Sx - p[0], Sy - p[1], -p[2]
    dx = R[0, 0] * dbx + R[1, 0] * dby + R[2, 0] * dbz
    dy = R[0, 1] * dbx + R[1, 1] * dby + R[2, 1] * dbz
    dz = R[0, 2] * dbx + R[1, 2] * dby + R[2, 2] * dbz
    sx = R[0, 0] * sbx + R[1, 0] * sby + R[2, 0] * sbz
    sy = R[0, 1] * sbx + R[1, 1] * sby + R[2, 1] * sbz
    sz = R[0, 2] * sbx + R[1, 2] * sby + R[2, 2] * sbz
    wa1, wa2, wa3 = sy * az - sz * ay, sz * ax - sx * az, sx * ay - sy * ax
    wd1, wd2, wd3 = sy * dz - sz * dy, sz * dx - sx * dz, sx * dy - sy * dx
    inv = 1.0 / (m11 * m22 - m12 * m21)
    # x row = p1 * row_a + q1 * row_d, y row = p2 * row_a + q2 * row_d
    for r in range(2):
        pk = m22 * inv if r == 0 else -m21 * inv
        qk = -m12 * inv if r == 0 else m11 * inv
        row = 2 * i + r
        Ja_out[row, 0] = pk * ax + qk * dx
        Ja_out[row, 1] = pk * ay + qk * dy
        Ja_out[row, 2] = pk * az + qk * dz
        Ja_out[row, 3] = pk * wa1 + qk * wd1
        Ja_out[row, 4] = pk * wa2 + qk * wd2
        Ja_out[row, 5] = pk * wa3 + qk * wd3


@njit
def solve6(A, b, x_out, LU) -> bool:
    """``x_out = A^-1 b`` (A (6, 6), b (6,)) by LU with partial pivoting in the scratch ``LU``
    (6, 6) (:func:`_factor6`, then :func:`_replay6` on ``b``); False, as LAPACK's gesv, when a
    pivot is exactly zero."""
    F, piv = scratch2(6, 6), scratch_int(6)
    if not _factor6(A, LU, F, piv):
        return False
    for k in range(6):
        x_out[k] = b[k]
    _replay6(LU, F, piv, x_out)
    return True


@njit
def _max_residual(q, qk, r_out) -> float:
    """``r_out = q - qk`` (6,) and its largest magnitude."""
    worst = 0.0
    for k in range(6):
        r_out[k] = q[k] - qk[k]
        worst = max(worst, abs(r_out[k]))
    return worst


@njit
def newton_fk(legs, q, R0, p0, R_out, p_out, Ja_out) -> int:
    """Forward kinematics: ``B <- R_e`` (R_out, p_out) at ``q`` (6,) by Newton on the IK from
    ``(R0, p0)``, to every actuator within FK_TOL_M, and J_a there (Ja_out). Each step
    ``J_a^-1 r`` is scaled down to at most 2 cm and 0.2 rad. FAILED when an IK fails, J_a is
    singular, or FK_MAX_IT iterations do not converge (the outputs are then garbage)."""
    qk, r, xi = scratch(6), scratch(6), scratch(6)
    LU = scratch2(6, 6)
    R_out[:, :] = R0
    p_out[:] = p0
    for _ in range(FK_MAX_IT):
        if leg_ik(legs, R_out, p_out, qk, Ja_out, True) != LEG_OK:
            return FAILED
        if _max_residual(q, qk, r) < FK_TOL_M:
            return OK
        if not solve6(Ja_out, r, xi, LU):
            return FAILED
        dv = math.sqrt(xi[0] * xi[0] + xi[1] * xi[1] + xi[2] * xi[2])
        dw = math.sqrt(xi[3] * xi[3] + xi[4] * xi[4] + xi[5] * xi[5])
        step = max(dv / _STEP_M, dw / _STEP_RAD)
        _move(R_out, p_out, xi, 1.0 / max(1.0, step))
    return FAILED


@njit
def _move(R, p, xi, dt) -> None:
    """``(R, p) <- (R, p) * exp(dt * xi)`` in place."""
    dR, dp = scratch2(3, 3), scratch(3)
    se3_exp_scaled(xi, dt, dR, dp)
    compose(R, p, dR, dp, R, p)


@njit
def body_jacobian(Ja, J_out, cond_max):
    """``J_out = inv(Ja)`` (6, 6) unless ``cond(Ja) > cond_max`` (2-norm, from the singular
    values; inf when one is zero). Returns ``(status, cond)``: on success ``cond`` may be an
    upper bound of the condition number. Loops, not LAPACK: numba's ``np.linalg.cond`` and
    ``inv`` cost more a call at this size, and seconds of compiling.

    The singular values (one-sided Jacobi, the dear part) are computed only when
    the bound ``||Ja||_F ||inv(Ja)||_F >= cond_2(Ja)`` (cheap once the inverse is known) does not
    already prove the check passes: the verdict and the failing ``cond`` are the exact
    ones."""
    if inverse6(Ja, J_out):
        bound = _frobenius6(Ja) * _frobenius6(J_out)
        if bound * (1.0 + FROBENIUS_SLACK) <= cond_max:
            return OK, bound
    cond = condition_number6(Ja)
    if cond > cond_max:
        return FAILED, cond
    if not inverse6(Ja, J_out):
        return FAILED, np.inf
    return OK, cond


#: Relative allowance for the rounding of the Frobenius bound (and of the computed inverse,
#: ~cond eps) before it is trusted to prove ``cond_2 <= cond_max``.
FROBENIUS_SLACK = 1e-6


@njit
def _frobenius6(A) -> float:
    """The Frobenius norm of A (6, 6)."""
    s = 0.0
    for i in range(6):
        for j in range(6):
            s += A[i, j] * A[i, j]
    return math.sqrt(s)


@njit
def condition_number6(A) -> float:
    """``sigma_max / sigma_min`` of A (6, 6) (:func:`qpucm.kernels.linalg.singular_range`);
    inf when a singular value is zero."""
    big, small = singular_range(A)
    return np.inf if small == 0.0 else big / small


@njit
def inverse6(A, out) -> bool:
    """``out = A^-1`` (6, 6), a column at a time: the factorisation once (:func:`_factor6`),
    then its row swaps and eliminations replayed on each unit vector (:func:`_replay6`), the
    floats of :func:`solve6` on each (a factorisation per column cost more);
    False when a pivot is exactly zero."""
    LU, F, piv, x = scratch2(6, 6), scratch2(6, 6), scratch_int(6), scratch(6)
    if not _factor6(A, LU, F, piv):
        return False
    for j in range(6):
        x[:] = 0.0
        x[j] = 1.0
        _replay6(LU, F, piv, x)
        for i in range(6):
            out[i, j] = x[i]
    return True


@njit
def _factor6(A, LU, F, piv) -> bool:
    """Gaussian elimination of A (6, 6) with partial pivoting, without a right-hand side: U
    in LU's upper triangle, the multiplier of row i at step k in ``F[i, k]`` (rows as they
    stood at that step) and step k's pivot row in ``piv[k]``; False when a pivot is exactly
    zero."""
    n = 6
    LU[:, :] = A
    for k in range(n):
        p, big = k, abs(LU[k, k])
        for i in range(k + 1, n):
            if abs(LU[i, k]) > big:
                p, big = i, abs(LU[i, k])
        if big == 0.0:
            return False
        piv[k] = p
        if p != k:
            for j in range(n):
                LU[k, j], LU[p, j] = LU[p, j], LU[k, j]
        for i in range(k + 1, n):
            f = LU[i, k] / LU[k, k]
            F[i, k] = f
            for j in range(k + 1, n):
                LU[i, j] -= f * LU[k, j]
    return True


@njit
def _replay6(LU, F, piv, x) -> None:
    """``x <- A^-1 x`` (6,) from :func:`_factor6`'s factors: its row swaps and eliminations
    in the order it took them (the floats of an elimination that carries ``x`` along), then
    the back substitution."""
    n = 6
    for k in range(n):
        p = piv[k]
        if p != k:
            x[k], x[p] = x[p], x[k]
        for i in range(k + 1, n):
            x[i] -= F[i, k] * x[k]
    for k in range(n - 1, -1, -1):
        s = x[k]
        for j in range(k + 1, n):
            s -= LU[k, j] * x[j]
        x[k] = s / LU[k, k]


@njit
def chord(legs, q1, R_start, p_start, xi, J, R_out, p_out, fix_out, q_at_out) -> int:
    """``B <- R_e`` (R_out, p_out) at ``q1`` (6,) by chord iterations from
    ``(R_start, p_start) * exp(xi)`` with the body Jacobian ``J`` (6, 6) held fixed, to every
    actuator within FK_TOL_M: ``fix_out`` (6,) sums the corrections added to ``xi`` and
    ``q_at_out`` (6,) is the IK of the pose found. FAILED after CHORD_MAX_IT iterations or
    a failed IK (the caller then falls back to :func:`newton_fk`)."""
    dR, dp = scratch2(3, 3), scratch(3)
    r, step = scratch(6), scratch(6)
    se3_exp(xi, dR, dp)
    compose(R_start, p_start, dR, dp, R_out, p_out)
    fix_out[:] = 0.0
    for _ in range(CHORD_MAX_IT):
        # want_jac False: leg_ik leaves its J_a argument (here J) alone
        if leg_ik(legs, R_out, p_out, q_at_out, J, False) != LEG_OK:
            return FAILED
        if _max_residual(q1, q_at_out, r) < FK_TOL_M:
            return OK
        for k in range(6):
            s = 0.0
            for j in range(6):
                s += J[k, j] * r[j]
            step[k] = s
            fix_out[k] += s
        se3_exp(step, dR, dp)
        compose(R_out, p_out, dR, dp, R_out, p_out)
    return FAILED
