"""A Franka Emika Panda arm (7 DOF) from ``example-robot-data``, holding the tool at R_e.

The URDF ships with the ``example-robot-data`` wheel (``cmeel.prefix/share/example-robot-data
/robots/panda_description``), so no network is needed. The two finger joints are locked
(removed) at 0, leaving nq = nv = 7. A frame ``R_e`` is added on the flange
(``panda_link8``) by the tool mount ``flange <- R_e``; by default R_e's +y axis is the
flange's +z axis (the tool sticks out of the flange), so with the home configuration the
tool points down (world -z). The base ``world <- panda_link0`` is set by :meth:`PandaArm.place`.
"""

from __future__ import annotations

import importlib.metadata
import math
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from qpucm.exceptions import ConfigError, UnreachablePose
from qpucm.geometry.se3 import Array, Pose
from qpucm.kernels import se3 as kse3
from qpucm.robots.base import JointLimits, Robot, finite_vector, integrate_vectors

#: Default mount ``flange <- R_e``: rotation of +90 deg about the flange x axis (y_e = z_f).
DEFAULT_MOUNT = Pose.from_rotvec(np.array([math.pi / 2, 0.0, 0.0]), np.zeros(3))
#: Home configuration (rad): elbow up, flange z axis pointing down.
HOME_Q = np.array([0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4])
FLANGE = "panda_link8"


def panda_description_dir() -> Path:
    """``panda_description`` folder shipped by the example-robot-data wheel.

    Raises:
        ConfigError: the package or its Panda files are missing.
    """
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as exc:
        raise ConfigError("robot", "panda needs `pip install example-robot-data`") from exc
    rel = "cmeel.prefix/share/example-robot-data/robots/panda_description"
    path = Path(str(dist.locate_file(rel)))
    if not (path / "urdf" / "panda.urdf").is_file():
        raise ConfigError("robot", f"example-robot-data has no Panda URDF under {path}")
    return path


def build_panda_model(mount: Pose = DEFAULT_MOUNT) -> tuple[pin.Model, int]:
    """The 7-DOF Panda (fingers locked at 0) with an ``R_e`` frame; returns (model, frame id)."""
    full = pin.buildModelFromUrdf(str(panda_description_dir() / "urdf" / "panda.urdf"))
    fingers = [j for j in range(1, full.njoints) if "finger" in full.names[j]]
    model = pin.buildReducedModel(full, fingers, pin.neutral(full))
    flange = model.getFrameId(FLANGE)
    frame = pin.Frame(
        "R_e",
        model.frames[flange].parentJoint,
        flange,
        model.frames[flange].placement * pin.SE3(np.asarray(mount.R), np.asarray(mount.p)),
        pin.FrameType.OP_FRAME,
    )
    return model, model.addFrame(frame)


class PandaArm(Robot):
    """The Panda behind the :class:`Robot` interface.

    Configuration ``q`` (7,) = joint angles (rad); ``qdot`` (7,) in rad/s. The body
    Jacobian is Pinocchio's LOCAL frame Jacobian of R_e: ``xi_e = J @ qdot``, (v, omega)
    in R_e.

    Args:
        mount: tool mount ``flange <- R_e`` (default: :data:`DEFAULT_MOUNT`).
    """

    name = "panda"
    nq = 7
    nv = 7
    joint_unit = "rad"

    def __init__(self, mount: Pose = DEFAULT_MOUNT) -> None:
        self.model, self.frame_id = build_panda_model(mount)
        self.data = self.model.createData()
        self._T_wb = Pose.identity()
        self._fk: list[list[Any]] = []  # the last forward(q)s: [q bytes, R, p, Pose | None]
        self._limits = JointLimits(
            self.model.lowerPositionLimit.copy(),
            self.model.upperPositionLimit.copy(),
            self.model.velocityLimit.copy(),
        )

    @property
    def base_pose(self) -> Pose:
        """``world <- panda_link0``."""
        return self._T_wb

    @property
    def limits(self) -> JointLimits:
        """Joint positions (rad) and speeds (rad/s) from the URDF, shape (7,) each."""
        return self._limits

    def home(self) -> Array:
        return HOME_Q.copy()

    def neutral(self) -> Array:
        return HOME_Q.copy()

    def place(self, home_pose: Pose) -> None:
        self._T_wb = Pose.identity()
        self._fk = []
        T = self.forward(self.home())
        self._T_wb = home_pose * T.inverse()
        self._fk = []

    def _check_q(self, q: Array, field: str = "q") -> Array:
        return finite_vector(q, 7, field)

    def _placement(self, q: Array) -> pin.SE3:
        """``panda_link0 <- R_e`` at ``q``: the joints' placements and R_e's alone (the
        floats of ``framesForwardKinematics``, which places every frame: 3.0 against
        1.5 us a call here)."""
        pin.forwardKinematics(self.model, self.data, q)
        return pin.updateFramePlacement(self.model, self.data, self.frame_id)

    def forward(self, q: Array) -> Pose:
        """Pose ``world <- R_e`` at ``q`` (7,). The last two are cached (the simulator, the
        controller and its predictions ask at q and at q after the step); their arrays are
        read-only."""
        q = self._check_q(q)
        key = q.tobytes()
        entry = self._cached_fk(key)
        if entry is None:
            T, R, p = self._T_wb, np.empty((3, 3)), np.empty(3)
            M = self._placement(q)
            kse3.place(T.R, T.p, M.rotation, M.translation, R, p)  # T_wb * M, numpy's floats
            entry = self._remember(key, R, p)
        if entry[3] is None:  # handed out from now on: read-only
            R, p = entry[1], entry[2]
            R.flags.writeable = False
            p.flags.writeable = False
            entry[3] = Pose(R, p)
        pose: Pose = entry[3]
        return pose

    def _remember(self, key: bytes, R: Array, p: Array) -> list[Any]:
        """Cache ``forward`` at the q whose bytes are ``key`` as (R, p); its Pose is made
        when :meth:`forward` hands it out (the controller's own calls copy R and p)."""
        entry = [key, R, p, None]
        self._fk = [entry, *self._fk[:1]]
        return entry

    def _cached_fk(self, key: bytes) -> list[Any] | None:
        for entry in self._fk:
            if entry[0] == key:
                return entry
        return None

    def jacobian(self, q: Array) -> Array:
        """Body Jacobian (6, 7): ``xi_e = J @ qdot``, (v, omega) in R_e (LOCAL)."""
        q = self._check_q(q)
        J = pin.computeFrameJacobian(self.model, self.data, q, self.frame_id, pin.LOCAL)
        return np.array(J)

    def integrate(self, q: Array, qdot: Array, dt: float) -> Array:
        return integrate_vectors(q, qdot, dt, 7)

    def fk_jacobian_into(self, q: Array, R: Array, p: Array, J: Array) -> None:
        """``forward(q)`` and ``jacobian(q)`` into ``R``, ``p``, ``J`` without Poses (the
        same operations as ``_T_wb * Pose(...)``, so the same values); the pose from
        :meth:`forward`'s cache when it holds q (the simulator asked at q just before)."""
        q = self._check_q(q)
        cached = self._cached_fk(q.tobytes())
        if cached is not None:
            R[:, :], p[:] = cached[1], cached[2]
        else:
            T, M = self._T_wb, self._placement(q)
            kse3.place(T.R, T.p, M.rotation, M.translation, R, p)  # the products in one call
        J[:, :] = pin.computeFrameJacobian(self.model, self.data, q, self.frame_id, pin.LOCAL)

    def step_motion_into(
        self,
        q: Array,
        qdot: Array,
        dt: float,
        dR: Array,
        dp: Array,
        now: tuple[Array, Array] | None = None,
    ) -> None:
        """``forward(q)^-1 * forward(q + dt qdot)`` into ``dR``, ``dp`` (R_e now <- after);
        ``now``: ``forward(q)`` as (R, p), from :meth:`fk_jacobian_into` (the same floats).
        ``forward(q + dt qdot)`` is cached: the drive moves the arm to that q (the same
        floats), where the next step asks for it."""
        if now is None:
            T0 = self.forward(q)
            now = (T0.R, T0.p)
        R0, p0 = now
        after = self.integrate(q, qdot, dt)
        M = self._placement(after)
        T, R1, p1 = self._T_wb, np.empty((3, 3)), np.empty(3)
        kse3.motion_to(R0, p0, T.R, T.p, M.rotation, M.translation, R1, p1, dR, dp)
        self._remember(after.tobytes(), R1, p1)

    def inverse(
        self,
        pose: Pose,
        q_guess: Array | None = None,
        *,
        tol: float = 1e-10,
        max_iter: int = 200,
        damping: float = 1e-6,
    ) -> Array:
        """Damped Newton IK from ``q_guess`` (default home), clipped to the joint limits.

        Converges when the body-twist error (m, rad) has norm below ``tol``.

        Raises:
            UnreachablePose: no convergence within ``max_iter`` iterations.
        """
        q = self.home() if q_guess is None else self._check_q(q_guess, "q_guess").copy()
        T_target = self._T_wb.inverse() * pose
        target = pin.SE3(np.asarray(T_target.R, float), np.asarray(T_target.p, float))
        lo, hi = self._limits.q_min, self._limits.q_max
        err = np.full(6, np.inf)
        for _ in range(max_iter):
            err = pin.log6(self._placement(q).actInv(target)).vector  # in R_e
            if float(np.linalg.norm(err)) < tol:
                return q
            J = pin.computeFrameJacobian(self.model, self.data, q, self.frame_id, pin.LOCAL)
            lam = damping + 1e-3 * float(err @ err)
            dq = J.T @ np.linalg.solve(J @ J.T + lam * np.eye(6), err)
            q = np.clip(q + _step_limited(dq, 0.5), lo, hi)
        raise UnreachablePose(f"panda IK did not converge (|error| = {np.linalg.norm(err):.3g})")


def _step_limited(dq: Array, max_norm: float) -> Array:
    n = float(np.linalg.norm(dq))
    return dq if n <= max_norm else dq * (max_norm / n)
