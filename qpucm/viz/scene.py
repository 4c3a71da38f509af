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

The colours of the tool, the wall and the path are distinct hues (:class:`Style`) so that a
screenshot can be checked by pixel colour (``tests/test_browser.py``).

Without a server: :class:`SceneRecorder` stands in for meshcat's viewer window, keeps the scene
tree in memory the way meshcat's server does, and writes it as one self-contained HTML page.
"""

from __future__ import annotations

import base64
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from importlib import resources
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import umsgpack

from qpucm.exceptions import ConfigError
from qpucm.geometry.se3 import Array, Pose, look_rotation

if TYPE_CHECKING:
    from qpucm.geometry.incision import Incision
    from qpucm.geometry.paths import Path
    from qpucm.geometry.tools import Tool
    from qpucm.robots.base import Robot
    from qpucm.scenarios.model import Scenario

ROOT = "qpucm"
#: Regions of :attr:`RunRecord.region`, in the order of increasing danger.
REGIONS = ("free", "safe", "critical", "dangerous", "rcm", "outside")


@dataclass(frozen=True)
class Style:
    """Colours (0xRRGGBB) and relative sizes of the scene.

    The tool (blue), the wall (orange) and the path (magenta) have distinct hues; the rings
    and the region collars reuse the error plots' band colours (green, yellow, orange, red).
    Sizes are fractions of the tool diameter unless said otherwise. ``robot_opacity`` below 1
    makes the robot's bodies see-through (the replay's task view uses 0.3).
    """

    tool: int = 0x1E50FF
    holder: int = 0x60646C
    wall: int = 0xFF8800
    wall_opacity: float = 0.6
    path: int = 0xE000E0
    trace: int = 0x202020
    ring_d_min: int = 0x2ECC40
    ring_d_max: int = 0xFFC800
    ring_d_cri: int = 0xE00000
    robot: int = 0x9AA0A8
    robot_dark: int = 0x50545C
    robot_opacity: float = 1.0
    background: int = 0xFFFFFF
    regions: dict[str, int] = field(
        default_factory=lambda: {
            "free": 0x2ECC40,
            "safe": 0xFFC800,
            "critical": 0xFF6A00,
            "dangerous": 0xC00000,
            "rcm": 0x2ECC40,
            "outside": 0x9E9E9E,
        }
    )
    path_radius: float = 0.08
    trace_radius: float = 0.14
    ring_radius: float = 0.04
    collar_radius: float = 0.68
    wall_thickness: float = 0.25


# --------------------------------------------------------------------------------------------
# Mesh helpers (vertices (n, 3) float32 in the node's frame, faces (m, 3) uint32)
# --------------------------------------------------------------------------------------------


def tube_mesh(
    points: Array, radius: float, sides: int = 12, closed: bool = False, caps: bool = True
) -> tuple[Array, Array]:
    """A tube of ``radius`` m around the polyline ``points`` (n, 3).

    The cross-sections are carried along the curve by parallel transport (no twist), so a
    curved tool is a smooth bent tube. ``closed`` joins the last point to the first (rings);
    ``caps`` closes the two ends of an open tube with flat discs.

    Returns:
        ``(vertices (n * sides [+2], 3), faces (m, 3))``.

    Raises:
        ConfigError: fewer than two distinct points, or a radius that is not positive.
    """
    pts = np.asarray(points, float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ConfigError("tube", f"points must be (n, 3), got shape {pts.shape}")
    keep = np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-12])
    pts = pts[keep]
    if closed and len(pts) > 2 and np.linalg.norm(pts[0] - pts[-1]) < 1e-12:
        pts = pts[:-1]
    if len(pts) < 2 or not radius > 0.0:
        raise ConfigError("tube", f"needs >= 2 distinct points and radius > 0, got {radius!r}")
    n = len(pts)
    if closed:
        tang = np.roll(pts, -1, axis=0) - np.roll(pts, 1, axis=0)
    else:
        tang = np.gradient(pts, axis=0)
    tang /= np.linalg.norm(tang, axis=1, keepdims=True)
    # Parallel transport of a normal along the tangents.
    normals = np.empty_like(pts)
    seed = np.cross(tang[0], [1.0, 0.0, 0.0])
    if np.linalg.norm(seed) < 0.1:
        seed = np.cross(tang[0], [0.0, 1.0, 0.0])
    normals[0] = seed / np.linalg.norm(seed)
    for i in range(1, n):
        v = normals[i - 1] - (normals[i - 1] @ tang[i]) * tang[i]
        nv = np.linalg.norm(v)
        normals[i] = v / nv if nv > 1e-9 else normals[i - 1]
    binormals = np.cross(tang, normals)
    ang = 2.0 * np.pi * np.arange(sides) / sides
    ring = np.cos(ang)[None, :, None] * normals[:, None, :] + (
        np.sin(ang)[None, :, None] * binormals[:, None, :]
    )
    verts = (pts[:, None, :] + radius * ring).reshape(-1, 3)
    segs = n if closed else n - 1
    row = np.arange(segs)[:, None]
    col = np.arange(sides)[None, :]
    a = row * sides + col
    b = row * sides + (col + 1) % sides
    c = ((row + 1) % n) * sides + col
    d = ((row + 1) % n) * sides + (col + 1) % sides
    faces = np.concatenate([np.stack([a, c, b], -1), np.stack([b, c, d], -1)]).reshape(-1, 3)
    if caps and not closed:
        first, last = len(verts), len(verts) + 1
        verts = np.vstack([verts, pts[0], pts[-1]])
        k = np.arange(sides)
        cap0 = np.stack([np.full(sides, first), (k + 1) % sides, k], -1)
        cap1 = np.stack(
            [np.full(sides, last), (n - 1) * sides + k, (n - 1) * sides + (k + 1) % sides], -1
        )
        faces = np.vstack([faces, cap0, cap1])
    return verts.astype(np.float32), faces.astype(np.uint32)


def annulus_mesh(r_in: float, r_out: float, thickness: float, n: int = 96) -> tuple[Array, Array]:
    """A flat ring (washer) in the local xy plane, ``z`` from ``-thickness/2`` to ``+thickness/2``.

    Returns ``(vertices (4n, 3), faces (8n, 3))``, in m.
    """
    if not 0.0 < r_in < r_out or not thickness > 0.0:
        raise ConfigError("wall", f"needs 0 < hole ({r_in!r}) < plate ({r_out!r}) radius")
    ang = 2.0 * np.pi * np.arange(n) / n
    c, s = np.cos(ang), np.sin(ang)
    h = 0.5 * thickness
    rings = [(r_in, -h), (r_out, -h), (r_out, h), (r_in, h)]  # bottom in/out, top out/in
    verts = np.concatenate([np.stack([r * c, r * s, np.full(n, z)], -1) for r, z in rings])
    k = np.arange(n)
    kn = (k + 1) % n
    faces = []
    for q in range(4):  # the four walls: bottom, outer, top, inner
        p0, p1 = q * n, ((q + 1) % 4) * n
        faces.append(np.stack([p0 + k, p0 + kn, p1 + k], -1))
        faces.append(np.stack([p0 + kn, p1 + kn, p1 + k], -1))
    return verts.astype(np.float32), np.concatenate(faces).astype(np.uint32)


def incision_frame(incision: Incision) -> Pose:
    """Pose ``world <- W`` of the wall frame.

    Origin O_r; z against the insertion normal (out of the body, "up" for a wall whose normal
    is world -z); x the world x axis projected on the wall (world y if x is normal to it);
    y = z x x. For the built-in scenarios W is the world frame moved to O_r, and (x_W, y_W)
    are the coordinates of the view "from above".
    """
    z = -np.asarray(incision.normal, float)
    x = np.array([1.0, 0.0, 0.0]) - z[0] * z
    if np.linalg.norm(x) < 1e-6:
        x = np.array([0.0, 1.0, 0.0]) - z[1] * z
    x /= np.linalg.norm(x)
    return Pose(np.column_stack([x, np.cross(z, x), z]), np.asarray(incision.centre, float))


def matrix(R: Array | None = None, p: Array | Sequence[float] | None = None) -> Array:
    """Homogeneous matrix (4, 4) from a rotation (3, 3) and a translation (3,)."""
    M = np.eye(4)
    if R is not None:
        M[:3, :3] = R
    if p is not None:
        M[:3, 3] = p
    return M


def segment_matrix(a: Array, b: Array) -> Array:
    """Transform (4, 4) placing a meshcat cylinder (local y axis, centred) from ``a`` to ``b``."""
    d = np.asarray(b, float) - np.asarray(a, float)
    return matrix(look_rotation(d), 0.5 * (np.asarray(a, float) + np.asarray(b, float)))


# --------------------------------------------------------------------------------------------
# Scene recorder: meshcat's window without a server
# --------------------------------------------------------------------------------------------


class _Node:
    __slots__ = ("children", "object", "properties", "transform", "animation")

    def __init__(self) -> None:
        self.children: dict[str, _Node] = {}
        self.object: bytes | None = None
        self.properties: list[bytes] = []
        self.transform: bytes | None = None
        self.animation: bytes | None = None

    def find(self, parts: list[str]) -> _Node:
        node = self
        for p in parts:
            node = node.children.setdefault(p, _Node())
        return node

    def walk(self) -> Iterator[_Node]:
        yield self
        for child in self.children.values():
            yield from child.walk()


class SceneRecorder:
    """A stand-in for ``meshcat.visualizer.ViewerWindow`` that keeps the scene in memory.

    ``meshcat.Visualizer(window=SceneRecorder())`` draws into it exactly as into a server;
    the recorder keeps the latest object, transform and properties of every node (as the
    meshcat server does) and :meth:`static_html` writes them into one page that embeds
    meshcat's viewer script, so the page opens offline with no server. The animation is
    replayed after every other command.
    """

    def __init__(self) -> None:
        self.tree = _Node()
        self.animation: bytes | None = None

    # The interface meshcat.Visualizer uses:
    def send(self, command: Any) -> None:
        """Apply a meshcat command object (``SetObject``, ``SetTransform``, ...)."""
        self.apply(command.lower())

    def get_scene(self) -> str:
        return self.static_html()

    def apply(self, data: dict[str, Any]) -> None:
        """Apply a lowered meshcat command (a dict with ``type`` and ``path``)."""
        kind = data["type"]
        parts = [p for p in str(data.get("path", "")).split("/") if p]
        blob = umsgpack.packb(data)
        if kind == "set_animation":
            self.animation = blob
            return
        if kind == "delete":
            if parts:
                parent = self.tree.find(parts[:-1])
                parent.children.pop(parts[-1], None)
            else:
                self.tree = _Node()
            return
        node = self.tree.find(parts)
        if kind == "set_object":
            node.object = blob
            node.properties = []
        elif kind == "set_transform":
            node.transform = blob
        elif kind == "set_property":
            node.properties.append(blob)
        else:
            raise ConfigError("meshcat command", f"unsupported type {kind!r}")

    def commands(self) -> list[bytes]:
        """The msgpack-encoded commands that rebuild the scene, in tree order."""
        out: list[bytes] = []
        for node in self.tree.walk():
            if node.object is not None:
                out.append(node.object)
            out.extend(node.properties)
            if node.transform is not None:
                out.append(node.transform)
        if self.animation is not None:
            out.append(self.animation)
        return out

    def static_html(self, title: str = "qpucm", overlay: str = "", script: str = "") -> str:
        """The scene as a self-contained HTML page (meshcat's viewer inlined, no network).

        Args:
            title: the page title.
            overlay: HTML shown in a box at the bottom left (already escaped).
            script: extra JavaScript run after the scene is built (``viewer`` is in scope).
        """
        js = resources.files("meshcat").joinpath("viewer/dist/main.min.js").read_text("utf-8")
        blobs = ",\n".join('"' + base64.b64encode(b).decode("ascii") + '"' for b in self.commands())
        return _HTML.format(
            title=_escape(title),
            mainjs=js.replace("</script", "<\\/script"),
            commands=blobs,
            overlay=f'<div id="qpucm-overlay">{overlay}</div>' if overlay else "",
            script=script,
        )


def _escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


_HTML = """<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<title>{title}</title>
<style>
body {{ margin: 0; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
#qpucm-overlay {{ position: absolute; left: 8px; bottom: 8px; padding: 4px 8px;
  font: 12px/1.35 sans-serif; color: #222; background: rgba(255, 255, 255, 0.8); }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
{overlay}
<script>
{mainjs}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
(function () {{
  var blobs = [
{commands}
  ];
  for (var i = 0; i < blobs.length; i++) {{
    var bin = atob(blobs[i]);
    var bytes = new Uint8Array(bin.length);
    for (var k = 0; k < bin.length; k++) bytes[k] = bin.charCodeAt(k);
    viewer.handle_command_bytearray(bytes);
  }}
}})();
{script}
</script>
</body>
</html>
"""


# --------------------------------------------------------------------------------------------
# Robot drawings
# --------------------------------------------------------------------------------------------


class RobotDrawing(Protocol):
    """How a robot is drawn: static objects once, then the world poses of its moving bodies."""

    def draw(self, vis: Any, style: Style) -> None:
        """Create the robot's objects under ``vis`` (the ``qpucm/robot`` node)."""

    def transforms(self, q: Array, pose: Pose) -> dict[str, Array]:
        """``{node under qpucm/robot: world <- body (4, 4)}`` at configuration ``q`` (nq,)
        with end-effector pose ``pose`` (world <- R_e)."""


class IdealDrawing:
    """The ideal end effector has no body beyond the sleeve drawn at O_e (``qpucm/ee``)."""

    def draw(self, vis: Any, style: Style) -> None:
        return None

    def transforms(self, q: Array, pose: Pose) -> dict[str, Array]:
        return {}


class HexapodDrawing:
    """The SpaceFAB hexapod: base plate and stage rails (static), the three XY sliders, the
    struts from each slider's sphere S_i to the platform's revolute point R_i, the platform.

    Uses only the robot's geometry and base pose: ``S_i = B <- (c_i + x_i u_i + y_i v_i)``
    from the configuration, ``R_i = (world <- R_e) (P <- R_e)^-1 r_i`` from the pose.
    """

    def __init__(self, robot: Any) -> None:
        self.robot = robot
        self.geo = robot.geometry

    def draw(self, vis: Any, style: Style) -> None:
        import meshcat.geometry as g

        geo = self.geo
        grey = g.MeshLambertMaterial(color=style.robot, opacity=style.robot_opacity)
        dark = g.MeshLambertMaterial(color=style.robot_dark, opacity=style.robot_opacity)
        half_stroke = 0.5 * max(max(s) for s in geo.stroke_m)
        r_in = 0.6 * min(geo.base_radius_m)
        r_out = max(geo.base_radius_m) + half_stroke + 0.03
        base = vis["base"]
        base.set_transform(self.robot.base_pose.as_matrix())
        v, f = annulus_mesh(r_in, r_out, 0.012)
        base["plate"].set_object(g.TriangularMeshGeometry(v, f), grey)
        base["plate"].set_transform(matrix(None, [0.0, 0.0, -0.021]))
        for i in range(3):
            c = geo.stage_centre(i)
            u, v_ax = geo.stage_axes(i)
            sx, sy = geo.stroke_m[i]
            R = np.column_stack([u, v_ax, np.cross(u, v_ax)])
            base[f"stage{i}"].set_object(g.Box([sx + 0.03, sy + 0.03, 0.008]), dark)
            base[f"stage{i}"].set_transform(matrix(R, c + np.array([0.0, 0.0, -0.011])))
        for i in range(3):
            vis[f"slider{i}"].set_object(g.Box([0.03, 0.03, 0.01]), grey)
            vis[f"strut{i}"].set_object(g.Cylinder(geo.strut_length_m[i], 0.004), dark)
            vis[f"sphere{i}"].set_object(g.Sphere(0.007), dark)
        r_p = max(geo.platform_radius_m)
        v, f = annulus_mesh(0.35 * r_p, 1.15 * r_p, 0.01)
        vis["platform"]["plate"].set_object(g.TriangularMeshGeometry(v, f), grey)
        vis["platform"]["plate"].set_transform(matrix(None, [0.0, 0.0, 0.008]))
        for i in range(3):  # spokes from the centre hub to the revolute joints
            r = geo.revolute_point(i)
            vis["platform"][f"spoke{i}"].set_object(
                g.Cylinder(float(np.linalg.norm(r)), 0.005), dark
            )
            vis["platform"][f"spoke{i}"].set_transform(segment_matrix(np.zeros(3), r))

    def transforms(self, q: Array, pose: Pose) -> dict[str, Array]:
        geo = self.geo
        T_wb = self.robot.base_pose
        T_wp = pose * geo.mount.inverse()
        out = {"platform": T_wp.as_matrix()}
        for i in range(3):
            u, v = geo.stage_axes(i)
            s_b = geo.stage_centre(i) + q[2 * i] * u + q[2 * i + 1] * v
            s_w = T_wb.act(s_b)
            r_w = T_wp.act(geo.revolute_point(i))
            out[f"slider{i}"] = matrix(T_wb.R, T_wb.act(s_b - np.array([0.0, 0.0, 0.005])))
            out[f"sphere{i}"] = matrix(None, s_w)
            out[f"strut{i}"] = segment_matrix(s_w, r_w)
        return out


class ArmDrawing:
    """A Pinocchio arm (the Panda) drawn from its URDF's visual meshes.

    The visual model is rebuilt from the same URDF with the same locked joints as
    :func:`qpucm.robots.panda.build_panda_model`; each geometry is a node ``link<k>`` with
    ``world <- geometry`` = ``(world <- base) (base <- geometry)(q)``.
    """

    def __init__(self, robot: Any, meshes: str = "visual") -> None:
        import pinocchio as pin

        from qpucm.robots.panda import panda_description_dir

        self.pin = pin
        self.robot = robot
        desc = panda_description_dir()
        urdf = str(desc / "urdf" / "panda.urdf")
        share = str(desc.parents[2])  # the folder holding example-robot-data/
        kind = pin.GeometryType.VISUAL if meshes == "visual" else pin.GeometryType.COLLISION
        full = pin.buildModelFromUrdf(urdf)
        geom_full = pin.buildGeomFromUrdf(full, urdf, kind, package_dirs=[share])
        locked = [j for j in range(1, full.njoints) if "finger" in full.names[j]]
        self.model, self.geom = pin.buildReducedModel(full, geom_full, locked, pin.neutral(full))
        if self.model.nq != robot.model.nq:
            raise ConfigError("robot", "the arm's visual model does not match its kinematics")
        self.data = self.model.createData()
        self.gdata = pin.GeometryData(self.geom)

    def draw(self, vis: Any, style: Style) -> None:
        import meshcat.geometry as g

        for k, obj in enumerate(self.geom.geometryObjects):
            file = str(obj.meshPath)
            ext = file.rsplit(".", 1)[-1].lower()
            if ext == "dae":
                mesh: Any = g.DaeMeshGeometry.from_file(file)
            elif ext == "stl":
                mesh = g.StlMeshGeometry.from_file(file)
            elif ext == "obj":
                mesh = g.ObjMeshGeometry.from_file(file)
            else:
                continue
            node = vis[f"link{k}"]["mesh"]
            node.set_object(
                mesh, g.MeshLambertMaterial(color=style.robot, opacity=style.robot_opacity)
            )
            node.set_transform(np.diag([*np.asarray(obj.meshScale, float), 1.0]))

    def transforms(self, q: Array, pose: Pose) -> dict[str, Array]:
        pin = self.pin
        pin.forwardKinematics(self.model, self.data, np.asarray(q, float))
        pin.updateGeometryPlacements(self.model, self.data, self.geom, self.gdata)
        T_wb = self.robot.base_pose.as_matrix()
        return {f"link{k}": T_wb @ self.gdata.oMg[k].homogeneous for k in range(self.geom.ngeoms)}


def _rot_x(a: float) -> Array:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def robot_drawing(robot: Robot | None, meshes: str = "visual") -> RobotDrawing:
    """The drawing of ``robot`` (by its ``name``): ideal, spacefab or panda.

    A robot whose drawing cannot be built (a missing package) is drawn as the ideal end
    effector, so that a replay never fails because of the robot's looks.
    """
    name = getattr(robot, "name", "ideal")
    try:
        if name == "spacefab":
            return HexapodDrawing(robot)
        if name == "panda":
            return ArmDrawing(robot, meshes)
    except (ImportError, ConfigError, OSError, ValueError, RuntimeError):
        return IdealDrawing()
    return IdealDrawing()


# --------------------------------------------------------------------------------------------
# The scene
# --------------------------------------------------------------------------------------------


@dataclass
class SceneParts:
    """What the scene shows: a tool (in R_e), an incision and a path (world), and a robot.

    ``robot`` must be placed (``robot.place(home)``) as it was for the run; None draws the
    ideal end effector.
    """

    tool: Tool
    incision: Incision
    path: Path | None = None
    robot: Robot | None = None

    @staticmethod
    def from_scenario(sc: Scenario, robot: Robot | None = None) -> SceneParts:
        """The parts of a scenario; the robot is built and placed as ``prepare`` does."""
        if robot is None:
            from qpucm.robots import load_robot
            from qpucm.scenarios.runner import start_poses

            robot = load_robot(sc.robot)
            robot.place(start_poses(sc)[0])
        return SceneParts(sc.tool, sc.incision, sc.path, robot)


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
        if not isinstance(self.drawing, ArmDrawing):  # the arm has its own flange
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
