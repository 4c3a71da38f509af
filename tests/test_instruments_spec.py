"""The scenario schema of several instruments and the anatomy (issue 27, items 1, 3 and 4):
both forms parse, every bad input is refused naming its field, obstacles get their SI sizes,
a mesh file is found beside its scenario file, and the built-ins parse and start."""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
import yaml

from qpucm.anatomy import (
    BoxObstacle,
    Breathing,
    CapsuleObstacle,
    CylinderObstacle,
    MeshObstacle,
    PlaneObstacle,
    Pulse,
    SphereObstacle,
    tool_obstacle_distance,
    vessel_mesh,
    write_stl,
)
from qpucm.exceptions import ConfigError, UnknownNameError
from qpucm.geometry.distance import closest_pair
from qpucm.scenarios.instruments import (
    instrument_scenario_names,
    is_multi,
    load_multi_scenario,
    parse_multi_scenario,
)
from qpucm.scenarios.model import apply_overrides, builtin_names, load_scenario, parse_scenario
from qpucm.scenarios.obstacles_spec import make_obstacle
from qpucm.scenarios.runner import prepare, start_poses

TOOL = {"type": "straight", "length_mm": 60, "diameter_mm": 1.0}


def entry(name: str, x_mm: float) -> dict[str, Any]:
    """An instrument through an RCM port at (x, 0, 0) mm, its tip 20 mm below it."""
    return {
        "name": name,
        "robot": "ideal",
        "tool": dict(TOOL),
        "incision": {"centre_mm": [x_mm, 0, 0], "normal": [0, 0, -1]},
        "path": {
            "type": "line",
            "start_mm": [x_mm, 0, -20],
            "direction": [0, 1, 0],
            "length_mm": 2,
        },
        "start": {"phase": "inside"},
    }


def two_tools() -> dict[str, Any]:
    return {
        "name": "two",
        "controller": "qp",
        "Te_s": 0.01,
        "max_time_s": 5,
        "gains": {"lambda": 2, "gamma": 3},
        "instruments": [entry("left", -4), entry("right", 4)],
    }


def single() -> dict[str, Any]:
    spec = entry("unused", 0)
    del spec["name"]
    return {"name": "one", "Te_s": 0.01, "max_time_s": 5, **spec}


def sphere(**extra: Any) -> dict[str, Any]:
    return {"type": "sphere", "centre_mm": [0, 5, -20], "radius_mm": 1.0, **extra}


# --- the two forms ------------------------------------------------------------------------


def test_form_a_builds_one_named_scenario_per_instrument_over_the_shared_keys():
    spec = two_tools()
    spec["instruments"][0]["gains"] = {"lambda": 7}  # merged over the shared gains
    ms = parse_multi_scenario(spec)
    assert ms.instrument_names == ("left", "right")
    left, right = (i.scenario for i in ms.instruments)
    assert (left.name, right.name) == ("two/left", "two/right")
    assert (left.gains.lam, left.gains.gamma) == (7.0, 3.0)
    assert (right.gains.lam, right.gains.gamma) == (2.0, 3.0)
    assert left.controller == right.controller == ms.controller == "qp"
    assert np.allclose(right.incision.centre, [4e-3, 0, 0])
    assert ms.coupling == "coupled" and ms.obstacles == ()
    assert ms.tool_clearance_m == pytest.approx(0.5e-3) and ms.eta_per_s == 5.0
    assert ms.dt == 0.01 and ms.max_time == 5.0


def test_default_instrument_names_are_i0_i1():
    spec = two_tools()
    for e in spec["instruments"]:
        del e["name"]
    assert parse_multi_scenario(spec).instrument_names == ("i0", "i1")


def test_coupling_is_read_and_taken_out_of_every_instrument_qp_section():
    spec = apply_overrides(two_tools(), ["qp.coupling=independent", "qp.margin_mm=0.1"])
    ms = parse_multi_scenario(spec)
    assert ms.coupling == "independent"
    assert all(i.scenario.qp == {"margin_mm": 0.1} for i in ms.instruments)
    assert spec["qp"]["coupling"] == "independent"  # the input is not changed


def test_form_b_is_the_single_form_with_obstacles_and_one_instrument_main():
    spec = {**single(), "obstacles": [sphere(clearance_mm=0.3)], "clearance": {"eta_per_s": 2}}
    ms = parse_multi_scenario(spec)
    assert ms.instrument_names == ("main",)
    sc = ms.instruments[0].scenario
    alone = parse_scenario(single())
    assert sc.name == "one/main"
    assert (sc.tool.length, sc.tool.diameter) == (alone.tool.length, alone.tool.diameter)
    assert np.allclose(sc.path.sample(9), alone.path.sample(9))
    assert ms.eta_per_s == 2.0 and [o.name for o in ms.obstacles] == ["sphere0"]


def test_is_multi_tells_the_forms_apart():
    assert not is_multi(single())
    assert is_multi(two_tools())
    assert is_multi({**single(), "clearance": {}})
    assert not is_multi(["instruments"])


# --- every error names its field ----------------------------------------------------------


def _set(path: str, value: Any) -> Callable[[dict[str, Any]], None]:
    """A mutation setting the dotted ``path`` (list indices as numbers) to ``value``."""

    def mutate(spec: dict[str, Any]) -> None:
        *parents, last = (int(p) if p.isdigit() else p for p in path.split("."))
        node: Any = spec
        for p in parents:
            node = node[p]
        node[last] = value

    return mutate


def _twin_names(spec: dict[str, Any]) -> None:
    spec["instruments"][1]["name"] = "left"


def _same_port(spec: dict[str, Any]) -> None:
    spec["instruments"][1]["incision"]["centre_mm"] = [-4, 0, 0]


def _many(spec: dict[str, Any]) -> None:
    spec["instruments"] = [entry(f"t{k}", 10.0 * k) for k in range(5)]


BAD: list[tuple[str, Callable[[dict[str, Any]], None], str, str]] = [
    ("unknown top key", _set("colour", "red"), "colour", "allowed: name"),
    ("entry key at the top", _set("tool", TOOL), "tool", "belongs to each"),
    ("unknown entry key", _set("instruments.1.colour", 1), "instruments[1].colour", "hold, robot"),
    (
        "wrong type",
        _set("instruments.1.tool.length_mm", "long"),
        "instruments[1].tool.length_mm",
        "number",
    ),
    ("shared gain", _set("gains.lambda", -1), "gains.lambda", "> 0"),
    (
        "entry gain",
        _set("instruments.0.gains", {"lambda": 1000}),
        "instruments[0].gains.lambda",
        "in (",
    ),
    ("entry qp", _set("instruments.1.qp", {"margin_mm": 99}), "instruments[1].qp.margin_mm", "in"),
    ("entry gains type", _set("instruments.1.gains", [1]), "instruments[1].gains", "mapping"),
    ("instruments type", _set("instruments", {}), "instruments", "1 to 4"),
    ("no instruments", _set("instruments", []), "instruments", "1 to 4"),
    ("five instruments", _many, "instruments", "1 to 4"),
    ("duplicate names", _twin_names, "instruments[1].name", "another instrument"),
    ("bad name", _set("instruments.0.name", "a~b"), "instruments[0].name", "letters"),
    ("eta * Te > 1", _set("clearance", {"eta_per_s": 101}), "clearance.eta_per_s", "1/Te_s"),
    ("clearance key", _set("clearance", {"tool_mm": 1}), "clearance.tool_mm", "tools_mm"),
    ("tools clearance", _set("clearance", {"tools_mm": -1}), "clearance.tools_mm", ">= 0"),
    ("coupling value", _set("qp", {"coupling": "loose"}), "qp.coupling", "coupled, independent"),
    (
        "entry coupling",
        _set("instruments.0.qp", {"coupling": "coupled"}),
        "instruments[0].qp.coupling",
        "shared",
    ),
    ("hold with a path", _set("instruments.0.hold", True), "instruments[0].hold", "has no path"),
    ("hold type", _set("instruments.0.hold", "yes"), "instruments[0].hold", "true or false"),
    ("same incision centre", _same_port, "instruments[1].incision.centre_mm", "cannot pass"),
    ("obstacle type", _set("obstacles", [{"type": "torus"}]), "obstacles[0].type", "sphere, plane"),
    ("obstacle key", _set("obstacles", [sphere(colour=1)]), "obstacles[0].colour", "radius_mm"),
    (
        "obstacle size",
        _set("obstacles", [sphere(radius_mm="1")]),
        "obstacles[0].radius_mm",
        "number",
    ),
    ("obstacle list", _set("obstacles", {"type": "sphere"}), "obstacles", "list"),
    (
        "obstacle names",
        _set("obstacles", [sphere(name="v"), sphere(name="v")]),
        "obstacles[1].name",
        "already",
    ),
    (
        "obstacle as a tool",
        _set("obstacles", [sphere(name="left")]),
        "obstacles[0].name",
        "instrument",
    ),
    (
        "motion type",
        _set("obstacles", [sphere(motion={"type": "spin"})]),
        "obstacles[0].motion.type",
        "pulse",
    ),
    (
        "motion rate",
        _set("obstacles", [sphere(motion={"type": "pulse", "amplitude_mm": 0.3})]),
        "obstacles[0].motion.period_s",
        "frequency_hz",
    ),
    (
        "motion frequency",
        _set(
            "obstacles", [sphere(motion={"type": "pulse", "amplitude_mm": 1, "frequency_hz": 50})]
        ),
        "obstacles[0].motion.frequency_hz",
        "Hz",
    ),
    ("mesh source", _set("obstacles", [{"type": "mesh"}]), "obstacles[0].file", "exactly one"),
    (
        "mesh file",
        _set("obstacles", [{"type": "mesh", "file": "nowhere.stl"}]),
        "obstacles[0].file",
        "cannot read",
    ),
    (
        "mesh generator",
        _set("obstacles", [{"type": "mesh", "generate": {"torus": {}}}]),
        "obstacles[0].generate",
        "vessel",
    ),
    (
        "mesh too large",
        _set(
            "obstacles",
            [{"type": "mesh", "generate": {"vessel": {"n_around": 2000, "n_along": 2000}}}],
        ),
        "obstacles[0].generate.vessel.n_along",
        "triangles",
    ),
    (
        "box rotation",
        _set(
            "obstacles",
            [
                {
                    "type": "box",
                    "centre_mm": [0, 0, 0],
                    "size_mm": [1, 1, 1],
                    "rotation_deg": [300, 300, 0],
                }
            ],
        ),
        "obstacles[0].rotation_deg",
        "360",
    ),
]


@pytest.mark.parametrize(("mutate", "field", "text"), [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_a_bad_scenario_is_refused_naming_its_field(mutate, field, text):
    spec = two_tools()
    mutate(spec)
    with pytest.raises(ConfigError) as caught:
        parse_multi_scenario(spec)
    assert caught.value.field == field
    assert text in str(caught.value)
    assert str(caught.value).startswith(f"{field}: ")


def test_a_prefixed_error_keeps_the_single_loader_message():
    bad = entry("x", 0)
    bad["tool"]["length_mm"] = "long"
    with pytest.raises(ConfigError) as alone:
        parse_scenario({"name": "x", **{k: v for k, v in bad.items() if k != "name"}})
    spec = two_tools()
    spec["instruments"][1]["tool"]["length_mm"] = "long"
    with pytest.raises(ConfigError) as caught:
        parse_multi_scenario(spec)
    assert str(caught.value) == f"instruments[1].{alone.value}"


def test_form_b_errors_keep_their_single_form_names():
    with pytest.raises(ConfigError) as caught:
        parse_multi_scenario({**single(), "obstacles": [], "tool": {"type": "bent"}})
    assert caught.value.field == "tool.type"
    with pytest.raises(ConfigError) as caught:
        parse_multi_scenario({**single(), "instrument": []})
    assert caught.value.field == "instrument" and "obstacles, clearance" in str(caught.value)


def test_ucm_ports_closer_than_the_tools_are_allowed_when_their_slack_parts_them():
    """Two UCM holes 1 mm apart: each axis may pass 1.25 mm from its centre, so 3.5 mm apart
    at most, enough for two 1 mm tools and 0.5 mm; the same holes under RCM are refused."""
    spec = two_tools()
    ucm = {"mode": "ucm", "d_min_mm": 1.0, "d_max_mm": 1.25, "d_cri_mm": 1.5}
    for e, x in zip(spec["instruments"], (-0.5, 0.5), strict=True):
        e["incision"] = {"centre_mm": [x, 0, 0], "normal": [0, 0, -1], **ucm}
        e["path"]["start_mm"] = [3 * x, 0, -20]
    assert len(parse_multi_scenario(copy.deepcopy(spec)).instruments) == 2
    for e in spec["instruments"]:
        e["incision"] = {"centre_mm": e["incision"]["centre_mm"], "normal": [0, 0, -1]}
    with pytest.raises(ConfigError, match="cannot pass 1.5 mm apart"):
        parse_multi_scenario(spec)


# --- obstacles in SI ----------------------------------------------------------------------


def test_primitives_are_built_with_their_si_sizes():
    s = make_obstacle(sphere(clearance_mm=0.3), "o", index=3)
    assert isinstance(s, SphereObstacle) and s.name == "sphere3"
    assert np.allclose(s.centre_m, [0, 5e-3, -20e-3]) and s.radius_m == pytest.approx(1e-3)
    assert s.clearance_m == pytest.approx(3e-4)
    p = make_obstacle({"type": "plane", "point_mm": [0, 0, -30], "normal": [0, 0, 2]}, "o")
    assert isinstance(p, PlaneObstacle) and np.allclose(p.normal, [0, 0, 1])
    assert np.allclose(p.point_m, [0, 0, -0.03]) and p.clearance_m == 0.0
    c = make_obstacle(
        {"type": "capsule", "point_a_mm": [0, 0, 0], "point_b_mm": [0, 3, 4], "radius_mm": 0.5}, "o"
    )
    assert isinstance(c, CapsuleObstacle) and np.allclose(c.point_b_m, [0, 3e-3, 4e-3])
    assert c.radius_m == pytest.approx(5e-4)
    y = make_obstacle(
        {
            "type": "cylinder",
            "centre_mm": [1, 0, 0],
            "axis": [0, 3, 0],
            "radius_mm": 2,
            "length_mm": 8,
        },
        "o",
    )
    assert isinstance(y, CylinderObstacle) and np.allclose(y.axis, [0, 1, 0])
    assert (y.radius_m, y.length_m) == pytest.approx((2e-3, 8e-3))


def test_a_box_is_sized_in_full_sides_and_turned_by_its_rotation_vector():
    b = make_obstacle(
        {"type": "box", "centre_mm": [0, 0, -5], "size_mm": [2, 4, 6], "rotation_deg": [0, 0, 90]},
        "o",
    )
    assert isinstance(b, BoxObstacle) and np.allclose(b.size_m, [2e-3, 4e-3, 6e-3])
    quarter_turn_z = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    assert np.allclose(b.rotation, quarter_turn_z, atol=1e-12)


def test_motions_are_built_in_si_from_mm_hz_and_degrees():
    pulse = make_obstacle(
        sphere(motion={"type": "pulse", "amplitude_mm": 0.4, "frequency_hz": 2, "phase_deg": 90}),
        "o",
    ).motion
    assert isinstance(pulse, Pulse) and pulse.mode == "radial"
    assert pulse.omega == pytest.approx(4 * math.pi) and pulse.phase == pytest.approx(math.pi / 2)
    assert pulse.offset(0.0) == pytest.approx(0.2e-3)  # A (1 - cos(pi / 2)) / 2
    moving = {"type": "pulse", "mode": "translation", "amplitude_mm": 1, "period_s": 0.5}
    moving["direction"] = [0, 0, 3]
    assert np.allclose(make_obstacle(sphere(motion=moving), "o").motion.direction, [0, 0, 1])
    breathing = make_obstacle(
        sphere(
            motion={"type": "breathing", "amplitude_mm": 2, "period_s": 4, "direction": [1, 0, 0]}
        ),
        "o",
    ).motion
    assert isinstance(breathing, Breathing) and breathing.period == 4.0
    assert np.allclose(breathing.translation(2.0), [2e-3, 0, 0])  # end-inhale at T / 2


def test_a_generated_vessel_is_placed_in_the_world():
    spec = {
        "type": "mesh",
        "name": "v",
        "generate": {
            "vessel": {
                "n_around": 8,
                "n_along": 4,
                "position_mm": [0, 0, -10],
                "rotation_deg": [0, 0, 90],
            }
        },
    }
    mesh = make_obstacle(spec, "o")
    assert isinstance(mesh, MeshObstacle) and len(mesh.mesh.triangles) == 64
    # the centre line starts on the vessel's +x axis, 20 mm out: +y in the world
    ring0 = mesh.mesh.vertices[:8].mean(axis=0)
    assert np.allclose(ring0, [0.0, 0.02, -0.01], atol=1e-9)


@pytest.mark.parametrize(("unit_m", "scale_mm"), [(1e-3, 1.0), (1.0, 1000.0)], ids=["mm", "m"])
def test_a_mesh_file_is_read_beside_its_scenario_file(tmp_path, monkeypatch, unit_m, scale_mm):
    folder = tmp_path / "case"
    folder.mkdir()
    mesh = vessel_mesh(0.02, 1e-3, math.pi / 4, 12, 6)
    write_stl(folder / "septum.stl", mesh, unit_m)
    obstacle = {"type": "mesh", "name": "septum", "file": "septum.stl", "scale_mm": scale_mm}
    (folder / "case.yaml").write_text(yaml.safe_dump({**single(), "obstacles": [obstacle]}))
    monkeypatch.chdir(tmp_path)  # elsewhere: the file is found beside the scenario, not here
    ms = load_multi_scenario(str(folder / "case.yaml"))
    read = ms.obstacles[0]
    assert isinstance(read, MeshObstacle) and len(read.mesh.triangles) == len(mesh.triangles)
    # the same points, to the file's float32 rounding (np.unique may order them otherwise)
    gaps = np.linalg.norm(mesh.vertices[:, None] - read.mesh.vertices[None], axis=2)
    assert read.mesh.vertices.shape == mesh.vertices.shape
    assert gaps.min(axis=1).max() < 1e-8 and gaps.min(axis=0).max() < 1e-8
    (folder / "septum.stl").unlink()
    with pytest.raises(ConfigError) as caught:
        load_multi_scenario(str(folder / "case.yaml"))
    assert caught.value.field == "obstacles[0].file" and "septum.stl" in str(caught.value)


# --- built-ins ----------------------------------------------------------------------------

BUILTINS = ("anatomy-vessel", "bimanual-curved", "endonasal-2")


def test_the_builtins_are_listed_apart_from_the_single_instrument_ones():
    assert instrument_scenario_names() == list(BUILTINS)
    assert not set(BUILTINS) & set(builtin_names())


@pytest.mark.parametrize("name", BUILTINS)
def test_a_builtin_parses_runs_short_and_every_instrument_starts_on_its_own(name):
    ms = load_multi_scenario(name)
    assert ms.max_time / ms.dt <= 2000 + 1e-9
    assert ms.eta_per_s * ms.dt <= 1.0
    poses = []
    for instrument in ms.instruments:
        prepare(instrument.scenario, "qp")  # raises if the start breaks a constraint
        poses.append(start_poses(instrument.scenario)[1])
    for a in range(len(poses)):
        for b in range(a):
            tools = ms.instruments[a].scenario.tool, ms.instruments[b].scenario.tool
            pair = closest_pair(tools[0], poses[a], tools[1], poses[b])
            assert pair.distance_m > ms.tool_clearance_m  # a coupled start is feasible
    for obstacle in ms.obstacles:
        for instrument, pose in zip(ms.instruments, poses, strict=True):
            d = tool_obstacle_distance(instrument.scenario.tool, pose, obstacle, 0.0)
            assert d.distance_m > obstacle.clearance_m  # a coupled start is feasible


@pytest.mark.parametrize("name", ["bimanual-curved", "endonasal-2"])
def test_two_instrument_builtins_have_tip_paths_that_cross_in_plan(name):
    """Segments of the paths' top views intersect: a blind baseline has a chance to collide."""
    a, b = (i.scenario.path for i in load_multi_scenario(name).instruments)
    assert _plan_segments_cross(a.sample(400)[:, :2], b.sample(400)[:, :2])


def _plan_segments_cross(pa: np.ndarray, pb: np.ndarray) -> bool:
    """Whether a segment of the polyline ``pa`` (n, 2) meets one of ``pb`` (m, 2)."""

    def side(o: np.ndarray, d: np.ndarray, x: np.ndarray) -> np.ndarray:  # sign of d x (x - o)
        return d[..., 0] * (x[..., 1] - o[..., 1]) - d[..., 1] * (x[..., 0] - o[..., 0])

    p, dp = pa[:-1, None], np.diff(pa, axis=0)[:, None]
    q, dq = pb[None, :-1], np.diff(pb, axis=0)[None]
    on_a = side(p, dp, q) * side(p, dp, q + dq) <= 0.0
    on_b = side(q, dq, p) * side(q, dq, p + dp) <= 0.0
    return bool(np.any(on_a & on_b))


def test_the_crossing_check_tells_crossing_from_parallel_paths():
    line = np.linspace([0.0, 0.0], [4.0, 0.0], 9)
    assert not _plan_segments_cross(line, line + [0.0, 1.0])
    assert _plan_segments_cross(line, np.linspace([2.0, -1.0], [2.5, 1.0], 9))


def test_the_anatomy_builtin_has_a_pulsing_vessel_of_20000_triangles_or_more():
    ms = load_multi_scenario("anatomy-vessel")
    (vessel,) = ms.obstacles
    assert isinstance(vessel, MeshObstacle) and len(vessel.mesh.triangles) >= 20_000
    assert isinstance(vessel.motion, Pulse) and vessel.motion.amplitude > 0.0
    path = ms.instruments[0].scenario.path.sample(200)
    # the wall lies on the tube: the path passes 0.5 to 1 mm beside it, so the tool's body
    # (0.5 mm in radius) comes within the 0.3 mm clearance of the pulsing wall
    gap = min(float(np.min(np.linalg.norm(vessel.mesh.vertices - p, axis=1))) for p in path)
    assert 0.5e-3 <= gap <= 1e-3


def test_a_single_builtin_loads_as_form_b_and_an_unknown_name_is_refused():
    ms = load_multi_scenario("ucm-canal")
    assert ms.instrument_names == ("main",)
    assert ms.instruments[0].scenario.tool.length == load_scenario("ucm-canal").tool.length
    with pytest.raises(UnknownNameError, match="endonasal-2"):
        load_multi_scenario("no-such-scenario")
