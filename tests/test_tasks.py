"""Every interaction matrix against a central finite difference under a rigid body twist."""

from __future__ import annotations

import numpy as np
import pytest

from qpucm.exceptions import GeometryError
from qpucm.geometry.incision import Incision
from qpucm.geometry.se3 import Pose
from qpucm.geometry.tools import ArcTool
from qpucm.scenes import pose_through_hole
from qpucm.tasks import AlignmentTask, LateralTask, snapshot
from qpucm.tasks.geometry import closest_point_rate_matrix
from qpucm.tasks.path_following import ApproachTask, PathFollowingTask
from qpucm.tasks.spring import spring_stiffness

H = 1e-6  # twist step (s) for central differences; twists are O(1e-2) m/s and rad/s


def fd(fun, pose: Pose, xi: np.ndarray) -> np.ndarray:
    return (fun(pose.moved(xi, H)) - fun(pose.moved(xi, -H))) / (2 * H)


def twists(seed: int, n: int = 6) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [np.concatenate([rng.normal(0, 0.01, 3), rng.normal(0, 0.2, 3)]) for _ in range(n)]


CASES = [("straight", 0.030), ("arc", 0.047), ("arc", 0.052), ("spline", 0.050)]


@pytest.mark.parametrize("name,s", CASES)
def test_lateral_jacobian_matches_finite_difference(tools, incision, name, s):
    tool = tools[name]
    offset = np.cross(tool.tangent(s), [0.3, 0.1, 0.7])
    offset *= 0.8e-3 / np.linalg.norm(offset)
    pose = pose_through_hole(tool, s, offset, incision)
    snap = snapshot(pose, tool, incision)
    assert not snap.closest.clamped
    L = LateralTask().jacobian(snap)
    for xi in twists(1):
        num = fd(lambda p: snapshot(p, tool, incision).d, pose, xi)
        np.testing.assert_allclose(L @ xi, num, atol=2e-7 * np.abs(num).max() + 1e-10)


@pytest.mark.parametrize("name,s", CASES)
def test_lateral_norm_rate_matches_finite_difference(tools, incision, name, s):
    tool = tools[name]
    offset = np.cross(tool.tangent(s), [0.0, 0.3, 1.0])
    offset *= 1.1e-3 / np.linalg.norm(offset)
    pose = pose_through_hole(tool, s, offset, incision)
    g = LateralTask.norm_rate_row(snapshot(pose, tool, incision))
    for xi in twists(2):
        num = fd(lambda p: np.array([snapshot(p, tool, incision).lateral]), pose, xi)
        np.testing.assert_allclose(g @ xi, num[0], atol=1e-6 * abs(num[0]) + 1e-10)


def test_curvature_term_matters_for_curved_tool(tools, incision):
    """Without the 1/(1 - d.kappa) factor the closest-point rate is measurably wrong."""
    tool = tools["arc"]
    s = 0.050
    offset = -1.2e-3 * tool.curvature(s) / np.linalg.norm(tool.curvature(s))
    pose = pose_through_hole(tool, s, offset, incision)
    snap = snapshot(pose, tool, incision)
    assert abs(snap.thales - 1.0) > 0.05
    xi = twists(3, 1)[0]
    num = fd(lambda p: snapshot(p, tool, incision).closest.point, pose, xi)
    exact = closest_point_rate_matrix(snap) @ xi
    np.testing.assert_allclose(exact, num, atol=1e-7 * np.abs(num).max() + 1e-12)
    assert np.linalg.norm(exact * snap.thales - num) > 1e-3 * np.linalg.norm(num)


@pytest.mark.parametrize("name,s", CASES)
def test_alignment_jacobian_matches_finite_difference(tools, incision, name, s):
    tool = tools[name]
    offset = np.cross(tool.tangent(s), [1.0, 0.2, 0.1])
    offset *= 0.6e-3 / np.linalg.norm(offset)
    pose = pose_through_hole(tool, s, offset, incision)
    snap = snapshot(pose, tool, incision)
    task = AlignmentTask()
    L = task.jacobian(snap)
    for xi in twists(4):
        num = fd(lambda p: task.error(snapshot(p, tool, incision)), pose, xi)
        np.testing.assert_allclose(L @ xi, num, atol=1e-6 * np.abs(num).max() + 1e-10)


def test_alignment_sign_of_eq17_as_printed_is_wrong(tools, incision):
    """eq. 17 without the minus of eq. 9 gives the wrong rate for a curved tool."""
    tool = tools["arc"]
    s = 0.049
    offset = np.cross(tool.tangent(s), [1.0, 0.0, 0.0]) * 1e-3
    pose = pose_through_hole(tool, s, offset, incision)
    snap = snapshot(pose, tool, incision)
    xi = twists(5, 1)[0]
    num = fd(lambda p: snapshot(p, tool, incision).closest.point, pose, xi)
    printed = -closest_point_rate_matrix(snap) @ xi
    assert np.linalg.norm(printed - num) > 0.5 * np.linalg.norm(num)


def test_alignment_matrix_has_rank_two_for_straight_tool(tools, incision):
    tool = tools["straight"]
    pose = pose_through_hole(tool, 0.03, np.array([5e-4, 0.0, 0.0]), incision)
    sv = np.linalg.svd(AlignmentTask().jacobian(snapshot(pose, tool, incision)), compute_uv=False)
    assert sv[1] > 1e-3 * sv[0] and sv[2] < 1e-9 * sv[0]


@pytest.mark.parametrize("name", ["straight", "arc"])
def test_tip_and_approach_jacobians_match_finite_difference(tools, incision, name):
    tool = tools[name]
    pose = pose_through_hole(tool, tool.length, np.array([2e-3, -1e-3, 3e-3]), incision)
    snap = snapshot(pose, tool, incision)
    L_pf = PathFollowingTask.jacobian(snap)
    L_app = ApproachTask.jacobian(snap)
    for xi in twists(6):
        tip_rate = fd(lambda p: snapshot(p, tool, incision).tip_world, pose, xi)
        np.testing.assert_allclose(pose.R @ (L_pf @ xi), tip_rate, atol=1e-9)
        err_rate = fd(lambda p: incision.centre - snapshot(p, tool, incision).tip_world, pose, xi)
        np.testing.assert_allclose(pose.R @ (L_app @ xi), err_rate, atol=1e-9)


def test_curvature_centre_singularity_is_detected(incision):
    tool = ArcTool(0.04, 0.016, np.pi / 3)
    s = 0.045
    centre_e = tool.point(s) + tool.curvature(s) / np.linalg.norm(tool.curvature(s)) ** 2
    pose = Pose(np.eye(3), incision.centre - centre_e)
    snap = snapshot(pose, tool, incision)
    assert np.isfinite(snap.d).all()
    with pytest.raises(GeometryError, match="centre of curvature"):
        LateralTask().jacobian(snap)


def test_spring_rises_continuously_from_d_min_to_d_max():
    d_min, d_max = 1e-3, 1.25e-3
    xs = np.linspace(0.9e-3, 1.3e-3, 401)
    a = np.array([spring_stiffness(x, d_min, d_max) for x in xs])
    assert a[0] == 0.0 and a[-1] == 1.0
    assert np.all(np.diff(a) >= 0.0)
    assert np.max(np.abs(np.diff(a))) < 0.02  # no jump anywhere, d_min and d_max included
    assert spring_stiffness(d_min + 1e-12, d_min, d_max) < 1e-6
    assert spring_stiffness(d_max - 1e-12, d_min, d_max) > 1 - 1e-6


def test_incision_rejects_inverted_bounds():
    from qpucm.exceptions import ConfigError

    with pytest.raises(ConfigError, match="d_min"):
        Incision(np.zeros(3), np.array([0, 0, -1.0]), "ucm", 2e-3, 1e-3, 3e-3)
    with pytest.raises(ConfigError, match="wider than the tool"):
        Incision.from_hole(np.zeros(3), np.array([0, 0, -1.0]), 0.4e-3, 0.5e-3)
