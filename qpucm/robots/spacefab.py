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

The kinematics run in numba kernels (:mod:`qpucm.kernels.hexapod`); the caches and warm
starts live in one packed state vector (:mod:`qpucm.kernels.hexapod_state`), so each call
is one kernel call. :meth:`SpaceFab.fk_jacobian_into` and :meth:`SpaceFab.step_motion_into`
are the entry points of a compiled control step: they write into the caller's arrays.

The geometry and its parameter file are in :mod:`qpucm.robots.spacefab_geometry`
(:class:`HexapodGeometry`, re-exported here), the reach study in
:mod:`qpucm.robots.spacefab_reach`.
"""

from __future__ import annotations

import numpy as np

from qpucm.exceptions import ConfigError, GeometryError, UnreachablePose
from qpucm.geometry.se3 import Array, Pose
from qpucm.kernels import hexapod as hk
from qpucm.kernels import hexapod_state as hs
from qpucm.kernels.hexapod import FK_TOL_M, LEG_SINGULARITY_MIN
from qpucm.robots.base import (
    JointLimits,
    Robot,
    WorkspaceLimits,
    finite_vector,
    integrate_vectors,
)
from qpucm.robots.spacefab_geometry import HexapodGeometry

__all__ = ["COND_MAX", "FK_TOL_M", "LEG_SINGULARITY_MIN", "HexapodGeometry", "SpaceFab"]


#: Largest condition number of J_a (SI units: m/s per m/s and m/s per rad/s) accepted by
#: :meth:`SpaceFab.jacobian`; above it the pose is treated as singular. The default
#: geometry stays below ~60 over the SF-3000 BS workspace (see robots/spacefab/README.md).
#: Read at every call (tests lower it).
COND_MAX = 1e4

_F64 = np.dtype(np.float64)


def _legs(geo: HexapodGeometry) -> Array:
    """The legs packed for the kernels, (3, 12): R_i, a_i in R_e; stage centre, u_i in B;
    L_i; branch (see :mod:`qpucm.kernels.hexapod`)."""
    inv = geo.mount.inverse()
    legs = np.empty((3, 12))
    for i in range(3):
        legs[i, 0:3] = inv.act(geo.revolute_point(i))
        legs[i, 3:6] = inv.R @ geo.revolute_axis(i)
        legs[i, 6:8] = geo.stage_centre(i)[:2]
        legs[i, 8:10] = geo.stage_axes(i)[0][:2]
        legs[i, 10] = geo.strut_length_m[i]
        legs[i, 11] = geo.branch[i]
    return legs


def _kernel_ready(q: object) -> bool:
    """Whether ``q`` can go to a kernel as it is: a float64 (6,) C-contiguous writeable array
    (numba would compile another version for any other layout or a read-only array)."""
    return type(q) is np.ndarray and q.dtype is _F64 and q.shape == (6,) and q.flags.carray


def _pose_arrays(pose: Pose) -> tuple[Array, Array]:
    """``(R (3, 3), p (3,))`` of ``pose`` as C-contiguous writeable float64 (kernel inputs)."""
    R = np.asarray(pose.R, dtype=float)
    p = np.asarray(pose.p, dtype=float)
    if R.shape != (3, 3) or p.shape != (3,):
        raise ConfigError("pose", f"expected R (3, 3) and p (3,), got {R.shape} and {p.shape}")
    return (R if R.flags.carray else R.copy()), (p if p.flags.carray else p.copy())


def _store_pose(st: Array, off: int, pose: Pose) -> None:
    st[off : off + 9] = np.asarray(pose.R, dtype=float).ravel()
    st[off + 9 : off + 12] = pose.p


def warm_up() -> None:
    """Load (or, the first time, compile) the kernels of :class:`SpaceFab` now: numba's
    first call in a process costs ~1 s even from the cache, which a server should not
    spend on its first request."""
    robot = SpaceFab()
    q = robot.home()
    R, p, J = np.empty((3, 3)), np.empty(3), np.empty((6, 6))
    robot.fk_jacobian_into(q, R, p, J)
    robot.step_motion_into(q, q, 0.01, R, p)
    robot.inverse(robot.forward(q))
    robot.actuator_jacobian(robot.forward(q))
    robot.jacobian(q + 1e-4)


class SpaceFab(Robot):
    """The SpaceFAB hexapod behind the :class:`Robot` interface (see the module docstring).

    Args:
        geometry: the hexapod's geometry; default :meth:`HexapodGeometry.load()`.
    """

    name = "spacefab"
    nq = 6
    nv = 6
    #: :meth:`jacobian` refuses cond(J_a) > COND_MAX and returns J = inv(J_a) of a finite
    #: J_a: J is finite with the same condition number, far below the monitor's 1e9.
    jacobian_conditioned = True

    def __init__(self, geometry: HexapodGeometry | None = None) -> None:
        self.geometry = geometry if geometry is not None else HexapodGeometry.load()
        self._legs = _legs(self.geometry)
        geo = self.geometry
        self.home_in_base = Pose(np.eye(3), np.array([0.0, 0.0, geo.home_height_m])) * geo.mount
        self._stroke = np.array([s for pair in geo.stroke_m for s in pair])
        self._speed = np.array([s for pair in geo.speed_m_s for s in pair])
        self._limits: JointLimits | None = None
        # warm start, caches and the last step_motion, packed (see kernels.hexapod_state)
        self._st = np.zeros(hs.SIZE)
        _store_pose(self._st, hs.HOME, self.home_in_base)
        _store_pose(self._st, hs.WARM, self.home_in_base)
        self._fk_Ja = self._st[hs.FK_JA : hs.FK_JA + 36].reshape(6, 6)  # views into _st
        self._scratch_R, self._scratch_p = np.empty((3, 3)), np.empty(3)
        self.place_base(Pose.identity())

    @property
    def legs(self) -> np.ndarray:
        """The legs' geometry as the hexapod kernels read it (:func:`_legs`), base frame,
        m; shared with the compiled step, not a copy."""
        return self._legs

    @property
    def kernel_state(self) -> np.ndarray:
        """The packed warm start, caches and last step motion (:mod:`qpucm.kernels.
        hexapod_state`, (SIZE,)); the compiled step's kernels read and write it in place."""
        return self._st

    # ---- placement -------------------------------------------------------------------
    @property
    def base_pose(self) -> Pose:
        """``world <- B``."""
        return self._T_wb

    def place_base(self, world_from_base: Pose) -> None:
        """Set ``world <- B`` directly (empties the caches and forgets the last motion)."""
        self._T_wb = Pose(np.array(world_from_base.R, float), np.array(world_from_base.p, float))
        _store_pose(self._st, hs.WB, self._T_wb)
        _store_pose(self._st, hs.BW, self._T_wb.inverse())
        for key in (hs.FK_KEY, hs.JAC_KEY, hs.LM_KEY):
            self._st[key : key + 6] = np.nan
        self._st[hs.SECOND : hs.SECOND + 6] = 0.0

    def place(self, home_pose: Pose) -> None:
        self.place_base(home_pose * self.home_in_base.inverse())

    # ---- kinematics --------------------------------------------------------------------
    def ik_and_jacobian(self, pose: Pose, jacobian: bool = True) -> tuple[list[float], list | None]:
        """Closed-form IK (and J_a) at ``pose`` (world <- R_e).

        Returns:
            ``(q, rows)``: the 6 actuator positions (m, list) and, when ``jacobian``, the
            6 rows of J_a (tuples of 6 floats, actuator m/s per body-twist component of R_e).

        Raises:
            UnreachablePose: a strut cannot reach its stage plane.
            GeometryError: a leg is at its serial singularity (strut vertical).
        """
        q, Ja = self._ik(pose, jacobian)
        return q.tolist(), ([tuple(row) for row in Ja.tolist()] if jacobian else None)

    def _ik(self, pose: Pose, jacobian: bool) -> tuple[Array, Array]:
        R, p = _pose_arrays(pose)
        q, Ja = np.empty(6), np.empty((6, 6))
        status = hs.ik_world(self._legs, self._st, R, p, q, Ja, bool(jacobian))
        if status != hk.OK:
            self._raise_leg(status - hs.LEG_ERROR)
        return q, Ja

    def _raise_leg(self, status: int) -> None:
        leg, kind = divmod(status, hk.LEG_STRIDE)
        if kind == hk.LEG_VERTICAL_AXIS:
            raise GeometryError("a revolute axis is vertical: the leg plane misses the stage plane")
        if kind == hk.LEG_UNREACHABLE:
            L = float(self._legs[leg, 10])
            raise UnreachablePose(f"strut of length {L:.6g} m cannot reach the stage plane")
        raise GeometryError(
            f"leg singularity: strut almost vertical (|det M|/(|a_h| L) = "
            f"{float(self._st[hs.DIAG]):.2e} < {LEG_SINGULARITY_MIN:g})"
        )

    def inverse(
        self, pose: Pose, q_guess: Array | None = None, *, within_strokes: bool = True
    ) -> Array:
        """Actuator positions (6,) in m for ``pose`` (world <- R_e), on the configured
        assembly branch (``q_guess`` is not needed: the IK is closed form).

        Raises:
            UnreachablePose: no solution, or (``within_strokes``) an actuator beyond its stroke.
        """
        q = self._ik(pose, False)[0]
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
            return self._ik(q_or_pose, True)[1]
        q = self._q_arg(q_or_pose, "q")
        self._check(hs.fk_world(self._legs, q, self._st, self._scratch_R, self._scratch_p), q)
        return self._fk_Ja.copy()

    def condition_number(self, q_or_pose: Array | Pose) -> float:
        """2-norm condition number of J_a in SI units (see :data:`COND_MAX`)."""
        return float(np.linalg.cond(self.actuator_jacobian(q_or_pose)))

    def jacobian(self, q: Array) -> Array:
        """Body Jacobian (6, 6) = ``inv(J_a)``: ``xi_e = J @ qdot``, twist in R_e.

        The last one is cached (the controller and :meth:`step_motion` ask at the same q).

        Raises:
            GeometryError: cond(J_a) > :data:`COND_MAX` (a parallel singularity), or as
                :meth:`forward`.
        """
        q = self._q_arg(q, "q")
        J = np.empty((6, 6))
        self._check(hs.jacobian(self._legs, q, self._st, J, COND_MAX), q)
        return J

    def forward(self, q: Array) -> Pose:
        """Pose ``world <- R_e`` (warm-started Newton on the IK, residual < FK_TOL_M; the
        last one is cached by the bytes of q).

        Raises:
            GeometryError: Newton did not converge (q outside the assembly).
        """
        q = self._q_arg(q, "q")
        R, p = np.empty((3, 3)), np.empty(3)
        self._check(hs.fk_world(self._legs, q, self._st, R, p), q)
        return Pose(R, p)

    def fk_jacobian_into(self, q: Array, R_out: Array, p_out: Array, J_out: Array) -> None:
        """:meth:`forward` then :meth:`jacobian` at ``q`` (6,), in one kernel call, into the
        caller's float64 C-contiguous arrays: ``world <- R_e`` as R_out (3, 3), p_out (3,)
        (m) and the body Jacobian J_out (6, 6). Same caches, state and exceptions."""
        q = self._q_arg(q, "q")
        self._check(hs.fk_jacobian(self._legs, q, self._st, R_out, p_out, J_out, COND_MAX), q)

    def integrate(self, q: Array, qdot: Array, dt: float) -> Array:
        return integrate_vectors(q, qdot, dt, 6)

    def step_motion(self, q: Array, qdot: Array, dt: float) -> Pose:
        """``forward(q)^-1 * forward(q + dt qdot)``: R_e now <- R_e after one period.

        Instead of a cold Newton FK, a chord iteration with the Jacobian J at ``q`` held
        fixed: only closed-form IK (no J_a) per iteration. It starts from ``exp(J dt qdot)``
        plus the second-order part of the previous step's motion (it changes little from
        step to step), or, when the QP asks again from the same ``q``, from the last answer
        moved by the difference. Over one period J changes by ~1e-4 relative, so it meets
        the FK's own tolerance (every actuator within :data:`FK_TOL_M`) in 1-2 iterations;
        if not, the full Newton FK decides. The pose found is the next FK's warm start.

        Raises:
            GeometryError: as :meth:`forward` and :meth:`jacobian`.
        """
        R, p = np.empty((3, 3)), np.empty(3)
        self.step_motion_into(q, qdot, dt, R, p)
        return Pose(R, p)

    def step_motion_into(
        self,
        q: Array,
        qdot: Array,
        dt: float,
        R_out: Array,
        p_out: Array,
        now: tuple[Array, Array] | None = None,
    ) -> None:
        """:meth:`step_motion` into the caller's float64 C-contiguous R_out (3, 3) and
        p_out (3,) (R_e now <- R_e after the step, m), in one kernel call (``now`` is not
        needed: the kernel's cache holds the pose at q)."""
        if not _kernel_ready(qdot):
            self._check_q(q, "q")  # q's errors first, as before
        q = self._q_arg(q, "q")
        qdot = self._q_arg(qdot, "qdot")
        dt = float(dt)
        status = hs.step_motion(self._legs, q, qdot, dt, self._st, R_out, p_out, COND_MAX)
        if status == hs.FK_FAILED_NEXT:
            self._check(hs.FK_FAILED, q + dt * qdot)
        self._check(status, q)

    def _check(self, status: int, q: Array) -> None:
        """Raise the exception of a kernel's ``status`` (at configuration ``q``)."""
        if status == hk.OK:
            return
        if status in (hs.BAD_Q, hs.BAD_QDOT):
            field = "q" if status == hs.BAD_Q else "qdot"
            raise ConfigError(field, f"expected 6 finite numbers, got shape {q.shape}")
        if status == hs.SINGULAR:
            cond = float(self._st[hs.DIAG])
            raise GeometryError(f"near-singular hexapod: cond(J_a) = {cond:.3g} > {COND_MAX:g}")
        raise GeometryError(f"forward kinematics did not converge for q = {q.tolist()} m")

    def _q_arg(self, q: Array, field: str) -> Array:
        """``q`` (6,) as a kernel argument: itself when it is already a float64 C-contiguous
        writeable array (the kernel checks that it is finite), else :meth:`_check_q`'s copy."""
        if _kernel_ready(q):
            return q
        return np.array(self._check_q(q, field))

    def _check_q(self, q: Array, field: str) -> Array:
        return finite_vector(q, 6, field)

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
