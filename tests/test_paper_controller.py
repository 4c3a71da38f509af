"""Closed-loop properties of the paper's controller on the ideal robot."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qpucm.controllers import Gains, PaperController
from qpucm.geometry.incision import Incision
from qpucm.geometry.paths import HelixPath
from qpucm.geometry.poses import aligned_pose
from qpucm.geometry.tools import StraightTool
from qpucm.robots import Drive, IdealRobot
from qpucm.scenarios import load_scenario, run_scenario
from qpucm.simulation import simulate


def _run(name: str, *overrides: str):
    return run_scenario(load_scenario(name, list(overrides)))


def test_rcm_helix_angle_below_a_hundredth_of_a_degree_and_falls_with_lambda():
    means = {}
    for lam in (0.1, 1.0, 10.0):
        rec = _run("rcm-helix-6.2", f"gains.lambda={lam}")
        m = rec.metrics()
        assert m["completed"], m["reason"]
        means[lam] = m["inside"]["rcm_angle_deg"]["mean"]
    assert means[1.0] < 0.01
    assert means[0.1] > means[1.0] > means[10.0]


def test_path_following_error_on_a_helix_is_at_the_first_order_floor():
    """Steady-state PF error within a factor 2 of kappa v^2 Te / (2 |beta|) (notes item 13)."""
    r, pitch, v, beta, dt = 1.5e-3, 1e-3, 2e-3, -3.0, 0.01
    c = pitch / (2 * math.pi)
    kappa = r / (r * r + c * c)
    floor = kappa * v * v * dt / (2 * abs(beta))
    tool = StraightTool(0.05)
    inc = Incision(np.zeros(3), np.array([0.0, 0.0, -1.0]), "rcm")
    helix = HelixPath(start=[0.0, 0.0, -0.013], axis=[0, 0, -1], radius=r, pitch=pitch, turns=4)
    robot = IdealRobot()
    from qpucm.geometry.poses import rotation_between

    start = helix.start()
    R = rotation_between(tool.tangent(tool.length), start / np.linalg.norm(start))
    pose0 = aligned_pose(tool, start / np.linalg.norm(start), start)
    assert np.allclose(pose0.R, R)
    ctrl = PaperController(robot, tool, inc, helix, Gains(v_tis=v, beta=beta), phase="inside")
    rec = simulate(ctrl, Drive(robot, robot.inverse(pose0)), dt, 60.0)
    assert rec.completed
    steady = rec.inside & (rec.s_path_m > 0.3 * helix.length)
    err = float(np.median(rec.pf_error_m[steady]))
    assert floor / 2 < err < 2 * floor, (err, floor)


def test_ucm_word_lateral_median_falls_with_lambda():
    medians = []
    for lam in (0.1, 1.0, 10.0):
        m = _run("ucm-word-6.3", f"gains.lambda={lam}").metrics()
        assert m["completed"], m["reason"]
        medians.append(m["inside"]["lateral_mm"]["median"])
    assert medians[0] > medians[1] > medians[2]


def test_printed_hierarchy_stalls_at_the_helix_entrance():
    rec = _run("rcm-helix-6.2", "paper.priority=printed", "max_time_s=20")
    assert not rec.completed
    assert 0.012 < rec.s_path_m.max() < 0.014  # the 13 mm entry line, then nothing


@pytest.mark.parametrize("lam", [1.0, 10.0])
def test_outside_phase_reaches_the_incision(lam):
    rec = _run("outside-6.1", f"gains.lambda={lam}")
    assert rec.completed and rec.reason == "approach reached"
    tip = rec.tip_world_m[-1]
    assert np.linalg.norm(tip) < 2e-5
