"""The meshcat scene, the offline replay, the live viewer and the plots, checked without a
browser: the scene's geometry against the models it draws, the animation against the run."""

from __future__ import annotations

import re
import time
from pathlib import Path

import numpy as np
import pytest
import umsgpack

from qpucm.exceptions import ConfigError
from qpucm.geometry.se3 import Pose
from qpucm.scenarios.model import load_scenario
from qpucm.scenarios.runner import run_scenario
from qpucm.viz.live import LiveViewer
from qpucm.viz.plots import plot_run, wall_points
from qpucm.viz.replay import build_replay, frame_indices, write_replay_html
from qpucm.viz.scene import (
    REGIONS,
    ROOT,
    Scene,
    SceneParts,
    SceneRecorder,
    annulus_mesh,
    incision_frame,
    tube_mesh,
)

# --------------------------------------------------------------------------------------------
# helpers


@pytest.fixture(scope="module")
def word() -> tuple:
    """A short QP run of the paper's word scenario (curved tool, UCM)."""
    sc = load_scenario("ucm-word-6.3", ["max_time_s=9"])
    return sc, run_scenario(sc, "qp")


@pytest.fixture(scope="module")
def helix() -> tuple:
    """A short run of the paper's RCM helix (straight tool)."""
    sc = load_scenario("rcm-helix-6.2", ["max_time_s=2"])
    return sc, run_scenario(sc, "paper")


def _node(rec: SceneRecorder, path: str):
    node = rec.tree
    for part in ["meshcat", *path.split("/")]:
        if part not in node.children:
            return None
        node = node.children[part]
    return node


def _mesh_vertices(rec: SceneRecorder, path: str) -> np.ndarray:
    """Vertices (n, 3) of the TriangularMeshGeometry set at ``path`` (under /meshcat)."""
    node = _node(rec, path)
    assert node is not None and node.object is not None, path
    data = umsgpack.unpackb(node.object)
    geom = data["object"]["geometries"][0]
    arr = geom["data"]["attributes"]["position"]["array"]
    return np.frombuffer(arr.data, dtype=np.float32).reshape(-1, 3).astype(float)


def _animation(rec: SceneRecorder) -> dict:
    assert rec.animation is not None
    return umsgpack.unpackb(rec.animation)


def _clip(anim: dict, node: str) -> dict:
    for a in anim["animations"]:
        if a["path"] == f"/meshcat/{ROOT}/{node}":
            return a["clip"]
    raise KeyError(node)


def _track(clip: dict, name: str) -> list[dict]:
    for t in clip["tracks"]:
        if t["name"] == "." + name:
            return t["keys"]
    raise KeyError(name)


def _bool_at(keys: list[dict], frame: int) -> bool:
    """Value of a discrete boolean track at ``frame``."""
    value = keys[0]["value"]
    for k in keys:
        if k["time"] <= frame:
            value = k["value"]
    return bool(value)


# --------------------------------------------------------------------------------------------
# meshes and frames


def test_tube_is_at_its_radius_around_a_curve():
    s = np.linspace(0.0, 1.0, 50)
    pts = np.stack([np.cos(2 * s), np.sin(2 * s), 0.3 * s], -1)
    v, f = tube_mesh(pts, 0.05, sides=10, caps=False)
    assert v.shape == (50 * 10, 3) and f.max() < len(v) and f.shape == (2 * 49 * 10, 3)
    # Every ring of vertices lies at the radius from its own centre point, in the normal plane.
    rings = v.reshape(50, 10, 3) - pts[:, None, :]
    assert np.allclose(np.linalg.norm(rings, axis=2), 0.05, rtol=1e-5)
    tang = np.gradient(pts, axis=0)
    tang /= np.linalg.norm(tang, axis=1, keepdims=True)
    assert np.max(np.abs(np.einsum("nkd,nd->nk", rings, tang))) < 1e-6


def test_closed_tube_and_caps_index_every_vertex():
    th = np.linspace(0, 2 * np.pi, 33)[:-1]
    circle = np.stack([np.cos(th), np.sin(th), 0 * th], -1)
    v, f = tube_mesh(circle, 0.1, sides=6, closed=True)
    assert f.shape == (2 * 32 * 6, 3) and set(np.unique(f)) == set(range(len(v)))
    v2, f2 = tube_mesh(circle[:5], 0.1, sides=6)
    assert len(v2) == 5 * 6 + 2 and set(np.unique(f2)) == set(range(len(v2)))


@pytest.mark.parametrize(
    "pts, radius",
    [(np.zeros((3, 3)), 0.1), (np.array([[0, 0, 0], [1, 0, 0.0]]), 0.0), (np.zeros((4, 2)), 1)],
)
def test_tube_rejects_bad_input(pts, radius):
    with pytest.raises(ConfigError):
        tube_mesh(pts, radius)


def test_annulus_has_its_hole_and_rim():
    v, f = annulus_mesh(1.0, 3.0, 0.2, n=40)
    r = np.linalg.norm(v[:, :2], axis=1)
    assert np.allclose(np.sort(np.unique(np.round(r, 5))), [1.0, 3.0])
    assert np.allclose(np.unique(np.round(v[:, 2], 6)), [-0.1, 0.1])
    assert f.max() < len(v)
    with pytest.raises(ConfigError):
        annulus_mesh(3.0, 1.0, 0.2)


def test_wall_frame_is_right_handed_with_z_out_of_the_body(incision):
    W = incision_frame(incision)
    assert np.allclose(W.R.T @ W.R, np.eye(3)) and np.isclose(np.linalg.det(W.R), 1.0)
    assert np.allclose(W.R[:, 2], -incision.normal)
    assert np.allclose(W.R, np.eye(3))  # the built-in wall (normal -z) keeps the world axes
    tilted = type(incision)(np.ones(3), np.array([1.0, 0.0, 0.0]), "rcm")
    Wt = incision_frame(tilted)
    assert np.allclose(Wt.R[:, 2], [-1, 0, 0]) and np.isclose(np.linalg.det(Wt.R), 1.0)


# --------------------------------------------------------------------------------------------
# the scene


def test_scene_draws_the_tool_at_its_real_diameter(word):
    sc, _ = word
    rec = SceneRecorder()
    import meshcat

    Scene(SceneParts.from_scenario(sc)).draw(meshcat.Visualizer(window=rec))
    v = _mesh_vertices(rec, f"{ROOT}/ee/tool")  # in R_e
    dist = np.array([np.linalg.norm(p - sc.tool.closest_point(p).point) for p in v])
    # Side vertices at the radius, cap centres on the axis; nothing beyond the radius.
    assert np.isclose(np.max(dist), sc.tool.diameter / 2, rtol=2e-3)
    assert np.mean(np.isclose(dist, sc.tool.diameter / 2, rtol=2e-3)) > 0.95
    ends = [np.linalg.norm(v - e, axis=1).min() for e in (sc.tool.point(0.0), sc.tool.tip)]
    assert max(ends) < 1e-6  # the tube spans the whole tool


def test_scene_draws_wall_rings_at_the_bounds(word, helix):
    import meshcat

    sc, _ = word
    rec = SceneRecorder()
    scene = Scene(SceneParts.from_scenario(sc))
    scene.draw(meshcat.Visualizer(window=rec))
    inc = sc.incision
    for name, r in (("d_min", inc.d_min), ("d_max", inc.d_max), ("d_cri", inc.d_cri)):
        v = _mesh_vertices(rec, f"{ROOT}/wall/{name}")  # wall frame: ring in z = 0
        rad = np.linalg.norm(v[:, :2], axis=1)
        rho = scene.style.ring_radius * sc.tool.diameter  # the ring's tube radius
        assert abs(np.mean(rad) - r) < 0.25 * rho and np.ptp(rad) <= 2.01 * rho
    plate = _mesh_vertices(rec, f"{ROOT}/wall/plate")
    hole = np.linalg.norm(plate[:, :2], axis=1).min()
    assert np.isclose(hole, inc.d_max + sc.tool.diameter / 2, rtol=1e-5)
    path = _mesh_vertices(rec, f"{ROOT}/path")
    ref = sc.path.sample(3000)
    gap = max(np.linalg.norm(ref - p, axis=1).min() for p in path[::50])
    assert gap < 2 * scene.style.path_radius * sc.tool.diameter
    # Every region has its collar, all hidden until the first frame.
    for name in REGIONS:
        assert _node(rec, f"{ROOT}/cue/{name}").object is not None
    # An RCM incision has no rings.
    sc2, _ = helix
    rec2 = SceneRecorder()
    Scene(SceneParts.from_scenario(sc2)).draw(meshcat.Visualizer(window=rec2))
    assert _node(rec2, f"{ROOT}/wall/d_max") is None and _node(rec2, f"{ROOT}/wall/plate")


def test_cue_point_gives_the_recorded_lateral_distance(word):
    sc, record = word
    scene = Scene(SceneParts.from_scenario(sc))
    for k in range(0, record.steps, 97):
        M = record.pose[k]
        pose = Pose(M[:3, :3], M[:3, 3])
        moving = scene.transforms(None, pose)
        assert np.allclose(moving["ee"], M)
        lateral = np.linalg.norm(moving["cue"][:3, 3] - sc.incision.centre)
        assert abs(lateral - record.lateral_m[k]) < 1e-9


def test_recorder_keeps_the_latest_state_like_the_server():
    import meshcat
    import meshcat.geometry as g

    rec = SceneRecorder()
    vis = meshcat.Visualizer(window=rec)
    vis["a/b"].set_object(g.Box([1, 1, 1]))
    vis["a/b"].set_property("visible", False)
    vis["a/b"].set_object(g.Sphere(1.0))  # replaces the object and its properties
    vis["a/b"].set_transform(np.eye(4))
    vis["a/b"].set_transform(2 * np.eye(4))
    vis["a/c"].set_object(g.Box([1, 1, 1]))
    vis["a/c"].delete()
    cmds = [umsgpack.unpackb(c) for c in rec.commands()]
    kinds = [(c["type"], c["path"]) for c in cmds]
    assert kinds == [("set_object", "/meshcat/a/b"), ("set_transform", "/meshcat/a/b")]
    assert cmds[0]["object"]["geometries"][0]["type"] == "SphereGeometry"
    assert cmds[1]["matrix"][0] == 2.0
    with pytest.raises(ConfigError):
        rec.apply({"type": "no_such_command", "path": "/x"})


# --------------------------------------------------------------------------------------------
# the replay


def test_frame_indices_play_in_real_time():
    t = np.arange(0, 27.5, 0.01)
    rows, rate = frame_indices(t, 30)
    assert rate == 30 and rows[0] == 0 and rows[-1] == len(t) - 1
    assert np.all(np.diff(rows) >= 0)
    frame_t = np.arange(len(rows)) / rate
    assert np.all(t[rows[:-1]] <= frame_t[:-1] + 1e-9)
    assert np.all(frame_t[:-1] - t[rows[:-1]] < 0.01 + 1e-9)
    rows2, rate2 = frame_indices(np.arange(0, 600, 0.01), 30, max_frames=1000)
    assert len(rows2) == 1000 and np.isclose((len(rows2) - 1) / rate2, 599.99)
    with pytest.raises(ConfigError):
        frame_indices(np.zeros(0))


def test_replay_animation_follows_the_record(word):
    sc, record = word
    rec, scene, duration = build_replay(record, sc)
    rows, rate = frame_indices(record.t_s)
    assert np.isclose(duration, (len(rows) - 1) / rate + 1.0, atol=1.5 / rate)
    anim = _animation(rec)
    assert anim["options"]["repetitions"] == float("inf")
    ee = _clip(anim, "ee")
    assert ee["fps"] == rate
    pos = _track(ee, "position")
    assert len(pos) == len(rows) + 1  # every frame and the held last one
    for key in pos[:: max(1, len(pos) // 15)][:-1]:
        k = rows[int(key["time"])]
        assert np.allclose(key["value"], record.pose[k][:3, 3], atol=1e-12)
    # Exactly one region collar is visible at every frame, and it is the recorded region.
    keys = {n: _track(_clip(anim, f"cue/{n}"), "visible") for n in REGIONS if _has(anim, n)}
    for f in range(0, len(rows), 7):
        shown = [n for n, ks in keys.items() if _bool_at(ks, f)]
        assert shown == [str(record.region[rows[f]])]
    # The trace is complete at the end and empty at the start.
    chunks = [a for a in anim["animations"] if "/trace/" in a["path"]]
    assert len(chunks) > 10
    last = int(pos[-1]["time"])
    for c in chunks:
        vis = c["clip"]["tracks"][0]["keys"]
        assert not _bool_at(vis, 0) or vis[0]["time"] > 0
        assert _bool_at(vis, last)
    verts = {a["path"]: _mesh_vertices(rec, a["path"][len("/meshcat/") :]) for a in chunks}
    tip = np.vstack(list(verts.values()))
    far = [np.linalg.norm(tip - p, axis=1).min() for p in record.tip_world_m[::40]]
    tol = 2 * scene.style.trace_radius * sc.tool.diameter
    assert max(far) < tol
    # The trace never runs ahead of the tip: a chunk is shown once the tip has drawn all of it.
    # (Its centre line: the mean of each ring of 6 vertices, which are samples of the tip.)
    for c in chunks:
        keys = c["clip"]["tracks"][0]["keys"]
        shown = min(k["time"] for k in keys if k["value"])
        centres = verts[c["path"]].reshape(-1, 6, 3).mean(axis=1)
        drawn = record.tip_world_m[: rows[int(shown)] + 1]
        gap = np.min(np.linalg.norm(centres[:, None, :] - drawn[None, :, :], axis=2), axis=1)
        assert gap.max() < 1e-6, (c["path"], shown, gap.max())


def _has(anim: dict, region: str) -> bool:
    return any(a["path"].endswith(f"/cue/{region}") for a in anim["animations"])


def test_write_replay_html_is_self_contained_and_atomic(word, tmp_path):
    sc, record = word
    out = write_replay_html(record, sc, tmp_path / "sub" / "run.html")
    assert out == tmp_path / "sub" / "run.html" and out.is_file()
    assert [p.name for p in out.parent.iterdir()] == ["run.html"]  # no temporary left behind
    text = out.read_text("utf-8")
    assert text.startswith("<!DOCTYPE html>") and "MeshCat.Viewer" in text
    assert "handle_command_bytearray" in text and "qpucm-overlay" in text
    # No resource is loaded from elsewhere: no src/href to a URL, no fetch of a URL.
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", text, re.I)
    assert not re.search(r"""fetch\(\s*["'](https?:)?//""", text)
    assert "<link" not in text
    urls = set(re.findall(r"https?://[A-Za-z0-9./_-]+", text))
    assert all("w3.org" in u or "github" in u or "threejs.org" in u for u in urls), urls


def test_screenshot_says_what_is_missing(word, tmp_path):
    from qpucm.viz.replay import main, screenshot

    sc, record = word
    page = write_replay_html(record, sc, tmp_path / "p.html")
    with pytest.raises(ConfigError, match="did not run"):
        screenshot(page, tmp_path / "p.png", browser=str(tmp_path / "no-such-browser"))
    with pytest.raises(ConfigError, match="no such page"):
        screenshot(tmp_path / "missing.html", tmp_path / "p.png", browser="true")
    with pytest.raises(ConfigError, match="failed"):
        screenshot(page, tmp_path / "p.png", browser="false")
    assert not (tmp_path / "p.png").exists()
    assert main([str(page), str(tmp_path / "p.png"), "--size", "big"]) == 2


def test_replay_needs_a_scenario_or_parts(word):
    _, record = word
    with pytest.raises(ConfigError):
        build_replay(record, None)
    with pytest.raises(ConfigError):
        build_replay(record, word[0], view="nowhere")


def test_replay_of_the_hexapod_moves_its_legs_rigidly():
    pytest.importorskip("pinocchio")
    try:
        sc = load_scenario("ucm-spiral-curved-7.3", ["robot=spacefab", "max_time_s=1"])
        record = run_scenario(sc, "qp")
    except ImportError as exc:  # the hexapod module is optional while it is being written
        pytest.skip(f"spacefab not available: {exc}")
    rec, scene, _ = build_replay(record, sc, view="robot")
    geo = scene.parts.robot.geometry  # type: ignore[union-attr]
    anim = _animation(rec)
    for i in range(3):
        strut = _track(_clip(anim, f"robot/strut{i}"), "position")
        sphere = _track(_clip(anim, f"robot/sphere{i}"), "position")
        # The strut's centre is half its length from the sphere centre S_i at every frame.
        for a, b in zip(strut[::10], sphere[::10], strict=True):
            half = np.linalg.norm(np.subtract(a["value"], b["value"]))
            assert np.isclose(half, geo.strut_length_m[i] / 2, rtol=1e-6)
    moving = scene.transforms(record.q[-1], Pose(record.pose[-1][:3, :3], record.pose[-1][:3, 3]))
    plat = moving["robot/platform"]
    for i in range(3):  # the strut ends at the platform's revolute point
        r_w = plat[:3, :3] @ geo.revolute_point(i) + plat[:3, 3]
        M = moving[f"robot/strut{i}"]
        end = M[:3, 3] + 0.5 * geo.strut_length_m[i] * M[:3, 1]
        assert np.linalg.norm(end - r_w) < 1e-9


def test_arm_drawing_holds_the_tool_mount_fixed():
    pytest.importorskip("pinocchio")
    try:
        from qpucm.robots.panda import PandaArm

        robot = PandaArm()
    except (ImportError, ConfigError) as exc:  # needs example-robot-data's URDF
        pytest.skip(f"panda not available: {exc}")
    from qpucm.viz.scene import ArmDrawing

    drawing = ArmDrawing(robot, meshes="collision")
    assert drawing.geom.ngeoms >= 8
    rel = []
    for q in (robot.home(), robot.home() + 0.2):
        pose = robot.forward(q)
        T = drawing.transforms(q, pose)
        last = T[f"link{drawing.geom.ngeoms - 1}"]
        rel.append(np.linalg.inv(pose.as_matrix()) @ last)
        assert all(np.allclose(M[:3, :3].T @ M[:3, :3], np.eye(3)) for M in T.values())
    assert np.allclose(rel[0], rel[1], atol=1e-9)  # the hand moves with R_e


def test_a_new_robot_is_drawn_by_the_drawing_registered_for_its_name(word, monkeypatch):
    import meshcat

    from qpucm.viz import drawings

    monkeypatch.setattr(drawings, "DRAWINGS", dict(drawings.DRAWINGS))  # undone after the test

    class Scara:
        name = "scara"

    class ScaraDrawing:
        flange = True  # holds the tool itself: the scene draws no sleeve

        def __init__(self, robot: object, meshes: str) -> None:
            self.meshes = meshes

        def draw(self, vis, style) -> None:
            vis["arm"].set_object(meshcat.geometry.Box([0.1, 0.1, 0.1]))

        def transforms(self, q, pose) -> dict:
            return {"arm": pose.as_matrix()}

    def broken(robot: object, meshes: str) -> ScaraDrawing:
        raise ImportError("no such package")

    assert isinstance(drawings.robot_drawing(Scara()), drawings.IdealDrawing)  # no entry yet
    drawings.register_drawing("scara", ScaraDrawing)
    drawing = drawings.robot_drawing(Scara(), "collision")
    assert isinstance(drawing, ScaraDrawing) and drawing.meshes == "collision"
    sc, _ = word
    scene = Scene(SceneParts(sc.tool, sc.incision, sc.path, Scara()))  # type: ignore[arg-type]
    rec = SceneRecorder()
    scene.draw(meshcat.Visualizer(window=rec))
    assert _node(rec, f"{ROOT}/robot/arm").object is not None
    assert _node(rec, f"{ROOT}/ee/holder") is None and _node(rec, f"{ROOT}/ee/tool")
    pose = Pose.identity()
    assert np.allclose(scene.transforms(np.zeros(2), pose)["robot/arm"], np.eye(4))
    drawings.register_drawing("scara", broken)  # a drawing that cannot be built
    assert isinstance(drawings.robot_drawing(Scara()), drawings.IdealDrawing)
    rec = SceneRecorder()
    Scene(SceneParts(sc.tool, sc.incision, sc.path, None)).draw(meshcat.Visualizer(window=rec))
    assert _node(rec, f"{ROOT}/ee/holder").object is not None  # the ideal end effector's sleeve


# --------------------------------------------------------------------------------------------
# the live viewer


def test_live_viewer_is_cheap_when_closed(word):
    sc, record = word
    viewer = LiveViewer(sc)
    q = record.q[0]
    n = 20000
    t0 = time.perf_counter()
    for _ in range(n):
        viewer.update(q)
    per_call = (time.perf_counter() - t0) / n
    assert per_call < 5e-6, f"{per_call * 1e6:.2f} us per update with no viewer"
    assert viewer.updates == n and viewer.draws == 0 and not viewer.is_open
    assert viewer.url is None and viewer.server_process is None
    page = viewer.html()  # the latest state, without a server
    assert "MeshCat.Viewer" in page
    viewer.close()  # nothing to close: a no-op


def test_live_viewer_rejects_bad_input(word):
    sc, _ = word
    with pytest.raises(ConfigError):
        LiveViewer(sc, max_rate_hz=0)
    viewer = LiveViewer(SceneParts(sc.tool, sc.incision, sc.path, None))
    viewer.update(np.zeros(5))  # only kept while closed
    with pytest.raises(ConfigError):
        viewer.html()


def test_live_viewer_region_matches_the_record(word):
    sc, record = word
    viewer = LiveViewer(sc)
    for k in range(0, record.steps, 61):
        region = viewer.region_of(Pose(record.pose[k][:3, :3], record.pose[k][:3, 3]))
        lat, inc = record.lateral_m[k], sc.incision
        expected = (
            "free" if lat <= inc.d_min else "safe" if lat <= inc.d_max
            else "critical" if lat <= inc.d_cri else "dangerous"
        )  # fmt: skip
        assert region == expected


def test_live_viewer_with_a_server_draws_and_shuts_it_down(word):
    sc, record = word
    viewer = LiveViewer(sc, open=True, max_rate_hz=1e6)
    proc = viewer.server_process
    try:
        assert proc is not None and proc.poll() is None
        assert viewer.url and viewer.url.startswith("http://")
        for k in range(0, 200, 4):
            viewer.update(record.q[k])
        assert viewer.draws == 50 and viewer._chunks >= 1
        page = viewer._vis.static_html()  # the server's own snapshot holds the scene
        assert "MeshCat" in page and page.count("fetch(") > 20
        viewer.period_s = 3600.0
        before = viewer.draws
        for k in range(100):
            viewer.update(record.q[k])
        assert viewer.draws == before  # rate-limited: skipped
    finally:
        viewer.close()
    assert proc.wait(10) is not None and not viewer.is_open


# --------------------------------------------------------------------------------------------
# plots


def test_plot_run_writes_the_figures(word, tmp_path):
    from PIL import Image

    _, record = word
    files = plot_run(record, tmp_path / "plots")
    assert [f.name for f in files] == ["errors.png", "trajectory.png"]
    sizes = [Image.open(f).size for f in files]
    assert sizes[0][1] > 600 and sizes[1][0] > 1200  # the trajectory has the wall panel
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == [
        "errors.png",
        "trajectory.png",
    ]


def test_plot_run_keeps_its_old_signature(helix, tmp_path):
    sc, record = helix
    record.meta.pop("spec", None)
    files = plot_run(record, tmp_path, sc.path)  # no tool: no wall panel, still two files
    assert all(Path(f).stat().st_size > 10_000 for f in files)


def test_wall_points_are_the_lateral_distance(word):
    sc, record = word
    pts = wall_points(record, sc.tool, sc.incision)
    assert np.allclose(np.linalg.norm(pts, axis=1), record.lateral_m, atol=1e-9)
    # The tool crosses the wall nearly square, so the point is close to the wall plane.
    assert np.max(np.abs(pts[:, 2])) < 0.5 * np.max(record.lateral_m)
