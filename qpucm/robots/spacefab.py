"""The PI SpaceFAB SF-3000 BS: an analytic runtime model of a 3-PPSR hexapod.

Topology (one leg, base to platform): an XY pair of prismatic actuators (the stage) moves
the centre ``S_i`` of a spherical joint in the base plane; a strut of fixed length ``L_i``
joins ``S_i`` to a revolute joint at ``R_i`` on the platform, whose axis ``a_i`` is fixed
in the platform and perpendicular to the strut. Each leg imposes two scalar constraints::

    (S_i - R_i) . a_i = 0            (the strut stays in the plane normal to a_i)
    |S_i - R_i|^2     = L_i^2        (fixed strut length)

Frames: the base frame B (z up, the stage plane is z = 0), the platform frame P (origin at
the platform centre in the plane of the revolute points, parallel to B at home), and the
end-effector frame R_e (the tool mount ``P <- R_e``; by default at the platform centre with
R_e's +y along -z_P, so that a tool mounted along +y points down). ``world <- B`` is set by
:meth:`SpaceFab.place`.

Configuration ``q`` (6,) = actuator positions (m) from mid-stroke, ordered
``(x_0, y_0, x_1, y_1, x_2, y_2)``; ``x_i`` along the leg's stage axis ``u_i`` and ``y_i``
along ``v_i = e_z x u_i``. Twists are body twists of R_e, ``(v, omega)`` in R_e.

The hot path (:meth:`SpaceFab.ik_and_jacobian`) is scalar Python on purpose: numpy's
per-call overhead on 3-vectors costs ~8x more than the arithmetic.

The geometry and its parameter file are in :mod:`qpucm.robots.spacefab_geometry`
(:class:`HexapodGeometry`, re-exported here), the reach study in
:mod:`qpucm.robots.spacefab_reach`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from qpucm.exceptions import ConfigError, GeometryError, UnreachablePose
from qpucm.geometry.se3 import Array, Pose, se3_exp_floats
from qpucm.robots.base import JointLimits, Robot, WorkspaceLimits
from qpucm.robots.spacefab_geometry import HexapodGeometry

__all__ = ["COND_MAX", "FK_TOL_M", "LEG_SINGULARITY_MIN", "HexapodGeometry", "SpaceFab"]


#: Below this value of sin(angle between a strut and the stage normal, measured in the
#: stage plane) a leg is at a serial singularity (strut vertical, both IK branches meet).
LEG_SINGULARITY_MIN = 1e-3
#: Largest condition number of J_a (SI units: m/s per m/s and m/s per rad/s) accepted by
#: :meth:`SpaceFab.jacobian`; above it the pose is treated as singular. The default
#: geometry stays below ~60 over the SF-3000 BS workspace (see robots/spacefab/README.md).
COND_MAX = 1e4
#: Forward kinematics stops when every actuator residual is below this (m).
FK_TOL_M = 1e-14
_FK_MAX_IT = 30
#: Iterations of :meth:`SpaceFab.step_motion` before it falls back to the full Newton FK.
_CHORD_MAX_IT = 6


class _Leg(NamedTuple):
    """Scalars of one leg for the hot path (R_e-frame joint data, B-frame stage data)."""

    rx: float  # R_i in R_e, m
    ry: float
    rz: float
    ax: float  # a_i in R_e, unit
    ay: float
    az: float
    cx: float  # stage centre in B, m
    cy: float
    ux: float  # x-actuator axis in B (v = e_z x u)
    uy: float
    L: float  # strut length, m
    branch: int


def _legs(geo: HexapodGeometry) -> tuple[_Leg, ...]:
    inv = geo.mount.inverse()
    legs = []
    for i in range(3):
        r = inv.act(geo.revolute_point(i))
        a = inv.R @ geo.revolute_axis(i)
        c = geo.stage_centre(i)
        u, _ = geo.stage_axes(i)
        legs.append(
            _Leg(
                float(r[0]),
                float(r[1]),
                float(r[2]),
                float(a[0]),
                float(a[1]),
                float(a[2]),
                float(c[0]),
                float(c[1]),
                float(u[0]),
                float(u[1]),
                geo.strut_length_m[i],
                geo.branch[i],
            )
        )
    return tuple(legs)


def _leg_solve(leg: _Leg, R: list[float], p: list[float], jac: bool) -> tuple[float, ...]:
    """IK of one leg at ``B <- R_e = (R, p)`` (R row-major, 9 floats; p 3 floats, m).

    Returns ``(x, y)`` (m), followed when ``jac`` by the two rows (6 floats each) of J_a.
    """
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
    # M (2, 2): actuator directions u, v against the constraint normals a and d = S - R (B).
    dbx, dby, dbz = Sx - X, Sy - Y, -Z
    m11 = Ax * ux + Ay * uy
    m12 = Ay * ux - Ax * uy
    m21 = dbx * ux + dby * uy
    m22 = dby * ux - dbx * uy
    det = m11 * m22 - m12 * m21
    if abs(det) < LEG_SINGULARITY_MIN * n * L:
        raise GeometryError(
            f"leg singularity: strut almost vertical (|det M|/(|a_h| L) = {abs(det) / (n * L):.2e}"
            f" < {LEG_SINGULARITY_MIN:g})"
        )
    # d and s = S - O_e in R_e; rows [(a, s x a); (d, s x d)] (wrench lines through S).
    sbx, sby, sbz = Sx - p[0], Sy - p[1], -p[2]
    dx = R[0] * dbx + R[3] * dby + R[6] * dbz
    dy = R[1] * dbx + R[4] * dby + R[7] * dbz
    dz = R[2] * dbx + R[5] * dby + R[8] * dbz
    sx = R[0] * sbx + R[3] * sby + R[6] * sbz
    sy = R[1] * sbx + R[4] * sby + R[7] * sbz
    sz = R[2] * sbx + R[5] * sby + R[8] * sbz
    wa1, wa2, wa3 = sy * az - sz * ay, sz * ax - sx * az, sx * ay - sy * ax
    wd1, wd2, wd3 = sy * dz - sz * dy, sz * dx - sx * dz, sx * dy - sy * dx
    i = 1.0 / det
    p1, q1 = m22 * i, -m12 * i  # x row = p1 * row_a + q1 * row_d
    p2, q2 = -m21 * i, m11 * i  # y row
    return (
        x,
        y,
        p1 * ax + q1 * dx,
        p1 * ay + q1 * dy,
        p1 * az + q1 * dz,
        p1 * wa1 + q1 * wd1,
        p1 * wa2 + q1 * wd2,
        p1 * wa3 + q1 * wd3,
        p2 * ax + q2 * dx,
        p2 * ay + q2 * dy,
        p2 * az + q2 * dz,
        p2 * wa1 + q2 * wd1,
        p2 * wa2 + q2 * wd2,
        p2 * wa3 + q2 * wd3,
    )


def _pose_floats(pose: Pose) -> tuple[list[float], list[float]]:
    R = np.asarray(pose.R, dtype=float)
    p = np.asarray(pose.p, dtype=float)
    if R.shape != (3, 3) or p.shape != (3,):
        raise ConfigError("pose", f"expected R (3, 3) and p (3,), got {R.shape} and {p.shape}")
    return R.ravel().tolist(), p.tolist()


def _compose(
    Ra: list[float], pa: list[float], Rb: list[float], pb: list[float]
) -> tuple[list[float], list[float]]:
    """``(Ra, pa) * (Rb, pb)`` on row-major float lists (rotation 9, translation 3)."""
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


class SpaceFab(Robot):
    """The SpaceFAB hexapod behind the :class:`Robot` interface (see the module docstring).

    Args:
        geometry: the hexapod's geometry; default :meth:`HexapodGeometry.load()`.
    """

    name = "spacefab"
    nq = 6
    nv = 6

    def __init__(self, geometry: HexapodGeometry | None = None) -> None:
        self.geometry = geometry if geometry is not None else HexapodGeometry.load()
        self._legs = _legs(self.geometry)
        geo = self.geometry
        self.home_in_base = Pose(np.eye(3), np.array([0.0, 0.0, geo.home_height_m])) * geo.mount
        self._stroke = np.array([s for pair in geo.stroke_m for s in pair])
        self._speed = np.array([s for pair in geo.speed_m_s for s in pair])
        self._warm = self.home_in_base
        self._cache: tuple[bytes, Pose, Array] | None = None
        self._limits: JointLimits | None = None
        self._jac: tuple[bytes, Array] | None = None  # body Jacobian at the last q asked
        # the last step_motion: (q bytes, the IK of the pose found, B <- R_e after the step)
        self._last_motion: tuple[bytes, Array, tuple[list[float], list[float]]] | None = None
        self._second_order = np.zeros(6)  # step_motion's last correction of exp(J dq), twist
        self.place_base(Pose.identity())

    # ---- placement -------------------------------------------------------------------
    @property
    def base_pose(self) -> Pose:
        """``world <- B``."""
        return self._T_wb

    def place_base(self, world_from_base: Pose) -> None:
        """Set ``world <- B`` directly."""
        self._T_wb = Pose(np.array(world_from_base.R, float), np.array(world_from_base.p, float))
        self._bw = _pose_floats(self._T_wb.inverse())
        self._cache = None
        self._jac = None
        self._last_motion = None
        self._second_order = np.zeros(6)

    def place(self, home_pose: Pose) -> None:
        self.place_base(home_pose * self.home_in_base.inverse())

    # ---- kinematics --------------------------------------------------------------------
    def ik_and_jacobian(self, pose: Pose, jacobian: bool = True) -> tuple[list[float], list | None]:
        """Closed-form IK (and J_a) at ``pose`` (world <- R_e), the hot path.

        Returns:
            ``(q, rows)``: the 6 actuator positions (m, list) and, when ``jacobian``, the
            6 rows of J_a (each 6 floats, actuator m/s per body-twist component of R_e).

        Raises:
            UnreachablePose: a strut cannot reach its stage plane.
            GeometryError: a leg is at its serial singularity (strut vertical).
        """
        R, p = _compose(*self._bw, *_pose_floats(pose))
        return self._solve_base(R, p, jacobian)

    def _solve_base(
        self, R: list[float], p: list[float], jac: bool
    ) -> tuple[list[float], list | None]:
        q: list[float] = []
        rows: list[tuple[float, ...]] = []
        for leg in self._legs:
            out = _leg_solve(leg, R, p, jac)
            q.append(out[0])
            q.append(out[1])
            if jac:
                rows.append(out[2:8])
                rows.append(out[8:14])
        return q, (rows if jac else None)

    def inverse(
        self, pose: Pose, q_guess: Array | None = None, *, within_strokes: bool = True
    ) -> Array:
        """Actuator positions (6,) in m for ``pose`` (world <- R_e), on the configured
        assembly branch (``q_guess`` is not needed: the IK is closed form).

        Raises:
            UnreachablePose: no solution, or (``within_strokes``) an actuator beyond its stroke.
        """
        q = np.array(self.ik_and_jacobian(pose, jacobian=False)[0])
        if within_strokes:
            over = np.abs(q) - 0.5 * self._stroke
            j = int(np.argmax(over))
            if over[j] > 1e-12:
                raise UnreachablePose(
                    f"actuator {j} at {q[j] * 1e3:.4f} mm beyond its stroke "
                    f"+-{self._stroke[j] * 500:.4f} mm"
                )
        return q

    def actuator_jacobian(self, q_or_pose: Array | Pose) -> Array:
        """J_a (6, 6): actuator rates (m/s) = ``J_a @ xi_e``, ``xi_e = (v, omega)`` the body
        twist of R_e in R_e. Accepts a configuration (6,) or a pose (world <- R_e)."""
        if isinstance(q_or_pose, Pose):
            return np.array(self.ik_and_jacobian(q_or_pose)[1])
        return self._fk_cached(self._check_q(q_or_pose, "q"))[1].copy()

    def condition_number(self, q_or_pose: Array | Pose) -> float:
        """2-norm condition number of J_a in SI units (see :data:`COND_MAX`)."""
        return float(np.linalg.cond(self.actuator_jacobian(q_or_pose)))

    def jacobian(self, q: Array) -> Array:
        """Body Jacobian (6, 6) = ``inv(J_a)``: ``xi_e = J @ qdot``, twist in R_e.

        The last one is cached (the controller and :meth:`step_motion` ask at the same q).

        Raises:
            GeometryError: cond(J_a) > :data:`COND_MAX` (a parallel singularity).
        """
        q = self._check_q(q, "q")
        key = q.tobytes()
        if self._jac is None or self._jac[0] != key:
            Ja = self._fk_cached(q)[1]
            s = np.linalg.svd(Ja, compute_uv=False)
            if s[-1] <= 0.0 or s[0] / s[-1] > COND_MAX:
                cond = s[0] / s[-1] if s[-1] > 0.0 else math.inf
                raise GeometryError(f"near-singular hexapod: cond(J_a) = {cond:.3g} > {COND_MAX:g}")
            self._jac = (key, np.linalg.inv(Ja))
        return self._jac[1].copy()

    def forward(self, q: Array) -> Pose:
        """Pose ``world <- R_e`` (warm-started Newton on the IK, residual < FK_TOL_M).

        Raises:
            GeometryError: Newton did not converge (q outside the assembly).
        """
        return self._T_wb * self._fk_cached(self._check_q(q, "q"))[0]

    def _fk_cached(self, q: Array) -> tuple[Pose, Array]:
        key = q.tobytes()
        if self._cache is None or self._cache[0] != key:
            T, Ja = self._fk_base(q)
            self._cache = (key, T, Ja)
        return self._cache[1], self._cache[2]

    def _fk_base(self, q: Array) -> tuple[Pose, Array]:
        for start in (self._warm, self.home_in_base):
            found = self._newton(q, start)
            if found is not None:
                self._warm = found[0]
                return found
        raise GeometryError(f"forward kinematics did not converge for q = {q.tolist()} m")

    def _newton(self, q: Array, T: Pose) -> tuple[Pose, Array] | None:
        for _ in range(_FK_MAX_IT):
            R, p = _pose_floats(T)
            try:
                qk, rows = self._solve_base(R, p, True)
            except (UnreachablePose, GeometryError):
                return None
            Ja = np.array(rows)
            r = q - np.array(qk)
            if float(np.max(np.abs(r))) < FK_TOL_M:
                return T, Ja
            try:
                xi = np.linalg.solve(Ja, r)
            except np.linalg.LinAlgError:
                return None
            step = max(float(np.linalg.norm(xi[:3])) / 0.02, float(np.linalg.norm(xi[3:])) / 0.2)
            T = T.moved(xi, 1.0 / max(1.0, step))
        return None

    def integrate(self, q: Array, qdot: Array, dt: float) -> Array:
        return self._check_q(q, "q") + dt * self._check_q(qdot, "qdot")

    def step_motion(self, q: Array, qdot: Array, dt: float) -> Pose:
        """``forward(q)^-1 * forward(q + dt qdot)``: R_e now <- R_e after one period.

        Instead of a cold Newton FK, a chord iteration with the Jacobian J at ``q`` held
        fixed: only closed-form IK (no J_a) per iteration. It starts from ``exp(J dt qdot)``
        plus the second-order part of the previous step's motion (it changes little from
        step to step), or, when the QP asks again from the same ``q``, from the last answer
        moved by the difference. Over one period J changes by ~1e-4 relative, so it meets
        the FK's own tolerance (every actuator within :data:`FK_TOL_M`) in 1-2 iterations;
        if not, the full Newton FK decides.

        Raises:
            GeometryError: as :meth:`forward` and :meth:`jacobian`.
        """
        q = self._check_q(q, "q")
        q1 = q + dt * self._check_q(qdot, "qdot")
        key = q.tobytes()
        T0 = self._fk_cached(q)[0]
        J = self.jacobian(q)
        last = self._last_motion
        if last is not None and last[0] == key:
            # a correction of the QP asks again from the same q, a little elsewhere
            T1, _, q_at = self._chord(q1, last[2], J @ (q1 - last[1]), J)
        else:
            guess = self._second_order
            T1, fix, q_at = self._chord(q1, _pose_floats(T0), J @ (q1 - q) + guess, J)
            self._second_order = np.zeros(6) if fix is None else guess + fix
        self._last_motion = (key, q_at, T1)
        pose = Pose(np.array(T1[0]).reshape(3, 3), np.array(T1[1]))
        self._warm = pose  # the drive will most likely go there next
        return T0.inverse() * pose

    def _chord(
        self, q1: Array, start: tuple[list[float], list[float]], xi: Array, J: Array
    ) -> tuple[tuple[list[float], list[float]], Array | None, Array]:
        """``B <- R_e`` at ``q1`` (6,) as floats (R row-major, p) by chord iterations from
        ``start`` moved by the body twist ``xi`` (6,), with the body Jacobian ``J`` held
        fixed, to :data:`FK_TOL_M`; the full Newton FK if they stall. Also returns the sum
        of the corrections (6,) the iterations added to ``xi`` (None after a fallback), and
        the actuator positions (6,) of the pose found (``q1`` to within the tolerance)."""
        target = q1.tolist()
        T = _compose(*start, *se3_exp_floats(xi.tolist()))
        fix = np.zeros(6)
        for _ in range(_CHORD_MAX_IT):
            try:
                qk = self._solve_base(*T, False)[0]
            except (UnreachablePose, GeometryError):
                break
            r = [a - b for a, b in zip(target, qk, strict=True)]
            if max(map(abs, r)) < FK_TOL_M:
                return T, fix, np.array(qk)
            step = J @ np.array(r)
            fix += step
            T = _compose(*T, *se3_exp_floats(step.tolist()))
        return _pose_floats(self._fk_base(q1)[0]), None, q1

    def _check_q(self, q: Array, field: str) -> Array:
        arr = np.asarray(q, dtype=float)
        # One finite sum means all six are finite: ~1 us instead of np.isfinite's ~5.
        if arr.shape != (6,) or not math.isfinite(float(arr.sum())):
            raise ConfigError(field, f"expected 6 finite numbers, got shape {arr.shape}")
        return arr

    # ---- limits ------------------------------------------------------------------------
    def home(self) -> Array:
        """Mid-stroke configuration (6,): all actuators at 0 m."""
        return np.zeros(6)

    def neutral(self) -> Array:
        return self.home()

    @property
    def limits(self) -> JointLimits:
        """Strokes ``+-stroke/2`` (m) and speeds (m/s), shape (6,) each (read-only: built
        once, the controller and the drive read them every step)."""
        if self._limits is None:
            half = 0.5 * self._stroke
            arrays = (-half, half.copy(), self._speed.copy())
            for a in arrays:
                a.flags.writeable = False
            self._limits = JointLimits(*arrays)
        return self._limits

    @property
    def workspace(self) -> WorkspaceLimits:
        """The SF-3000 BS travel half-ranges about the home pose, along R_e's home axes.

        The datasheet ranges are along the platform axes; they are mapped to R_e's axes
        with ``|R_pe|^T`` (exact for the default mount, which permutes the axes).
        """
        geo = self.geometry
        Rabs = np.abs(geo.mount.R.T)
        return WorkspaceLimits(
            home=self.forward(self.home()),
            translation_m=Rabs @ np.array(geo.workspace_translation_m),
            rotation_rad=Rabs @ np.array(geo.workspace_rotation_rad),
        )

    def platform_pose(self, q: Array) -> Pose:
        """``world <- P`` at configuration ``q`` (6,)."""
        return self.forward(q) * self.geometry.mount.inverse()
