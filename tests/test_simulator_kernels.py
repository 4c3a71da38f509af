"""The simulator's kernels give the figures of the Python arithmetic they replace, bit for
bit: the ideal robot's integration and the ground-truth probe."""

from __future__ import annotations

import numpy as np
import pytest

from qpucm.exceptions import GeometryError
from qpucm.geometry.se3 import Pose, so3_exp, so3_log
from qpucm.robots.ideal import IdealRobot
from qpucm.scenarios import load_scenario, prepare
from qpucm.simulation.simulator import Probe


def test_ideal_integration_equals_the_pose_arithmetic_bit_for_bit():
    robot, rng = IdealRobot(), np.random.default_rng(4)
    q = robot.neutral()
    for _ in range(3000):
        qdot = 0.3 * rng.standard_normal(6)
        moved = robot.forward(q).moved(qdot, 0.01)
        expected = np.concatenate([moved.p, so3_exp(so3_log(moved.R)).ravel()])
        q = robot.integrate(q, qdot, 0.01)
        assert np.array_equal(q, expected)
    R = q[3:].reshape(3, 3)
    assert np.abs(R @ R.T - np.eye(3)).max() < 1e-14  # still a rotation


def test_the_probe_kernel_equals_the_snapshot_objects_bit_for_bit():
    for name in ("rcm-helix-6.2", "ucm-word-6.3", "ucm-spiral-curved-7.3"):
        ctrl, drive = prepare(load_scenario(name), "paper")
        fast, slow = Probe(ctrl), Probe(ctrl)
        slow._kernel = False  # the Snapshot objects and the Python path
        rng = np.random.default_rng(1)
        q = drive.q.copy()
        for k in range(200):
            pose = drive.robot.forward(q)
            a, b = fast.measure(pose, k > 20), slow.measure(pose, k > 20)
            figures = (a.lateral, a.pf_error, a.s_path, a.angle_deg)
            assert np.array_equal(
                figures, (b.lateral, b.pf_error, b.s_path, b.angle_deg), equal_nan=True
            )
            assert np.array_equal(a.tip_world, b.tip_world)
            assert np.array_equal(a.path_point, b.path_point, equal_nan=True)
            rec = ctrl.step(q)
            q = drive.command(rec.qdot + 1e-4 * rng.standard_normal(rec.qdot.shape), 0.01).q


def test_the_probe_raises_the_paths_error_for_a_pose_it_cannot_project():
    """A non-finite tip fails the kernel's projection: the path's own GeometryError, as the
    Python objects raise it."""
    ctrl, drive = prepare(load_scenario("ucm-word-6.3"), "paper")
    pose = drive.robot.forward(drive.q)
    bad = Pose(pose.R, np.array([np.nan, 0.0, 0.0]))
    for kernel in (True, False):
        probe = Probe(ctrl)
        probe._kernel = kernel
        assert probe.measure(bad, False).pf_error != probe.measure(bad, False).pf_error  # NaN
        with pytest.raises(GeometryError):
            probe.measure(bad, True)
