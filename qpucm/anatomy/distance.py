"""The distance from a tool's body to an obstacle, its witness points, and its rate.

The tool's body is its :class:`~qpucm.anatomy.tool_capsules.CapsuleChain` (conservative,
within 1 um of the true body). coal measures the chain's polyline against the obstacle in one
call (``coal.distance``, the least over the capsules: they share one radius); the body's
distance is that less the chain's radius and less the obstacle's normal offset at ``t`` (a
swelling vessel, :mod:`qpucm.anatomy.motion`). Two cases differ:

* the axis inside a solid obstacle: coal's one-call traversal stops at the first overlapping
  chord, so the chain is measured capsule by capsule for the deepest overlap (signed);
* the axis crossing a mesh's surface: the distance is ``-r_chain - offset`` and the normal
  that of the crossed face (a mesh is a surface: its distance is unsigned).

Rate. With ``n`` the unit normal from the obstacle to the tool (world), ``x_e`` the tool's
witness point in R_e and ``(v, w)`` the tool's body twist in R_e (:mod:`qpucm.geometry.se3`),
the tool's witness point moves at ``R (v + w x x_e)`` (world), so, as the witness points are
closest points (their own motion along the surfaces does not change the distance to first
order),

    d(distance)/dt = G @ xi + motion_term,
    G = [ (R^T n)^T, (x_e x R^T n)^T ]  (1, 6),
    motion_term = -n . v_obstacle = -n . translation_velocity(t) - offset_rate(t),

the obstacle's velocity at its witness point entering as in dynamic vector-field
inequalities (Marinho et al., IEEE T-RO 2019). ``G`` is the same for any point of the tool
on the line through the witness points along ``n`` (``n . (w x n) = 0``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import coal
import numpy as np

from qpucm.exceptions import ConfigError, GeometryError
from qpucm.geometry.se3 import Array, Pose
from qpucm.geometry.tools import Tool

from .obstacles import MeshObstacle, Obstacle
from .tool_capsules import CapsuleChain, chain_of

#: Below this axis-to-obstacle distance (m) the normal is taken from coal or the mesh face,
#: not from the witness points (they coincide, or for a crossed mesh, are unreliable).
NORMAL_FROM_POINTS_M = 1e-12


@dataclass(frozen=True, slots=True)
class ObstacleDistance:
    """The distance from a tool's body to one obstacle at one instant.

    Attributes:
        obstacle: the obstacle's name. distance_m: body to obstacle, m (negative when they
            overlap, for a solid obstacle). clearance_m: the obstacle's required clearance.
        point_tool_w: witness point on the tool's body (3,), m, world.
        point_obstacle_w: witness point on the obstacle's surface (3,), m, world.
        normal_w: unit normal from the obstacle to the tool (3,), world.
        capsule: index of the chain's capsule holding the tool's witness.
        s_m: arc length of the tool's centre-curve point nearest the witness, m.
        point_tool_e: the tool's centre-curve witness point (3,), m, R_e.
        G: (1, 6) rate of ``distance_m`` per unit body twist ``(v, w)`` in R_e (m/s per m/s,
            m/s per rad/s).
        motion_term_mps: rate of ``distance_m`` due to the obstacle's motion, m/s.
    """

    obstacle: str
    distance_m: float
    clearance_m: float
    point_tool_w: Array
    point_obstacle_w: Array
    normal_w: Array
    capsule: int
    s_m: float
    point_tool_e: Array
    G: Array
    motion_term_mps: float

    @property
    def margin_m(self) -> float:
        """``distance_m - clearance_m``, m: >= 0 when the clearance holds."""
        return self.distance_m - self.clearance_m

    def rate(self, xi: Array) -> float:
        """d distance_m / dt (m/s) under the tool's body twist ``xi`` (6,), R_e."""
        return float(self.G[0] @ np.asarray(xi, float)) + self.motion_term_mps


_REQUEST = coal.DistanceRequest()
_REQUEST.gjk_tolerance = 1e-9  # coal's default 1e-6 m would eat the 1 um budget


def tool_obstacle_distance(
    tool: Tool | CapsuleChain, pose_w: Pose, obstacle: Obstacle, t_s: float = 0.0
) -> ObstacleDistance:
    """The distance from ``tool``'s body at ``pose_w`` (world <- R_e) to ``obstacle`` at
    time ``t_s`` (s), its witness points, normal and rate (module docstring).

    Args:
        tool: a tool (its default 1 um chain is built once) or a chain.

    Raises:
        ConfigError: naming ``tool_obstacle_distance.<argument>`` for a wrong type.
        GeometryError: the tool's centre curve touches the obstacle where no normal exists.
    """
    chain = tool if isinstance(tool, CapsuleChain) else _chain(tool)
    if not isinstance(pose_w, Pose):
        raise ConfigError("tool_obstacle_distance.pose_w", "must be a Pose (world <- R_e)")
    if not isinstance(obstacle, Obstacle):
        raise ConfigError("tool_obstacle_distance.obstacle", "must be an Obstacle")
    obstacle_tf = obstacle.transform(t_s)
    result = coal.DistanceResult()
    tool_tf = coal.Transform3s(pose_w.R, pose_w.p)
    axis_d = coal.distance(chain.bvh, tool_tf, obstacle.geometry, obstacle_tf, _REQUEST, result)
    capsule = int(result.b1)
    p_axis = result.getNearestPoint1()
    if axis_d < 0.0 and not isinstance(obstacle, MeshObstacle):
        capsule, axis_d, result = _deepest_capsule(chain, pose_w, obstacle, obstacle_tf)
        # coal's normal points from the capsule to the obstacle; its witness lies on the
        # capsule's surface, r behind the axis point
        p_axis = result.getNearestPoint1() - chain.radius * result.normal
    p_obs = result.getNearestPoint2()
    crossing = axis_d <= NORMAL_FROM_POINTS_M and isinstance(obstacle, MeshObstacle)
    if crossing:  # coal's second point is then anywhere on the crossed face: use the first
        p_obs = p_axis
    n = _normal(axis_d, p_axis, p_obs, result, obstacle)
    return _assemble(chain, pose_w, obstacle, t_s, float(axis_d), capsule, p_axis, p_obs, n)


def _assemble(
    chain: CapsuleChain,
    pose_w: Pose,
    obstacle: Obstacle,
    t_s: float,
    axis_d: float,
    capsule: int,
    p_axis: Array,
    p_obs: Array,
    n: Array,
) -> ObstacleDistance:
    """The result from coal's witnesses, on plain floats where numpy's per-call cost on
    3-vectors would exceed the arithmetic (this runs once per obstacle per step)."""
    motion = obstacle.motion
    offset = motion.offset(t_s)
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = pose_w.R.tolist()
    n0, n1, n2 = n.tolist()
    a0, a1, a2 = p_axis.tolist()
    q0, q1, q2 = pose_w.p.tolist()
    d0, d1, d2 = a0 - q0, a1 - q1, a2 - q2
    x0 = r00 * d0 + r10 * d1 + r20 * d2  # x_e = R^T (p_axis - p)
    x1 = r01 * d0 + r11 * d1 + r21 * d2
    x2 = r02 * d0 + r12 * d1 + r22 * d2
    m0 = r00 * n0 + r10 * n1 + r20 * n2  # n_e = R^T n
    m1 = r01 * n0 + r11 * n1 + r21 * n2
    m2 = r02 * n0 + r12 * n1 + r22 * n2
    G = np.array([[m0, m1, m2, x1 * m2 - x2 * m1, x2 * m0 - x0 * m2, x0 * m1 - x1 * m0]])
    v0, v1, v2 = motion.velocity(t_s).tolist()
    motion_term = -(n0 * v0 + n1 * v1 + n2 * v2) - motion.offset_rate(t_s)
    r = chain.radius
    return ObstacleDistance(
        obstacle=obstacle.name,
        distance_m=axis_d - r - offset,
        clearance_m=obstacle.clearance_m,
        point_tool_w=np.array([a0 - r * n0, a1 - r * n1, a2 - r * n2]),
        point_obstacle_w=p_obs + offset * n,
        normal_w=n,
        capsule=capsule,
        s_m=chain.arc_length(capsule, (x0, x1, x2)),
        point_tool_e=np.array([x0, x1, x2]),
        G=G,
        motion_term_mps=motion_term,
    )


def _deepest_capsule(
    chain: CapsuleChain, pose_w: Pose, obstacle: Obstacle, obstacle_tf: coal.Transform3s
) -> tuple[int, float, coal.DistanceResult]:
    """The capsule of deepest overlap with a solid obstacle that holds the chain's axis,
    measured capsule by capsule: ``(index, axis distance (m, < 0), its coal result)``."""
    best: tuple[int, float, coal.DistanceResult] | None = None
    for k, (shape, R, p) in enumerate(chain.capsule_shapes):
        result = coal.DistanceResult()
        tf = coal.Transform3s(pose_w.R @ R, pose_w.R @ p + pose_w.p)
        d = coal.distance(shape, tf, obstacle.geometry, obstacle_tf, _REQUEST, result)
        if best is None or d + chain.radius < best[1]:
            best = (k, d + chain.radius, result)
    assert best is not None  # a chain has at least one capsule
    return best


def _chain(tool: object) -> CapsuleChain:
    if not isinstance(tool, Tool):
        raise ConfigError(
            "tool_obstacle_distance.tool", f"must be a Tool or CapsuleChain, not {type(tool)}"
        )
    return chain_of(tool)


def _normal(
    axis_d: float, p_axis: Array, p_obs: Array, result: coal.DistanceResult, obstacle: Obstacle
) -> Array:
    """Unit normal from the obstacle to the tool (world).

    From the witness points while they are apart (flipped when the axis is inside a solid:
    then ``p_obs - p_axis`` points out). Where they meet: for a mesh, the outward normal of
    the face the axis crosses; for a solid, coal's normal (from the tool to the obstacle,
    hence negated).
    """
    g0, g1, g2 = (p_axis - p_obs).tolist()
    size = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
    if size > NORMAL_FROM_POINTS_M:
        scale = (1.0 if axis_d >= 0.0 else -1.0) / size
        return np.array([g0 * scale, g1 * scale, g2 * scale])
    if isinstance(obstacle, MeshObstacle):  # coal's normal of crossing triangles is arbitrary
        if 0 <= result.b2 < len(obstacle.face_normals):
            face = obstacle.face_normals[int(result.b2)]
            if float(face @ face) > 0.5:
                return np.array(face)
    else:
        coal_normal = np.array(result.normal, dtype=float)
        if abs(float(np.linalg.norm(coal_normal)) - 1.0) < 1e-6:
            return -coal_normal
    raise GeometryError(
        f"the tool's centre curve touches obstacle {obstacle.name!r}: no normal is defined"
    )
