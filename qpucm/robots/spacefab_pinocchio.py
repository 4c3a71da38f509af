"""A Pinocchio closed-loop reference model of the SpaceFAB hexapod (tests, visualisation).

Pinocchio 4.1 models closed loops as a kinematic tree plus constraints, so the hexapod is
a tree cut at the three spherical joints:

* the platform hangs from the base B (Pinocchio's universe) by a free-flyer joint, whose
  configuration is ``B <- P`` and whose velocity is the platform's body twist in P;
* each leg's strut hangs from the platform by a revolute joint about ``a_i``;
* each leg's stage is a chain ``B -> PX (u_i) -> PY (v_i)`` carrying the spherical centre;
* one ``PointAnchorConstraintModel`` per leg joins the strut end to the spherical centre.

Configuration layout (nq = 16, nv = 15) in joint order: free flyer (7 / 6), the three
revolutes (1 each), then the stages ``x_0, y_0, x_1, y_1, x_2, y_2`` (1 each). Actuator
strokes and speeds are in ``model.lower/upperPositionLimit`` and ``model.velocityLimit``.

Frames for drawing: ``base``, ``platform``, ``R_e``, and per leg ``leg{i}_stage_x`` (the x
carriage), ``leg{i}_sphere`` (the spherical centre S_i on the y carriage),
``leg{i}_revolute`` (R_i, x axis along a_i) and ``leg{i}_strut_end`` (the strut's lower end).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from qpucm.geometry.se3 import Array, Pose
from qpucm.robots.spacefab_geometry import HexapodGeometry

_INERTIA = pin.Inertia(0.1, np.zeros(3), 1e-4 * np.eye(3))  # nominal: kinematics only


class SpaceFabModel(NamedTuple):
    """The reference model.

    Attributes:
        model: the tree (pin.Model), base frame B = universe.
        constraint_models: the three ``PointAnchorConstraintModel`` (strut end == S_i).
        actuator_q_idx, actuator_v_idx: indices of ``(x_0, y_0, ..., y_2)`` in q and v (6,).
        revolute_q_idx: indices of the three revolute angles in q (3,).
        geometry: the geometry it was built from.
    """

    model: pin.Model
    constraint_models: list[pin.PointAnchorConstraintModel]
    actuator_q_idx: list[int]
    actuator_v_idx: list[int]
    revolute_q_idx: list[int]
    geometry: HexapodGeometry


def _se3(pose: Pose) -> pin.SE3:
    return pin.SE3(np.asarray(pose.R, float), np.asarray(pose.p, float))


def _revolute_frame(geo: HexapodGeometry, i: int) -> Array:
    """Rotation P <- revolute joint (3, 3): x = a_i, y = home strut direction (to S_i)."""
    a = geo.revolute_axis(i)
    d = geo.stage_centre(i) - (geo.revolute_point(i) + np.array([0, 0, geo.home_height_m]))
    d /= np.linalg.norm(d)
    return np.column_stack([a, d, np.cross(a, d)])


def _add_frame(model: pin.Model, name: str, joint: int, placement: pin.SE3) -> None:
    parent = model.getFrameId(model.names[joint]) if joint > 0 else 0
    model.addFrame(pin.Frame(name, joint, parent, placement, pin.FrameType.OP_FRAME))


def build_spacefab_model(geometry: HexapodGeometry) -> SpaceFabModel:
    """Build the tree and its three point-anchor constraints (see the module docstring)."""
    model = pin.Model()
    model.name = "spacefab"
    _add_frame(model, "base", 0, pin.SE3.Identity())
    jp = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "platform_joint")
    model.appendBodyToJoint(jp, _INERTIA, pin.SE3.Identity())
    _add_frame(model, "platform", jp, pin.SE3.Identity())
    _add_frame(model, "R_e", jp, _se3(geometry.mount))
    struts = []
    for i in range(3):
        place = pin.SE3(_revolute_frame(geometry, i), geometry.revolute_point(i))
        jr = model.addJoint(jp, pin.JointModelRX(), place, f"leg{i}_revolute_joint")
        model.appendBodyToJoint(jr, _INERTIA, pin.SE3.Identity())
        _add_frame(model, f"leg{i}_revolute", jr, pin.SE3.Identity())
        end = pin.SE3(np.eye(3), np.array([0.0, geometry.strut_length_m[i], 0.0]))
        _add_frame(model, f"leg{i}_strut_end", jr, end)
        struts.append((jr, end))
    carriages = [_add_stage(model, geometry, i) for i in range(3)]
    _set_limits(model, geometry)
    constraints = [
        pin.PointAnchorConstraintModel(model, jr, end, jy, pin.SE3.Identity())
        for (jr, end), jy in zip(struts, carriages, strict=True)
    ]
    act_q = [model.joints[j].idx_q for i in range(3) for j in (carriages[i] - 1, carriages[i])]
    act_v = [model.joints[j].idx_v for i in range(3) for j in (carriages[i] - 1, carriages[i])]
    rev_q = [model.joints[jr].idx_q for jr, _ in struts]
    return SpaceFabModel(model, constraints, act_q, act_v, rev_q, geometry)


def _add_stage(model: pin.Model, geo: HexapodGeometry, i: int) -> int:
    """Add leg i's XY stage (x joint then y joint); returns the y joint's id."""
    t = geo.stage_angle_rad[i]
    rot = np.array([[math.cos(t), -math.sin(t), 0.0], [math.sin(t), math.cos(t), 0.0], [0, 0, 1]])
    jx = model.addJoint(0, pin.JointModelPX(), pin.SE3(rot, geo.stage_centre(i)), f"leg{i}_x")
    model.appendBodyToJoint(jx, _INERTIA, pin.SE3.Identity())
    _add_frame(model, f"leg{i}_stage_x", jx, pin.SE3.Identity())
    jy = model.addJoint(jx, pin.JointModelPY(), pin.SE3.Identity(), f"leg{i}_y")
    model.appendBodyToJoint(jy, _INERTIA, pin.SE3.Identity())
    _add_frame(model, f"leg{i}_sphere", jy, pin.SE3.Identity())
    return jy


def _set_limits(model: pin.Model, geo: HexapodGeometry) -> None:
    lo, hi = model.lowerPositionLimit.copy(), model.upperPositionLimit.copy()
    vmax = model.velocityLimit.copy()
    lo[:3], hi[:3] = -1.0, 1.0  # platform position (m): loose, the strokes bound it
    lo[3:7], hi[3:7] = -1.01, 1.01  # quaternion components
    vmax[:6] = 1e3
    for i in range(3):
        jr = model.getJointId(f"leg{i}_revolute_joint")
        lo[model.joints[jr].idx_q], hi[model.joints[jr].idx_q] = -math.pi, math.pi
        vmax[model.joints[jr].idx_v] = 1e3
        for k, axis in enumerate("xy"):
            j = model.joints[model.getJointId(f"leg{i}_{axis}")]
            half = 0.5 * geo.stroke_m[i][k]
            lo[j.idx_q], hi[j.idx_q] = -half, half
            vmax[j.idx_v] = geo.speed_m_s[i][k]
    model.lowerPositionLimit, model.upperPositionLimit, model.velocityLimit = lo, hi, vmax


def configuration(ref: SpaceFabModel, base_from_ee: Pose, q_act: Array) -> Array:
    """Full tree configuration (nq,) for the pose ``B <- R_e`` and actuators ``q_act`` (6,)
    (from the analytic IK): free flyer ``B <- P``, revolute angles from the struts."""
    geo, model = ref.geometry, ref.model
    T_bp = base_from_ee * geo.mount.inverse()
    q = pin.neutral(model)
    quat = pin.Quaternion(np.asarray(T_bp.R, float))
    q[:3] = T_bp.p
    q[3:7] = quat.coeffs()  # (x, y, z, w), Pinocchio's order
    for i in range(3):
        u, v = geo.stage_axes(i)
        S = geo.stage_centre(i) + q_act[2 * i] * u + q_act[2 * i + 1] * v
        d_p = T_bp.inverse_act(S) - geo.revolute_point(i)  # strut in P
        d_j = _revolute_frame(geo, i).T @ d_p  # rotate about x: (0, L cos, L sin)
        q[ref.revolute_q_idx[i]] = math.atan2(d_j[2], d_j[1])
    q[ref.actuator_q_idx] = q_act
    return q


def closure_residual(ref: SpaceFabModel, q: Array) -> Array:
    """Stacked constraint position errors (9,) in m: strut end minus spherical centre."""
    data = ref.model.createData()
    pin.forwardKinematics(ref.model, data, q)
    out = []
    for cm in ref.constraint_models:
        cd = cm.createData()
        cm.calc(ref.model, data, cd)
        out.append(np.array(cd.constraint_position_error, float).ravel())
    return np.concatenate(out)


def constraint_jacobian(ref: SpaceFabModel, q: Array) -> Array:
    """Stacked constraint Jacobians (9, nv) of the three point anchors at ``q``."""
    data = ref.model.createData()
    pin.computeJointJacobians(ref.model, data, q)
    rows = []
    for cm in ref.constraint_models:
        cd = cm.createData()
        cm.calc(ref.model, data, cd)
        rows.append(np.array(cm.jacobian(ref.model, data, cd)))
    return np.vstack(rows)


def actuator_jacobian(ref: SpaceFabModel, q: Array) -> Array:
    """J_a (6, 6) from the constraint Jacobians: actuator rates = J_a @ xi_e, ``xi_e`` the
    body twist (v, omega) of R_e in R_e. Solves ``Jc_passive [w_rev; qdot_act] = -Jc_p v_p``
    for the 9 passive + actuated rates, with ``v_p = Ad(P <- R_e) xi_e``."""
    Jc = constraint_jacobian(ref, q)
    rev_v = [
        ref.model.joints[ref.model.getJointId(f"leg{i}_revolute_joint")].idx_v for i in range(3)
    ]
    cols = rev_v + list(ref.actuator_v_idx)
    rates = -np.linalg.solve(Jc[:, cols], Jc[:, :6])  # (9, 6) per platform body twist
    ad = _se3(ref.geometry.mount).toActionMatrix()  # (6, 6) maps R_e twists to P twists
    return rates[3:, :] @ ad
