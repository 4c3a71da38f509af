"""The Panda arm: offline model, tool mount, body Jacobian, IK, placement, and the same
interface as the ideal robot and the hexapod."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from qpucm.exceptions import ConfigError, UnreachablePose
from qpucm.geometry.se3 import Pose
from qpucm.robots import Drive, IdealRobot, Robot, load_robot
from qpucm.robots.panda import PandaArm, panda_description_dir
from qpucm.robots.spacefab import SpaceFab

# A placement with the tool pointing down (y_e = -z_world), as the scenarios use.
HOME_POSE = Pose.from_rotvec(np.array([-math.pi / 2, 0.0, 0.0]), np.array([0.4, 0.1, 0.2]))


@pytest.fixture(scope="module")
def panda() -> PandaArm:
    arm = PandaArm()
    arm.place(HOME_POSE)
    return arm


def _body_twist_fd(robot: Robot, q: np.ndarray, qdot: np.ndarray, h: float) -> np.ndarray:
    """Central difference of the exact SE(3) log around forward(q): a body twist in R_e."""
    T0 = robot.forward(q)

    def log(T: Pose) -> np.ndarray:
        rel = T0.inverse() * T
        return pin.log6(pin.SE3(rel.R, rel.p)).vector

    return (log(robot.forward(q + h * qdot)) - log(robot.forward(q - h * qdot))) / (2 * h)


def test_model_ships_offline_with_seven_joints(panda: PandaArm) -> None:
    assert (panda_description_dir() / "urdf" / "panda.urdf").is_file()
    assert (panda.nq, panda.nv, panda.model.nq, panda.model.nv) == (7, 7, 7, 7)
    assert panda.model.existFrame("R_e")
    lim = panda.limits
    np.testing.assert_allclose(lim.q_max[3], -0.0698)
    np.testing.assert_allclose(lim.v_max, [2.175] * 4 + [2.61] * 3)


def test_home_points_the_tool_down_and_place_moves_the_base(panda: PandaArm) -> None:
    q = panda.home()
    assert np.all(q > panda.limits.q_min) and np.all(q < panda.limits.q_max)
    T = panda.forward(q)
    np.testing.assert_allclose(T.R, HOME_POSE.R, atol=1e-12)
    np.testing.assert_allclose(T.p, HOME_POSE.p, atol=1e-12)
    unplaced = PandaArm().forward(q)  # base at the world origin: the tool points down
    np.testing.assert_allclose(unplaced.R[:, 1], [0.0, 0.0, -1.0], atol=1e-12)
    assert 0.3 < unplaced.p[2] < 0.8


def test_body_jacobian_matches_finite_differences(panda: PandaArm) -> None:
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = panda.home() + rng.uniform(-0.4, 0.4, 7)
        J = panda.jacobian(q)
        assert J.shape == (6, 7)
        for _ in range(2):
            qdot = rng.normal(size=7)
            np.testing.assert_allclose(J @ qdot, _body_twist_fd(panda, q, qdot, 1e-6), atol=1e-8)


def test_the_into_variants_give_the_pose_arithmetics_floats(panda: PandaArm) -> None:
    """fk_jacobian_into and step_motion_into (with and without the pose at q) against
    forward, jacobian and ``forward(q)^-1 * forward(q + dt qdot)``, bit for bit."""
    rng = np.random.default_rng(3)
    R, p, J, dR, dp = np.empty((3, 3)), np.empty(3), np.empty((6, 7)), np.empty((3, 3)), np.empty(3)
    for _ in range(20):
        q, qdot = panda.home() + rng.uniform(-0.4, 0.4, 7), rng.normal(size=7)
        panda.fk_jacobian_into(q, R, p, J)
        T = panda.forward(q)
        assert np.array_equal(R, T.R) and np.array_equal(p, T.p)
        assert np.array_equal(J, panda.jacobian(q))
        motion = T.inverse() * panda.forward(panda.integrate(q, qdot, 0.01))
        for now in (None, (R, p)):
            panda.step_motion_into(q, qdot, 0.01, dR, dp, now)
            assert np.array_equal(dR, motion.R) and np.array_equal(dp, motion.p)


def test_the_pose_after_a_step_motion_is_cached_with_the_same_floats(panda: PandaArm) -> None:
    """step_motion_into caches forward(q + dt qdot) (the drive's next q): a fresh arm's
    forward and fk_jacobian_into there give the same bits, and the handed-out pose is
    read-only."""
    fresh = PandaArm()
    fresh.place(HOME_POSE)
    rng = np.random.default_rng(5)
    R, p, J, dR, dp = np.empty((3, 3)), np.empty(3), np.empty((6, 7)), np.empty((3, 3)), np.empty(3)
    for _ in range(10):
        q, qdot = panda.home() + rng.uniform(-0.4, 0.4, 7), rng.normal(size=7)
        panda.step_motion_into(q, qdot, 0.01, dR, dp)
        after = q + 0.01 * qdot
        assert panda._cached_fk(after.tobytes()) is not None
        panda.fk_jacobian_into(after, R, p, J)
        truth = fresh.forward(after.copy())
        assert np.array_equal(R, truth.R) and np.array_equal(p, truth.p)
        pose = panda.forward(after)
        assert np.array_equal(pose.R, truth.R) and np.array_equal(pose.p, truth.p)
        assert not pose.R.flags.writeable and not pose.p.flags.writeable
        assert panda.forward(after) is pose  # one Pose per cached q


def test_the_placement_is_framesForwardKinematics_floats(panda: PandaArm) -> None:
    """R_e's placement alone (forwardKinematics + updateFramePlacement) gives the bits of
    framesForwardKinematics, which places every frame."""
    data = panda.model.createData()
    rng = np.random.default_rng(7)
    for _ in range(200):
        q = rng.uniform(panda.limits.q_min, panda.limits.q_max)
        pin.framesForwardKinematics(panda.model, data, q)
        M = panda._placement(q)
        assert np.array_equal(M.rotation, data.oMf[panda.frame_id].rotation)
        assert np.array_equal(M.translation, data.oMf[panda.frame_id].translation)


def test_integrate_is_numpys_sum_and_names_the_bad_vector(panda: PandaArm) -> None:
    rng = np.random.default_rng(6)
    for _ in range(50):
        q, qdot, dt = rng.normal(size=7), rng.normal(size=7) * 10.0 ** rng.integers(-6, 3), 1e-3
        assert np.array_equal(panda.integrate(q, qdot, dt), q + dt * qdot)
    good = panda.home()
    for field, args in (("q", (good * np.nan, good)), ("qdot", (good, good * np.inf))):
        with pytest.raises(ConfigError, match=f"^{field}:"):
            panda.integrate(*args, 0.01)
    with pytest.raises(ConfigError, match="^qdot:"):
        panda.integrate(good, good[:6], 0.01)


def test_inverse_round_trips_and_reports_unreachable(panda: PandaArm) -> None:
    rng = np.random.default_rng(1)
    for _ in range(5):
        target = panda.forward(panda.home() + rng.uniform(-0.3, 0.3, 7))
        q = panda.inverse(target)
        assert np.abs(panda.forward(q).log_to(target)).max() < 1e-9
        assert np.all(q >= panda.limits.q_min) and np.all(q <= panda.limits.q_max)
    far = HOME_POSE * Pose(np.eye(3), np.array([0.0, 0.0, 3.0]))
    with pytest.raises(UnreachablePose):
        panda.inverse(far, max_iter=50)


def test_bad_configuration_names_the_field(panda: PandaArm) -> None:
    with pytest.raises(ConfigError, match="^q:"):
        panda.jacobian(np.zeros(6))


@pytest.mark.parametrize("name", ["ideal", "spacefab", "panda"])
def test_robots_are_interchangeable_behind_the_interface(name: str) -> None:
    """Resolved-rate steps through a Drive move R_e by the commanded body twist."""
    robot = load_robot(name)
    robot.place(HOME_POSE)
    xi = np.array([1e-3, -2e-3, 0.5e-3, 0.01, -0.02, 0.015])  # m/s, rad/s in R_e
    dt, steps = 0.01, 20
    drive = Drive(robot, robot.home() if not isinstance(robot, IdealRobot) else _ideal_q(HOME_POSE))
    expected = robot.forward(drive.q)
    for k in range(steps):
        J = robot.jacobian(drive.q)
        out = drive.command(np.linalg.lstsq(J, xi, rcond=None)[0], dt, k)
        assert not out.events and not out.stopped
        expected = expected.moved(xi, dt)
    err = robot.forward(drive.q).log_to(expected)
    assert np.abs(err).max() < 1e-5  # first-order integration of qdot over 0.2 s


def _ideal_q(pose: Pose) -> np.ndarray:
    return IdealRobot.configuration(pose)


def test_spacefab_and_panda_register_under_their_names() -> None:
    assert isinstance(load_robot("spacefab"), SpaceFab)
    assert isinstance(load_robot("panda"), PandaArm)
