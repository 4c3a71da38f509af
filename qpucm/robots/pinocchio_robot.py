"""Any serial arm Pinocchio can load (a URDF file or an example-robot-data arm), holding the
tool at a frame ``R_e`` mounted on one of its frames.

The model is read from a URDF; the joints named in ``lock`` are removed (fixed at their
neutral value, e.g. a gripper's fingers). A frame ``R_e`` is added on the chosen frame by the
tool mount ``frame <- R_e``: R_e's +y axis is the tool axis, and by default it is the frame's
+z axis (:data:`DEFAULT_MOUNT`: the tool sticks out of the flange, as ``tool0`` of a UR or
``panda_link8`` of the Panda define it). Position and speed limits come from the URDF
(``lowerPositionLimit``, ``upperPositionLimit``, ``velocityLimit``) unless overridden per joint.
The base ``world <- model root`` is set by :meth:`PinocchioRobot.place`, which puts R_e at the
home configuration on the task (the scenarios' home pose).

Configuration ``q`` (nq,) and velocity ``qdot`` (nv,), nq == nv: revolute joints in rad,
prismatic joints in m (continuous and floating joints are refused: lock them).
"""

from __future__ import annotations

import importlib.metadata
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from qpucm.exceptions import ConfigError, UnreachablePose, quote
from qpucm.geometry.se3 import Array, Pose
from qpucm.kernels import se3 as kse3
from qpucm.robots.base import JointLimits, Robot, finite_vector, integrate_vectors

#: Default mount ``frame <- R_e``: +90 deg about the frame's x axis (R_e's y = the frame's z).
DEFAULT_MOUNT = Pose.from_rotvec(np.array([math.pi / 2, 0.0, 0.0]), np.zeros(3))

#: The folder of the example-robot-data wheel that holds its robots, inside the wheel.
ROBOTS_FOLDER = "cmeel.prefix/share/example-robot-data/robots"

#: Fixed-base arms of example-robot-data: ``{name: URDF path inside ROBOTS_FOLDER}``.
ARM_MODELS: dict[str, str] = {
    "panda": "panda_description/urdf/panda.urdf",
    "ur3": "ur_description/urdf/ur3_robot.urdf",
    "ur3_limited": "ur_description/urdf/ur3_joint_limited_robot.urdf",
    "ur5": "ur_description/urdf/ur5_robot.urdf",
    "ur5_limited": "ur_description/urdf/ur5_joint_limited_robot.urdf",
    "ur10": "ur_description/urdf/ur10_robot.urdf",
    "ur10_limited": "ur_description/urdf/ur10_joint_limited_robot.urdf",
    "xarm7": "xarm_description/urdf/xarm7.urdf",
    "z1": "z1_description/urdf/z1.urdf",
    "so100": "so_arm_description/urdf/so100.urdf",
    "so101": "so_arm_description/urdf/so101.urdf",
}

#: The largest URDF file read (bytes): a robot's description, not a data set.
MAX_URDF_BYTES = 20_000_000

#: A per-joint limit override in SI: (q_min, q_max, v_max), None keeping the model's value.
JointOverride = tuple[float | None, float | None, float | None]


def example_robots_dir() -> Path:
    """The ``robots`` folder of the installed example-robot-data wheel.

    Raises:
        ConfigError: example-robot-data is not installed.
    """
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as exc:
        raise ConfigError("robot", "needs `pip install example-robot-data`") from exc
    return Path(str(dist.locate_file(ROBOTS_FOLDER)))


def resolve_urdf(model: str | os.PathLike[str], field: str = "robot.model") -> Path:
    """The URDF file of ``model``: a name of :data:`ARM_MODELS` or a path to a ``.urdf`` file.

    Raises:
        ConfigError: an unknown name (listing the arms and the folder searched) or a missing
            file, naming ``field``.
    """
    text = os.fspath(model)
    if isinstance(model, str) and text in ARM_MODELS:
        path = example_robots_dir() / ARM_MODELS[text]
        if not path.is_file():
            raise ConfigError(field, f"example-robot-data has no {text} URDF at {path}")
        return path
    if not text.endswith(".urdf") and os.sep not in text and "/" not in text:
        raise ConfigError(
            field,
            f"{quote(text)} is not an example-robot-data arm; allowed: "
            f"{', '.join(ARM_MODELS)} (in {example_robots_dir()}), or a .urdf file",
        )
    path = Path(text)
    try:  # a NUL or a name too long is a missing file too
        size = path.stat().st_size if path.is_file() else -1
    except (OSError, ValueError):
        size = -1
    if size < 0:
        raise ConfigError(field, f"no URDF file {quote(text)} (a .urdf file or an arm name)")
    if size > MAX_URDF_BYTES:
        raise ConfigError(
            field, f"{quote(text)} has {size:,} bytes; a URDF may have {MAX_URDF_BYTES:,}"
        )
    return path


def _joint_ids(model: pin.Model, names: Sequence[str], field: str) -> list[int]:
    """Joint indices of ``names`` in ``model``; ConfigError naming ``field`` for a stranger."""
    known = [model.names[j] for j in range(1, model.njoints)]
    ids = []
    for name in names:
        if name not in known:
            raise ConfigError(field, f"{quote(name)} is not a joint; joints: {', '.join(known)}")
        ids.append(model.getJointId(name))
    return sorted(ids)


def build_model(
    urdf: Path, frame: str, mount: Pose, lock: Sequence[str], field: str
) -> tuple[pin.Model, int]:
    """The model of ``urdf`` without the ``lock`` joints, with R_e on ``frame`` at ``mount``
    (``frame <- R_e``); returns (model, R_e's frame id)."""
    try:
        full = pin.buildModelFromUrdf(str(urdf))
    except (RuntimeError, ValueError) as exc:
        raise ConfigError(f"{field}.model", f"Pinocchio cannot read {urdf}: {exc}") from exc
    try:
        model = pin.buildReducedModel(
            full, _joint_ids(full, lock, f"{field}.lock"), pin.neutral(full)
        )
    except (RuntimeError, ValueError) as exc:  # e.g. a link named as a locked joint
        raise ConfigError(f"{field}.lock", f"Pinocchio cannot lock {list(lock)}: {exc}") from exc
    if not model.existFrame(frame):
        frames = [f.name for f in model.frames if f.name != "universe"]
        raise ConfigError(
            f"{field}.frame",
            f"{quote(frame)} is not a frame of {urdf.name}; frames: {', '.join(frames)}",
        )
    multi = [model.names[j] for j in range(1, model.njoints) if model.joints[j].nq != 1]
    if multi or model.nv != model.njoints - 1:
        raise ConfigError(
            f"{field}.lock",
            f"{urdf.name} has joints that are not one revolute or prismatic axis "
            f"({', '.join(multi) or 'a floating base'}); lock them",
        )
    if model.nq == 0:
        raise ConfigError(f"{field}.model", f"{urdf.name} has no joint left to move")
    parent = model.getFrameId(frame)
    placement = model.frames[parent].placement * pin.SE3(np.asarray(mount.R), np.asarray(mount.p))
    added = pin.Frame(
        "R_e", model.frames[parent].parentJoint, parent, placement, pin.FrameType.OP_FRAME
    )
    return model, model.addFrame(added)


def _limits(model: pin.Model, overrides: Mapping[str, JointOverride], field: str) -> JointLimits:
    """The model's limits with ``overrides``; ConfigError when one is missing or inverted."""
    lo, hi = model.lowerPositionLimit.copy(), model.upperPositionLimit.copy()
    v = model.velocityLimit.copy()
    for name, (q_min, q_max, v_max) in overrides.items():
        k = model.joints[_joint_ids(model, [name], f"{field}.limits")[0]].idx_q
        lo[k] = lo[k] if q_min is None else q_min
        hi[k] = hi[k] if q_max is None else q_max
        v[k] = v[k] if v_max is None else v_max
    names = [model.names[j] for j in range(1, model.njoints)]
    for k, name in enumerate(names):
        if not (np.isfinite(lo[k]) and np.isfinite(hi[k]) and lo[k] < hi[k]):
            raise ConfigError(
                f"{field}.limits.{name}",
                f"needs finite position limits with min < max, got [{lo[k]:g}, {hi[k]:g}]",
            )
        if not (np.isfinite(v[k]) and v[k] > 0.0):
            raise ConfigError(f"{field}.limits.{name}", f"needs a speed limit > 0, got {v[k]:g}")
    return JointLimits(lo, hi, v)


class PinocchioRobot(Robot):
    """A Pinocchio arm behind the :class:`Robot` interface.

    The body Jacobian is Pinocchio's LOCAL frame Jacobian of R_e, shape (6, nv):
    ``xi_e = J @ qdot``, (v, omega) in R_e. The last two forward poses are cached (the
    simulator, the controller and its predictions ask at q and at q after the step).

    Args:
        model: an example-robot-data arm (:data:`ARM_MODELS`) or a path to a URDF file.
        frame: the frame of the model that holds the tool (e.g. ``tool0``).
        mount: ``frame <- R_e`` (default :data:`DEFAULT_MOUNT`: the tool along the frame's +z).
        lock: joints removed from the model (fixed at their neutral value).
        home: home configuration (nq,), within the limits (default: their middle).
        limits: ``{joint name: (q_min, q_max, v_max)}`` in SI (m or rad, m/s or rad/s), None
            keeping the URDF's value.
        name: the robot's name (default: the arm's name or the URDF file's stem).
        field: the name of this robot's input in error messages (a scenario's ``robot``).
    """

    joint_unit = "rad"

    def __init__(
        self,
        model: str | os.PathLike[str],
        frame: str,
        *,
        mount: Pose = DEFAULT_MOUNT,
        lock: Sequence[str] = (),
        home: Array | None = None,
        limits: Mapping[str, JointOverride] | None = None,
        name: str | None = None,
        field: str = "robot",
    ) -> None:
        self.urdf = resolve_urdf(model, f"{field}.model")
        self.frame_name, self.locked = frame, tuple(lock)
        self.model, self.frame_id = build_model(self.urdf, frame, mount, lock, field)
        self.data = self.model.createData()
        self.name = name or (os.fspath(model) if os.fspath(model) in ARM_MODELS else self.urdf.stem)
        self.nq = self.nv = int(self.model.nq)
        self._limits = _limits(self.model, limits or {}, field)
        self._home = self._checked_home(home, f"{field}.home")
        self._T_wb = Pose.identity()
        self._fk: list[list[Any]] = []  # the last forward(q)s: [q bytes, R, p, Pose | None]

    def _checked_home(self, home: Array | None, field: str) -> Array:
        lim = self._limits
        if home is None:
            return 0.5 * (lim.q_min + lim.q_max)
        q = finite_vector(np.asarray(home, float), self.nq, field).copy()
        outside = np.flatnonzero((q < lim.q_min) | (q > lim.q_max))
        if outside.size:
            k = int(outside[0])
            raise ConfigError(
                field,
                f"joint {self.model.names[k + 1]} at {q[k]:g} is outside its limits "
                f"[{lim.q_min[k]:g}, {lim.q_max[k]:g}]",
            )
        return q

    @property
    def base_pose(self) -> Pose:
        """``world <- model root``."""
        return self._T_wb

    @property
    def limits(self) -> JointLimits:
        """Joint positions and speeds, shape (nv,) each (rad, rad/s; m, m/s if prismatic)."""
        return self._limits

    def home(self) -> Array:
        return self._home.copy()

    def neutral(self) -> Array:
        return self._home.copy()

    def place(self, home_pose: Pose) -> None:
        """Move the base so that ``forward(home()) == home_pose`` (world <- R_e)."""
        self._T_wb = Pose.identity()
        self._fk = []
        T = self.forward(self.home())
        self._T_wb = home_pose * T.inverse()
        self._fk = []

    def _check_q(self, q: Array, field: str = "q") -> Array:
        return finite_vector(q, self.nq, field)

    def _placement(self, q: Array) -> pin.SE3:
        """``root <- R_e`` at ``q``: the joints' placements and R_e's alone (the floats of
        ``framesForwardKinematics``, which places every frame and costs about twice as much
        for the Panda)."""
        pin.forwardKinematics(self.model, self.data, q)
        return pin.updateFramePlacement(self.model, self.data, self.frame_id)

    def forward(self, q: Array) -> Pose:
        """Pose ``world <- R_e`` at ``q`` (nq,); a cached pose's arrays are read-only."""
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
        """Body Jacobian (6, nv): ``xi_e = J @ qdot``, (v, omega) in R_e (LOCAL)."""
        q = self._check_q(q)
        J = pin.computeFrameJacobian(self.model, self.data, q, self.frame_id, pin.LOCAL)
        return np.array(J)

    def integrate(self, q: Array, qdot: Array, dt: float) -> Array:
        return integrate_vectors(q, qdot, dt, self.nq)

    def fk_jacobian_into(self, q: Array, R: Array, p: Array, J: Array) -> None:
        """``forward(q)`` into ``R`` (3, 3), ``p`` (3,) and ``jacobian(q)`` into ``J``
        (6, nv) without Poses (the same floats, exactly (==): ``tests/test_panda.py``); the
        pose from :meth:`forward`'s cache when it holds q (the simulator asked at q just
        before)."""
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
        """``forward(q)^-1 * forward(q + dt qdot)`` into ``dR`` (3, 3), ``dp`` (3,)
        (R_e now <- after); ``now``: ``forward(q)`` as (R, p). ``forward(q + dt qdot)`` is
        cached: the drive moves the arm to that q, where the next step asks for it."""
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
        raise UnreachablePose(
            f"{self.name} IK did not converge (|error| = {np.linalg.norm(err):.3g})"
        )


def _step_limited(dq: Array, max_norm: float) -> Array:
    n = float(np.linalg.norm(dq))
    return dq if n <= max_norm else dq * (max_norm / n)
