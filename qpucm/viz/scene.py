"""The meshcat scene of a run: robot, tool, incision wall, reference path, tip trace, region cue.

Everything is in the world frame, in metres, like the rest of qpucm. The scene lives under one
meshcat node, :data:`ROOT`, whose transform is ``translation(-focus)``: meshcat's orbit camera
turns about the origin of the meshcat world, so moving the scene (not the camera) puts the
point of interest (the incision and the path) at the centre of the view.

Node tree (paths relative to ``/meshcat``)::

    qpucm                    translation(-focus)
    qpucm/wall/plate         the incision wall: a plate with a hole of radius d_max + tool radius
    qpucm/wall/d_min, d_max, d_cri   rings of those lateral distances about O_r (UCM only)
    qpucm/path               the reference path, a thin tube
    qpucm/trace/<k>          the tip's trace, in chunks (shown as the run goes on)
    qpucm/ee                 world <- R_e (moves)
    qpucm/ee/tool            the tool as a tube of its real diameter, in R_e
    qpucm/ee/holder          a short grey sleeve at O_e (the ideal end effector, the hexapod's hub)
    qpucm/cue                translation to the tool's point nearest O_r (moves)
    qpucm/cue/<region>       one collar per region; only the current region's is visible
    qpucm/robot/...          the robot's bodies (hexapod, arm), world <- body (move)
    qpucm/constraints/<name> the shape a constraint offers (``drawing()``: a plane, a sphere)

The colours of the tool, the wall and the path are distinct hues (:class:`Style`) so that a
screenshot can be checked by pixel colour (``tests/test_browser.py``).

The parts live in their own modules: :mod:`qpucm.viz.style` (colours, sizes),
:mod:`qpucm.viz.meshes` (tubes, rings, transforms), :mod:`qpucm.viz.drawings` (each robot's
bodies, picked by its ``name``) and :mod:`qpucm.viz.recorder` (:class:`SceneRecorder`: meshcat's
viewer window without a server, written as one self-contained HTML page). Their public names are
re-exported here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from qpucm.controllers.margins import unique_names
from qpucm.geometry.se3 import Array, Pose
from qpucm.scenarios.parts import extra_constraints, scenario_robot, start_poses
from qpucm.viz.drawings import (
    DRAWINGS,
    ArmDrawing,
    HexapodDrawing,
    IdealDrawing,
    Plane,
    RobotDrawing,
    Sphere,
    constraint_shape,
    draw_constraint_shape,
    register_drawing,
    robot_drawing,
)
from qpucm.viz.meshes import annulus_mesh, incision_frame, matrix, segment_matrix, tube_mesh
from qpucm.viz.recorder import SceneRecorder
from qpucm.viz.style import Style

if TYPE_CHECKING:
    from qpucm.geometry.incision import Incision
    from qpucm.geometry.paths import Path
    from qpucm.geometry.tools import Tool
    from qpucm.robots.base import Robot
    from qpucm.scenarios.model import Scenario

__all__ = [
    "DRAWINGS",
    "REGIONS",
    "ROOT",
    "ArmDrawing",
    "HexapodDrawing",
    "IdealDrawing",
    "Plane",
    "RobotDrawing",
    "Scene",
    "SceneParts",
    "SceneRecorder",
    "Sphere",
    "Style",
    "annulus_mesh",
    "incision_frame",
    "matrix",
    "region_name",
    "register_drawing",
    "robot_drawing",
    "segment_matrix",
    "tube_mesh",
]

ROOT = "qpucm"
#: Regions of :attr:`RunRecord.region`, in the order of increasing danger.
REGIONS = ("free", "safe", "critical", "dangerous", "rcm", "outside")


@dataclass
class SceneParts:
    """What the scene shows: a tool (in R_e), an incision and a path (world), and a robot.

    ``robot`` must be placed (``robot.place(home)``) as it was for the run; None draws the
    ideal end effector. ``constraints``: hard constraints; those that offer a shape
    (``drawing()``, :func:`~qpucm.viz.drawings.constraint_shape`) are drawn.
    """

    tool: Tool
    incision: Incision
    path: Path | None = None
    robot: Robot | None = None
    constraints: Sequence[Any] = ()

    @staticmethod
    def from_scenario(
        sc: Scenario, robot: Robot | None = None, constraints: Sequence[Any] = ()
    ) -> SceneParts:
        """The parts of a scenario, its own constraints then ``constraints``; the robot is
        built and placed as ``prepare`` does."""
        if robot is None:
            robot = scenario_robot(sc)
            robot.place(start_poses(sc)[0])
        held = [*extra_constraints(sc), *constraints]
        return SceneParts(sc.tool, sc.incision, sc.path, robot, held)


class Scene:
    """Builds the meshcat scene of :class:`SceneParts` and computes its moving transforms.

    Args:
        parts: the tool, incision, path and robot.
        style: colours and sizes.
        meshes: ``"visual"`` or ``"collision"`` meshes for an arm.
    """

    def __init__(self, parts: SceneParts, style: Style | None = None, meshes: str = "visual"):
        self.parts = parts
        self.style = style or Style()
        self.drawing = robot_drawing(parts.robot, meshes)
        self.tool_r = 0.5 * parts.tool.diameter
        inc = parts.incision
        self.ucm = inc.mode == "ucm"
        self.hole_r = (inc.d_max if self.ucm else 0.5 * self.tool_r) + self.tool_r
        self._path_pts = (
            parts.path.sample(max(200, min(4000, int(parts.path.length / 2e-5))))
            if parts.path is not None
            else np.zeros((0, 3))
        )
        self.focus, self.extent = self._frame_of_interest()
        self.task_extent = self.extent
        self.wall_frame = incision_frame(inc)
        self.shapes = self._constraint_shapes()

    def _constraint_shapes(self) -> dict[str, Plane | Sphere]:
        """``{node name: shape}`` of the constraints that offer one (checked here)."""
        cs = list(self.parts.constraints)
        names = unique_names([str(getattr(c, "name", "constraint")) for c in cs])
        shapes = {n: constraint_shape(c, f"constraints[{k}]") for k, (n, c) in
                  enumerate(zip(names, cs, strict=True))}  # fmt: skip
        return {n: s for n, s in shapes.items() if s is not None}

    # ---- layout ----------------------------------------------------------------------------
    def _frame_of_interest(self) -> tuple[Array, float]:
        """(centre (3,), size m) of the region to look at: the incision and the path."""
        inc = self.parts.incision
        pts = [np.asarray(inc.centre, float)[None, :]]
        if len(self._path_pts):
            pts.append(self._path_pts)
        allp = np.vstack(pts)
        lo, hi = allp.min(0), allp.max(0)
        size = max(float(np.max(hi - lo)), 8.0 * self.hole_r, 4.0 * self.parts.tool.diameter)
        return 0.5 * (lo + hi), size

    def include_robot(self, q: Array | None, pose: Pose) -> None:
        """Widen the frame of interest to the robot's bodies at ``q`` / ``pose`` (call before
        :meth:`draw`: the focus is fixed when the scene is drawn)."""
        pts = [M[:3, 3] for M in self.transforms(q, pose).values()]
        pts += [pose.act(p) for p in self.parts.tool.sample(8)]
        if not pts:
            return
        c, e = self.focus, self.extent
        allp = np.vstack([np.array(pts), c - 0.5 * e, c + 0.5 * e])
        lo, hi = allp.min(0), allp.max(0)
        self.focus, self.extent = 0.5 * (lo + hi), float(np.max(hi - lo))

    def plate_radius(self) -> float:
        """Outer radius of the drawn wall plate, m."""
        return max(2.2 * self.hole_r, 0.25 * self.task_extent)

    # ---- drawing ---------------------------------------------------------------------------
    def draw(self, vis: Any, camera: bool = True) -> None:
        """Create every object under ``vis`` (a ``meshcat.Visualizer``) and set the camera."""
        import meshcat.geometry as g

        st = self.style
        root = vis[ROOT]
        root.delete()
        root.set_transform(matrix(None, -self.focus))
        d = self.parts.tool.diameter
        # The wall with its hole and rings.
        W = self.wall_frame.as_matrix()
        wall = root["wall"]
        wall.set_transform(W)
        v, f = annulus_mesh(self.hole_r, self.plate_radius(), st.wall_thickness * d)
        wall["plate"].set_object(
            g.TriangularMeshGeometry(v, f),
            g.MeshLambertMaterial(color=st.wall, opacity=st.wall_opacity),
        )
        if self.ucm:
            inc = self.parts.incision
            th = np.linspace(0.0, 2.0 * np.pi, 97)[:-1]
            for name, r, colour in (
                ("d_min", inc.d_min, st.ring_d_min),
                ("d_max", inc.d_max, st.ring_d_max),
                ("d_cri", inc.d_cri, st.ring_d_cri),
            ):
                if r <= 0.0:
                    continue
                circle = np.stack([r * np.cos(th), r * np.sin(th), np.zeros_like(th)], -1)
                v, f = tube_mesh(circle, st.ring_radius * d, sides=8, closed=True)
                wall[name].set_object(
                    g.TriangularMeshGeometry(v, f), g.MeshBasicMaterial(color=colour)
                )
        # The reference path.
        if len(self._path_pts) >= 2:
            v, f = tube_mesh(self._path_pts, st.path_radius * d, sides=10)
            root["path"].set_object(
                g.TriangularMeshGeometry(v, f), g.MeshBasicMaterial(color=st.path)
            )
        # The tool on the end effector.
        ee = root["ee"]
        tool_pts = self.parts.tool.sample(max(16, int(self.parts.tool.length / (0.5 * d))))
        v, f = tube_mesh(tool_pts, self.tool_r, sides=20)
        ee["tool"].set_object(g.TriangularMeshGeometry(v, f), g.MeshLambertMaterial(color=st.tool))
        if not self.drawing.flange:  # an arm holds the tool at its own flange
            length = max(6.0 * d, 0.1 * self.parts.tool.length)
            ee["holder"].set_object(
                g.Cylinder(length, 2.5 * self.tool_r), g.MeshLambertMaterial(color=st.holder)
            )
            ee["holder"].set_transform(matrix(None, [0.0, -0.5 * length, 0.0]))
        # The region collars.
        cue = root["cue"]
        for name in REGIONS:
            cue[name].set_object(
                g.Sphere(st.collar_radius * d),
                g.MeshLambertMaterial(color=st.regions[name]),
            )
            cue[name].set_property("visible", False)
        # The robot.
        self.drawing.draw(root["robot"], st)
        # The shapes the constraints offer.
        for name, shape in self.shapes.items():
            draw_constraint_shape(root["constraints"][name], shape, self.plate_radius())
        # The viewer's own furniture: white background, no grid or axes.
        rgb = [((st.background >> s) & 0xFF) / 255.0 for s in (16, 8, 0)]
        vis["/Background"].set_property("top_color", rgb)
        vis["/Background"].set_property("bottom_color", rgb)
        vis["/Grid"].set_property("visible", False)
        vis["/Axes"].set_property("visible", False)
        if camera:
            self.set_camera(vis)

    def set_camera(
        self, vis: Any, azimuth_deg: float = 0.0, elevation_deg: float = 38.0, zoom: float = 1.0
    ) -> None:
        """Look at the focus from the tool's side of the wall.

        ``elevation_deg`` is measured from the wall plane towards the outside (against the
        insertion normal). ``azimuth_deg`` turns the camera about the normal; at 0 it looks
        along the world +y axis projected on the wall (so that, for a horizontal wall, world
        x runs left to right and a word in the plane reads as written). The distance frames
        :attr:`extent` in meshcat's 75 degree field of view; ``zoom`` > 1 comes closer.
        """
        W = self.wall_frame.R
        n = -W[:, 2]  # insertion normal
        ahead = np.array([0.0, 1.0, 0.0]) - n[1] * n
        if np.linalg.norm(ahead) < 1e-6:
            ahead = W[:, 1].copy()
        ahead /= np.linalg.norm(ahead)
        side = np.cross(n, ahead)
        az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
        back = -(math.cos(az) * ahead + math.sin(az) * side)
        direction = math.cos(el) * back - math.sin(el) * n
        dist = 1.0 * self.extent / zoom
        offset = dist * direction  # camera position relative to the focus, world frame
        cam = vis["/Cameras/default/rotated/<object>"]
        # The camera's parent frame is meshcat's world turned +90 deg about x (y up).
        cam.set_property("position", [float(offset[0]), float(offset[2]), float(-offset[1])])
        cam.set_property("near", float(max(1e-4, 0.02 * dist)))
        cam.set_property("far", float(100.0 * dist + 10.0))
        vis["/Cameras/default"].set_transform(np.eye(4))

    # ---- moving parts ----------------------------------------------------------------------
    def cue_point(self, pose: Pose) -> Array:
        """The tool's point closest to O_r, world (3,), m."""
        inc = self.parts.incision
        local = self.parts.tool.closest_point(pose.inverse_act(np.asarray(inc.centre, float)))
        return pose.act(local.point)

    def transforms(self, q: Array | None, pose: Pose) -> dict[str, Array]:
        """``{node under qpucm: world <- node (4, 4)}`` of every moving node.

        Args:
            q: the robot configuration (nq,), or None (then the robot's bodies stay put).
            pose: world <- R_e.
        """
        out = {"ee": pose.as_matrix(), "cue": matrix(None, self.cue_point(pose))}
        if q is not None:
            for k, M in self.drawing.transforms(np.asarray(q, float), pose).items():
                out[f"robot/{k}"] = M
        return out

    def trace_chunk(self, vis: Any, index: int, points: Array) -> None:
        """Draw the trace segment ``points`` (n >= 2, world) as ``qpucm/trace/<index>``."""
        import meshcat.geometry as g

        v, f = tube_mesh(points, self.style.trace_radius * self.parts.tool.diameter, 6, caps=False)
        vis[ROOT]["trace"][f"{index:05d}"].set_object(
            g.TriangularMeshGeometry(v, f), g.MeshBasicMaterial(color=self.style.trace)
        )


def region_name(region: Any) -> str:
    """A record's region string, or ``"outside"`` when it is not a known region."""
    name = str(region)
    return name if name in REGIONS else "outside"
