"""Obstacles and meshes through coal (issue 27, item 3): distances against closed forms and
sampled references, the capsule chain's error, G and the motion term against finite
differences, and the mesh readers."""

from __future__ import annotations

import math
import struct

import coal
import numpy as np
import pytest

from qpucm.anatomy import (
    BoxObstacle,
    Breathing,
    CapsuleObstacle,
    CylinderObstacle,
    MeshFileError,
    MeshObstacle,
    Motion,
    PlaneObstacle,
    Pulse,
    SphereObstacle,
    TriangleMesh,
    capsule_chain,
    mesh_io,
    read_mesh,
    tool_obstacle_distance,
    vessel_mesh,
    write_stl,
)
from qpucm.anatomy.tool_capsules import arc_chord_count
from qpucm.exceptions import ConfigError
from qpucm.geometry.se3 import Pose, so3_exp
from qpucm.geometry.tools import ArcTool, SplineTool, StraightTool

UM = 1e-6


def point_triangle_distances(q, corners):
    """Exact distances (M,) from the point ``q`` (3,) to the triangles ``corners`` (M, 3, 3):
    the closest point by Voronoi region of the triangle (vertex, edge, face)."""
    a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
    ab, ac, ap = b - a, c - a, q - a
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp, cp = q - b, q - c
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = 1.0 / (va + vb + vc)
        closest = a + ab * (vb * denom)[:, None] + ac * (vc * denom)[:, None]  # face
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    cases = [
        (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0),
        (vb <= 0) & (d2 >= 0) & (d6 <= 0),
        (vc <= 0) & (d1 >= 0) & (d3 <= 0),
        (d6 >= 0) & (d5 <= d6),
        (d3 >= 0) & (d4 <= d3),
        (d1 <= 0) & (d2 <= 0),
    ]
    values = [
        b + (c - b) * t_bc[:, None],
        a + ac * t_ac[:, None],
        a + ab * t_ab[:, None],
        c,
        b,
        a,
    ]
    for case, value in zip(
        cases, values, strict=True
    ):  # later cases win: vertices over edges over face
        closest = np.where(case[:, None], value, closest)
    return np.linalg.norm(q - closest, axis=1)


class SampledMesh:
    """Exact point-to-mesh distances by brute force over the triangles that may be nearer
    than a bound (their centroid's distance less their size)."""

    def __init__(self, mesh, keep=None):
        corners = np.asarray(mesh.vertices)[np.asarray(mesh.triangles)]
        self.corners = corners if keep is None else corners[keep]
        self.centre = self.corners.mean(axis=1)
        self.reach = np.linalg.norm(self.corners - self.centre[:, None], axis=2).max(axis=1)

    def distance(self, q, bound):
        """The distance from ``q`` (3,) to the mesh, or inf when it exceeds ``bound``."""
        near = np.linalg.norm(self.centre - q, axis=1) - self.reach <= bound
        if not near.any():
            return math.inf
        return float(point_triangle_distances(q, self.corners[near]).min())

    def near(self, points, bound, half):
        """The same mesh cut to the triangles that may lie within ``bound`` of a point within
        ``half`` of one of ``points`` (K, 3)."""
        gap = np.full(len(self.centre), math.inf)
        for p in points:
            gap = np.minimum(gap, np.linalg.norm(self.centre - p, axis=1))
        out = SampledMesh.__new__(SampledMesh)
        keep = gap - self.reach <= bound + half
        out.corners, out.centre, out.reach = self.corners[keep], self.centre[keep], self.reach[keep]
        return out

    def curve_distance(self, curve, length, bound):
        """The distance from the curve ``s -> point`` on [0, length]: 201 samples, then two
        finer grids around each of the best three (spacing down to 10 nm on a 50 mm tool).
        Each sample is measured only against triangles that may beat the best so far."""
        s = np.linspace(0.0, length, 201)
        # a curve point is within half an arc-length step of a sample
        mesh = self.near(np.array([curve(float(x)) for x in s]), bound, (s[1] - s[0]) / 2)
        coarse = []
        for x in s:
            coarse.append(mesh.distance(curve(float(x)), bound))
            bound = min(bound, coarse[-1])
        best = bound
        step = s[1] - s[0]
        for k in np.argsort(coarse)[:3]:
            centre, half = s[k], step
            for _ in range(2):
                fine = np.linspace(max(0.0, centre - half), min(length, centre + half), 101)
                d = []
                for x in fine:
                    d.append(mesh.distance(curve(float(x)), best))
                    best = min(best, d[-1])
                centre, half = fine[int(np.argmin(d))], fine[1] - fine[0]
        return best


# ---------------------------------------------------------------- obstacles, closed forms

STRAIGHT = StraightTool(0.05, 1.0e-3)
ARC = ArcTool(0.02, 0.015, 1.2, bend=[0.0, 0.0, 1.0], diameter=0.8e-3)


def _segment_distance(p, a, b):
    ab = b - a
    u = np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + u * ab)))


def test_sphere_distance_is_the_centre_to_segment_distance_less_both_radii():
    rng = np.random.default_rng(1)
    for _ in range(20):
        pose = Pose(so3_exp(rng.normal(size=3)), rng.normal(size=3) * 0.01)
        centre = (
            pose.act(np.array([0.0, rng.uniform(-0.01, 0.06), 0.0])) + rng.normal(size=3) * 3e-3
        )
        radius = rng.uniform(0.5e-3, 2e-3)
        d = tool_obstacle_distance(STRAIGHT, pose, SphereObstacle("s", centre, radius))
        a, b = pose.act(np.zeros(3)), pose.act(np.array([0.0, 0.05, 0.0]))
        expected = _segment_distance(centre, a, b) - radius - 0.5e-3
        assert d.distance_m == pytest.approx(expected, abs=1e-9)
        if expected > 0:
            assert np.linalg.norm(d.point_tool_w - d.point_obstacle_w) == pytest.approx(
                expected, abs=1e-9
            )


def test_plane_distance_is_the_lowest_end_above_the_wall_less_the_radius():
    rng = np.random.default_rng(2)
    for _ in range(20):
        pose = Pose(so3_exp(rng.normal(size=3)), rng.normal(size=3) * 0.01)
        normal = rng.normal(size=3)
        normal /= np.linalg.norm(normal)
        point = pose.p - normal * rng.uniform(-0.01, 0.03)
        d = tool_obstacle_distance(STRAIGHT, pose, PlaneObstacle("w", point, normal))
        ends = [pose.act(np.zeros(3)), pose.act(np.array([0.0, 0.05, 0.0]))]
        expected = min(normal @ (e - point) for e in ends) - 0.5e-3
        assert d.distance_m == pytest.approx(expected, abs=1e-9)
        np.testing.assert_allclose(d.normal_w, normal, atol=1e-9)


def test_capsule_cylinder_and_box_distances_match_closed_forms_beside_a_straight_tool():
    pose = Pose.identity()  # the tool lies on the y axis, 0 to 50 mm
    capsule = CapsuleObstacle("c", [3e-3, 0.01, -0.01], [3e-3, 0.01, 0.01], 1e-3)
    cylinder = CylinderObstacle("y", [0.0, 0.02, 4e-3], [1.0, 0.0, 0.0], 1.5e-3, 0.01)
    box = BoxObstacle("b", [0.0, 0.03, -5e-3], [4e-3, 4e-3, 2e-3], rotvec_rad=[0, 0, 0.3])
    assert tool_obstacle_distance(STRAIGHT, pose, capsule).distance_m == pytest.approx(
        3e-3 - 1e-3 - 0.5e-3, abs=1e-9
    )
    assert tool_obstacle_distance(STRAIGHT, pose, cylinder).distance_m == pytest.approx(
        4e-3 - 1.5e-3 - 0.5e-3, abs=1e-9
    )
    d = tool_obstacle_distance(STRAIGHT, pose, box)  # a z rotation keeps the top face at z = -4 mm
    assert d.distance_m == pytest.approx(4e-3 - 0.5e-3, abs=1e-9)
    np.testing.assert_allclose(d.normal_w, [0, 0, 1], atol=1e-9)
    assert 0.028 < d.s_m < 0.032 and d.capsule == 0


def test_an_overlap_with_a_solid_reports_the_deepest_penetration():
    sphere = SphereObstacle("s", [0.2e-3, 0.02, 0.0], 1e-3)
    d = tool_obstacle_distance(STRAIGHT, Pose.identity(), sphere)
    assert d.distance_m == pytest.approx(0.2e-3 - 1e-3 - 0.5e-3, abs=1e-9)
    np.testing.assert_allclose(d.normal_w, [-1, 0, 0], atol=1e-9)
    arc_pose = Pose.identity()
    chain = capsule_chain(ARC)
    box = BoxObstacle("b", [0.0, 0.02, 0.2e-3], [4e-3, 6e-3, 2e-3])  # the tool crosses it
    d = tool_obstacle_distance(STRAIGHT, Pose.identity(), box)
    assert d.distance_m == pytest.approx(-(1e-3 - 0.2e-3) - 0.5e-3, abs=1e-8)  # out along -z
    np.testing.assert_allclose(d.normal_w, [0, 0, -1], atol=1e-6)
    beside_tip = ARC.tip + np.array([0.3e-3, 0.0, 0.0])  # x is normal to the arc's plane
    d = tool_obstacle_distance(ARC, arc_pose, SphereObstacle("t", beside_tip, 2e-3))
    assert d.distance_m == pytest.approx(0.3e-3 - 2e-3 - chain.radius, abs=1e-9)
    assert d.capsule == len(chain) - 1


@pytest.mark.parametrize(
    ("build", "field"),
    [
        (lambda: SphereObstacle("s", [0, 0, 0], 5.0), "SphereObstacle.radius_m"),
        (lambda: SphereObstacle("s", [0, 0, 30.0], 1e-3), "SphereObstacle.centre_m"),
        (lambda: SphereObstacle("", [0, 0, 0], 1e-3), "SphereObstacle.name"),
        (lambda: SphereObstacle("s", [0, 0], 1e-3), "SphereObstacle.centre_m"),
        (lambda: PlaneObstacle("w", [0, 0, 0], [0, 0, 0]), "PlaneObstacle.normal"),
        (lambda: CapsuleObstacle("c", [0, 0, 0], [0, 0, 0], 1e-3), "CapsuleObstacle.point_b_m"),
        (lambda: BoxObstacle("b", [0, 0, 0], [1e-3, 0, 1e-3]), "BoxObstacle.size_m[1]"),
        (lambda: BoxObstacle("b", [0, 0, 0], [1e-3] * 3, [0, 0, 90.0]), "BoxObstacle.rotvec_rad"),
        (
            lambda: CylinderObstacle("y", [0, 0, 0], [0, 0, 1], 1e-3, 40.0),
            "CylinderObstacle.length_m",
        ),
        (
            lambda: SphereObstacle("s", [0, 0, 0], 1e-3, clearance_m=1.0),
            "SphereObstacle.clearance_m",
        ),
        (lambda: SphereObstacle("s", [0, 0, 0], 1e-3, motion="pulse"), "SphereObstacle.motion"),
        (lambda: Pulse(0.2e-3, 0.0), "Pulse.period_s"),
        (lambda: Pulse(0.2e-3, 1.0, mode="swirl"), "Pulse.mode"),
        (lambda: Pulse(0.2e-3, 1.0, mode="translation"), "Pulse.direction"),
        (lambda: Breathing(5.0, 4.0, [0, 0, 1]), "Breathing.amplitude_m"),
        (lambda: Breathing(5e-3, 4.0, [0, 0, 1], exponent=2.5), "Breathing.exponent"),
        (lambda: vessel_mesh(n_around=2), "vessel_mesh.n_around"),
        (lambda: vessel_mesh(radius_m=0.05), "vessel_mesh.radius_m"),
        (lambda: capsule_chain(ARC, tolerance_m=1e-10), "capsule_chain.tolerance_m"),
        (lambda: MeshObstacle("m", "septum.stl"), "MeshObstacle.mesh"),
    ],
)
def test_bad_arguments_are_refused_naming_the_field(build, field):
    with pytest.raises(ConfigError) as err:
        build()
    assert err.value.field == field


# ---------------------------------------------------------------- capsule chains


@pytest.mark.parametrize(
    ("radius", "angle"), [(0.005, 0.4), (0.015, 1.2), (0.05, 2.5), (0.2, 0.1), (1.0, 1.5)]
)
def test_an_arc_chain_is_conservative_and_within_1_um_of_the_true_body(radius, angle):
    tool = ArcTool(0.01, radius, angle, bend=[1.0, 0.0, 0.0], diameter=1e-3)
    chain = capsule_chain(tool)
    assert len(chain) == 1 + arc_chord_count(radius, angle, 0.5e-6)
    assert chain.error_bound <= 1e-6 and chain.sagitta > 0.0
    rng = np.random.default_rng(3)
    s = rng.uniform(0.0, tool.length, 300)
    offsets = rng.normal(size=(300, 3)) * 2e-3
    a, b = chain.nodes[:-1], chain.nodes[1:]
    worst = 0.0
    for sk, off in zip(s, offsets, strict=True):
        q = tool.point(float(sk)) + off
        true = np.linalg.norm(q - tool.closest_point(q).point) - tool.diameter / 2
        ab = b - a
        u = np.clip(np.einsum("ij,ij->i", q - a, ab) / np.einsum("ij,ij->i", ab, ab), 0, 1)
        chained = np.linalg.norm(q - (a + u[:, None] * ab), axis=1).min() - chain.radius
        assert chained <= true + 1e-12  # conservative: never farther than the true body
        worst = max(worst, true - chained)
    assert worst <= 1e-6


def test_a_coarse_arc_chain_would_fail_the_check_so_the_check_can_fail():
    tool = ArcTool(0.01, 0.015, 1.2, diameter=1e-3)
    chain = capsule_chain(tool, tolerance_m=1e-4)
    assert chain.error_bound > 1e-6
    mid = tool.point(0.01 + 0.015 * 0.6)
    centre = tool.centre
    q = mid + (mid - centre) / np.linalg.norm(mid - centre) * 3e-3  # outside the bend
    true = 3e-3 - 0.5e-3
    d = tool_obstacle_distance(chain, Pose.identity(), SphereObstacle("q", q, 1e-6))
    assert true - d.distance_m - 1e-6 > 1e-6


def test_a_straight_tool_is_one_exact_capsule_and_a_spline_chain_meets_its_bound():
    chain = capsule_chain(STRAIGHT)
    assert len(chain) == 1 and chain.error_bound == 0.0 and chain.radius == 0.5e-3
    theta = np.linspace(0.0, 1.0, 12)
    points = np.stack([0.0 * theta, 0.02 * np.sin(theta), 0.02 * (1 - np.cos(theta))], 1)
    spline = SplineTool(points, diameter=1e-3)
    chain = capsule_chain(spline)
    assert chain.error_bound <= 1e-6
    dense = np.array([spline.point(float(s)) for s in np.linspace(0, spline.length, 3000)])
    a, b = chain.nodes[:-1], chain.nodes[1:]
    ab = b - a
    worst = 0.0
    for q in dense:
        u = np.clip(np.einsum("ij,ij->i", q - a, ab) / np.einsum("ij,ij->i", ab, ab), 0, 1)
        worst = max(worst, np.linalg.norm(q - (a + u[:, None] * ab), axis=1).min())
    assert worst <= chain.sagitta + 1e-12


# ---------------------------------------------------------------- meshes against sampling


@pytest.fixture(scope="module")
def vessel():
    pose = Pose(so3_exp(np.array([0.3, -0.2, 0.1])), np.array([0.004, 0.035, -0.006]))
    return vessel_mesh(centreline_radius_m=0.012, radius_m=1.2e-3, pose_w=pose)


def _mesh_case(tool, pose, vessel):
    obstacle = MeshObstacle("vessel", vessel, clearance_m=0.3e-3)
    d = tool_obstacle_distance(tool, pose, obstacle)
    assert d.distance_m > 0.0
    curve = lambda s: pose.act(tool.point(s))  # noqa: E731
    # a bound 50 um above coal's axis distance: a reference beyond it reads as the bound,
    # so the check still fails when coal is off by more than 1 um either way
    bound = d.distance_m + tool.diameter / 2 + 50e-6
    reference = SampledMesh(vessel).curve_distance(curve, tool.length, bound)
    return d, reference - tool.diameter / 2


def sampled_mesh_points_to_tool(tool, pose, mesh, around_w, reach=0.6e-3, spacing=10e-6):
    """The least distance from the true tool body to points sampled on the triangles whose
    centroid lies within ``reach`` of ``around_w`` (a barycentric grid of ``spacing``, edges
    and corners included), through the tool's exact closest point. Only the samples whose
    distance to the chain's polyline is within two sagittas of the least can be nearest to
    the curve (the two are within a sagitta of each other), so only they are measured."""
    corners = np.asarray(mesh.vertices)[np.asarray(mesh.triangles)]
    near = corners[np.linalg.norm(corners.mean(axis=1) - around_w, axis=1) < reach]
    samples = []
    for a, b, c in near:
        k = math.ceil(max(np.linalg.norm(b - a), np.linalg.norm(c - a)) / spacing)
        i, j = np.meshgrid(np.arange(k + 1), np.arange(k + 1), indexing="ij")
        keep = i + j <= k
        u, v = i[keep] / k, j[keep] / k
        samples.append(a + u[:, None] * (b - a) + v[:, None] * (c - a))
    local = (np.concatenate(samples) - pose.p) @ pose.R  # R_e
    chain = capsule_chain(tool)
    to_polyline = np.full(len(local), math.inf)
    for a, b in zip(chain.nodes[:-1], chain.nodes[1:], strict=True):
        u = np.clip((local - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
        to_polyline = np.minimum(
            to_polyline, np.linalg.norm(local - a - u[:, None] * (b - a), axis=1)
        )
    candidates = local[to_polyline <= to_polyline.min() + 2 * chain.sagitta + 1e-9]
    best = min(float(np.linalg.norm(q - tool.closest_point(q).point)) for q in candidates)
    return best - tool.diameter / 2


@pytest.mark.parametrize("which", ["straight", "arc"])
def test_mesh_distance_matches_a_sampled_distance_on_the_mesh_to_1_um(which, vessel):
    assert len(vessel.triangles) >= 20_000
    rng = np.random.default_rng(4 if which == "straight" else 5)
    tool = STRAIGHT if which == "straight" else ARC
    checked = 0
    for _ in range(12):
        pose = Pose(so3_exp(rng.normal(size=3) * 0.3), rng.normal(size=3) * 0.004)
        obstacle = MeshObstacle("vessel", vessel)
        if tool_obstacle_distance(tool, pose, obstacle).distance_m <= 0.2e-3:
            continue
        d, true = _mesh_case(tool, pose, vessel)
        assert abs(d.distance_m - true) <= 1e-6
        on_mesh = sampled_mesh_points_to_tool(tool, pose, vessel, d.point_obstacle_w)
        assert d.distance_m - 1e-12 <= on_mesh <= d.distance_m + 1e-6  # conservative, 1 um
        assert np.linalg.norm(d.point_tool_w - d.point_obstacle_w) == pytest.approx(
            d.distance_m, abs=1e-9
        )
        checked += 1
        if checked == 3:
            break
    assert checked == 3


def test_a_vessel_mesh_has_outward_faces_on_its_tube():
    mesh = vessel_mesh(n_around=24, n_along=10)
    corners = mesh.vertices[mesh.triangles]
    centre = corners.mean(axis=1)
    normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    on_line = 0.02 * centre[:, :2] / np.linalg.norm(centre[:, :2], axis=1)[:, None]
    outward = centre - np.column_stack([on_line, np.zeros(len(centre))])
    assert np.all(np.einsum("ij,ij->i", normal, outward) > 0.0)
    assert len(vessel_mesh().triangles) == 20_000


# ---------------------------------------------------------------- rates: G and the motion


def _obstacles(vessel):
    return [
        SphereObstacle("s", [3e-3, 0.02, 1e-3], 1e-3),
        PlaneObstacle("w", [0.0, 0.0, -4e-3], [0.2, 0.1, 1.0]),
        BoxObstacle("b", [4e-3, 0.03, 0.0], [2e-3, 5e-3, 3e-3], rotvec_rad=[0.1, 0.2, 0.3]),
        CylinderObstacle("y", [-4e-3, 0.01, 2e-3], [0.3, 0.0, 1.0], 1e-3, 0.01),
        CapsuleObstacle("c", [-3e-3, 0.04, -0.01], [-3e-3, 0.035, 0.01], 1e-3),
        MeshObstacle("m", vessel),
    ]


@pytest.mark.parametrize("tool", [STRAIGHT, ARC], ids=["straight", "arc"])
def test_G_matches_finite_differences_of_the_distance_under_body_twists(tool, vessel):
    rng = np.random.default_rng(6)
    pose = Pose(so3_exp(np.array([0.05, 0.0, -0.05])), np.array([0.0, 0.0, 0.0]))
    h = 1e-4
    for obstacle in _obstacles(vessel):
        d = tool_obstacle_distance(tool, pose, obstacle)
        for _ in range(3):
            xi = np.concatenate([rng.normal(size=3) * 0.01, rng.normal(size=3) * 0.1])
            up = tool_obstacle_distance(tool, pose.moved(xi, h), obstacle).distance_m
            down = tool_obstacle_distance(tool, pose.moved(xi, -h), obstacle).distance_m
            fd = (up - down) / (2 * h)
            assert d.rate(xi) == pytest.approx(fd, abs=2e-6 + 1e-4 * abs(fd)), obstacle.name


@pytest.mark.parametrize(
    "motion",
    [
        Pulse(0.3e-3, 0.8, phase_rad=0.4),
        Pulse(1e-3, 1.1, mode="translation", direction=[1.0, 0.5, -0.2]),
        Breathing(4e-3, 4.0, [0.1, 0.2, 1.0], exponent=3, phase_rad=0.3),
    ],
    ids=["radial", "translation", "breathing"],
)
def test_the_motion_term_matches_finite_differences_in_time(motion, vessel):
    pose = Pose.identity()
    obstacles = [
        SphereObstacle("s", [3e-3, 0.02, 1e-3], 1e-3, motion=motion),
        MeshObstacle("m", vessel, motion=motion),
    ]
    h = 1e-5
    for obstacle in obstacles:
        for t in (0.13, 0.71, 1.9):
            d = tool_obstacle_distance(ARC, pose, obstacle, t)
            up = tool_obstacle_distance(ARC, pose, obstacle, t + h).distance_m
            down = tool_obstacle_distance(ARC, pose, obstacle, t - h).distance_m
            fd = (up - down) / (2 * h)
            assert d.motion_term_mps == pytest.approx(fd, abs=1e-8 + 1e-5 * abs(fd))
            assert abs(fd) > 1e-6  # the obstacle does move: the check can fail


def test_motions_move_as_stated():
    pulse = Pulse(0.2e-3, 1.0)
    assert pulse.offset(0.0) == 0.0 and pulse.offset(0.5) == pytest.approx(0.2e-3)
    breathing = Breathing(5e-3, 4.0, [0, 0, 2.0])
    np.testing.assert_allclose(breathing.translation(2.0), [0, 0, 5e-3], atol=1e-15)
    np.testing.assert_allclose(breathing.translation(0.0), 0.0, atol=1e-15)
    for motion in (pulse, breathing):
        for t in (0.3, 1.7):
            h = 1e-6
            fd = (motion.translation(t + h) - motion.translation(t - h)) / (2 * h)
            np.testing.assert_allclose(motion.velocity(t), fd, atol=1e-9)
            fd_offset = (motion.offset(t + h) - motion.offset(t - h)) / (2 * h)
            assert motion.offset_rate(t) == pytest.approx(fd_offset, abs=1e-9)


# ---------------------------------------------------------------- readers


def _ascii_stl(mesh):
    lines = ["solid test"]
    for tri in mesh.vertices[mesh.triangles]:
        lines += ["  facet normal 0 0 0", "    outer loop"]
        lines += [f"      vertex {x!r} {y!r} {z!r}" for x, y, z in tri.tolist()]
        lines += ["    endloop", "  endfacet"]
    return "\n".join(lines + ["endsolid test", ""])


def _same_mesh(a, b, atol):
    ca = np.sort(np.round(a.vertices[a.triangles] / atol).reshape(len(a.triangles), -1), axis=0)
    cb = np.sort(np.round(b.vertices[b.triangles] / atol).reshape(len(b.triangles), -1), axis=0)
    assert ca.shape == cb.shape and np.abs(ca - cb).max() <= 1


def test_binary_and_ascii_stl_and_obj_read_back_the_mesh(tmp_path):
    mesh = vessel_mesh(n_around=12, n_along=4)
    binary = write_stl(tmp_path / "v.stl", mesh, unit_m=1e-3)
    _same_mesh(read_mesh(binary, unit_m=1e-3), mesh, 1e-8)
    (tmp_path / "a.stl").write_text(_ascii_stl(mesh))
    read = read_mesh(tmp_path / "a.stl")
    _same_mesh(read, mesh, 1e-12)
    assert len(read.vertices) == len(mesh.vertices)  # shared corners are merged
    obj = ["# a quad and a triangle", "o thing", "v 0 0 0", "v 1 0 0", "v 1 1 0", "v 0 1 0"]
    obj += ["vt 0 0", "vn 0 0 1", "f 1/1/1 2/1/1 3/1/1 4/1/1", "v 0 0 1", "f -1 1 2"]
    (tmp_path / "q.obj").write_text("\n".join(obj))
    quad = read_mesh(tmp_path / "q.obj", unit_m=1e-3)
    np.testing.assert_array_equal(quad.triangles, [[0, 1, 2], [0, 2, 3], [4, 0, 1]])
    assert quad.vertices.max() == pytest.approx(1e-3)
    with_solid = bytearray(binary.read_bytes())
    with_solid[:5] = b"solid"  # a binary file whose header begins like an ASCII one
    (tmp_path / "s.stl").write_bytes(bytes(with_solid))
    assert len(read_mesh(tmp_path / "s.stl").triangles) == len(mesh.triangles)


@pytest.mark.parametrize(
    ("name", "content", "match"),
    [
        ("t.stl", b"\0" * 80 + struct.pack("<I", 10) + b"\0" * 50, "announces 10 triangles"),
        ("s.stl", b"\0" * 20, "too short"),
        ("a.stl", b"solid x\nfacet normal 0 0 0\nouter loop\nvertex 0 0\n", "line 4"),
        ("b.stl", b"solid x\nvertex 0 0 0\nvertex 1 0 0\nendsolid\n", "needs 3 per facet"),
        ("n.stl", b"solid x\nvertex 0 0 nan\nvertex 1 0 0\nvertex 0 1 0\n", "not finite"),
        ("z.stl", b"solid x\nvertex 0 0 0\nvertex 0 0 0\nvertex 0 0 0\n", "zero area"),
        ("f.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n", "vertex 7 does not exist"),
        ("g.obj", b"v 0 0 0\nv 1 0 x\n", "line 2: not a number"),
        ("e.obj", b"# nothing\n", "no face"),
        ("m.ply", b"ply\n", "unknown mesh type '.ply'"),
    ],
)
def test_broken_mesh_files_are_refused_with_a_clear_error(tmp_path, name, content, match):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(MeshFileError, match=match) as err:
        read_mesh(path)
    assert err.value.field == "mesh.file" and name in str(err.value)


def test_missing_and_oversized_files_are_refused(tmp_path, monkeypatch):
    with pytest.raises(MeshFileError, match="cannot read"):
        read_mesh(tmp_path / "none.stl")
    path = write_stl(tmp_path / "v.stl", vessel_mesh(n_around=8, n_along=2))
    monkeypatch.setattr(mesh_io, "MAX_MESH_BYTES", 100)
    with pytest.raises(MeshFileError, match="more than the 100 allowed"):
        read_mesh(path)
    with pytest.raises(ConfigError, match="unit_m"):
        read_mesh(path, unit_m=1000.0)


def test_a_mesh_obstacle_from_a_file_in_mm_is_placed_in_metres(tmp_path):
    mesh = vessel_mesh()
    path = write_stl(tmp_path / "vessel.stl", mesh, unit_m=1e-3)
    from_file = MeshObstacle.from_file("vessel", path, unit_m=1e-3, clearance_m=0.5e-3)
    direct = MeshObstacle("vessel", mesh)
    pose = Pose(np.eye(3), np.array([0.0, 0.0, 5e-3]))
    a = tool_obstacle_distance(STRAIGHT, pose, from_file).distance_m
    b = tool_obstacle_distance(STRAIGHT, pose, direct).distance_m
    assert a == pytest.approx(b, abs=1e-8)  # float32 in the file: nm
    with pytest.raises(ConfigError, match="in mm read as m"):
        MeshObstacle.from_file("vessel", path)
    with pytest.raises(ConfigError, match="TriangleMesh.triangles"):
        TriangleMesh(mesh.vertices, mesh.triangles + len(mesh.vertices))


def test_a_tool_crossing_a_mesh_wall_gets_minus_its_radius_and_the_face_normal():
    mesh = vessel_mesh()  # the tube around the circle of radius 20 mm in the xy plane
    obstacle = MeshObstacle("vessel", mesh, motion=Pulse(0.2e-3, 0.8))
    u = np.array([math.cos(0.7), math.sin(0.7), 0.0])
    R = np.column_stack([np.cross(u, [0.0, 0.0, 1.0]), u, [0.0, 0.0, 1.0]])
    pose = Pose(R, np.array([0.0, 0.0, 0.1e-3]))  # along u: through both walls of the tube
    d = tool_obstacle_distance(STRAIGHT, pose, obstacle, 0.2)
    assert d.distance_m == pytest.approx(-0.5e-3 - obstacle.motion.offset(0.2), abs=1e-9)
    assert abs(d.normal_w @ u) > 0.99
    assert min(abs(d.s_m - 0.0185), abs(d.s_m - 0.0215)) < 0.05e-3


def test_a_motion_of_my_own_moves_the_obstacle_and_enters_the_rate():
    class Drift(Motion):
        def translation(self, t_s):
            return np.array([1e-3 * t_s, 0.0, 0.0])

        def velocity(self, t_s):
            return np.array([1e-3, 0.0, 0.0])

    sphere = SphereObstacle("s", [-3e-3, 0.02, 0.0], 1e-3, motion=Drift())
    at_0 = tool_obstacle_distance(STRAIGHT, Pose.identity(), sphere, 0.0)
    at_1 = tool_obstacle_distance(STRAIGHT, Pose.identity(), sphere, 1.0)
    assert at_1.distance_m == pytest.approx(at_0.distance_m - 1e-3, abs=1e-9)
    assert at_0.motion_term_mps == pytest.approx(-1e-3, abs=1e-12)


@pytest.mark.parametrize("tool", [STRAIGHT, ARC], ids=["straight", "arc"])
def test_the_one_call_polyline_measure_is_the_least_over_the_capsules(tool, vessel):
    """coal measures the chain's polyline in one call; capsule by capsule gives the same."""
    chain = capsule_chain(tool)
    rng = np.random.default_rng(8)
    request = coal.DistanceRequest()
    request.gjk_tolerance = 1e-9
    compared = 0
    for obstacle in _obstacles(vessel):
        for _ in range(4):
            pose = Pose(so3_exp(rng.normal(size=3) * 0.2), rng.normal(size=3) * 2e-3)
            d = tool_obstacle_distance(chain, pose, obstacle)
            if d.distance_m <= 0.0:
                continue
            each = []
            for shape, R, p in chain.capsule_shapes:
                tf = coal.Transform3s(pose.R @ R, pose.R @ p + pose.p)
                result = coal.DistanceResult()
                each.append(
                    coal.distance(
                        shape, tf, obstacle.geometry, obstacle.transform(0.0), request, result
                    )
                )
            assert d.distance_m == pytest.approx(min(each), abs=1e-9), obstacle.name
            assert d.capsule == int(np.argmin(each)) or min(each) == pytest.approx(
                each[d.capsule], abs=1e-9
            )
            compared += 1
    assert compared >= 12
