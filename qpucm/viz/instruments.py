"""Several instruments, the anatomy's obstacles and each pair's closest-point segment in one
meshcat scene, live or as a self-contained replay page.

Everything is in the world frame, in metres. Each instrument is one
:class:`~qpucm.viz.scene.Scene` (its wall, path, tool and robot) drawn under its own node;
the obstacles and the segments are drawn beside them. The root moves the scene by
``translation(-focus)``, as one scene does, so that meshcat's camera turns about the middle
of every instrument's incision and path and of the obstacles.

Node tree (paths relative to ``/meshcat``)::

    qpucm                             translation(-focus)
    qpucm/instruments/<name>/qpucm    one instrument's scene (identity: it shares the root)
    qpucm/obstacles/<name>            world <- obstacle, ``obstacle.transform(t)`` (moves)
    qpucm/obstacles/<name>/shape      obstacle <- shape; its scale swells with an offset
    qpucm/obstacles/<name>/swollen    a mesh's surface at its largest offset (see below)
    qpucm/pairs/<name>                world <- segment: y from the first witness point to the
                                      second, scaled by the distance (moves)
    qpucm/pairs/<name>/near, far      the segment in red (within 2x its clearance) or grey;
                                      one of them is visible at a time

An obstacle's normal offset (a :class:`~qpucm.anatomy.motion.Pulse` of ``mode="radial"``: a
vessel whose wall swells) is drawn approximately: a sphere grows exactly, by a scale; a box,
a cylinder and a capsule grow by a scale along each of their axes (their edges and caps are
then slightly off); a mesh cannot be scaled about one point, so it is drawn at rest with a
see-through shell at its largest offset (each vertex moved along its normal), shown while
the offset exceeds half of it; a plane's offset is not drawn.
"""

from __future__ import annotations

import dataclasses
import html
from collections.abc import Sequence
from pathlib import Path as FsPath
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from qpucm.anatomy.obstacles import Obstacle
from qpucm.controllers.margins import unique_names
from qpucm.exceptions import ConfigError
from qpucm.geometry.se3 import Array, Pose
from qpucm.io import atomic_write_text
from qpucm.viz.drawings import Plane
from qpucm.viz.meshes import matrix, segment_matrix
from qpucm.viz.replay import (
    FPS,
    FRAGMENT_SCRIPT,
    HOLD_S,
    LOOP_OPTIONS,
    TASK_ROBOT_OPACITY,
    frame_indices,
    margin_chart,
)
from qpucm.viz.scene import ROOT, Scene, SceneParts, SceneRecorder, Style

if TYPE_CHECKING:
    from qpucm.instruments.record import MultiRunRecord, PairTrace
    from qpucm.scenarios.model import Scenario
    from qpucm.simulation.record import RunRecord

#: Colour and opacity of the obstacles (a teal: a hue apart from the tool's blue, the wall's
#: orange and the path's magenta, so that a screenshot can be judged by colour).
OBSTACLE_COLOUR, OBSTACLE_OPACITY = 0x00A8B0, 0.55
#: Opacity of a mesh's swollen shell.
SHELL_OPACITY = 0.25
#: Colours of a closest-point segment: within twice its clearance, and farther.
NEAR_COLOUR, FAR_COLOUR = 0xE00000, 0x8A8A8A
#: A pair is drawn red while its distance is below this multiple of its clearance.
NEAR_FACTOR = 2.0
#: The segment's radius, as a fraction of the thinnest tool's diameter.
SEGMENT_RADIUS = 0.15
#: The shortest segment drawn, m (a zero scale would make the node's matrix singular).
MIN_SEGMENT_M = 1e-7
#: Cylinder axis (meshcat: local y) turned onto z, coal's axis of capsules and cylinders.
_Y_TO_Z = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def _node(name: str) -> str:
    """A name usable as one meshcat path element."""
    return name.replace("/", "_") or "_"


class Segment(NamedTuple):
    """One pair's closest points at an instant: ``first`` and ``second`` (3,), m, world,
    and ``near``: whether the distance is below :data:`NEAR_FACTOR` times the clearance."""

    first: Array
    second: Array
    near: bool


@dataclasses.dataclass
class SceneFrame:
    """The moving state of the scene at one instant.

    Attributes:
        transforms: ``{node under qpucm: parent <- node (4, 4)}``.
        scales: ``{node under qpucm: (3,) scale along the node's own axes}``.
        visible: ``{node under qpucm: shown}`` of the nodes that come and go.
    """

    transforms: dict[str, Array]
    scales: dict[str, Array]
    visible: dict[str, bool]


class ObstacleDrawing:
    """How one obstacle is drawn: its shape once, then its pose and swelling at a time.

    Args:
        obstacle: the obstacle (its coal geometry's kind, rest pose and motion are read).
        node: its node name under ``qpucm/obstacles``.
        plate_m: the side of the plate that stands for a plane, m.

    Raises:
        ConfigError: an obstacle kind that cannot be drawn.
    """

    KINDS = ("plane", "sphere", "capsule", "cylinder", "box", "mesh")

    def __init__(self, obstacle: Obstacle, node: str, plate_m: float) -> None:
        if obstacle.kind not in self.KINDS:
            raise ConfigError(
                f"obstacles.{obstacle.name}",
                f"kind {obstacle.kind!r} cannot be drawn; allowed: {', '.join(self.KINDS)}",
            )
        self.obstacle, self.node, self.plate_m = obstacle, node, plate_m
        self.moves = obstacle.motion.translates
        self.shell_m = 0.0  # a mesh's largest offset over the shown times (set by swelling)

    def points(self) -> Array:
        """(k, 3) points that the view must frame, m, world at rest (none for a plane)."""
        ob: Any = self.obstacle
        if ob.kind == "plane":
            return np.zeros((0, 3))
        if ob.kind == "mesh":
            v = np.asarray(ob.mesh.vertices, float)
            return np.vstack([v.min(0), v.max(0)])
        return np.asarray(ob.position, float)[None, :]

    def draw(self, vis: Any) -> None:
        """Create the obstacle's objects under ``vis`` (its node)."""
        import meshcat.geometry as g

        ob: Any = self.obstacle
        material = g.MeshLambertMaterial(color=OBSTACLE_COLOUR, opacity=OBSTACLE_OPACITY)
        shape = vis["shape"]
        if ob.kind == "sphere":
            shape.set_object(g.Sphere(ob.radius_m), material)
        elif ob.kind == "box":
            shape.set_object(g.Box(np.asarray(ob.size_m, float).tolist()), material)
        elif ob.kind == "cylinder":
            shape.set_object(g.Cylinder(ob.length_m, ob.radius_m), material)
            shape.set_transform(matrix(_Y_TO_Z))
        elif ob.kind == "capsule":
            half = 0.5 * float(np.linalg.norm(ob.point_b_m - ob.point_a_m))
            shape["body"].set_object(g.Cylinder(2.0 * half, ob.radius_m), material)
            for end, y in (("end_a", -half), ("end_b", half)):
                shape[end].set_object(g.Sphere(ob.radius_m), material)
                shape[end].set_transform(matrix(None, [0.0, y, 0.0]))
            shape.set_transform(matrix(_Y_TO_Z))
        elif ob.kind == "plane":
            thick = 1e-3 * self.plate_m  # drawn just behind the plane: the solid side
            frame = Plane(ob.point_m, ob.normal).frame() @ matrix(None, [0, 0, -0.5 * thick])
            shape.set_object(g.Box([self.plate_m, self.plate_m, thick]), material)
            shape.set_transform(frame)
        else:
            mesh = g.TriangularMeshGeometry(ob.mesh.vertices, ob.mesh.triangles)
            shape.set_object(mesh, material)
            if self.shell_m > 0.0:
                self._draw_shell(vis["swollen"])
        vis.set_transform(self.transform(0.0))

    def _draw_shell(self, vis: Any) -> None:
        import meshcat.geometry as g

        mesh: Any = self.obstacle.mesh  # type: ignore[attr-defined]
        v = np.asarray(mesh.vertices, float) + self.shell_m * vertex_normals(mesh)
        vis.set_object(
            g.TriangularMeshGeometry(v, mesh.triangles),
            g.MeshLambertMaterial(color=OBSTACLE_COLOUR, opacity=SHELL_OPACITY),
        )

    def transform(self, t_s: float) -> Array:
        """world <- obstacle (4, 4) at ``t_s``."""
        T = self.obstacle.transform(t_s)
        return matrix(T.getRotation(), T.getTranslation())

    def scale(self, t_s: float) -> Array | None:
        """(3,) scale of the ``shape`` node for the offset at ``t_s``, along the shape's own
        axes; None when the shape is not scaled (no offset, a plane or a mesh)."""
        ob: Any = self.obstacle
        o = float(ob.motion.offset(t_s))
        if ob.kind in ("plane", "mesh") or not o:
            return None
        if ob.kind == "sphere":
            return np.full(3, (ob.radius_m + o) / ob.radius_m)
        if ob.kind == "box":
            sides = np.asarray(ob.size_m, float)
            return (sides + 2.0 * o) / sides
        if ob.kind == "cylinder":
            r = (ob.radius_m + o) / ob.radius_m
            return np.array([r, (ob.length_m + 2.0 * o) / ob.length_m, r])
        reach = 0.5 * float(np.linalg.norm(ob.point_b_m - ob.point_a_m)) + ob.radius_m
        r = (ob.radius_m + o) / ob.radius_m
        return np.array([r, (reach + o) / reach, r])  # a capsule: along its axis to its tips

    def swollen(self, t_s: float) -> bool | None:
        """Whether a mesh's swollen shell shows at ``t_s`` (None: it has none)."""
        if self.shell_m <= 0.0:
            return None
        return float(self.obstacle.motion.offset(t_s)) >= 0.5 * self.shell_m


def vertex_normals(mesh: Any) -> Array:
    """(n, 3) unit normals at a :class:`~qpucm.anatomy.mesh_io.TriangleMesh`'s vertices,
    world: the sum of the adjacent triangles' ``(b - a) x (c - a)`` (area weighted);
    zero at a vertex of degenerate triangles only."""
    v = np.asarray(mesh.vertices, float)
    tri = np.asarray(mesh.triangles, np.int64)
    c = v[tri]
    n = np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])
    out = np.zeros_like(v)
    for k in range(3):
        np.add.at(out, tri[:, k], n)
    length = np.linalg.norm(out, axis=1, keepdims=True)
    return np.divide(out, length, out=np.zeros_like(out), where=length > 0.0)


def scene_parts(source: Any) -> SceneParts:
    """One instrument's :class:`SceneParts`: given, or built from a scenario (its robot
    built and placed as ``prepare`` does); an object with only ``tool``, ``incision`` and
    ``path`` draws the tool on the ideal end effector."""
    if isinstance(source, SceneParts):
        return source
    if all(hasattr(source, a) for a in ("robot", "start", "constraints", "robot_spec")):
        return SceneParts.from_scenario(source)
    return SceneParts(source.tool, source.incision, getattr(source, "path", None))


class MultiScene:
    """Builds the scene of several instruments, obstacles and pair segments, and computes
    its moving state (:class:`SceneFrame`).

    Args:
        parts: each instrument's parts, in order. names: their names (unique, or numbered).
        obstacles: the obstacles. pairs: the names of the pairs whose segments are drawn.
        style: colours and sizes (one for every instrument). meshes: an arm's meshes.

    Raises:
        ConfigError: no instrument, names that do not match the parts, or an obstacle that
            cannot be drawn.
    """

    def __init__(
        self,
        parts: Sequence[SceneParts],
        names: Sequence[str],
        obstacles: Sequence[Obstacle] = (),
        pairs: Sequence[str] = (),
        style: Style | None = None,
        meshes: str = "visual",
    ) -> None:
        if not parts or len(parts) != len(names):
            raise ConfigError(
                "instruments", f"{len(parts)} scene parts for {len(names)} names; need >= 1 each"
            )
        self.style = style or Style()
        self.names = [_node(n) for n in unique_names([str(n) for n in names])]
        self.scenes = [Scene(p, self.style, meshes) for p in parts]
        for k, ob in enumerate(obstacles):
            if not isinstance(ob, Obstacle):
                raise ConfigError(f"obstacles[{k}]", f"must be an Obstacle, got {type(ob)}")
        self.focus, self.extent = self._frame_of_interest(obstacles)
        nodes = [_node(n) for n in unique_names([o.name for o in obstacles])]
        self.obstacles = [ObstacleDrawing(o, n, 2.0 * self.extent)
                          for o, n in zip(obstacles, nodes, strict=True)]  # fmt: skip
        self.pairs = [_node(n) for n in unique_names([str(p) for p in pairs])]
        self.segment_r = SEGMENT_RADIUS * min(p.tool.diameter for p in parts)

    def _frame_of_interest(self, obstacles: Sequence[Obstacle]) -> tuple[Array, float]:
        """(centre (3,), size m) framing every instrument's view and the obstacles."""
        pts = [s.focus + 0.5 * s.extent * np.array([sign, sign, sign]) for s in self.scenes
               for sign in (-1.0, 1.0)]  # fmt: skip
        for ob in obstacles:
            pts.extend(ObstacleDrawing(ob, "", 1.0).points())
        allp = np.vstack(pts)
        lo, hi = allp.min(0), allp.max(0)
        return 0.5 * (lo + hi), float(np.max(hi - lo))

    def swell_shells(self, times_s: Array) -> None:
        """Give each mesh with a normal offset its shell at the largest offset over
        ``times_s`` (s); call before :meth:`draw`."""
        for d in self.obstacles:
            if d.obstacle.kind == "mesh":
                d.shell_m = max((float(d.obstacle.motion.offset(float(t))) for t in times_s),
                                default=0.0)  # fmt: skip

    def draw(self, vis: Any, camera: bool = True) -> None:
        """Create every object under ``vis`` (a ``meshcat.Visualizer``) and set the camera."""
        import meshcat.geometry as g

        root = vis[ROOT]
        root.delete()
        root.set_transform(matrix(None, -self.focus))
        for name, scene in zip(self.names, self.scenes, strict=True):
            inner = root["instruments"][name]
            scene.draw(inner, camera=False)
            inner[ROOT].set_transform(np.eye(4))  # the instruments share the outer root
        for d in self.obstacles:
            d.draw(root["obstacles"][d.node])
        for name in self.pairs:
            for part, colour in (("near", NEAR_COLOUR), ("far", FAR_COLOUR)):
                node = root["pairs"][name][part]
                node.set_object(g.Cylinder(1.0, self.segment_r), g.MeshBasicMaterial(color=colour))
                node.set_property("visible", part == "far")
        if camera:
            self.set_camera(vis)

    def set_camera(self, vis: Any, **kwargs: Any) -> None:
        """Look at the whole scene from the first instrument's side of its wall (the
        arguments of :meth:`Scene.set_camera`)."""
        first = self.scenes[0]
        first.focus, first.extent = self.focus, self.extent
        first.set_camera(vis, **kwargs)

    def state(
        self,
        poses: Sequence[Pose],
        qs: Sequence[Array | None],
        t_s: float,
        segments: Sequence[Segment | None],
    ) -> SceneFrame:
        """The moving state at ``t_s`` (s): each instrument at ``poses[i]`` (world <- R_e)
        and ``qs[i]`` (nq,) or None, each pair's segment (None: hidden)."""
        out = SceneFrame({}, {}, {})
        for name, scene, pose, q in zip(self.names, self.scenes, poses, qs, strict=True):
            for node, M in scene.transforms(q, pose).items():
                out.transforms[f"instruments/{name}/{ROOT}/{node}"] = M
        for d in self.obstacles:
            base = f"obstacles/{d.node}"
            if d.moves:
                out.transforms[base] = d.transform(t_s)
            s = d.scale(t_s)
            if s is not None:
                out.scales[f"{base}/shape"] = s
            shown = d.swollen(t_s)
            if shown is not None:
                out.visible[f"{base}/swollen"] = shown
        for name, seg in zip(self.pairs, segments, strict=True):
            self._segment_state(out, f"pairs/{name}", seg)
        return out

    @staticmethod
    def _segment_state(out: SceneFrame, base: str, seg: Segment | None) -> None:
        if seg is None:
            out.visible[f"{base}/near"] = out.visible[f"{base}/far"] = False
            return
        a, b = np.asarray(seg.first, float), np.asarray(seg.second, float)
        length = float(np.linalg.norm(b - a))
        out.transforms[base] = segment_matrix(a, b) if length > 0.0 else matrix(None, a)
        out.scales[base] = np.array([1.0, max(length, MIN_SEGMENT_M), 1.0])
        out.visible[f"{base}/near"], out.visible[f"{base}/far"] = seg.near, not seg.near

    def update(self, vis: Any, frame: SceneFrame) -> None:
        """Apply ``frame`` to a live ``meshcat.Visualizer`` drawn by :meth:`draw`."""
        root = vis[ROOT]
        for node, M in frame.transforms.items():
            scale = frame.scales.get(node)
            root[node].set_transform(M if scale is None else M @ np.diag([*scale, 1.0]))
        for node, scale in frame.scales.items():
            if node not in frame.transforms:
                root[node].set_property("scale", [float(v) for v in scale])
        for node, shown in frame.visible.items():
            root[node].set_property("visible", bool(shown))


def draw_multi_scene(
    vis: Any,
    scenarios: Sequence[Scenario | SceneParts],
    obstacles: Sequence[Obstacle] = (),
    names: Sequence[str] | None = None,
    pairs: Sequence[str] = (),
    style: Style | None = None,
    times_s: Array | None = None,
) -> MultiScene:
    """Draw every instrument (a scenario, or its :class:`SceneParts`), the obstacles and
    the pairs' segments into ``vis`` (a ``meshcat.Visualizer``, live or a
    :class:`SceneRecorder`); move them with ``scene.update(vis, scene.state(...))``.

    ``names`` default to ``instrument0``, ``instrument1``...; ``times_s`` (s), the times
    to be shown, size a swelling mesh's shell (none without them).
    """
    names = list(names) if names is not None else [f"instrument{k}" for k in range(len(scenarios))]
    scene = MultiScene([scene_parts(s) for s in scenarios], names, obstacles, pairs, style)
    if times_s is not None:
        scene.swell_shells(np.asarray(times_s, float))
    scene.draw(vis)
    return scene


def record_segment(pair: PairTrace, k: int) -> Segment:
    """Pair ``pair``'s segment at step ``k`` of its trace."""
    near = float(pair.distance_m[k]) < NEAR_FACTOR * float(pair.clearance_m)
    return Segment(pair.point_first_w[k], pair.point_second_w[k], near)


def _check_record(record: MultiRunRecord, scenarios: Sequence[Any]) -> list[RunRecord]:
    runs = list(record.runs.values())
    if not runs or len(scenarios) != len(runs):
        raise ConfigError(
            "scenarios", f"one per instrument: {len(runs)} instruments, {len(scenarios)} given"
        )
    for name, run in record.runs.items():
        poses = np.asarray(run.pose, float)
        if run.steps < 1 or poses.shape != (run.steps, 4, 4):
            raise ConfigError(f"record.runs[{name!r}].pose",
                              f"expected ({run.steps} >= 1, 4, 4), got {poses.shape}")  # fmt: skip
    for j, p in enumerate(record.pairs):
        for key in ("distance_m", "point_first_w", "point_second_w"):
            if len(getattr(p, key)) != record.steps:
                raise ConfigError(f"record.pairs[{j}].{key}",
                                  f"needs one row a step ({record.steps}), got "
                                  f"{len(getattr(p, key))}")  # fmt: skip
    return runs


def build_multi_replay(
    record: MultiRunRecord,
    scenarios: Sequence[Scenario | SceneParts],
    obstacles: Sequence[Obstacle] = (),
    *,
    style: Style | None = None,
    fps: float = FPS,
    meshes: str = "visual",
) -> tuple[SceneRecorder, MultiScene, float]:
    """The recorded scene of a run of several instruments, with its animation.

    Args:
        record: the run (each instrument's ``pose`` (n_i, 4, 4) world <- R_e, ``q`` and
            ``t_s``; each pair's witness points (N, 3) world and distances (N,)).
        scenarios: one per instrument, in the order of ``record.runs`` (a scenario, or its
            :class:`SceneParts`). obstacles: the run's obstacles.
        style: colours and sizes. fps: frames a second. meshes: an arm's meshes.

    Returns:
        ``(recorder, scene, duration_s)`` as :func:`qpucm.viz.replay.build_replay`.

    Raises:
        ConfigError: a scenario count unlike the instruments', an empty run, arrays of bad
            shapes, or an obstacle that cannot be drawn.
    """
    import meshcat
    import meshcat.animation as ma
    from meshcat.commands import SetAnimation

    runs = _check_record(record, scenarios)
    longest = max(runs, key=lambda r: r.steps)
    t = np.asarray(longest.t_s, float)
    style = style or Style()
    if style.robot_opacity == 1.0:  # the task view: see-through robots, as one replay's
        style = dataclasses.replace(style, robot_opacity=TASK_ROBOT_OPACITY)
    parts = [scene_parts(s) for s in scenarios]
    names = list(record.runs)
    scene = MultiScene(parts, names, obstacles, [p.name for p in record.pairs], style, meshes)
    rows, fps = frame_indices(t, fps)
    scene.swell_shells(t[rows])
    rec = SceneRecorder()
    vis = meshcat.Visualizer(window=rec)
    scene.draw(vis)
    frames = [_frame(scene, runs, record.pairs, int(k), float(t[k])) for k in rows]
    last = len(rows) - 1 + max(1, int(round(HOLD_S * fps)))
    anim = ma.Animation(default_framerate=fps)
    root = vis[ROOT]
    for f, frame in [*enumerate(frames), (last, frames[-1])]:
        with anim.at_frame(root, f) as at:
            for node, M in frame.transforms.items():
                at[node].set_transform(M)
            for node, s in frame.scales.items():
                at[node].set_property("scale", "vector3", [float(v) for v in s])
    for node in frames[0].visible:
        _visibility_track(anim, root[node], [fr.visible[node] for fr in frames], last)
    scene.update(vis, frames[0])  # the still frame before the animation starts
    rec.apply(SetAnimation(anim, play=True, repetitions=1).lower() | LOOP_OPTIONS)
    return rec, scene, last / fps


def _frame(
    scene: MultiScene, runs: list[RunRecord], pairs: list[PairTrace], k: int, t_s: float
) -> SceneFrame:
    """The scene at step ``k``: an instrument that ended first stays at its last pose."""
    poses, qs = [], []
    for run in runs:
        i = min(k, run.steps - 1)
        M = np.asarray(run.pose[i], float)
        poses.append(Pose(M[:3, :3], M[:3, 3]))
        q = np.asarray(run.q, float)
        qs.append(q[i] if q.ndim == 2 and len(q) == run.steps and q.shape[1] > 0 else None)
    return scene.state(poses, qs, t_s, [record_segment(p, k) for p in pairs])


def _visibility_track(anim: Any, vis: Any, shown: list[bool], last: int) -> None:
    """A boolean ``visible`` track of ``vis``'s node: a key where it changes."""
    clip = anim.at_frame(vis, 0).get_clip()
    prev = None
    for f, s in enumerate(shown):
        if s != prev:
            clip.set_property(f, "visible", "boolean", bool(s))
            prev = s
    clip.set_property(last, "visible", "boolean", bool(shown[-1]))


def margin_record(record: MultiRunRecord) -> RunRecord:
    """A :class:`RunRecord` on the run's time line whose margins are each pair's (named as
    the pair, m) then each instrument's own (``<instrument>: <constraint>``), NaN after an
    instrument ended: what :func:`qpucm.viz.replay.margin_chart` draws. An instrument's
    clearance constraint (named as its pair, or as the obstacle) is its pair's line, once."""
    longest = max(record.runs.values(), key=lambda r: r.steps)
    n = record.steps
    names = [p.name for p in record.pairs]
    units = ["m"] * len(names)
    columns = [np.asarray(p.margin_m, float) for p in record.pairs]
    for inst, run in record.runs.items():
        shown = {*names, *(p.second for p in record.pairs if p.first == inst)}
        for j, name in enumerate(run.margin_names):
            if name in shown:
                continue
            col = np.full(n, np.nan)
            col[: run.steps] = np.asarray(run.constraint_margins, float)[: run.steps, j]
            columns.append(col)
            names.append(f"{inst}: {name}")
            units.append(run.margin_units[j] if j < len(run.margin_units) else "m")
    margins = np.column_stack(columns) if columns else np.zeros((n, 0))
    return dataclasses.replace(
        longest, constraint_margins=margins, margin_names=names, margin_units=units, meta={}
    )


def multi_replay_html(
    record: MultiRunRecord,
    scenarios: Sequence[Scenario | SceneParts],
    obstacles: Sequence[Obstacle] = (),
    **kwargs: Any,
) -> str:
    """The replay page of a run of several instruments as a string (the arguments of
    :func:`build_multi_replay`); the URL fragments of :mod:`qpucm.viz.replay` apply."""
    rec, _scene, duration = build_multi_replay(record, scenarios, obstacles, **kwargs)
    title = f"{record.scenario} · {record.mode}"
    lows = record.clearance_mm()
    shown = [f"{html.escape(name)} min {c['min']:.3f} mm" for name, c in lows.items()
             if c["min"] is not None]  # fmt: skip
    steps = ", ".join(f"{html.escape(n)} {r.steps}" for n, r in record.runs.items())
    legend = (
        f"<b>{html.escape(title)}</b><br>steps: {steps}"
        + (f"<br>clearance margins: {'; '.join(shown)}" if shown else "")
        + "<br>tools blue, walls orange, paths magenta, obstacles teal; closest points red "
        f"within {NEAR_FACTOR:g}x the clearance, grey beyond"
    )
    script = FRAGMENT_SCRIPT % {"last": max(0.0, duration - 1e-3)}
    chart = margin_chart(margin_record(record))
    return rec.static_html(title=title, overlay=legend + chart, script=script)


def write_multi_replay_html(
    record: MultiRunRecord,
    scenarios: Sequence[Scenario | SceneParts],
    obstacles: Sequence[Obstacle],
    file: str | FsPath,
    **kwargs: Any,
) -> FsPath:
    """Write the replay of ``record`` to ``file`` (atomically, self-contained) and return
    its path; keyword arguments go to :func:`build_multi_replay`."""
    file = FsPath(file)
    atomic_write_text(file, multi_replay_html(record, scenarios, obstacles, **kwargs))
    return file
