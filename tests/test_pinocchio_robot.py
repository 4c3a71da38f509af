"""Any Pinocchio arm (issue 25 item 4): PinocchioRobot from a URDF or an example-robot-data
name, its YAML form, prepare(robot=), the Panda as one instance, the compiled step's robot
kind, and a UR5 through the paper's RCM and UCM scenarios."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import qpucm
from qpucm.controllers.compiled import robot_kind
from qpucm.exceptions import ConfigError
from qpucm.geometry.se3 import Pose
from qpucm.kernels import control_step as kstep
from qpucm.robots import IdealRobot, Robot
from qpucm.robots.panda import FINGERS, FLANGE, HOME_Q, PandaArm
from qpucm.robots.pinocchio_robot import ARM_MODELS, PinocchioRobot, example_robots_dir
from qpucm.robots.spacefab import SpaceFab
from qpucm.scenarios.model import load_scenario
from qpucm.scenarios.runner import prepare, run_scenario

UR5_HOME_DEG = [0, -90, 90, -90, -90, 0]
UR5_YAML = f"{{type: pinocchio, model: ur5, frame: tool0, home_deg: {UR5_HOME_DEG}}}"
EXAMPLES = Path(__file__).resolve().parents[1] / "robots" / "ur5"
HOME_POSE = Pose.from_rotvec(np.array([-np.pi / 2, 0.0, 0.0]), np.array([0.4, 0.1, 0.2]))


@pytest.fixture(scope="module")
def ur5() -> PinocchioRobot:
    arm = PinocchioRobot("ur5", "tool0", home=np.radians(UR5_HOME_DEG))
    arm.place(HOME_POSE)
    return arm


def _body_twist_fd(robot: Robot, q: np.ndarray, qdot: np.ndarray, h: float) -> np.ndarray:
    """Central difference of the exact SE(3) log around forward(q): a body twist in R_e."""
    T0 = robot.forward(q)

    def log(T: Pose) -> np.ndarray:
        rel = T0.inverse() * T
        return pin.log6(pin.SE3(rel.R, rel.p)).vector

    return (log(robot.forward(q + h * qdot)) - log(robot.forward(q - h * qdot))) / (2 * h)


def test_the_ur5_comes_from_its_urdf_with_the_urdf_limits(ur5: PinocchioRobot) -> None:
    assert ur5.urdf == example_robots_dir() / "ur_description/urdf/ur5_robot.urdf"
    assert (ur5.name, ur5.nq, ur5.nv) == ("ur5", 6, 6)
    model = pin.buildModelFromUrdf(str(ur5.urdf))
    np.testing.assert_array_equal(ur5.limits.q_min, model.lowerPositionLimit)
    np.testing.assert_array_equal(ur5.limits.q_max, model.upperPositionLimit)
    np.testing.assert_array_equal(ur5.limits.v_max, model.velocityLimit)
    T = ur5.forward(ur5.home())  # placed: R_e at the home pose
    np.testing.assert_allclose(T.R, HOME_POSE.R, atol=1e-12)
    np.testing.assert_allclose(T.p, HOME_POSE.p, atol=1e-12)


def test_the_tool_axis_is_the_frames_z_axis_by_default() -> None:
    arm = PinocchioRobot("ur5", "tool0", home=np.radians(UR5_HOME_DEG))
    q = arm.home()
    data = arm.model.createData()
    pin.framesForwardKinematics(arm.model, data, q)
    tool0 = data.oMf[arm.model.getFrameId("tool0")]
    np.testing.assert_allclose(arm.forward(q).R[:, 1], tool0.rotation[:, 2], atol=1e-15)
    np.testing.assert_allclose(arm.forward(q).p, tool0.translation, atol=1e-15)


def test_body_jacobian_matches_finite_differences(ur5: PinocchioRobot) -> None:
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = ur5.home() + rng.uniform(-0.4, 0.4, 6)
        J = ur5.jacobian(q)
        assert J.shape == (6, 6)
        for _ in range(2):
            qdot = rng.normal(size=6)
            np.testing.assert_allclose(J @ qdot, _body_twist_fd(ur5, q, qdot, 1e-6), atol=1e-8)


def test_the_into_variants_give_forward_and_jacobian_floats(ur5: PinocchioRobot) -> None:
    rng = np.random.default_rng(3)
    R, p, J, dR, dp = np.empty((3, 3)), np.empty(3), np.empty((6, 6)), np.empty((3, 3)), np.empty(3)
    for _ in range(10):
        q, qdot = ur5.home() + rng.uniform(-0.4, 0.4, 6), rng.normal(size=6)
        ur5.fk_jacobian_into(q, R, p, J)
        T = ur5.forward(q)
        assert np.array_equal(R, T.R) and np.array_equal(p, T.p)
        assert np.array_equal(J, ur5.jacobian(q))
        motion = T.inverse() * ur5.forward(ur5.integrate(q, qdot, 0.01))
        ur5.step_motion_into(q, qdot, 0.01, dR, dp, (R, p))
        assert np.array_equal(dR, motion.R) and np.array_equal(dp, motion.p)


def test_inverse_round_trips(ur5: PinocchioRobot) -> None:
    target = ur5.forward(ur5.home() + np.radians([5, -4, 3, 6, -2, 7]))
    q = ur5.inverse(target)
    assert np.abs(ur5.forward(q).log_to(target)).max() < 1e-9


def test_limits_overrides_lock_and_the_middle_of_the_limits_as_home(tmp_path: Path) -> None:
    arm = PinocchioRobot("ur5", "tool0", limits={"elbow_joint": (-1.0, 2.0, None)})
    k = 2  # elbow_joint
    assert (arm.limits.q_min[k], arm.limits.q_max[k]) == (-1.0, 2.0)
    assert arm.limits.v_max[k] == pin.buildModelFromUrdf(str(arm.urdf)).velocityLimit[k]
    np.testing.assert_array_equal(arm.home(), 0.5 * (arm.limits.q_min + arm.limits.q_max))
    so = PinocchioRobot("z1", "link06", lock=["jointGripper"])
    assert so.nq == 6 and "jointGripper" not in list(so.model.names)


def test_the_panda_is_a_pinocchio_robot_with_the_same_floats() -> None:
    panda = PandaArm()
    generic = PinocchioRobot("panda", FLANGE, lock=FINGERS, home=HOME_Q)
    assert isinstance(panda, PinocchioRobot) and panda.name == "panda" and generic.nq == 7
    panda.place(HOME_POSE)
    generic.place(HOME_POSE)
    rng = np.random.default_rng(2)
    for _ in range(10):
        q = HOME_Q + rng.uniform(-0.3, 0.3, 7)
        a, b = panda.forward(q), generic.forward(q)
        assert np.array_equal(a.R, b.R) and np.array_equal(a.p, b.p)
        assert np.array_equal(panda.jacobian(q), generic.jacobian(q))


@pytest.mark.parametrize(
    ("kwargs", "field", "says"),
    [
        ({"model": "r2d2"}, "robot.model", "ur5"),
        ({"model": "missing/robot.urdf"}, "robot.model", "no URDF file"),
        ({"frame": "flange9"}, "robot.frame", "tool0"),
        ({"lock": ["elbow"]}, "robot.lock", "elbow_joint"),
        ({"home": np.zeros(5)}, "robot.home", "6 finite"),
        ({"home": np.full(6, 4.0)}, "robot.home", "outside its limits"),
        ({"limits": {"elbow_joint": (1.0, -1.0, None)}}, "robot.limits.elbow_joint", "min < max"),
    ],
)
def test_bad_arguments_name_the_field(kwargs: dict, field: str, says: str) -> None:
    args = {"model": "ur5", "frame": "tool0", **kwargs}
    with pytest.raises(ConfigError, match=f"^{field}: .*{says}"):
        PinocchioRobot(args.pop("model"), args.pop("frame"), **args)


def test_an_unknown_name_lists_the_arms_and_the_folder() -> None:
    with pytest.raises(ConfigError) as err:
        PinocchioRobot("r2d2", "tool0")
    assert all(name in str(err.value) for name in ARM_MODELS)
    assert str(example_robots_dir()) in str(err.value)


def test_joints_that_are_not_one_axis_are_refused() -> None:
    with pytest.raises(ConfigError, match="^robot.lock: .*not one revolute or prismatic"):
        PinocchioRobot(example_robots_dir() / "kinova_description/robots/kinova.urdf", "base")


def test_the_yaml_form_builds_the_arm_and_the_strings_still_work() -> None:
    sc = load_scenario("rcm-helix-6.2", [f"robot={UR5_YAML}"])
    assert sc.robot == "ur5" and sc.robot_spec is not None
    robot = sc.robot_spec.build()
    assert isinstance(robot, PinocchioRobot)
    np.testing.assert_allclose(robot.home(), np.radians(UR5_HOME_DEG))
    for name, cls in (("ideal", IdealRobot), ("spacefab", SpaceFab), ("panda", PandaArm)):
        spec = load_scenario("rcm-helix-6.2", [f"robot={name}"]).robot_spec
        assert spec is not None and isinstance(spec.build(), cls)


def test_yaml_limits_and_mount_are_converted_from_degrees_and_mm() -> None:
    text = (
        f"{{type: pinocchio, model: ur5, frame: tool0, home_deg: {UR5_HOME_DEG}, mount: "
        "{rotation_deg: [0, 0, 90], translation_mm: [0, 0, 20]}, "
        "limits: {elbow_joint: {max_deg: 90, speed_deg_s: 45}}}"
    )
    spec = load_scenario("rcm-helix-6.2", [f"robot={text}"]).robot_spec
    assert spec is not None
    robot = spec.build()
    assert isinstance(robot, PinocchioRobot)
    np.testing.assert_allclose(robot.limits.q_max[2], np.pi / 2)
    np.testing.assert_allclose(robot.limits.v_max[2], np.pi / 4)
    mount = robot.model.frames[robot.frame_id].placement  # parent joint <- R_e
    tool0 = robot.model.frames[robot.model.getFrameId("tool0")].placement
    rel = tool0.actInv(mount)
    np.testing.assert_allclose(rel.translation, [0.0, 0.0, 0.02], atol=1e-15)
    np.testing.assert_allclose(rel.rotation[:, 0], [0.0, 1.0, 0.0], atol=1e-15)


@pytest.mark.parametrize(
    ("robot", "field", "says"),
    [
        ("{type: pinocchio, model: ur5, frame: tool0, colour: red}", "robot.colour", "unknown key"),
        ("{type: pinocchio, model: ur5, frame: tool9}", "robot.frame", "tool0"),
        ("{type: pinocchio, model: r2d2, frame: tool0}", "robot.model", "example-robot-data"),
        ("{type: pinocchio, model: no/such.urdf, frame: t}", "robot.model", "no URDF file"),
        ("{type: urdf, model: ur5, frame: tool0}", "robot.type", "allowed: pinocchio"),
        ("{type: pinocchio, model: ur5, frame: tool0, home_deg: [0, 1]}", "robot.home_deg", "6"),
        (
            "{type: pinocchio, model: ur5, frame: tool0, home_deg: [0, 0, 200, 0, 0, 0]}",
            "robot.home_deg",
            "outside its limits",
        ),  # fmt: skip
        (
            "{type: pinocchio, model: ur5, frame: tool0, limits: {elbow_joint: {max_mm: 3}}}",
            "robot.limits.elbow_joint",
            "revolute joint: its keys are min_deg",
        ),  # fmt: skip
        (
            "{type: pinocchio, model: ur5, frame: tool0, limits: {elbow: {max_deg: 3}}}",
            "robot.limits",
            "elbow_joint",
        ),  # fmt: skip
        ("{type: pinocchio, model: ur5, frame: tool0, lock: elbow_joint}", "robot.lock", "list"),
        ("{type: pinocchio, model: ur5, frame: tool0}", "robot.home_deg", "middle.*singular"),
        (
            "{type: pinocchio, model: ur5, frame: tool0, home_deg: [0, -90, 0, -90, -90, 0]}",
            "robot.home_deg",
            "singular",
        ),  # fmt: skip
        ("r2d2", "robot", "allowed: ideal, spacefab, panda"),
        ("[ur5]", "robot", "mapping"),
    ],
)
def test_bad_yaml_names_the_field(robot: str, field: str, says: str) -> None:
    with pytest.raises(ConfigError, match=f"^{field}: .*{says}"):
        load_scenario("rcm-helix-6.2", [f"robot={robot}"])


def test_a_relative_urdf_is_relative_to_the_scenario_file(tmp_path: Path) -> None:
    (tmp_path / "arm").mkdir()
    shutil.copy(example_robots_dir() / "ur_description/urdf/ur5_robot.urdf", tmp_path / "arm")
    text = (EXAMPLES / "ur5-rcm-helix-6.2.yaml").read_text("utf-8")
    file = tmp_path / "mine.yaml"
    file.write_text(text.replace("model: ur5 ", "model: arm/ur5_robot.urdf "), "utf-8")
    sc = load_scenario(str(file))
    assert sc.robot == "ur5_robot" and sc.robot_spec is not None
    assert Path(sc.robot_spec.model) == tmp_path / "arm" / "ur5_robot.urdf"


def test_prepare_takes_a_robot_of_your_own() -> None:
    sc = load_scenario("rcm-helix-6.2")  # the ideal robot's scenario
    arm = PinocchioRobot("ur5", "tool0", home=np.radians(UR5_HOME_DEG))
    ctrl, drive = prepare(sc, controller="qp", robot=arm)
    assert ctrl.robot is arm and drive.robot is arm and drive.q.shape == (6,)
    tip = arm.forward(drive.q).act(sc.tool.tip)
    np.testing.assert_allclose(tip, sc.path.start(), atol=1e-9)  # type: ignore[union-attr]
    with pytest.raises(ConfigError, match="^robot: must be a qpucm.robots.Robot"):
        prepare(sc, robot="ur5")  # type: ignore[arg-type]


def test_the_compiled_step_keys_on_the_class_not_the_name() -> None:
    class Renamed(PinocchioRobot):
        name = "ideal"

    arm = Renamed("ur5", "tool0", name="ideal")
    assert robot_kind(arm) == kstep.EXTERNAL
    assert robot_kind(PandaArm()) == kstep.EXTERNAL
    assert robot_kind(IdealRobot()) == kstep.IDEAL
    assert robot_kind(SpaceFab()) == kstep.HEXAPOD


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ur5-rcm-helix-6.2", "ur5-ucm-word-6.3"])
def test_the_ur5_examples_complete_without_a_breach(name: str) -> None:
    sc = load_scenario(str(EXAMPLES / f"{name}.yaml"))
    rec = run_scenario(sc)  # the QP, compiled engine
    metrics = rec.metrics()
    assert rec.meta["robot"] == "ur5"
    assert metrics["completed"], metrics["reason"]
    assert metrics["breaches"]["total"] == 0
    assert metrics["inside"]["pf_error_mm"]["max"] < 0.05


def test_the_api_exports_it() -> None:
    assert qpucm.PinocchioRobot is PinocchioRobot


@pytest.mark.slow
@pytest.mark.parametrize("name", ["rcm-helix-6.2", "ucm-word-6.3"])
def test_the_compiled_step_gives_the_reference_commands_on_the_ur5(name: str) -> None:
    """The lock step of tests/test_compiled_step.py on the UR5: the compiled engine calls
    the arm's Pinocchio kinematics and gives the reference engine's commands."""
    from test_compiled_step import RELATIVE, lockstep

    worst, steps = lockstep(name, (f"robot={UR5_YAML}",))
    assert steps > 1000
    assert worst <= RELATIVE, f"{name}: qdot differs by {worst:.3g} relative"


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("not xml", "Pinocchio cannot read"),
        ('<robot name="r"><link name="a"/></robot>', "no joint"),
    ],
)
def test_a_urdf_that_is_no_arm_is_refused(tmp_path: Path, text: str, says: str) -> None:
    file = tmp_path / "r.urdf"
    file.write_text(text, "utf-8")
    with pytest.raises(ConfigError, match=f"^robot.model: .*{says}"):
        PinocchioRobot(file, "a")
