"""A scenario's ``robot:``: a built-in name, a mapping that declares any Pinocchio arm, or a
PI hexapod controller (``{type: pi-gcs, host, port}``: :mod:`qpucm.gcs`).

::

    robot: panda                      # ideal | spacefab | panda
    robot:                            # or any arm Pinocchio can load
      type: pinocchio
      model: ur5                      # an example-robot-data arm, or path/to/robot.urdf
      frame: tool0                    # the frame that holds the tool
      name: my-ur5                    # optional (default: the arm's name or the URDF's stem)
      mount: {rotation_deg: [90, 0, 0], translation_mm: [0, 0, 0]}   # frame <- R_e
      home_deg: [0, -90, 90, -90, -90, 0]   # one angle a joint (revolute joints)
      lock: [gripper]                 # joints removed from the model
      limits: {elbow_joint: {min_deg: -170, max_deg: 170, speed_deg_s: 90}}

A relative ``model`` path is relative to the scenario file. ``mount`` is a rotation vector
(deg) and a translation (mm) of R_e in the frame; R_e's +y axis is the tool axis (default
``rotation_deg: [90, 0, 0]``: the tool along the frame's +z). Limits of a prismatic joint
are ``min_mm``, ``max_mm``, ``speed_mm_s``. The mapping is checked when the scenario is
loaded, by building the robot once: the frame, the joints, the limits, and a home
configuration that is not singular (the default home, the middle of the limits, is a UR5
stretched out: give ``home_deg``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from qpucm.exceptions import ConfigError, quote
from qpucm.fields import Fields
from qpucm.gcs.options import PI_GCS_TYPE, PIGCSOptions, parse_pi_gcs
from qpucm.geometry.se3 import Pose
from qpucm.robots.catalogue import ROBOT_NAMES, load_robot
from qpucm.units import M_PER_MM, RAD_PER_DEG

if TYPE_CHECKING:
    from qpucm.robots.base import Robot

BUILTIN_ROBOTS = ROBOT_NAMES
ROBOT_TYPES = ("pinocchio", PI_GCS_TYPE)
#: Mount translations and limits of a prismatic joint: ``|x| <= 10 m``; angles: ``|x| <= 3600 deg``.
MAX_MOUNT_MM, MAX_ANGLE_DEG = 10_000.0, 3600.0
MAX_SPEED_DEG_S, MAX_SPEED_MM_S = 36_000.0, 10_000.0
#: A home whose Jacobian's smallest / largest singular value is below this is singular.
SINGULAR_HOME = 1e-6
LIMIT_KEYS = {
    "revolute": ("min_deg", "max_deg", "speed_deg_s"),
    "prismatic": ("min_mm", "max_mm", "speed_mm_s"),
}


@dataclass(frozen=True)
class RobotSpec:
    """A validated ``robot:`` entry, in SI.

    Attributes:
        name: the robot's name (a built-in's, or the arm's / URDF stem).
        model: the URDF file (a resolved path) of a Pinocchio arm; "" for a built-in.
        frame: the model's frame that holds the tool.
        mount_rotvec, mount_p: ``frame <- R_e`` as a rotation vector (3,) rad, translation m.
        home: home configuration (nq,) in rad, or None (the middle of the limits).
        lock: joints removed from the model.
        limits: ``(joint, q_min, q_max, v_max)`` overrides in SI, None keeping the URDF's.
    """

    name: str
    model: str = ""
    frame: str = ""
    mount_rotvec: tuple[float, ...] = (math.pi / 2, 0.0, 0.0)
    mount_p: tuple[float, ...] = (0.0, 0.0, 0.0)
    home: tuple[float, ...] | None = None
    lock: tuple[str, ...] = ()
    limits: tuple[tuple[str, float | None, float | None, float | None], ...] = ()
    #: ``{joint: "revolute" | "prismatic"}``: the units the YAML gave its limits in
    limit_units: dict[str, str] = field(default_factory=dict, compare=False, hash=False)
    #: ``type: pi-gcs``: the PI controller that drives the SpaceFAB model's hexapod
    gcs: PIGCSOptions | None = None

    def build(self, field: str = "robot") -> Robot:
        """A new robot of this spec (unplaced); errors name ``field``'s keys."""
        if not self.model:
            return load_robot(self.name)
        from qpucm.robots.pinocchio_robot import PinocchioRobot

        return PinocchioRobot(
            self.model,
            self.frame,
            mount=Pose.from_rotvec(np.array(self.mount_rotvec), np.array(self.mount_p)),
            lock=self.lock,
            home=None if self.home is None else np.array(self.home),
            limits={j: (lo, hi, v) for j, lo, hi, v in self.limits},
            name=self.name or None,
            field=field,
        )


def parse_robot(raw: Any, base_dir: Path | None = None, field: str = "robot") -> RobotSpec:
    """The spec of a ``robot:`` value (a built-in name or a ``type: pinocchio`` mapping).

    Raises:
        ConfigError: naming the bad key and what is allowed (an unknown key, model, frame,
            joint; a missing file; a value out of range).
    """
    if isinstance(raw, str):
        if raw not in BUILTIN_ROBOTS:
            raise ConfigError(
                field,
                f"{quote(raw)} is not allowed; allowed: {', '.join(BUILTIN_ROBOTS)}, or a "
                "mapping {type: pinocchio, model, frame}",
            )
        return RobotSpec(raw)
    if not isinstance(raw, dict):
        raise ConfigError(
            field,
            f"must be {', '.join(BUILTIN_ROBOTS)} or a mapping {{type: pinocchio, model, "
            f"frame}}, got {quote(raw)}",
        )
    if raw.get("type") == PI_GCS_TYPE:  # the SpaceFAB, driven through PI's controller
        return RobotSpec("spacefab", gcs=parse_pi_gcs(raw, field))
    f = Fields(raw, field)
    f.string("type", choices=ROBOT_TYPES)
    model = _model_file(f.string("model"), base_dir)
    spec = _pinocchio_spec(f, model)
    f.done()
    home = spec.home
    robot = replace(spec, home=None).build(field)  # frame, joints, limits against the model
    _check_limit_units(spec, robot, f.name("limits"))
    _check_home(home, robot, f.name("home_deg"))
    _check_not_singular(robot, home, f.name("home_deg"))
    return replace(spec, name=robot.name)


def _check_not_singular(robot: Robot, home: tuple[float, ...] | None, field: str) -> None:
    """The home configuration must move R_e in as many directions as the arm has joints (up
    to 6): a singular home (e.g. a UR5 stretched out, the middle of its limits) would stop
    the first step."""
    q = robot.home() if home is None else np.array(home)
    sv = np.linalg.svd(robot.jacobian(q), compute_uv=False)[: min(6, robot.nv)]
    if sv[-1] <= SINGULAR_HOME * sv[0]:
        where = "the middle of the joint limits" if home is None else "home_deg"
        raise ConfigError(
            field,
            f"the home configuration ({where}) is singular (singular values of the Jacobian "
            f"{sv[-1]:.3g} / {sv[0]:.3g}); give home_deg with the arm bent away from its "
            "singularities",
        )


def _check_limit_units(spec: RobotSpec, robot: Robot, field: str) -> None:
    """A revolute joint's limits are in deg, a prismatic joint's in mm."""
    model = getattr(robot, "model", None)
    for joint, *_ in spec.limits:
        given = spec.limit_units.get(joint, "revolute")
        kind = model.joints[model.getJointId(joint)].shortname() if model is not None else ""
        actual = "prismatic" if kind.startswith("JointModelP") else "revolute"
        if given != actual:
            raise ConfigError(
                f"{field}.{joint}",
                f"is a {actual} joint: its keys are {', '.join(LIMIT_KEYS[actual])}",
            )


def _joint_name(robot: Robot, k: int) -> str:
    """The name of joint ``k`` (0-based) of a Pinocchio arm, else its index."""
    model = getattr(robot, "model", None)
    return str(model.names[k + 1]) if model is not None else str(k)


def _check_home(home: tuple[float, ...] | None, robot: Robot, field: str) -> None:
    """``home_deg`` has one angle a joint, each within the joint's limits (shown in deg)."""
    if home is None:
        return
    if len(home) != robot.nq:
        raise ConfigError(field, f"must have {robot.nq} angles (deg), got {len(home)}")
    lim = robot.limits
    assert lim is not None  # a Pinocchio arm has limits
    for k, q in enumerate(home):
        if not lim.q_min[k] <= q <= lim.q_max[k]:
            raise ConfigError(
                field,
                f"joint {_joint_name(robot, k)} at {q / RAD_PER_DEG:g} deg is outside its limits "
                f"[{lim.q_min[k] / RAD_PER_DEG:g}, {lim.q_max[k] / RAD_PER_DEG:g}] deg",
            )


def _model_file(text: str, base_dir: Path | None) -> str:
    """An arm's name as given; a file name relative to the scenario's folder."""
    from qpucm.robots.pinocchio_robot import ARM_MODELS

    if text in ARM_MODELS or base_dir is None or Path(text).is_absolute():
        return text
    if text.endswith(".urdf") or "/" in text:
        return str(base_dir / text)
    return text


def _pinocchio_spec(f: Fields, model: str) -> RobotSpec:
    frame = f.string("frame")
    name = f.string("name", "")
    mount = f.section("mount", {})
    rotvec = mount.vector("rotation_deg", [90.0, 0.0, 0.0], bound=MAX_ANGLE_DEG, unit="deg")
    p = mount.vector("translation_mm", [0.0, 0.0, 0.0], bound=MAX_MOUNT_MM, unit="mm")
    mount.done()
    lock = f.raw("lock", [])
    if not isinstance(lock, list) or not all(isinstance(j, str) for j in lock):
        raise ConfigError(f.name("lock"), f"must be a list of joint names, got {quote(lock)}")
    home = _home(f)
    limits = f.section("limits", {})
    overrides = tuple(_joint_limits(limits.section(joint)) for joint in limits.spec)
    units = {joint: _limit_kind(limits.spec[joint]) for joint in limits.spec}
    limits.done()
    return RobotSpec(
        name=name,
        model=model,
        frame=frame,
        mount_rotvec=tuple(float(x) for x in rotvec * RAD_PER_DEG),
        mount_p=tuple(float(x) for x in p * M_PER_MM),
        home=home,
        lock=tuple(lock),
        limits=overrides,
        limit_units=units,
    )


def _home(f: Fields) -> tuple[float, ...] | None:
    """``home_deg``: one angle a joint (deg), in rad; None when absent."""
    raw = f.raw("home_deg", None)
    if raw is None:
        return None
    if not isinstance(raw, list) or not raw:
        raise ConfigError(
            f.name("home_deg"), f"must be a list of joint angles (deg), got {quote(raw)}"
        )
    values = f.vector("home_deg", size=len(raw), bound=MAX_ANGLE_DEG, unit="deg")
    return tuple(float(x) * RAD_PER_DEG for x in values)


def _limit_kind(keys: Any) -> str:
    """``"prismatic"`` when a joint's limit keys are in mm, ``"revolute"`` otherwise."""
    return "prismatic" if any(k.endswith(("_mm", "_mm_s")) for k in keys) else "revolute"


def _joint_limits(f: Fields) -> tuple[str, float | None, float | None, float | None]:
    """One joint's overrides: ``min_deg``, ``max_deg``, ``speed_deg_s`` (revolute) or
    ``min_mm``, ``max_mm``, ``speed_mm_s`` (prismatic), any subset, in SI."""
    joint = f.field.rpartition(".")[2]
    kind = _limit_kind(f.spec)
    lo_key, hi_key, v_key = LIMIT_KEYS[kind]
    bound, speed, factor = (
        (MAX_MOUNT_MM, MAX_SPEED_MM_S, M_PER_MM)
        if kind == "prismatic"
        else (MAX_ANGLE_DEG, MAX_SPEED_DEG_S, RAD_PER_DEG)
    )
    unit = "mm" if kind == "prismatic" else "deg"
    lo = f.number(lo_key, None, minimum=-bound, maximum=bound, unit=unit) if f.has(lo_key) else None
    hi = f.number(hi_key, None, minimum=-bound, maximum=bound, unit=unit) if f.has(hi_key) else None
    v = (
        f.number(v_key, None, positive=True, maximum=speed, unit=f"{unit}/s")
        if f.has(v_key)
        else None
    )
    for key in (lo_key, hi_key, v_key):
        f.raw(key, None)
    f.done()
    return (
        joint,
        None if lo is None else lo * factor,
        None if hi is None else hi * factor,
        None if v is None else v * factor,
    )
