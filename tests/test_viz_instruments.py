"""The scene and replay of several instruments (issue 27, item 6): every tool, incision, path
and obstacle in one self-contained page, moving obstacles, and each pair's closest-point
segment, red within twice its clearance; checked on a synthetic record against the formulas
that made it (the animation data read back from the page's scene tree)."""

from __future__ import annotations

import json
import math
import os
import re

import meshcat
import numpy as np
import pytest
import umsgpack

from qpucm.anatomy import (
    BoxObstacle,
    CapsuleObstacle,
    CylinderObstacle,
    MeshObstacle,
    Obstacle,
    PlaneObstacle,
    Pulse,
    SphereObstacle,
    vessel_mesh,
)
from qpucm.exceptions import ConfigError
from qpucm.geometry.incision import Incision
from qpucm.geometry.paths_shapes import LinePath
from qpucm.geometry.se3 import Pose
from qpucm.geometry.tools import ArcTool, StraightTool
from qpucm.instruments.record import MultiRunRecord, PairTrace
from qpucm.simulation.record import RunRecord
from qpucm.viz.instruments import (
    Segment,
    build_multi_replay,
    draw_multi_scene,
    margin_record,
    write_multi_replay_html,
)
from qpucm.viz.replay import find_browser, frame_indices
from qpucm.viz.scene import ROOT, SceneParts, SceneRecorder, Style

DT_S = 0.05
STEPS = {"left": 40, "right": 28}  # the right instrument ends first
#: R_e's +y (the tool's axis) pointing down, world -z.
DOWN = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
BALL = {"centre": np.array([0.0, 0.0, -0.008]), "amplitude": 0.5e-3, "period": 0.8}
VESSEL = {"centreline": 0.006, "radius": 0.8e-3, "amplitude": 0.3e-3, "period": 0.7}


def _parts() -> list[SceneParts]:
    left = SceneParts(
        StraightTool(0.03, 1e-3),
        Incision(np.array([-0.004, 0.0, 0.0]), np.array([0.0, 0.0, -1.0])),
        LinePath([-0.004, 0.0, -0.008], [1.0, 0.0, 0.0], 0.004),
    )
    right = SceneParts(
        ArcTool(0.02, 0.01, 0.8, diameter=1.2e-3),
        Incision(
            np.array([0.004, 0.0, 0.0]), np.array([0.0, 0.0, -1.0]), "ucm", 0.5e-3, 1e-3, 1.5e-3
        ),  # fmt: skip
        LinePath([0.004, 0.0, -0.008], [-1.0, 0.0, 0.0], 0.003),
    )
    return [left, right]


def _run(name: str, x0: float, vx: float) -> RunRecord:
    n = STEPS[name]
    t = DT_S * np.arange(n)
    pose = np.tile(np.eye(4), (n, 1, 1))
    pose[:, :3, :3] = DOWN
    pose[:, :3, 3] = np.column_stack([x0 + vx * t, np.zeros(n), np.full(n, 0.02)])
    margins = (1e-3 * np.cos(t))[:, None]
    return RunRecord(
        name, "qp", None, DT_S, "rcm", 0.0, 0.0, 0.0, t_s=t, pose=pose, q=np.zeros((n, 0)),
        tip_world_m=pose[:, :3, 3] + [0.0, 0.0, -0.03], region=np.full(n, "free"),
        constraint_margins=np.hstack([margins, 2 * margins]), margin_names=["rcm", "ball"],
        margin_units=["m", "m"],
    )  # fmt: skip


def _pair(name: str, second: str, clearance_m: float, distance_m: np.ndarray) -> PairTrace:
    rng = np.random.default_rng(7)  # where the witness points are does not matter here
    first = rng.uniform(-0.002, 0.002, (len(distance_m), 3)) + [0.0, 0.0, -0.005]
    direction = rng.normal(size=(len(distance_m), 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    second_w = first + distance_m[:, None] * direction
    kind = "tools" if second == "right" else "obstacle"
    return PairTrace(name, kind, "left", second, clearance_m, distance_m, first, second_w)


def _obstacles(n_around: int = 8, n_along: int = 6) -> list[Obstacle]:
    ball = SphereObstacle(
        "ball", BALL["centre"], 1e-3, 0.3e-3,
        Pulse(BALL["amplitude"], BALL["period"], "translation", [1.0, 0.0, 0.0]),
    )  # fmt: skip
    mesh = vessel_mesh(VESSEL["centreline"], VESSEL["radius"], math.pi / 3, n_around, n_along,
                       Pose(np.eye(3), np.array([0.0, -0.004, -0.01])))  # fmt: skip
    vessel = MeshObstacle("vessel", mesh, 0.5e-3, Pulse(VESSEL["amplitude"], VESSEL["period"]))
    return [ball, vessel]


def _record() -> MultiRunRecord:
    runs = {"left": _run("left", -0.006, 0.002), "right": _run("right", 0.006, -0.002)}
    n = max(STEPS.values())
    t = DT_S * np.arange(n)
    tools = 5e-3 - 4.5e-3 * t / t[-1]  # closes in: crosses 2 x 1 mm once
    ball = 1.2e-3 + 0.8e-3 * np.sin(2 * math.pi * t / 0.9)  # in and out of 2 x 0.3 mm
    pairs = [_pair("left~right", "right", 1e-3, tools), _pair("left~ball", "ball", 0.3e-3, ball)]
    return MultiRunRecord("two-tools", "coupled", runs, pairs, completed=True)


@pytest.fixture(scope="module")
def replay() -> tuple:
    record = _record()
    rec, scene, duration = build_multi_replay(record, _parts(), _obstacles())
    return record, rec, scene, duration


def _tree_node(rec: SceneRecorder, path: str):
    node = rec.tree
    for part in ["meshcat", ROOT, *path.split("/")]:
        if part not in node.children:
            return None
        node = node.children[part]
    return node


def _placed(rec: SceneRecorder, node: str) -> np.ndarray:
    """The static transform (4, 4) set at ``node`` under the root."""
    cmd = umsgpack.unpackb(_tree_node(rec, node).transform)
    return np.array(cmd["matrix"], float).reshape(4, 4).T


def _clip(rec: SceneRecorder, node: str) -> dict | None:
    assert rec.animation is not None
    for a in umsgpack.unpackb(rec.animation)["animations"]:
        if a["path"] == f"/meshcat/{ROOT}/{node}":
            return a["clip"]
    return None


def _track(clip: dict, name: str) -> list[dict]:
    return next(t["keys"] for t in clip["tracks"] if t["name"] == "." + name)


def _held(keys: list[dict], frame: int):
    """The value of a discrete (boolean) track at ``frame``."""
    value = keys[0]["value"]
    for key in keys:
        if key["time"] <= frame:
            value = key["value"]
    return value


def _at(keys: list[dict], frame: int) -> np.ndarray:
    """The key of a sampled track at ``frame`` (every frame has one)."""
    return np.array(next(k["value"] for k in keys if k["time"] == frame), float)


def _rows(record: MultiRunRecord) -> np.ndarray:
    return frame_indices(record.runs["left"].t_s)[0]


def test_page_is_self_contained_and_holds_every_part(tmp_path):
    record = _record()
    out = write_multi_replay_html(record, _parts(), _obstacles(), tmp_path / "sub" / "m.html")
    assert [p.name for p in out.parent.iterdir()] == ["m.html"]  # atomic: nothing left over
    text = out.read_text("utf-8")
    assert text.startswith("<!DOCTYPE html>") and "MeshCat.Viewer" in text
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", text, re.I)
    assert not re.search(r"""fetch\(\s*["'](https?:)?//""", text) and "<link" not in text
    urls = set(re.findall(r"https?://[A-Za-z0-9./_-]+", text))
    assert all("w3.org" in u or "github" in u or "threejs.org" in u for u in urls), urls
    assert "two-tools" in text and "left~right min" in text  # the title, the legend


def test_scene_holds_every_instrument_obstacle_and_pair(replay):
    _record, rec, _scene, _duration = replay
    for name in ("left", "right"):
        for part in ("ee/tool", "wall/plate", "path"):
            node = _tree_node(rec, f"instruments/{name}/{ROOT}/{part}")
            assert node is not None and node.object is not None, (name, part)
    assert _tree_node(rec, "instruments/right/qpucm/wall/d_max").object is not None  # UCM
    assert _tree_node(rec, "instruments/left/qpucm/wall/d_max") is None  # RCM: no rings
    for node in ("obstacles/ball/shape", "obstacles/vessel/shape", "obstacles/vessel/swollen"):
        assert _tree_node(rec, node).object is not None, node
    for pair in ("left~right", "left~ball"):
        for part in ("near", "far"):
            assert _tree_node(rec, f"pairs/{pair}/{part}").object is not None


def test_segment_turns_red_within_twice_the_clearance(replay):
    record, rec, _scene, _duration = replay
    rows = _rows(record)
    for pair in record.pairs:
        near = _track(_clip(rec, f"pairs/{pair.name}/near"), "visible")
        far = _track(_clip(rec, f"pairs/{pair.name}/far"), "visible")
        expected = pair.distance_m[rows] < 2.0 * pair.clearance_m  # the 2x
        shown = np.array([_held(near, f) for f in range(len(rows))])
        assert (shown == expected).all(), pair.name
        assert all(_held(far, f) != s for f, s in enumerate(shown))
        assert expected.any() and not expected.all()  # the colour does switch
        # The segment joins the witness points: its centre, and its length as the y scale.
        clip = _clip(rec, f"pairs/{pair.name}")
        for f in (0, len(rows) // 2, len(rows) - 1):
            k = rows[f]
            mid = 0.5 * (pair.point_first_w[k] + pair.point_second_w[k])
            assert np.allclose(_at(_track(clip, "position"), f), mid, atol=1e-9)
            assert _at(_track(clip, "scale"), f)[1] == pytest.approx(pair.distance_m[k])


def test_moving_obstacle_follows_its_motion_and_the_vessel_swells(replay):
    record, rec, _scene, _duration = replay
    rows = _rows(record)
    t = record.runs["left"].t_s[rows]
    keys = _track(_clip(rec, "obstacles/ball"), "position")
    x = np.array([_at(keys, f)[0] for f in range(len(rows))])
    w = 2 * math.pi / BALL["period"]
    assert np.allclose(x, BALL["centre"][0] + BALL["amplitude"] * np.sin(w * t), atol=1e-9)
    assert np.ptp(x) > BALL["amplitude"]  # it does move over the run
    assert _clip(rec, "obstacles/vessel") is None  # a pulse of the radius: no translation
    # The shell is the vessel grown by the largest offset shown, and shows past half of it.
    offset = 0.5 * VESSEL["amplitude"] * (1 - np.cos(2 * math.pi * t / VESSEL["period"]))
    data = umsgpack.unpackb(_tree_node(rec, "obstacles/vessel/swollen").object)
    arr = data["object"]["geometries"][0]["data"]["attributes"]["position"]["array"]
    v = np.frombuffer(arr.data, np.float32).reshape(-1, 3) - [0.0, -0.004, -0.01]
    tube = np.hypot(np.hypot(v[:, 0], v[:, 1]) - VESSEL["centreline"], v[:, 2])
    # the polygon's vertices lie on the tube, moved along their normals (which a coarse
    # polygon's open ends tilt a little) by the offset
    assert np.allclose(tube, VESSEL["radius"] + offset.max(), atol=0.02 * offset.max())
    shown = _track(_clip(rec, "obstacles/vessel/swollen"), "visible")
    assert [_held(shown, f) for f in range(len(rows))] == list(offset >= 0.5 * offset.max())


def test_ended_instrument_stays_at_its_last_pose(replay):
    record, rec, _scene, _duration = replay
    rows = _rows(record)
    right = record.runs["right"]
    keys = _track(_clip(rec, f"instruments/right/{ROOT}/ee"), "position")
    for f, k in enumerate(rows):
        expected = right.pose[min(k, right.steps - 1), :3, 3]
        assert np.allclose(_at(keys, f), expected, atol=1e-12), (f, k)
    assert rows[-1] > right.steps  # frames past the right instrument's end were checked


def test_margin_chart_holds_each_pair_and_each_instrument(tmp_path):
    record = _record()
    text = write_multi_replay_html(record, _parts(), _obstacles(), tmp_path / "m.html").read_text()
    found = re.search(r'<script type="application/json" id="qpucm-margins">(.*?)</script>', text)
    data = json.loads(found.group(1))
    # left's own clearance to the ball is the pair's line; right's "ball" is its own
    assert set(data["margins"]) == {"left~right", "left~ball", "left: rcm", "right: rcm",
                                    "right: ball"}  # fmt: skip
    t = np.asarray(data["t_s"])
    rows = np.rint(t / DT_S).astype(int)
    pair = record.pairs[0]
    assert np.allclose(data["margins"]["left~right"], 1e3 * pair.margin_m[rows], atol=1e-6)
    right = data["margins"]["right: rcm"]
    ended = rows >= STEPS["right"]
    assert ended.any() and all(v is None for v, e in zip(right, ended, strict=True) if e)
    lows = margin_record(record).margin_summary()
    assert lows["left~ball"]["min_mm"] == pytest.approx(1e3 * record.pairs[1].margin_m.min())


def test_page_with_a_20k_triangle_mesh_stays_small(tmp_path):
    record = _record()
    big = _obstacles(n_around=100, n_along=100)  # 20,000 triangles, with its swollen shell
    assert len(big[1].mesh.triangles) == 20_000
    out = write_multi_replay_html(record, _parts(), big, tmp_path / "big.html")
    small = write_multi_replay_html(record, _parts(), _obstacles(), tmp_path / "small.html")
    size, base = out.stat().st_size, small.stat().st_size
    assert size < 4e6, f"{size / 1e6:.2f} MB"
    # the two surfaces, as float32 vertices and uint32 faces, base64: about 1 MB
    assert 0.5e6 < size - base < 1.5e6, (size, base)


def test_live_scene_moves_with_its_state():
    rec = SceneRecorder()
    vis = meshcat.Visualizer(window=rec)
    obstacles = _obstacles()
    times = np.linspace(0.0, 0.7, 15)  # a whole period of the vessel's pulse
    scene = draw_multi_scene(vis, _parts(), obstacles, ["a", "b"], ["a~b"], Style(), times)
    assert _tree_node(rec, "obstacles/vessel/swollen").object is not None
    pose = Pose(DOWN, np.array([0.001, 0.002, 0.02]))
    seg_a, seg_b = np.array([0.0, 0.0, -0.005]), np.array([0.0, 0.003, -0.005])
    frame = scene.state([pose, pose], [None, None], 0.2, [Segment(seg_a, seg_b, True)])
    scene.update(vis, frame)

    assert np.allclose(_placed(rec, "instruments/b/qpucm/ee"), pose.as_matrix())
    ball = _placed(rec, "obstacles/ball")[:3, 3]
    assert np.allclose(ball, obstacles[0].transform(0.2).getTranslation())
    segment = _placed(rec, "pairs/a~b")
    assert np.allclose(segment[:3, 3], 0.5 * (seg_a + seg_b))
    assert np.linalg.norm(segment[:3, 1]) == pytest.approx(0.003)  # y scaled by the length
    swell = 0.5 * (1.0 - math.cos(2.0 * math.pi * 0.2 / VESSEL["period"]))  # of its peak
    assert frame.visible["obstacles/vessel/swollen"] is bool(swell >= 0.5)
    props = [umsgpack.unpackb(p) for p in _tree_node(rec, "pairs/a~b/near").properties]
    assert props[-1]["property"] == "visible" and props[-1]["value"] is True


def test_every_primitive_is_drawn_and_swells():
    pulse = Pulse(0.2e-3, 0.5)  # radial: the surfaces swell by up to 0.2 mm
    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    centre = np.array([0.0, 0.0, -0.01])
    obstacles = [
        PlaneObstacle("floor", [0.0, 0.0, -0.02], [0.0, 0.0, 1.0]),
        SphereObstacle("ball", centre, 1e-3, motion=pulse),
        CapsuleObstacle("pill", centre - 2e-3 * axis, centre + 2e-3 * axis, 0.5e-3, motion=pulse),
        CylinderObstacle("rod", centre, axis, 0.5e-3, 4e-3, motion=pulse),
        BoxObstacle("brick", centre, [1e-3, 2e-3, 3e-3], [0.0, 0.0, 0.3], motion=pulse),
    ]
    rec = SceneRecorder()
    scene = draw_multi_scene(meshcat.Visualizer(window=rec), _parts(), obstacles)
    for node in ("floor/shape", "ball/shape", "pill/shape/body", "pill/shape/end_b", "rod/shape",
                 "brick/shape"):  # fmt: skip
        assert _tree_node(rec, f"obstacles/{node}").object is not None, node
    # A cylinder and a capsule lie along their axis; the plate lies in the plane.
    for name in ("rod", "pill"):
        M = _placed(rec, f"obstacles/{name}") @ _placed(rec, f"obstacles/{name}/shape")
        assert abs(M[:3, 1] @ axis) == pytest.approx(1.0)  # meshcat's cylinder axis: y
        assert np.allclose(M[:3, 3], centre)
    plate = _placed(rec, "obstacles/floor") @ _placed(rec, "obstacles/floor/shape")
    assert np.allclose(plate[:3, 2], [0.0, 0.0, 1.0]) and plate[2, 3] < -0.02  # behind it
    t = 0.125  # a quarter period: half the amplitude
    o = 0.5 * 0.2e-3 * (1.0 - math.cos(2.0 * math.pi * t / 0.5))
    scales = scene.state([Pose.identity()] * 2, [None, None], t, []).scales
    assert np.allclose(scales["obstacles/ball/shape"], (1e-3 + o) / 1e-3)
    r = (0.5e-3 + o) / 0.5e-3
    assert np.allclose(scales["obstacles/rod/shape"], [r, (4e-3 + 2 * o) / 4e-3, r])
    assert np.allclose(scales["obstacles/pill/shape"], [r, (2.5e-3 + o) / 2.5e-3, r])
    assert np.allclose(scales["obstacles/brick/shape"], (np.array([1, 2, 3]) * 1e-3 + 2 * o)
                       / (np.array([1, 2, 3]) * 1e-3))  # fmt: skip
    assert "obstacles/floor/shape" not in scales  # a plane's offset is not drawn


def test_a_scenario_draws_its_own_parts():
    from qpucm.scenarios.model import load_scenario

    sc = load_scenario("ucm-word-6.3")
    rec = SceneRecorder()
    draw_multi_scene(meshcat.Visualizer(window=rec), [sc, _parts()[0]], names=["word", "x"])
    tool = _tree_node(rec, f"instruments/word/{ROOT}/ee/tool")
    assert tool is not None and tool.object is not None
    assert _tree_node(rec, f"instruments/word/{ROOT}/wall/d_max").object is not None  # UCM


def test_bad_input_is_named():
    record = _record()
    with pytest.raises(ConfigError, match="scenarios"):
        build_multi_replay(record, _parts()[:1], _obstacles())
    record.pairs[0].point_first_w = record.pairs[0].point_first_w[:-1]
    with pytest.raises(ConfigError, match=r"pairs\[0\].point_first_w"):
        build_multi_replay(record, _parts(), _obstacles())

    class Torus(Obstacle):
        kind = "torus"

    torus = Torus("ring", _obstacles()[0].geometry, np.eye(3), np.zeros(3), 0.0, None)
    with pytest.raises(ConfigError, match="torus"):
        build_multi_replay(_record(), _parts(), [torus])


CHROMIUM = find_browser()


@pytest.mark.skipif(
    CHROMIUM is None and os.environ.get("QPUCM_REQUIRE_BROWSER") != "1",
    reason="headless Chromium not installed (apt-get install chromium)",
)
def test_page_renders_tools_obstacles_and_segments(tmp_path):
    """One offline screenshot: the tools' blue, the obstacles' teal and a red segment."""
    from PIL import Image

    from qpucm.viz.instruments import NEAR_COLOUR, OBSTACLE_COLOUR
    from qpucm.viz.replay import screenshot

    if CHROMIUM is None:
        pytest.fail("QPUCM_REQUIRE_BROWSER=1 but no Chromium: apt-get install chromium")
    page = write_multi_replay_html(_record(), _parts(), _obstacles(), tmp_path / "m.html")
    img = np.asarray(Image.open(screenshot(page, tmp_path / "m.png", "end&clean", (640, 480)))
                     .convert("RGB")).astype(int)  # fmt: skip

    def count(colour: int, tol: int = 60) -> int:
        ref = np.array([(colour >> 16) & 255, (colour >> 8) & 255, colour & 255])
        return int((np.abs(img - ref).sum(axis=2) < tol).sum())

    assert img.std() > 20, "a uniform picture: WebGL drew nothing"
    assert count(Style().tool, 120) > 200
    assert count(OBSTACLE_COLOUR, 120) > 50
    assert count(NEAR_COLOUR, 90) > 5  # at the end the tools are within 2 mm: red
