"""The hexapod's cached kinematics in one packed state vector, and the kernels that the
robot (:class:`qpucm.robots.spacefab.SpaceFab`) calls: one kernel per entry point.

The state ``st`` (float64, :data:`SIZE`) holds, at the offsets below, poses as 12 floats
(R row-major (9), then p (3), m) and configurations ``q`` (6,) (m)::

    WARM      B <- R_e where the next Newton FK starts (the last pose found)
    HOME      B <- R_e at home (the second start of the FK)
    WB, BW    world <- B and its inverse
    FK_KEY    q of the FK cache (NaN: empty), FK_POSE B <- R_e there, FK_JA J_a (6, 6) there
    JAC_KEY   q of the body Jacobian cache (NaN: empty), JAC inv(J_a) (6, 6) there
    LM_KEY    q of the last step_motion (NaN: none), LM_Q the IK of the pose it found,
              LM_POSE that pose (B <- R_e after the step)
    SECOND    the second-order part (6,) of the last step_motion's guess (twist in R_e)
    DIAG      a number for the caller's error message (cond(J_a), a leg's ratio)

A cache key matches when its six floats equal ``q`` bit for bit (as ``q.tobytes()``): the
same value and the same sign of zero; NaN matches nothing. Status codes: :data:`OK`, or
one of ``BAD_Q``..``LEG_ERROR`` (see each kernel).
"""

from __future__ import annotations

import math

import numpy as np

from qpucm.kernels.hexapod import (
    LEG_SINGULAR,
    LEG_STRIDE,
    OK,
    body_jacobian,
    chord,
    leg_ik,
    leg_singularity_ratio,
    newton_fk,
)
from qpucm.kernels.jit import njit
from qpucm.kernels.se3 import compose, inverse_compose
from qpucm.kernels.stack_arrays import scratch, scratch2

WARM, HOME, WB, BW = 0, 12, 24, 36
FK_KEY, FK_POSE, FK_JA = 48, 54, 66
JAC_KEY, JAC = 102, 108
LM_KEY, LM_Q, LM_POSE = 144, 150, 156
SECOND, DIAG = 168, 174
SIZE = 175

#: Status codes of the entry kernels (besides OK = 0).
BAD_Q = 1  # q is not finite
BAD_QDOT = 2  # qdot is not finite
FK_FAILED = 3  # the Newton FK did not converge at q
FK_FAILED_NEXT = 4  # the Newton FK did not converge at q + dt qdot (step_motion)
SINGULAR = 5  # cond(J_a) > cond_max; st[DIAG] = cond
LEG_ERROR = 8  # ik_world: LEG_ERROR + leg_ik's status; st[DIAG] = the singularity ratio


@njit
def rot(st, off):
    """The rotation (3, 3) of the pose at ``off``: a view into ``st``."""
    return st[off : off + 9].reshape((3, 3))


@njit
def pos(st, off):
    """The translation (3,) of the pose at ``off``: a view into ``st``."""
    return st[off + 9 : off + 12]


@njit
def mat6(st, off):
    """The (6, 6) matrix at ``off``: a view into ``st``."""
    return st[off : off + 36].reshape((6, 6))


@njit
def _finite_sum(x) -> bool:
    """Whether the sum of ``x`` (6,) is finite (one sum: every entry is then finite)."""
    s = 0.0
    for k in range(6):
        s += x[k]
    return math.isfinite(s)


@njit
def _matches(st, off, q) -> bool:
    """Whether the key at ``off`` holds ``q`` (6,) bit for bit."""
    for k in range(6):
        a, b = st[off + k], q[k]
        if a != b or math.copysign(1.0, a) != math.copysign(1.0, b):
            return False
    return True


@njit
def _fk_base(legs, q, st, R_out, p_out, Ja_out) -> int:
    """Newton FK at ``q`` from WARM, then from HOME; WARM <- the pose found."""
    for start in (WARM, HOME):
        if newton_fk(legs, q, rot(st, start), pos(st, start), R_out, p_out, Ja_out) == OK:
            rot(st, WARM)[:, :] = R_out
            pos(st, WARM)[:] = p_out
            return OK
    return FK_FAILED


@njit
def _fk_cached(legs, q, st) -> int:
    """FK_POSE and FK_JA at ``q``: the cache, or :func:`_fk_base` (the cache is left alone
    when it fails)."""
    if _matches(st, FK_KEY, q):
        return OK
    R, p, Ja = scratch2(3, 3), scratch(3), scratch2(6, 6)
    if _fk_base(legs, q, st, R, p, Ja) != OK:
        return FK_FAILED
    rot(st, FK_POSE)[:, :] = R
    pos(st, FK_POSE)[:] = p
    mat6(st, FK_JA)[:, :] = Ja
    st[FK_KEY : FK_KEY + 6] = q
    return OK


@njit
def _jacobian_cached(legs, q, st, cond_max) -> int:
    """JAC = inv(J_a) at ``q``: the cache, or the FK's J_a inverted (SINGULAR when
    cond(J_a) > cond_max, the cache then left alone)."""
    if _matches(st, JAC_KEY, q):
        return OK
    status = _fk_cached(legs, q, st)
    if status != OK:
        return status
    status, cond = body_jacobian(mat6(st, FK_JA), mat6(st, JAC), cond_max)
    st[DIAG] = cond
    if status != OK:
        return SINGULAR
    st[JAC_KEY : JAC_KEY + 6] = q
    return OK


@njit
def fk_world(legs, q, st, R_out, p_out) -> int:
    """``world <- R_e`` (R_out (3, 3), p_out (3,)) at ``q`` (6,), through the FK cache.
    BAD_Q or FK_FAILED."""
    if not _finite_sum(q):
        return BAD_Q
    status = _fk_cached(legs, q, st)
    if status == OK:
        compose(rot(st, WB), pos(st, WB), rot(st, FK_POSE), pos(st, FK_POSE), R_out, p_out)
    return status


@njit
def jacobian(legs, q, st, J_out, cond_max) -> int:
    """Body Jacobian ``inv(J_a)`` (J_out (6, 6)) at ``q`` (6,), through its cache and the FK's.
    BAD_Q, FK_FAILED or SINGULAR."""
    if not _finite_sum(q):
        return BAD_Q
    status = _jacobian_cached(legs, q, st, cond_max)
    if status == OK:
        J_out[:, :] = mat6(st, JAC)
    return status


@njit
def fk_jacobian(legs, q, st, R_out, p_out, J_out, cond_max) -> int:
    """:func:`fk_world` then :func:`jacobian` at the same ``q``, in one call."""
    status = fk_world(legs, q, st, R_out, p_out)
    if status != OK:
        return status
    return jacobian(legs, q, st, J_out, cond_max)


@njit
def ik_world(legs, st, R, p, q_out, Ja_out, want_jac) -> int:
    """Closed-form IK (q_out (6,)) and, when ``want_jac``, J_a (Ja_out (6, 6)) at
    ``world <- R_e = (R, p)``. LEG_ERROR + :func:`leg_ik`'s status on failure."""
    Rb, pb = np.empty((3, 3)), np.empty(3)
    compose(rot(st, BW), pos(st, BW), R, p, Rb, pb)
    status = leg_ik(legs, Rb, pb, q_out, Ja_out, want_jac)
    if status == OK:
        return OK
    if status % LEG_STRIDE == LEG_SINGULAR:
        st[DIAG] = leg_singularity_ratio(legs, status // LEG_STRIDE, Rb, pb)
    return LEG_ERROR + status


@njit
def _matvec_diff(J, a, b, out) -> None:
    """``out += J @ (a - b)`` (J (6, 6); a, b, out (6,))."""
    for k in range(6):
        s = 0.0
        for j in range(6):
            s += J[k, j] * (a[j] - b[j])
        out[k] += s


@njit
def step_motion(legs, q, qdot, dt, st, R_out, p_out, cond_max) -> int:
    """``FK(q)^-1 FK(q + dt qdot)`` (R_out (3, 3), p_out (3,)): R_e now <- R_e after the step.

    Chord iterations with J at ``q`` held fixed from ``FK(q) exp(J dt qdot + SECOND)``, or,
    when LM_KEY is ``q``, from LM_POSE moved by ``J (q1 - LM_Q)``; the Newton FK at ``q1``
    if they stall. Then SECOND (first case only), LM_* and WARM are updated. BAD_Q,
    BAD_QDOT, FK_FAILED, SINGULAR or FK_FAILED_NEXT (state before the chord unchanged).
    """
    if not _finite_sum(q):
        return BAD_Q
    if not _finite_sum(qdot):
        return BAD_QDOT
    q1 = scratch(6)
    for k in range(6):
        q1[k] = q[k] + dt * qdot[k]
    status = _fk_cached(legs, q, st)  # FK_POSE at q (the Jacobian's cache may skip it)
    if status == OK:
        status = _jacobian_cached(legs, q, st, cond_max)
    if status != OK:
        return status
    J = mat6(st, JAC)
    R1, p1, Ja = scratch2(3, 3), scratch(3), scratch2(6, 6)
    xi, fix, q_at = scratch(6), scratch(6), scratch(6)
    for k in range(6):
        xi[k] = 0.0
    again = _matches(st, LM_KEY, q)  # a correction of the QP asks again from the same q
    if again:
        _matvec_diff(J, q1, st[LM_Q : LM_Q + 6], xi)
        start = LM_POSE
    else:
        xi[:] = st[SECOND : SECOND + 6]
        _matvec_diff(J, q1, q, xi)
        start = FK_POSE
    status = chord(legs, q1, rot(st, start), pos(st, start), xi, J, R1, p1, fix, q_at)
    if status != OK:
        if _fk_base(legs, q1, st, R1, p1, Ja) != OK:
            return FK_FAILED_NEXT
        q_at[:] = q1
    if not again:
        if status == OK:
            st[SECOND : SECOND + 6] += fix
        else:
            st[SECOND : SECOND + 6] = 0.0
    st[LM_KEY : LM_KEY + 6] = q
    st[LM_Q : LM_Q + 6] = q_at
    for off in (LM_POSE, WARM):  # the drive will most likely go there next
        rot(st, off)[:, :] = R1
        pos(st, off)[:] = p1
    inverse_compose(rot(st, FK_POSE), pos(st, FK_POSE), R1, p1, R_out, p_out)
    return OK
