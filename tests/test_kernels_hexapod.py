"""The hexapod's numba kernels against the pure-Python kinematics they replaced (a copy is
kept below as the reference), the fast entry points against the Pose-returning methods
(bit for bit), the body Jacobian against finite differences of the FK, and the errors.

Run once with ``NUMBA_DISABLE_JIT=1`` too: the kernels must also run as plain Python.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from qpucm.exceptions import ConfigError, GeometryError, UnreachablePose
from qpucm.geometry.se3 import Pose, se3_exp_floats, so3_log
from qpucm.kernels import hexapod as hk
from qpucm.kernels import hexapod_state as hs
from qpucm.kernels import se3 as ks
from qpucm.robots import spacefab
from qpucm.robots.spacefab import SpaceFab

WORLD_HOME = Pose.from_rotvec(np.array([0.1, -0.2, 0.3]), np.array([0.3, -0.1, 0.05]))
N_SAMPLES = 200


# ---- the reference: the pure-Python kinematics before the kernels (verbatim logic) ------
def _leg_solve(leg, R, p, jac):
    rx, ry, rz, ax, ay, az, cx, cy, ux, uy, L, branch = leg
    X = R[0] * rx + R[1] * ry + R[2] * rz + p[0]
    Y = R[3] * rx + R[4] * ry + R[5] * rz + p[1]
    Z = R[6] * rx + R[7] * ry + R[8] * rz + p[2]
    Ax = R[0] * ax + R[1] * ay + R[2] * az
    Ay = R[3] * ax + R[4] * ay + R[5] * az
    Az = R[6] * ax + R[7] * ay + R[8] * az
    n2 = Ax * Ax + Ay * Ay
    if n2 < 1e-12:
        raise GeometryError("a revolute axis is vertical: the leg plane misses the stage plane")
    alpha = Az * Z / n2
    c2 = L * L - alpha * alpha * n2 - Z * Z
    if c2 < 0.0:
        raise UnreachablePose(f"strut of length {L:.6g} m cannot reach the stage plane")
    n = math.sqrt(n2)
    k = branch * math.sqrt(c2) / n
    Sx = X + alpha * Ax + k * Ay
    Sy = Y + alpha * Ay - k * Ax
    ex, ey = Sx - cx, Sy - cy
    x = ex * ux + ey * uy
    y = ey * ux - ex * uy
    if not jac:
        return (x, y)
    dbx, dby, dbz = Sx - X, Sy - Y, -Z
    m11 = Ax * ux + Ay * uy
    m12 = Ay * ux - Ax * uy
    m21 = dbx * ux + dby * uy
    m22 = dby * ux - dbx * uy
    det = m11 * m22 - m12 * m21
    if abs(det) < 1e-3 * n * L:
        raise GeometryError(
            f"leg singularity: strut almost vertical (|det M|/(|a_h| L) = {abs(det) / (n * L):.2e}"
            f" < {1e-3:g})"
        )
    sbx, sby, sbz = Sx - p[0], Sy - p[1], -p[2]
    dx = R[0] * dbx + R[3] * dby + R[6] * dbz
    dy = R[1] * dbx + R[4] * dby + R[7] * dbz
    dz = R[2] * dbx + R[5] * dby + R[8] * dbz
    sx = R[0] * sbx + R[3] * sby + R[6] * sbz
    sy = R[1] * sbx + R[4] * sby + R[7] * sbz
    sz = R[2] * sbx + R[5] * sby + R[8] * sbz
    wa = (sy * az - sz * ay, sz * ax - sx * az, sx * ay - sy * ax)
    wd = (sy * dz - sz * dy, sz * dx - sx * dz, sx * dy - sy * dx)
    i = 1.0 / det
    out = [x, y]
    for pk, qk in ((m22 * i, -m12 * i), (-m21 * i, m11 * i)):
        out += [pk * ax + qk * dx, pk * ay + qk * dy, pk * az + qk * dz]
        out += [pk * wa[j] + qk * wd[j] for j in range(3)]
    return tuple(out)


def _compose(Ra, pa, Rb, pb):
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = Ra
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = Rb
    x, y, z = pb
    R = [
        a0 * b0 + a1 * b3 + a2 * b6,
        a0 * b1 + a1 * b4 + a2 * b7,
        a0 * b2 + a1 * b5 + a2 * b8,
        a3 * b0 + a4 * b3 + a5 * b6,
        a3 * b1 + a4 * b4 + a5 * b7,
        a3 * b2 + a4 * b5 + a5 * b8,
        a6 * b0 + a7 * b3 + a8 * b6,
        a6 * b1 + a7 * b4 + a8 * b7,
        a6 * b2 + a7 * b5 + a8 * b8,
    ]
    p = [
        a0 * x + a1 * y + a2 * z + pa[0],
        a3 * x + a4 * y + a5 * z + pa[1],
        a6 * x + a7 * y + a8 * z + pa[2],
    ]
    return R, p


def _floats(pose: Pose):
    return np.asarray(pose.R, float).ravel().tolist(), np.asarray(pose.p, float).tolist()


class Reference:
    """The old SpaceFab kinematics (forward, jacobian, step_motion, IK) on the same legs."""

    def __init__(self, robot: SpaceFab, cond_max: float = 1e4) -> None:
        self.legs = [tuple(float(v) for v in row) for row in robot._legs]
        self.home_in_base = robot.home_in_base
        self.T_wb = robot.base_pose
        self.bw = _floats(self.T_wb.inverse())
        self.cond_max = cond_max
        self.warm = self.home_in_base
        self.cache = None
        self.jac = None
        self.last_motion = None
        self.second_order = np.zeros(6)

    def solve_base(self, R, p, jac):
        q, rows = [], []
        for leg in self.legs:
            out = _leg_solve(leg, R, p, jac)
            q += out[:2]
            if jac:
                rows += [out[2:8], out[8:14]]
        return q, (rows if jac else None)

    def ik_and_jacobian(self, pose, jacobian=True):
        return self.solve_base(*_compose(*self.bw, *_floats(pose)), jacobian)

    def forward(self, q):
        return self.T_wb * self.fk_cached(np.asarray(q, float))[0]

    def fk_cached(self, q):
        key = q.tobytes()
        if self.cache is None or self.cache[0] != key:
            self.cache = (key, *self.fk_base(q))
        return self.cache[1], self.cache[2]

    def fk_base(self, q):
        for start in (self.warm, self.home_in_base):
            found = self.newton(q, start)
            if found is not None:
                self.warm = found[0]
                return found
        raise GeometryError(f"forward kinematics did not converge for q = {q.tolist()} m")

    def newton(self, q, T):
        for _ in range(30):
            try:
                qk, rows = self.solve_base(*_floats(T), True)
            except (UnreachablePose, GeometryError):
                return None
            Ja = np.array(rows)
            r = q - np.array(qk)
            if float(np.max(np.abs(r))) < hk.FK_TOL_M:
                return T, Ja
            try:
                xi = np.linalg.solve(Ja, r)
            except np.linalg.LinAlgError:
                return None
            step = max(float(np.linalg.norm(xi[:3])) / 0.02, float(np.linalg.norm(xi[3:])) / 0.2)
            T = T.moved(xi, 1.0 / max(1.0, step))
        return None

    def jacobian(self, q):
        q = np.asarray(q, float)
        key = q.tobytes()
        if self.jac is None or self.jac[0] != key:
            Ja = self.fk_cached(q)[1]
            s = np.linalg.svd(Ja, compute_uv=False)
            if s[-1] <= 0.0 or s[0] / s[-1] > self.cond_max:
                cond = s[0] / s[-1] if s[-1] > 0.0 else math.inf
                raise GeometryError(
                    f"near-singular hexapod: cond(J_a) = {cond:.3g} > {self.cond_max:g}"
                )
            self.jac = (key, np.linalg.inv(Ja))
        return self.jac[1].copy()

    def step_motion(self, q, qdot, dt):
        q = np.asarray(q, float)
        q1 = q + dt * np.asarray(qdot, float)
        key = q.tobytes()
        T0 = self.fk_cached(q)[0]
        J = self.jacobian(q)
        last = self.last_motion
        if last is not None and last[0] == key:
            T1, _, q_at = self.chord(q1, last[2], J @ (q1 - last[1]), J)
        else:
            guess = self.second_order
            T1, fix, q_at = self.chord(q1, _floats(T0), J @ (q1 - q) + guess, J)
            self.second_order = np.zeros(6) if fix is None else guess + fix
        self.last_motion = (key, q_at, T1)
        pose = Pose(np.array(T1[0]).reshape(3, 3), np.array(T1[1]))
        self.warm = pose
        return T0.inverse() * pose

    def chord(self, q1, start, xi, J):
        target = q1.tolist()
        T = _compose(*start, *se3_exp_floats(xi.tolist()))
        fix = np.zeros(6)
        for _ in range(6):
            try:
                qk = self.solve_base(*T, False)[0]
            except (UnreachablePose, GeometryError):
                break
            r = [a - b for a, b in zip(target, qk, strict=True)]
            if max(map(abs, r)) < hk.FK_TOL_M:
                return T, fix, np.array(qk)
            step = J @ np.array(r)
            fix += step
            T = _compose(*T, *se3_exp_floats(step.tolist()))
        return _floats(self.fk_base(q1)[0]), None, q1


# ---- fixtures and helpers ----------------------------------------------------------------
def _placed() -> SpaceFab:
    robot = SpaceFab()
    robot.place(WORLD_HOME)
    return robot


def _samples(robot: SpaceFab, n: int, seed: int, box: float = 0.8) -> list[tuple[Pose, np.ndarray]]:
    """``(world <- R_e, q)`` of random poses in ``box`` x the workspace, within the strokes."""
    ws = robot.workspace
    rng = np.random.default_rng(seed)
    out: list[tuple[Pose, np.ndarray]] = []
    while len(out) < n:
        c = rng.uniform(-box, box, 6)
        pose = ws.home * Pose.from_rotvec(c[3:] * ws.rotation_rad, c[:3] * ws.translation_m)
        try:
            out.append((pose, robot.inverse(pose)))
        except UnreachablePose:
            continue
    return out


def _configs(robot: SpaceFab, n: int, seed: int, box: float = 0.5) -> list[np.ndarray]:
    return [q for _, q in _samples(robot, n, seed, box)]


class Agreement:
    """Pose differences between two FKs that each stop once every actuator is within
    FK_TOL_M: almost always ~1e-16 (Newton converges quadratically), but an iterate that
    stops just under the tolerance on one side leaves up to ~|J| FK_TOL_M, so a few
    percent may exceed 1e-12, none 1e-10."""

    def __init__(self) -> None:
        self.diffs: list[float] = []

    def add(self, a: Pose, b: Pose) -> None:
        d = max(float(np.abs(a.R - b.R).max()), float(np.abs(a.p - b.p).max()))
        assert d < 1e-10
        self.diffs.append(d)

    def check(self) -> None:
        d = np.array(self.diffs)
        assert len(d) > 0 and np.mean(d > 1e-12) <= 0.02 and np.median(d) < 1e-14


def _close_pose(a: Pose, b: Pose, tol: float) -> None:
    np.testing.assert_allclose(a.R, b.R, atol=tol, rtol=0)
    np.testing.assert_allclose(a.p, b.p, atol=tol, rtol=0)


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


# ---- (a) kernels against the reference ---------------------------------------------------
def test_se3_kernels_match_the_float_helpers() -> None:
    rng = np.random.default_rng(0)
    R, p, R2, p2 = np.empty((3, 3)), np.empty(3), np.empty((3, 3)), np.empty(3)
    for scale in (1e-12, 1e-6, 0.1, 2.0):
        for _ in range(20):
            xi = rng.normal(size=6) * scale
            ks.se3_exp(xi, R, p)
            Rf, pf = se3_exp_floats(xi.tolist())
            np.testing.assert_allclose(R.ravel(), Rf, atol=1e-15, rtol=0)
            np.testing.assert_allclose(p, pf, atol=1e-15, rtol=0)
            pose = Pose.from_rotvec(rng.normal(size=3), rng.normal(size=3))
            ks.se3_exp_scaled(xi, 0.3, R, p)
            ks.compose(pose.R.copy(), pose.p.copy(), R, p, R2, p2)
            _close_pose(Pose(R2, p2), pose.moved(xi, 0.3), 1e-15)
            ks.inverse_compose(pose.R.copy(), pose.p.copy(), R2, p2, R, p)  # undoes it
            _close_pose(Pose(R, p), pose.inverse() * Pose(R2, p2), 1e-15)


def test_place_is_pose_times_pose_exactly() -> None:
    """``se3.place`` takes the products ``Pose * Pose`` takes, in its order: the same floats
    (exactly (==)) on 200 seeded random pairs, in both memory layouts of the output."""
    rng = np.random.default_rng(1)
    for k in range(200):
        a = Pose.from_rotvec(rng.normal(size=3), rng.normal(size=3))
        b = Pose.from_rotvec(rng.normal(size=3), rng.normal(size=3) * 0.1)
        R, p = (np.empty((3, 3)) if k % 2 else np.empty((3, 3)).T), np.empty(3)
        ks.place(a.R, a.p, b.R, b.p, R, p)
        want = a * b
        assert np.array_equal(R, want.R) and np.array_equal(p, want.p)


def test_leg_ik_matches_the_reference_on_random_poses() -> None:
    robot = _placed()
    ref = Reference(robot)
    qk, Ja = np.empty(6), np.empty((6, 6))
    for pose, _ in _samples(robot, N_SAMPLES, 1):
        T = robot.base_pose.inverse() * pose  # B <- R_e
        q_ref, rows = ref.solve_base(*_floats(T), True)
        assert hk.leg_ik(robot._legs, T.R.copy(), T.p.copy(), qk, Ja, True) == hk.LEG_OK
        np.testing.assert_allclose(qk, q_ref, atol=1e-12, rtol=0)
        assert _rel(Ja, np.array(rows)) < 1e-12
        q_new, rows_new = robot.ik_and_jacobian(pose)  # the public IK on world poses
        q_old, rows_old = ref.ik_and_jacobian(pose)
        np.testing.assert_allclose(q_new, q_old, atol=1e-12, rtol=0)
        assert _rel(np.array(rows_new), np.array(rows_old)) < 1e-12
        assert isinstance(q_new, list) and isinstance(rows_new[0], tuple)
        np.testing.assert_allclose(robot.actuator_jacobian(pose), np.array(rows_old), atol=1e-12)


def test_newton_fk_matches_the_reference_from_home() -> None:
    robot = _placed()
    ref = Reference(robot)
    R, p, Ja = np.empty((3, 3)), np.empty(3), np.empty((6, 6))
    H = robot.home_in_base
    agree, failed = Agreement(), 0
    for q in _configs(robot, N_SAMPLES, 2, box=0.8):
        status = hk.newton_fk(robot._legs, q, H.R.copy(), H.p.copy(), R, p, Ja)
        found = ref.newton(q, H)
        assert (status == hk.OK) == (found is not None)  # both fail, or neither
        if found is None:
            failed += 1
            continue
        agree.add(Pose(R, p), found[0])
        assert _rel(Ja, found[1]) < 1e-10
        np.testing.assert_allclose(robot.inverse(robot.base_pose * Pose(R, p)), q, atol=1e-11)
    agree.check()
    assert failed < N_SAMPLES // 10


def test_forward_and_jacobian_match_the_reference_along_a_walk() -> None:
    """Warm starts included: both follow the same sequence of configurations."""
    robot = _placed()
    ref = Reference(robot)
    agree = Agreement()
    for q in _configs(robot, N_SAMPLES, 3):
        agree.add(robot.forward(q), ref.forward(q))
        assert _rel(robot.jacobian(q), ref.jacobian(q)) < 1e-10
        assert _rel(robot.actuator_jacobian(q), ref.fk_cached(q)[1]) < 1e-10
    agree.check()


def test_step_motion_matches_the_reference_along_a_trajectory() -> None:
    robot = _placed()
    ref = Reference(robot)
    rng = np.random.default_rng(4)
    jumps = _configs(_placed(), 4, 12)
    q, dt = np.zeros(6), 0.01
    v = 0.5 * robot.limits.v_max
    agree = Agreement()
    for k in range(N_SAMPLES):
        qdot = rng.uniform(-v, v)
        for _ in range(1 + (k % 3 == 0)):  # now and then the QP asks again from the same q
            agree.add(robot.step_motion(q, qdot, dt), ref.step_motion(q, qdot, dt))
            qdot = qdot + rng.normal(size=6) * 1e-4
        np.testing.assert_allclose(
            robot._st[hs.SECOND : hs.SECOND + 6], ref.second_order, atol=1e-12, rtol=0
        )
        q = np.clip(q + dt * qdot, 0.9 * robot.limits.q_min, 0.9 * robot.limits.q_max)
        if k % 50 == 49:  # a jump: the chord stalls and the Newton FK decides
            q = jumps[k // 50]
    agree.check()


def test_chord_kernel_matches_the_reference() -> None:
    robot = _placed()
    ref = Reference(robot)
    rng = np.random.default_rng(5)
    R, p, fix, q_at = np.empty((3, 3)), np.empty(3), np.empty(6), np.empty(6)
    for q in _configs(robot, 50, 6):
        T0 = ref.fk_base(q)[0]
        J = ref.jacobian(q)
        q1 = q + rng.normal(size=6) * 1e-4
        xi = J @ (q1 - q)
        status = hk.chord(robot._legs, q1, T0.R.copy(), T0.p.copy(), xi, J, R, p, fix, q_at)
        T1, fix_ref, q_at_ref = ref.chord(q1, _floats(T0), xi, J)
        assert status == hk.OK and fix_ref is not None
        np.testing.assert_allclose(R.ravel(), T1[0], atol=1e-12, rtol=0)
        np.testing.assert_allclose(p, T1[1], atol=1e-12, rtol=0)
        np.testing.assert_allclose(fix, fix_ref, atol=1e-12, rtol=0)
        np.testing.assert_allclose(q_at, q_at_ref, atol=1e-12, rtol=0)
    # half the Jacobian halves the error per iteration: 6 iterations do not reach FK_TOL_M
    J = 0.5 * ref.jacobian(np.zeros(6))
    H, q1 = robot.home_in_base, np.full(6, 1e-3)
    assert hk.chord(robot._legs, q1, H.R.copy(), H.p.copy(), np.zeros(6), J, R, p, fix, q_at)
    assert ref.chord(q1, _floats(H), np.zeros(6), J)[1] is None  # the reference stalls too


# ---- (b) the fast entry points are the Pose methods, bit for bit -------------------------
def test_fast_entry_points_equal_the_pose_methods_bit_for_bit() -> None:
    slow, fast = _placed(), _placed()
    rng = np.random.default_rng(8)
    R, p, J = np.empty((3, 3)), np.empty(3), np.empty((6, 6))
    q, dt = np.zeros(6), 0.01
    v = 0.5 * slow.limits.v_max
    jumps = _configs(_placed(), 3, 13)
    for k in range(60):
        qdot = rng.uniform(-v, v)
        T, Js = slow.forward(q), slow.jacobian(q)
        fast.fk_jacobian_into(q, R, p, J)
        assert np.array_equal(T.R, R) and np.array_equal(T.p, p) and np.array_equal(Js, J)
        for _ in range(2):  # the second one starts from the last motion
            M = slow.step_motion(q, qdot, dt)
            fast.step_motion_into(q, qdot, dt, R, p)
            assert np.array_equal(M.R, R) and np.array_equal(M.p, p)
            qdot = qdot * (1 + 1e-3)
        q = q + dt * qdot if k % 20 else jumps[k // 20]
        assert np.array_equal(slow._st, fast._st, equal_nan=True)  # same caches and warm start


# ---- (c) the body Jacobian against finite differences of the FK --------------------------
def test_body_jacobian_matches_finite_differences_of_fk() -> None:
    robot = _placed()
    R, p, J = np.empty((3, 3)), np.empty(3), np.empty((6, 6))
    # central differences: truncation ~ h^2, the FK's own error (< |J| FK_TOL_M) / h
    h = 1e-5
    rng = np.random.default_rng(9)
    for q in _configs(robot, 20, 10):
        robot.fk_jacobian_into(q, R, p, J)
        R0, J0 = R.copy(), J.copy()
        for j in range(6):
            e = np.zeros(6)
            e[j] = h
            plus, minus = robot.forward(q + e), robot.forward(q - e)
            v = R0.T @ (plus.p - minus.p) / (2 * h)
            w = (so3_log(R0.T @ plus.R) - so3_log(R0.T @ minus.R)) / (2 * h)
            np.testing.assert_allclose(J0[:, j], np.concatenate([v, w]), atol=2e-6, rtol=0)
        # and the motion of one step is exp(J dt qdot), up to second order (|xi|^2 ~ 1e-11)
        qdot = rng.normal(size=6) * 1e-3
        robot.step_motion_into(q, qdot, 1e-3, R, p)
        xi = np.concatenate([p, so3_log(R)])
        np.testing.assert_allclose(xi, J0 @ qdot * 1e-3, atol=1e-10, rtol=0)


# ---- (d) the errors: same exceptions, same messages --------------------------------------
def _same_error(new, old, kind) -> str:
    with pytest.raises(kind) as got:
        new()
    with pytest.raises(kind) as want:
        old()
    assert type(got.value) is type(want.value)
    assert str(got.value) == str(want.value)
    return str(got.value)


def test_errors_have_the_messages_of_the_reference(monkeypatch: pytest.MonkeyPatch) -> None:
    robot = _placed()
    ref = Reference(robot)
    geo = robot.geometry
    lift = geo.strut_length_m[0] - geo.home_height_m
    up = WORLD_HOME * Pose(np.eye(3), np.array([0.0, -(lift + 1e-3), 0.0]))  # -y_e = up
    msg = _same_error(
        lambda: robot.ik_and_jacobian(up), lambda: ref.ik_and_jacobian(up), UnreachablePose
    )
    assert "strut of length" in msg
    with pytest.raises(UnreachablePose, match="strut of length"):
        robot.inverse(up, within_strokes=False)
    near = WORLD_HOME * Pose(np.eye(3), np.array([0.0, -lift * (1 - 1e-9), 0.0]))
    msg = _same_error(
        lambda: robot.actuator_jacobian(near), lambda: ref.ik_and_jacobian(near), GeometryError
    )
    assert "leg singularity" in msg
    a0 = robot._legs[0, 3:6]  # leg 0's revolute axis in R_e, turned to B's z
    z_e = robot.home_in_base.R.T @ np.array([0.0, 0.0, 1.0])
    axis = np.cross(a0, z_e)
    turn = math.atan2(np.linalg.norm(axis), a0 @ z_e) * axis / np.linalg.norm(axis)
    tilted = WORLD_HOME * Pose.from_rotvec(turn, np.zeros(3))
    msg = _same_error(
        lambda: robot.inverse(tilted), lambda: ref.ik_and_jacobian(tilted), GeometryError
    )
    assert "revolute axis is vertical" in msg
    bad = np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0])  # no assembly: Newton fails from both starts
    msg = _same_error(lambda: robot.forward(bad), lambda: ref.forward(bad), GeometryError)
    assert "did not converge" in msg
    R, p, J = np.empty((3, 3)), np.empty(3), np.empty((6, 6))
    with pytest.raises(GeometryError, match="did not converge"):
        robot.fk_jacobian_into(bad, R, p, J)
    with pytest.raises(GeometryError, match=r"did not converge for q = \[0\.3"):
        robot.step_motion(np.zeros(6), bad / 0.01, 0.01)  # the next pose cannot be found


def test_near_singular_and_bad_inputs_raise_as_before(monkeypatch: pytest.MonkeyPatch) -> None:
    robot = _placed()
    ref = Reference(robot, cond_max=5.0)
    monkeypatch.setattr(spacefab, "COND_MAX", 5.0)
    q = np.zeros(6)
    msg = _same_error(lambda: robot.jacobian(q), lambda: ref.jacobian(q), GeometryError)
    assert "near-singular hexapod: cond(J_a)" in msg
    R, p, J = np.empty((3, 3)), np.empty(3), np.empty((6, 6))
    with pytest.raises(GeometryError, match=r"cond\(J_a\)"):
        robot.fk_jacobian_into(q, R, p, J)
    with pytest.raises(GeometryError, match=r"cond\(J_a\)"):
        robot.step_motion_into(q, q, 0.01, R, p)
    monkeypatch.undo()
    for bad_q in (np.zeros(5), np.full(6, np.nan), [0.0] * 6 + [1.0]):
        with pytest.raises(ConfigError, match="^q: expected 6 finite numbers"):
            robot.forward(bad_q)
        with pytest.raises(ConfigError, match="^q: expected 6 finite numbers"):
            robot.fk_jacobian_into(bad_q, R, p, J)
    with pytest.raises(ConfigError, match=r"^qdot: expected 6 finite numbers, got shape \(6,\)"):
        robot.step_motion_into(q, np.full(6, np.inf), 0.01, R, p)
    with pytest.raises(ConfigError, match=r"^q: .*got shape \(6,\)"):  # q's error first
        robot.step_motion(np.full(6, np.nan), np.zeros(3), 0.01)


def test_condition_number_and_inverse_loops_match_lapack() -> None:
    """body_jacobian's loops (one-sided Jacobi, LU by columns) against numpy's LAPACK, on
    random matrices up to cond 1e8 and on the hexapod's J_a along a walk."""
    from qpucm.kernels.hexapod import condition_number6, inverse6

    rng = np.random.default_rng(11)
    out = np.empty((6, 6))
    for k in range(300):
        U, _ = np.linalg.qr(rng.standard_normal((6, 6)))
        V, _ = np.linalg.qr(rng.standard_normal((6, 6)))
        sigma = np.logspace(0, -(k % 9), 6) * rng.uniform(0.1, 10.0)
        A = (U * sigma) @ V.T
        cond = np.linalg.cond(A)  # both lose ~cond * eps of sigma_min to rounding
        assert condition_number6(A) == pytest.approx(cond, rel=max(1e-12, 1e-14 * cond))
        assert inverse6(A, out)
        ref = np.linalg.inv(A)
        assert np.abs(out - ref).max() <= 1e-15 * np.linalg.cond(A) * np.abs(ref).max() * 10
    singular = rng.standard_normal((6, 6))
    singular[:, 3] = 0.0
    assert condition_number6(singular) == np.inf
    assert not inverse6(np.zeros((6, 6)), out)


def _eliminate(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A^-1 b by Gaussian elimination with partial pivoting that carries b along (solve6 as
    it was before it factored once), in plain Python: the floats to keep."""
    LU, x = A.astype(float).copy(), b.astype(float).copy()
    for k in range(6):
        piv, big = k, abs(LU[k, k])
        for i in range(k + 1, 6):
            if abs(LU[i, k]) > big:
                piv, big = i, abs(LU[i, k])
        LU[[k, piv]], x[[k, piv]] = LU[[piv, k]], x[[piv, k]]
        for i in range(k + 1, 6):
            f = LU[i, k] / LU[k, k]
            for j in range(k + 1, 6):
                LU[i, j] -= f * LU[k, j]
            x[i] -= f * x[k]
    for k in range(5, -1, -1):
        s = x[k]
        for j in range(k + 1, 6):
            s -= LU[k, j] * x[j]
        x[k] = s / LU[k, k]
    return x


def test_solve6_and_inverse6_keep_the_floats_of_carrying_the_right_hand_side() -> None:
    """Both factor once and replay the factors on a right-hand side: the same floats, bit for
    bit, as the elimination that carries it along, pivoting rows included."""
    from qpucm.kernels.hexapod import inverse6, solve6

    rng = np.random.default_rng(5)
    out, x, LU = np.empty((6, 6)), np.empty(6), np.empty((6, 6))
    for k in range(200):
        A = rng.standard_normal((6, 6)) * np.logspace(0, -(k % 7), 6)
        b = rng.standard_normal(6)
        assert solve6(A, b, x, LU)
        assert np.array_equal(x, _eliminate(A, b))
        assert inverse6(A, out)
        for j in range(6):
            assert np.array_equal(out[:, j], _eliminate(A, np.eye(6)[j]))
