"""A hexapod's travel ranges as hard constraints (:mod:`qpucm.constraints.travel`): the rows
are the finite difference of the controller's coordinates X Y Z U V W under rigid twists of
R_e, the margin is the nearest coordinate's distance to its range, and the QP on the paper's
spiral keeps every coordinate inside the SF-3000 BS's ranges (the in-process run without them
rolls the platform to W = 5.4 deg, past its 5 deg)."""

from __future__ import annotations

import numpy as np
import pytest

import qpucm
from qpucm.constraints.travel import (
    PlatformTravel,
    coordinate_rates,
    spacefab_travel,
    travel_constraints,
)
from qpucm.geometry.hexapod_coordinates import coordinates
from qpucm.geometry.se3 import Pose, so3_exp
from qpucm.geometry.tools import StraightTool
from qpucm.scenarios.runner import run_prepared
from qpucm.tasks.state import State


def _geometry(rng):
    mount = Pose(so3_exp(rng.normal(size=3)), rng.normal(scale=0.05, size=3))
    home_P = Pose(so3_exp(rng.normal(size=3)), rng.normal(scale=0.1, size=3))
    return mount, home_P, rng.normal(scale=0.03, size=3)


def test_the_rates_are_the_finite_difference_of_the_coordinates():
    rng = np.random.default_rng(11)
    h = 1e-7
    for _ in range(20):
        mount, home_P, pivot = _geometry(rng)
        small = Pose(so3_exp(rng.normal(scale=0.05, size=3)), rng.normal(scale=0.01, size=3))
        pose_e = home_P * small * mount  # near zero coordinates: a few degrees off
        G = coordinate_rates(pose_e, mount, home_P, pivot)

        def g(p: Pose, home_P=home_P, mount=mount, pivot=pivot) -> np.ndarray:
            return coordinates(home_P.inverse() * (p * mount.inverse()), pivot)

        for j in range(6):
            xi = np.zeros(6)
            xi[j] = 1.0
            fd = (g(pose_e.moved(xi, h)) - g(pose_e.moved(xi, -h))) / (2 * h)
            np.testing.assert_allclose(G[:, j], fd, rtol=1e-6, atol=1e-8)


def test_rows_and_margin():
    rng = np.random.default_rng(2)
    mount, home_P, pivot = _geometry(rng)
    tool = StraightTool(0.05)
    half = np.array([0.025, 0.05, 0.00635, *np.radians([5.0, 5.0, 5.0])])
    trans, rot = travel_constraints(mount, home_P, pivot, half, (1e-4, 1e-3))
    small = Pose(so3_exp(np.array([0.01, -0.02, 0.03])), np.array([0.004, -0.002, 0.001]))
    pose_e = home_P * small * mount
    J = rng.normal(size=(6, 6))
    st = State.single(tool, np.zeros(6), pose_e, J, 0.01)
    g = coordinates(small, pivot)
    for c, part in ((trans, slice(0, 3)), (rot, slice(3, 6))):
        rows = c.rows(st)
        assert rows.kind == "ineq" and rows.M.shape == (6, 6)
        G = coordinate_rates(pose_e, mount, home_P, pivot)[part]
        np.testing.assert_allclose(rows.M[:3], 1e3 * 0.01 * G @ J, rtol=1e-12)
        np.testing.assert_allclose(rows.M[3:], -rows.M[:3], rtol=0)
        room = 1e3 * (half[part] - c.margin_kept)
        np.testing.assert_allclose(
            rows.v, np.concatenate([room - 1e3 * g[part], room + 1e3 * g[part]])
        )
        m = c.margin(st)
        assert m.margin == pytest.approx(float(np.min(half[part] - np.abs(g[part]))), abs=1e-15)
        assert m.unit == ("m" if part.start == 0 else "rad")
    with pytest.raises(qpucm.ConfigError, match="PlatformTravel.part"):
        PlatformTravel("roll", mount, home_P, pivot, half[:3], 0.0)


def test_the_qp_keeps_the_hexapod_inside_its_travel_on_the_spiral():
    sc = qpucm.load_scenario("rcm-spiral-7.2", ["controller=qp"])
    ctrl, drive = qpucm.prepare(sc)
    travel = spacefab_travel(ctrl.robot, sc.incision.centre)
    free = run_prepared(sc, ctrl, drive)
    ctrl, drive = qpucm.prepare(sc, constraints=travel)
    held = run_prepared(sc, ctrl, drive)
    assert held.completed and not held.breach.any(), held.reason

    def worst_rotation_deg(record) -> float:
        worst = 0.0
        for T in record.pose:
            pose = Pose(T[:3, :3], T[:3, 3])
            worst = max(worst, float(np.abs(travel[1].values(pose)).max()))
        return float(np.degrees(worst))

    assert worst_rotation_deg(free) > 5.0  # without: past the 5 deg the controller allows
    assert worst_rotation_deg(held) <= 5.0 - np.degrees(travel[1].margin_kept) + 1e-6
