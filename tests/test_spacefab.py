"""The SpaceFAB hexapod: analytic model against Pinocchio's closed-loop model and finite
differences, FK/IK, workspace, singularities, parameter loading and the drive."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from qpucm.exceptions import ConfigError, GeometryError, UnreachablePose
from qpucm.geometry.se3 import Pose
from qpucm.robots import spacefab, spacefab_reach
from qpucm.robots.base import Drive
from qpucm.robots.data import robot_data_dir
from qpucm.robots.spacefab import HexapodGeometry, SpaceFab
from qpucm.robots.spacefab_pinocchio import (
    actuator_jacobian,
    build_spacefab_model,
    closure_residual,
    configuration,
    constraint_jacobian,
)

WORLD_HOME = Pose.from_rotvec(np.array([0.1, -0.2, 0.3]), np.array([0.3, -0.1, 0.05]))


@pytest.fixture(scope="module")
def robot() -> SpaceFab:
    r = SpaceFab()
    r.place(WORLD_HOME)
    return r


@pytest.fixture(scope="module")
def ref(robot: SpaceFab):
    return build_spacefab_model(robot.geometry)


@pytest.fixture(scope="module")
def poses(robot: SpaceFab) -> list[Pose]:
    """Poses world <- R_e inside the strokes, sampled in 0.8 x the workspace box."""
    ws = robot.workspace
    rng = np.random.default_rng(7)
    out: list[Pose] = []
    while len(out) < 12:
        c = rng.uniform(-0.8, 0.8, 6)
        pose = ws.home * Pose.from_rotvec(c[3:] * ws.rotation_rad, c[:3] * ws.translation_m)
        try:
            robot.inverse(pose)
        except UnreachablePose:
            continue
        out.append(pose)
    return out


def _base_pose(robot: SpaceFab, pose: Pose) -> Pose:
    return robot.base_pose.inverse() * pose


def _pose_error(a: Pose, b: Pose) -> float:
    return float(np.abs(a.log_to(b)).max())


# ---- FK / IK ----------------------------------------------------------------------------
def test_home_is_mid_stroke_and_place_puts_it_at_home_pose(robot: SpaceFab) -> None:
    assert _pose_error(robot.forward(robot.home()), WORLD_HOME) < 1e-12
    np.testing.assert_allclose(robot.inverse(WORLD_HOME), np.zeros(6), atol=1e-14)
    # R_e's y axis is -z of the platform, i.e. of the base at home.
    y_e_in_base = (robot.base_pose.inverse() * WORLD_HOME).R[:, 1]
    np.testing.assert_allclose(y_e_in_base, [0.0, 0.0, -1.0], atol=1e-15)


def test_fk_of_ik_is_identity(robot: SpaceFab, poses: list[Pose]) -> None:
    for pose in poses:
        q = robot.inverse(pose)
        assert _pose_error(robot.forward(q), pose) < 1e-10
        np.testing.assert_allclose(robot.inverse(robot.forward(q)), q, atol=1e-11, rtol=0)


def test_ik_of_fk_is_identity_from_cold_start(poses: list[Pose]) -> None:
    fresh = SpaceFab()  # no warm start, base at the origin
    rng = np.random.default_rng(3)
    half = 0.5 * fresh.limits.q_max
    for _ in range(10):
        q = rng.uniform(-half, half)
        np.testing.assert_allclose(fresh.inverse(fresh.forward(q)), q, atol=1e-11, rtol=0)


def test_branch_selects_the_mirror_assembly() -> None:
    geo = HexapodGeometry.load()
    mirrored = SpaceFab(_replace(geo, branch=(-1, 1, 1)))
    q = mirrored.inverse(mirrored.home_in_base, within_strokes=False)
    offset = -2.0 * geo.strut_offset(0)[:2]  # S_0 jumps through the foot of R_0
    np.testing.assert_allclose(q[:2], offset, atol=1e-12)
    np.testing.assert_allclose(q[2:], 0.0, atol=1e-12)


def test_ik_raises_unreachable_beyond_strokes_and_struts(robot: SpaceFab) -> None:
    with pytest.raises(UnreachablePose, match="stroke"):
        robot.inverse(WORLD_HOME * Pose(np.eye(3), np.array([0.03, 0.0, 0.0])))
    lift = robot.geometry.strut_length_m[0] - robot.geometry.home_height_m
    up = WORLD_HOME * Pose(np.eye(3), np.array([0.0, -(lift + 1e-3), 0.0]))  # -y_e = up
    with pytest.raises(UnreachablePose, match="strut"):
        robot.inverse(up, within_strokes=False)


def test_vertical_struts_raise_geometry_error(robot: SpaceFab) -> None:
    lift = robot.geometry.strut_length_m[0] - robot.geometry.home_height_m
    up = WORLD_HOME * Pose(np.eye(3), np.array([0.0, -lift * (1 - 1e-9), 0.0]))
    with pytest.raises(GeometryError, match="leg singularity"):
        robot.actuator_jacobian(up)


def test_jacobian_refuses_ill_conditioned_pose(
    robot: SpaceFab, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(spacefab, "COND_MAX", 5.0)
    with pytest.raises(GeometryError, match="cond"):
        robot.jacobian(robot.home())


# ---- J_a: analytic, Pinocchio, finite differences ----------------------------------------
def test_actuator_jacobian_matches_finite_differences_of_ik(
    robot: SpaceFab, poses: list[Pose]
) -> None:
    rng = np.random.default_rng(11)
    h = 3e-7  # central differences: truncation ~ h^2, round-off ~ 1e-17 / h
    for pose in poses:
        Ja = robot.actuator_jacobian(pose)
        for _ in range(3):
            xi = rng.normal(size=6)
            qp = robot.inverse(pose.moved(xi, h), within_strokes=False)
            qm = robot.inverse(pose.moved(xi, -h), within_strokes=False)
            np.testing.assert_allclose(Ja @ xi, (qp - qm) / (2 * h), atol=3e-9, rtol=0)


def test_actuator_jacobian_matches_pinocchio_constraints(
    robot: SpaceFab, ref, poses: list[Pose]
) -> None:
    for pose in poses:
        q_full = configuration(ref, _base_pose(robot, pose), robot.inverse(pose))
        np.testing.assert_allclose(
            robot.actuator_jacobian(pose), actuator_jacobian(ref, q_full), atol=1e-10, rtol=0
        )


def test_closure_residual_is_zero_on_sampled_poses(robot: SpaceFab, ref, poses) -> None:
    worst = 0.0
    for pose in poses:
        q = robot.inverse(pose)
        q_full = configuration(ref, _base_pose(robot, pose), q)
        worst = max(worst, float(np.abs(closure_residual(ref, q_full)).max()))
        # The check can fail: a wrong actuator value opens the loop.
        q_bad = configuration(ref, _base_pose(robot, pose), q + np.array([1e-5, 0, 0, 0, 0, 0]))
        assert np.linalg.norm(closure_residual(ref, q_bad)) > 1e-6
    assert worst < 1e-12


def test_pinocchio_constraint_jacobian_is_the_derivative_of_its_residual(
    robot: SpaceFab, ref, poses
) -> None:
    import pinocchio as pin

    rng = np.random.default_rng(5)
    model, h = ref.model, 1e-6
    for pose in poses[:4]:
        q_full = configuration(ref, _base_pose(robot, pose), robot.inverse(pose))
        v = rng.normal(size=model.nv)
        plus = closure_residual(ref, pin.integrate(model, q_full, h * v))
        minus = closure_residual(ref, pin.integrate(model, q_full, -h * v))
        np.testing.assert_allclose(
            constraint_jacobian(ref, q_full) @ v, (plus - minus) / (2 * h), atol=1e-8
        )


def test_pinocchio_model_limits_hold_strokes_and_speeds(robot: SpaceFab, ref) -> None:
    lim = robot.limits
    np.testing.assert_allclose(ref.model.upperPositionLimit[ref.actuator_q_idx], lim.q_max)
    np.testing.assert_allclose(ref.model.lowerPositionLimit[ref.actuator_q_idx], lim.q_min)
    np.testing.assert_allclose(ref.model.velocityLimit[ref.actuator_v_idx], lim.v_max)
    for name in ("base", "platform", "R_e", "leg0_stage_x", "leg2_sphere", "leg1_strut_end"):
        assert ref.model.existFrame(name)


def test_body_jacobian_is_inverse_of_ja_and_matches_fk(robot: SpaceFab, poses) -> None:
    rng = np.random.default_rng(2)
    h = 1e-7
    for pose in poses[:5]:
        q = robot.inverse(pose)
        J = robot.jacobian(q)
        np.testing.assert_allclose(J @ robot.actuator_jacobian(q), np.eye(6), atol=1e-10)
        qdot = rng.normal(size=6) * 1e-3
        twist = robot.forward(q - h * qdot).log_to(robot.forward(q + h * qdot)) / (2 * h)
        np.testing.assert_allclose(J @ qdot, twist, atol=1e-7)


def test_condition_number_over_workspace(robot: SpaceFab, record_property) -> None:
    lo, hi, inside, total = spacefab_reach.workspace_condition(robot, n=3)
    record_property("cond_Ja_range", (lo, hi))
    print(
        f"cond(J_a) over the 3^6 workspace grid ({inside}/{total} in strokes): {lo:.1f}..{hi:.1f}"
    )
    assert inside > 20
    assert 1.0 < lo <= hi < 100.0  # README: 11.5 .. 66.9 on the 7^6 grid


def test_pure_axis_reach_is_close_to_the_sf3000_figures(robot: SpaceFab) -> None:
    table = spacefab_reach.reach_table(robot)
    spec = {"tx": 25.0, "ty": 50.0, "tz": 6.35, "rx": 5.0, "ry": 5.0, "rz": 5.0}
    for axis, (neg, pos) in table.items():
        print(f"{axis}: -{neg:.2f} / +{pos:.2f}")
        for reach in (neg, pos):
            assert 0.95 * spec[axis] <= reach <= 2.0 * spec[axis], (axis, reach)
    assert table["tx"][1] == pytest.approx(25.0, abs=1e-3)
    assert table["ty"][0] == pytest.approx(50.0, abs=1e-3)


def test_workspace_limits_are_the_sf3000_half_ranges_in_re_axes(robot: SpaceFab) -> None:
    ws = robot.workspace
    np.testing.assert_allclose(ws.translation_m, [0.025, 0.00635, 0.05], atol=1e-15)
    np.testing.assert_allclose(ws.rotation_rad, np.full(3, math.radians(5.0)), atol=1e-15)
    assert _pose_error(ws.home, WORLD_HOME) < 1e-12


# ---- drive ------------------------------------------------------------------------------
def test_drive_saturates_speeds_and_strokes_and_records_events(robot: SpaceFab) -> None:
    lim = robot.limits
    drive = Drive(robot, robot.home())
    step = drive.command(np.array([2 * lim.v_max[0], 0, 0, 0, 0, -3 * lim.v_max[5]]), 0.01, 4)
    assert [(e.kind, e.joint, e.action, e.step) for e in step.events] == [
        ("velocity", 0, "saturated", 4),
        ("velocity", 5, "saturated", 4),
    ]
    np.testing.assert_allclose(step.qdot[[0, 5]], [lim.v_max[0], -lim.v_max[5]])
    near = robot.home()
    near[2] = lim.q_max[2] - 1e-5
    drive = Drive(robot, near)
    step = drive.command(np.array([0, 0, lim.v_max[2], 0, 0, 0]), 0.01)
    assert [(e.kind, e.joint) for e in step.events] == [("position", 2)]
    assert drive.q[2] == pytest.approx(lim.q_max[2])


def test_drive_stop_policy_stops_with_a_reason(robot: SpaceFab) -> None:
    drive = Drive(robot, robot.home(), policy="stop")
    step = drive.command(np.full(6, 1.0), 0.01)
    assert step.stopped and "velocity limit of joint 0" in step.reason
    np.testing.assert_array_equal(drive.q, robot.home())


# ---- inputs and parameters --------------------------------------------------------------
def test_bad_configuration_names_the_field(robot: SpaceFab) -> None:
    with pytest.raises(ConfigError, match="^q:"):
        robot.forward(np.zeros(5))
    with pytest.raises(ConfigError, match="^qdot:"):
        robot.integrate(np.zeros(6), np.full(6, np.nan), 0.1)


def _replace(geo: HexapodGeometry, **kw) -> HexapodGeometry:
    import dataclasses

    return dataclasses.replace(geo, **kw)


def _params() -> dict:
    return yaml.safe_load((robot_data_dir("spacefab") / "params.yaml").read_text())


def _break(edit):
    def apply(d: dict) -> dict:
        edit(d)
        return d

    return apply


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (lambda d: d.pop("workspace"), "workspace"),
        (lambda d: d.update(extra=1), "extra"),
        (lambda d: d["legs"].pop(), "legs"),
        (lambda d: d["legs"][1].pop("strut_length_mm"), "legs[1].strut_length_mm"),
        (lambda d: d["legs"][2].update(strut_length_mm="long"), "legs[2].strut_length_mm"),
        (lambda d: d["legs"][0].update(stroke_mm=[50.0]), "legs[0].stroke_mm"),
        (lambda d: d["legs"][0].update(branch=0), "legs[0].branch"),
        (lambda d: d["legs"][2].update(branch=1.5), "legs[2].branch"),
        (lambda d: d["legs"][1].update(strut_tilt_deg=10.0), "strut_tilt_rad[1]"),
        (lambda d: d["legs"][0].update(speed_mm_s=[0.0, 1.0]), "speed_m_s"),
        (lambda d: d["tool_mount"].update(rotvec_deg=[0, 0]), "tool_mount.rotvec_deg"),
    ],
)
def test_bad_params_raise_config_error_naming_the_field(tmp_path: Path, edit, field) -> None:
    d = _params()
    edit(d)
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(d))
    with pytest.raises(ConfigError) as info:
        HexapodGeometry.load(path)
    assert info.value.field == field


def test_params_load_in_si_units() -> None:
    geo = HexapodGeometry.load()
    assert geo.stroke_m[0] == pytest.approx((0.05, 0.1))
    assert geo.strut_length_m[2] == pytest.approx(0.25)
    assert geo.leg_angle_rad[1] == pytest.approx(math.radians(150.0))
    assert geo.home_height_m == pytest.approx(math.sqrt(0.25**2 - 0.08**2), abs=1e-6)
