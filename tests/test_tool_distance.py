"""Tool-to-tool distance (issue 27, item 2): :func:`qpucm.geometry.distance.closest_pair`
against a brute-force sampled distance, its rate against finite differences under rigid
twists, its symmetry, its rows and its refusals of bad input.

The brute force shares no code with the module: it samples both centre curves densely through
the tools' own ``point`` (200 points each), then refines the best few sample pairs with
scipy's L-BFGS-B on the squared distance, again through ``point``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize

from qpucm.exceptions import ConfigError
from qpucm.geometry.distance import (
    ClosestPair,
    closest_pair,
    distance_jacobians,
    distance_rows,
)
from qpucm.geometry.se3 import Pose, so3_exp
from qpucm.geometry.tools import ArcTool, SplineTool, StraightTool, Tool

UM = 1e-6
#: How far below the module's distance the brute force may come, m: the module is exact for
#: straight and arc pieces (measured: 2e-16 m); a spline is refined on its Hermite table,
#: about 2e-10 m off its curve (measured: 2e-12 m).
EXACT = {"straight": 1e-12, "arc": 1e-12, "spline": 2e-10}
PAIRS = [("straight", "straight"), ("straight", "arc"), ("arc", "arc"), ("spline", "straight")]
#: Checked against the brute force too, on fewer cases.
MORE_PAIRS = [("arc", "spline"), ("spline", "spline")]
ALL_PAIRS = PAIRS + MORE_PAIRS
SCENARIOS = ("near", "crossing", "touching", "parallel", "end", "far")
CASES_PER_PAIR = 60  # 10 of each scenario


# --------------------------------------------------------------------------------------------
# Random tools and poses (seeded)


def unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def rotation(rng: np.random.Generator) -> np.ndarray:
    return so3_exp(unit(rng) * rng.uniform(0.0, math.pi))


def straight_tool(rng: np.random.Generator) -> StraightTool:
    return StraightTool(rng.uniform(0.02, 0.15), diameter=rng.uniform(3e-4, 3e-3))


def arc_tool(rng: np.random.Generator) -> ArcTool:
    shaft = 0.0 if rng.random() < 0.2 else rng.uniform(0.005, 0.08)
    return ArcTool(
        shaft,
        rng.uniform(0.005, 0.04),
        rng.uniform(0.2, 3.0),
        bend=unit(rng),
        diameter=rng.uniform(3e-4, 3e-3),
    )


def spline_points(rng: np.random.Generator) -> np.ndarray:
    """Seven points of a gently curving tool from O_e along +y, 40 to 120 mm long."""
    y = np.linspace(0.0, rng.uniform(0.04, 0.12), 7)
    x = rng.uniform(-8.0, 8.0) * y**2 + rng.uniform(-60.0, 60.0) * y**3
    z = rng.uniform(-8.0, 8.0) * y**2 + rng.uniform(-60.0, 60.0) * y**3
    return np.column_stack([x, y, z])


_SPLINES = [SplineTool(spline_points(np.random.default_rng(100 + i))) for i in range(3)]


def make_tool(kind: str, rng: np.random.Generator) -> Tool:
    if kind == "straight":
        return straight_tool(rng)
    if kind == "arc":
        return arc_tool(rng)
    return _SPLINES[int(rng.integers(len(_SPLINES)))]  # a table is read once per tool


def world_tangent(tool: Tool, pose: Pose, s: float) -> np.ndarray:
    return pose.R @ tool.tangent(s)


def placed(tool: Tool, s: float, R: np.ndarray, target: np.ndarray) -> Pose:
    """The pose of rotation ``R`` putting the tool's point at arc length ``s`` on ``target``."""
    return Pose(R, target - R @ tool.point(s))


def make_case(
    kinds: tuple[str, str], scenario: str, rng: np.random.Generator
) -> tuple[Tool, Pose, Tool, Pose]:
    """Two tools and poses, b placed against a as the scenario says."""
    ta, tb = make_tool(kinds[0], rng), make_tool(kinds[1], rng)
    pa = Pose(rotation(rng), rng.uniform(-0.05, 0.05, 3))
    sa, sb = rng.uniform(0.0, ta.length), rng.uniform(0.0, tb.length)
    xa, Ra, Rb = pa.act(ta.point(sa)), pa.R, rotation(rng)
    if scenario == "near":
        return ta, pa, tb, placed(tb, sb, Rb, xa + rng.uniform(0.0, 0.01) * unit(rng))
    if scenario == "far":
        return ta, pa, tb, placed(tb, sb, Rb, xa + rng.uniform(0.03, 0.1) * unit(rng))
    if scenario in ("crossing", "touching"):
        n = np.cross(world_tangent(ta, pa, sa), Rb @ tb.tangent(sb))
        gap = 0.0 if scenario == "crossing" else 0.5 * (ta.diameter + tb.diameter)
        return ta, pa, tb, placed(tb, sb, Rb, xa + gap * n / np.linalg.norm(n))
    if scenario == "parallel":  # b's R_e y axis within 1e-9 to 1e-3 rad of a's
        R = Ra @ so3_exp(unit(rng) * 10.0 ** rng.uniform(-9.0, -3.0))
        y = Ra[:, 1]  # the shafts' direction
        side = np.cross(y, unit(rng))
        lateral = rng.uniform(1e-4, 3e-3) * side / np.linalg.norm(side)
        return ta, pa, tb, placed(tb, 0.0, R, pa.p + lateral + rng.uniform(-0.02, 0.02) * y)
    tip, t = pa.act(ta.tip), world_tangent(ta, pa, ta.length)  # "end": beyond a's tip
    target = tip + rng.uniform(5e-4, 5e-3) * t + rng.uniform(0.0, 2e-3) * unit(rng)
    return ta, pa, tb, placed(tb, sb, Rb, target)


# --------------------------------------------------------------------------------------------
# The brute force


_SAMPLES: dict[int, tuple[Tool, np.ndarray, np.ndarray]] = {}


def sampled(tool: Tool, pose: Pose, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` arc lengths and the tool's points there in the world (R_e points kept per tool)."""
    hit = _SAMPLES.get(id(tool))
    if hit is None or hit[0] is not tool or len(hit[1]) != n:
        s = np.linspace(0.0, tool.length, n)
        hit = _SAMPLES[id(tool)] = (tool, s, np.array([tool.point(x) for x in s]))
    return hit[1], hit[2] @ pose.R.T + pose.p


def brute_force(ta: Tool, pa: Pose, tb: Tool, pb: Pose, n: int = 200) -> float:
    """The centre curves' minimum distance, m, from dense samples refined by L-BFGS-B."""
    sa, Xa = sampled(ta, pa, n)
    sb, Xb = sampled(tb, pb, n)
    D2 = ((Xa[:, None, :] - Xb[None, :, :]) ** 2).sum(axis=2)
    best, seeds = float(D2.min()), []
    flat_d2 = D2.ravel()
    lowest = np.argpartition(flat_d2, 200)[:200]
    for flat in lowest[np.argsort(flat_d2[lowest])]:
        i, j = np.unravel_index(flat, D2.shape)
        if all(abs(i - k) > 4 or abs(j - m) > 4 for k, m in seeds):
            seeds.append((i, j))
        if len(seeds) == 3:
            break

    def f(x: np.ndarray) -> tuple[float, np.ndarray]:
        gap = pb.act(tb.point(float(x[1]))) - pa.act(ta.point(float(x[0])))
        grad = [-gap @ (pa.R @ ta.tangent(float(x[0]))), gap @ (pb.R @ tb.tangent(float(x[1])))]
        return float(gap @ gap), 2.0 * np.array(grad)

    bounds = [(0.0, ta.length), (0.0, tb.length)]
    for i, j in seeds:
        res = minimize(
            f,
            [sa[i], sb[j]],
            jac=True,
            method="L-BFGS-B",
            bounds=bounds,
            options={"ftol": 1e-16, "gtol": 1e-13, "maxiter": 200},
        )
        best = min(best, float(res.fun))
    return math.sqrt(max(best, 0.0))


def cases(
    kinds: tuple[str, str], seed: int, per: int = CASES_PER_PAIR // len(SCENARIOS)
) -> list[tuple[str, Tool, Pose, Tool, Pose]]:
    rng = np.random.default_rng(seed)
    return [(sc, *make_case(kinds, sc, rng)) for sc in SCENARIOS for _ in range(per)]


def check_consistent(pair: ClosestPair, ta: Tool, pa: Pose, tb: Tool, pb: Pose, tol: float):
    """The witnesses are the tools' points at s_a, s_b and the distances agree with them."""
    np.testing.assert_allclose(pair.point_a_w, pa.act(ta.point(pair.s_a)), atol=tol)
    np.testing.assert_allclose(pair.point_b_w, pb.act(tb.point(pair.s_b)), atol=tol)
    gap = pair.point_b_w - pair.point_a_w
    assert abs(np.linalg.norm(gap) - pair.centre_distance_m) <= 1e-15
    radii = 0.5 * (ta.diameter + tb.diameter)
    assert pair.distance_m == pytest.approx(pair.centre_distance_m - radii, abs=1e-15)
    assert abs(np.linalg.norm(pair.normal_w) - 1.0) < 1e-12
    if pair.centre_distance_m > 1e-9:
        np.testing.assert_allclose(pair.normal_w * pair.centre_distance_m, gap, atol=1e-15)


# --------------------------------------------------------------------------------------------
# (1) Against the brute force


@pytest.mark.parametrize("kinds", ALL_PAIRS, ids=["-".join(k) for k in ALL_PAIRS])
def test_distance_matches_brute_force(kinds):
    exact = max(EXACT[kinds[0]], EXACT[kinds[1]])
    consistent = 1e-12 if exact < 1e-10 else 1e-8  # a spline's s is its table's (4e-9 m)
    worst = {}
    per = 2 if kinds in MORE_PAIRS else CASES_PER_PAIR // len(SCENARIOS)
    for k, (scenario, ta, pa, tb, pb) in enumerate(cases(kinds, 27 + ALL_PAIRS.index(kinds), per)):
        pair = closest_pair(ta, pa, tb, pb)
        ref = brute_force(ta, pa, tb, pb)
        err = pair.centre_distance_m - ref
        assert abs(err) <= UM, f"case {k} ({scenario}): {pair.centre_distance_m} vs {ref}"
        assert err <= exact, f"case {k} ({scenario}): the brute force is {err:g} m closer"
        check_consistent(pair, ta, pa, tb, pb, consistent)
        worst[scenario] = max(worst.get(scenario, 0.0), abs(err))
    assert set(worst) == set(SCENARIOS)


def test_crossing_segments_touch_and_parallel_segments_take_the_overlap():
    a = StraightTool(0.1, diameter=1e-3)
    crossing = closest_pair(a, Pose.identity(), a, Pose(so3_exp([0.0, 0.0, 0.5]), np.zeros(3)))
    assert crossing.centre_distance_m == pytest.approx(0.0, abs=1e-15)
    assert crossing.distance_m == pytest.approx(-1e-3, abs=1e-15)
    np.testing.assert_allclose(abs(crossing.normal_w), [0.0, 0.0, 1.0], atol=1e-12)
    shifted = Pose(np.eye(3), np.array([2e-3, 0.03, 0.0]))  # overlap s in [0.03, 0.1]
    parallel = closest_pair(a, Pose.identity(), a, shifted)
    assert parallel.centre_distance_m == pytest.approx(2e-3, abs=1e-15)
    assert parallel.s_a == pytest.approx(0.065, abs=1e-12)
    np.testing.assert_allclose(parallel.normal_w, [1.0, 0.0, 0.0], atol=1e-12)


def two_minima_case(shift: float) -> tuple[Tool, Pose, Tool, Pose]:
    """A near-straight arc b (radius 2 m) along a chord of arc a (radius 20 mm), its middle
    0.1 mm out of a's plane, bowing towards it: two local minima (25 um) over the two
    crossings, equal by symmetry; when b slides ``shift`` m along the chord one of them is
    lower by about ``1e-2 * |shift|`` (1.7 um for 0.2 mm)."""
    a = ArcTool(0.0, 0.02, 3.0, bend=[1.0, 0.0, 0.0])
    b = ArcTool(0.0, 2.0, 0.05, bend=[0.0, 0.0, 1.0])
    centre, mid = a.centre, 1.5  # a's symmetry axis is at phi = 1.5
    axis = np.array([-math.cos(mid), math.sin(mid), 0.0])
    chord, z = np.array([math.sin(mid), math.cos(mid), 0.0]), np.array([0.0, 0.0, 1.0])
    t_mid, n_mid = b.tangent(0.05), -b.curvature(0.05) / np.linalg.norm(b.curvature(0.05))
    local = np.column_stack([t_mid, n_mid, np.cross(t_mid, n_mid)])
    R = np.column_stack([chord, z, np.cross(chord, z)]) @ local.T  # b's mid along the chord
    target = centre + 0.01 * axis + 1e-4 * z + shift * chord
    return a, Pose.identity(), b, placed(b, 0.05, R, target)


def test_of_two_near_equal_minima_the_lower_is_found():
    """Both minima lie within the scan's bound of each other: each is refined, the lower
    kept (in either order of the tools, so whichever arc is scanned)."""
    for shift in (0.0, 2e-4, -2e-4):
        ta, pa, tb, pb = two_minima_case(shift)
        ref = brute_force(ta, pa, tb, pb)
        for pair in (closest_pair(ta, pa, tb, pb), closest_pair(tb, pb, ta, pa)):
            assert pair.centre_distance_m == pytest.approx(ref, abs=1e-12)
    low, high = two_minima_case(2e-4), two_minima_case(-2e-4)
    assert closest_pair(*low).s_a < 0.02 * 1.5 < closest_pair(*high).s_a  # a's middle


def test_segment_on_the_axis_of_an_arc():
    """Every arc point is equally far from a segment along the circle's axis through its
    centre: the quartic vanishes; the ends still give the distance."""
    arc = ArcTool(0.0, 0.02, 1.0, bend=[1.0, 0.0, 0.0])
    normal = arc.normal  # the arc's plane normal, R_e
    seg = StraightTool(0.05)
    R = np.column_stack([np.cross(normal, [1.0, 0.0, 0.0]), normal, [1.0, 0.0, 0.0]])
    if np.linalg.det(R) < 0:
        R[:, 0] *= -1.0
    pose_b = Pose(R, arc.centre - 0.01 * normal)  # through the plane
    pair = closest_pair(arc, Pose.identity(), seg, pose_b)
    assert pair.centre_distance_m == pytest.approx(0.02, abs=1e-15)
    assert pair.centre_distance_m == pytest.approx(
        brute_force(arc, Pose.identity(), seg, pose_b), abs=UM
    )


# --------------------------------------------------------------------------------------------
# (2) The rate of the distance against finite differences


def generic_cases(kinds: tuple[str, str], seed: int, n: int):
    """Random ``near`` cases, skipping (by construction of the filter, before any Jacobian is
    taken) those where the distance need not be differentiable: centre curves within 1 mm
    (crossing), or witness tangents within 18 deg of parallel (a continuum of minima)."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        ta, pa, tb, pb = make_case(kinds, "near", rng)
        pair = closest_pair(ta, pa, tb, pb)
        ua, ub = world_tangent(ta, pa, pair.s_a), world_tangent(tb, pb, pair.s_b)
        if pair.centre_distance_m > 1e-3 and abs(ua @ ub) < 0.95:
            out.append((ta, pa, tb, pb, pair))
    return out


H = 1e-6  # s, of a unit twist (1e-6 m, 1e-6 rad)


def finite_difference_rows(ta: Tool, pa: Pose, tb: Tool, pb: Pose) -> tuple[np.ndarray, ...]:
    rows = np.zeros((2, 6))
    for k in range(6):
        xi = np.eye(6)[k]
        for side in (0, 1):
            pose = (pa, pb)[side]
            d = [
                closest_pair(
                    ta,
                    pose.moved(sign * xi, H) if side == 0 else pa,
                    tb,
                    pose.moved(sign * xi, H) if side == 1 else pb,
                ).distance_m
                for sign in (1.0, -1.0)
            ]
            rows[side, k] = (d[0] - d[1]) / (2.0 * H)
    return rows[0:1], rows[1:2]


@pytest.mark.parametrize("kinds", PAIRS, ids=["-".join(k) for k in PAIRS])
def test_jacobians_match_finite_differences(kinds):
    for ta, pa, tb, pb, pair in generic_cases(kinds, 270 + PAIRS.index(kinds), 8):
        Ga, Gb = distance_jacobians(pair)
        assert Ga.shape == Gb.shape == (1, 6)
        fa, fb = finite_difference_rows(ta, pa, tb, pb)
        np.testing.assert_allclose(Ga, fa, atol=1e-6)
        np.testing.assert_allclose(Gb, fb, atol=1e-6)


def test_rows_bound_the_predicted_distance():
    """``A_a xi_a + A_b xi_b <= b`` is ``-(1e3 dt) d(distance)/dt <= 1e3 dt eta (d - d_safe)``:
    over a short step the row's left side is the distance lost, in mm."""
    ta, pa, tb, pb, pair = generic_cases(("straight", "arc"), 5, 1)[0]
    eta, d_safe, dt = 20.0, 5e-4, 1e-3
    rows = distance_rows(pair, eta, d_safe, dt)
    Ga, Gb = distance_jacobians(pair)
    np.testing.assert_allclose(rows.A_a, -1e3 * dt * Ga)
    np.testing.assert_allclose(rows.A_b, -1e3 * dt * Gb)
    assert rows.b[0] == pytest.approx(1e3 * dt * eta * (pair.distance_m - d_safe))
    rng = np.random.default_rng(6)
    xa, xb = rng.normal(size=6) * 1e-2, rng.normal(size=6) * 1e-2
    after = closest_pair(ta, pa.moved(xa, dt), tb, pb.moved(xb, dt))
    lost_mm = 1e3 * (pair.distance_m - after.distance_m)
    assert (rows.A_a @ xa + rows.A_b @ xb)[0] == pytest.approx(lost_mm, abs=1e-6)
    Ja, Jb = rng.normal(size=(6, 3)), rng.normal(size=(6, 4))
    x = rng.normal(size=7)
    M = rows.joint_row(Ja, slice(0, 3), Jb, slice(3, 7), 7)
    assert M @ x == pytest.approx(rows.A_a @ Ja @ x[:3] + rows.A_b @ Jb @ x[3:])
    same = rows.joint_row(Ja, slice(0, 3), Ja, slice(0, 3), 3)  # two tools of one robot
    assert same @ x[:3] == pytest.approx((rows.A_a + rows.A_b) @ Ja @ x[:3])


# --------------------------------------------------------------------------------------------
# (3) Symmetry


@pytest.mark.parametrize("kinds", PAIRS, ids=["-".join(k) for k in PAIRS])
def test_distance_is_symmetric(kinds):
    for _, ta, pa, tb, pb in cases(kinds, 2700 + PAIRS.index(kinds))[::3]:
        ab, ba = closest_pair(ta, pa, tb, pb), closest_pair(tb, pb, ta, pa)
        assert ab.distance_m == pytest.approx(ba.distance_m, abs=1e-12)
    for ta, pa, tb, pb, ab in generic_cases(kinds, 2800 + PAIRS.index(kinds), 6):
        ba = closest_pair(tb, pb, ta, pa)
        assert (ab.s_a, ab.s_b) == pytest.approx((ba.s_b, ba.s_a), abs=1e-6)
        np.testing.assert_allclose(ab.normal_w, -ba.normal_w, atol=1e-12)


# --------------------------------------------------------------------------------------------
# (4) Bad input


BAD = [
    ("tool_a", lambda a, p: closest_pair(object(), p, a, p)),  # type: ignore[arg-type]
    ("tool_b", lambda a, p: closest_pair(a, p, "needle", p)),  # type: ignore[arg-type]
    ("pose_a", lambda a, p: closest_pair(a, Pose(np.eye(3), np.array([np.nan, 0, 0])), a, p)),
    ("pose_b", lambda a, p: closest_pair(a, p, a, Pose(np.full((3, 3), np.inf), np.zeros(3)))),
    ("pose_b", lambda a, p: closest_pair(a, p, a, Pose(2.0 * np.eye(3), np.zeros(3)))),
    ("pose_a", lambda a, p: closest_pair(a, np.eye(4), a, p)),  # type: ignore[arg-type]
    ("eta", lambda a, p: distance_rows(closest_pair(a, p, a, p), -1.0, 0.0, 1e-3)),
    ("eta", lambda a, p: distance_rows(closest_pair(a, p, a, p), 2e3, 0.0, 1e-3)),
    ("d_safe", lambda a, p: distance_rows(closest_pair(a, p, a, p), 10.0, 1.0, 1e-3)),
    ("dt", lambda a, p: distance_rows(closest_pair(a, p, a, p), 10.0, 0.0, math.nan)),
]


@pytest.mark.parametrize(("field", "call"), BAD, ids=[f"{f}-{i}" for i, (f, _) in enumerate(BAD)])
def test_bad_input_names_the_argument(field, call):
    tool, pose = StraightTool(0.05), Pose(np.eye(3), np.array([0.0, 0.0, 0.01]))
    with pytest.raises(ConfigError) as err:
        call(tool, pose)
    assert err.value.field == field
    assert str(err.value).startswith(f"{field}: ")


def test_an_unknown_tool_kind_is_refused_by_name():
    class Bent(Tool):  # a Tool, but no piece decomposition is known for it
        length, diameter = 0.05, 1e-3

        def point(self, s):
            return np.array([0.0, s, 0.0])

        tangent = curvature = closest_point = point  # never called

    with pytest.raises(ConfigError, match=r"^tool_b: must be a StraightTool, ArcTool or Spline"):
        closest_pair(StraightTool(0.05), Pose.identity(), Bent(), Pose.identity())
