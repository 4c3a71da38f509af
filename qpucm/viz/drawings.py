"""How each robot is drawn in the meshcat scene, picked by the robot's ``name``, and the
shapes a constraint may offer to be drawn (:class:`Plane`, :class:`Sphere`).

A drawing creates the robot's static objects once (under the ``qpucm/robot`` node) and then
gives the world poses of its moving bodies at each configuration. :data:`DRAWINGS` maps a
robot name to the factory of its drawing; :func:`register_drawing` adds one for a new robot
without touching the scene. A robot with no entry is drawn as the ideal end effector.

A constraint with a ``drawing()`` method (optional, see
:class:`~qpucm.constraints.base.Constraint`) returns a :class:`Plane` or a :class:`Sphere`
(world frame, m), or None; the scene draws it under ``qpucm/constraints/<name>``
(:func:`constraint_shape` checks it).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from qpucm.exceptions import ConfigError
from qpucm.geometry.se3 import Array, Pose
from qpucm.viz.meshes import annulus_mesh, matrix, segment_matrix
from qpucm.viz.style import Style

if TYPE_CHECKING:
    from qpucm.robots.base import Robot


class RobotDrawing(Protocol):
    """How a robot is drawn: static objects once, then the world poses of its moving bodies.

    ``flange`` is True when the robot's own bodies hold the tool (an arm's flange); otherwise
    the scene draws a short sleeve at O_e.
    """

    flange: bool

    def draw(self, vis: Any, style: Style) -> None:
        """Create the robot's objects under ``vis`` (the ``qpucm/robot`` node)."""

    def transforms(self, q: Array, pose: Pose) -> dict[str, Array]:
        """``{node under qpucm/robot: world <- body (4, 4)}`` at configuration ``q`` (nq,)
        with end-effector pose ``pose`` (world <- R_e)."""


class IdealDrawing:
    """The ideal end effector has no body beyond the sleeve drawn at O_e (``qpucm/ee``)."""

    flange = False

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

    flange = False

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

    flange = True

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


#: A drawing's factory: ``(robot, meshes) -> drawing``; ``meshes`` is ``"visual"`` or
#: ``"collision"`` (for a robot drawn from its URDF).
DrawingFactory = Callable[[Any, str], RobotDrawing]


def _hexapod_drawing(robot: Any, meshes: str) -> RobotDrawing:
    return HexapodDrawing(robot)


#: ``{robot name: factory of its drawing}``; :func:`register_drawing` extends it.
DRAWINGS: dict[str, DrawingFactory] = {"spacefab": _hexapod_drawing, "panda": ArmDrawing}


def register_drawing(name: str, factory: DrawingFactory) -> None:
    """Draw the robots called ``name`` with ``factory(robot, meshes)`` from now on."""
    DRAWINGS[name] = factory


def robot_drawing(robot: Robot | None, meshes: str = "visual") -> RobotDrawing:
    """The drawing of ``robot``, by its ``name`` in :data:`DRAWINGS` (the ideal end effector
    for a name not there, or for None).

    A robot whose drawing cannot be built (a missing package) is drawn as the ideal end
    effector, so that a replay never fails because of the robot's looks.
    """
    factory = DRAWINGS.get(getattr(robot, "name", "ideal"))
    if factory is None:
        return IdealDrawing()
    try:
        return factory(robot, meshes)
    except (ImportError, ConfigError, OSError, ValueError, RuntimeError):
        return IdealDrawing()


# -- the shapes of constraints ------------------------------------------------------------------

#: Colour and opacity of a constraint's shape in the scene (a see-through green).
CONSTRAINT_COLOUR, CONSTRAINT_OPACITY = 0x00A060, 0.35


def _finite_vector(field: str, v: Any, nonzero: bool = False) -> Array:
    a = np.asarray(v, dtype=float) if not isinstance(v, str) else np.zeros(0)
    if a.shape != (3,) or not np.isfinite(a).all() or (nonzero and not np.any(a)):
        what = "a finite non-zero 3-vector" if nonzero else "a finite 3-vector"
        raise ConfigError(field, f"must be {what} (world frame, m), got {v!r}")
    return a


def _positive(field: str, v: Any, allow_zero: bool = False) -> float:
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    if not ok or v < 0.0 or (v == 0.0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ConfigError(field, f"must be a finite number {bound} m, got {v!r}")
    return float(v)


@dataclass(frozen=True)
class Plane:
    """A plane a constraint offers to be drawn: through ``point`` (3,), its unit normal
    ``normal`` (3,) pointing to the side the constraint allows, world frame, m; drawn as a
    square ``size`` m wide about ``point`` (0: as wide as the scene's wall plate).

    Raises:
        ConfigError: a point or a normal that is not a finite 3-vector (the normal non-zero;
            it is normalised), or a negative size.
    """

    point: Array
    normal: Array
    size: float = 0.0

    def __post_init__(self) -> None:
        n = _finite_vector("Plane.normal", self.normal, nonzero=True)
        object.__setattr__(self, "point", _finite_vector("Plane.point", self.point))
        object.__setattr__(self, "normal", n / np.linalg.norm(n))
        object.__setattr__(self, "size", _positive("Plane.size", self.size, allow_zero=True))

    def frame(self) -> Array:
        """world <- plane (4, 4): origin ``point``, z along ``normal``."""
        z = self.normal
        x = np.cross([0.0, 1.0, 0.0], z) if abs(z[1]) < 0.9 else np.cross([1.0, 0.0, 0.0], z)
        x /= np.linalg.norm(x)
        return matrix(np.column_stack([x, np.cross(z, x), z]), self.point)


@dataclass(frozen=True)
class Sphere:
    """A sphere a constraint offers to be drawn: ``centre`` (3,) world frame, m, and
    ``radius`` m.

    Raises:
        ConfigError: a centre that is not a finite 3-vector or a radius not > 0.
    """

    centre: Array
    radius: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "centre", _finite_vector("Sphere.centre", self.centre))
        object.__setattr__(self, "radius", _positive("Sphere.radius", self.radius))


def constraint_shape(constraint: Any, field: str) -> Plane | Sphere | None:
    """The shape ``constraint.drawing()`` offers, or None (no such method, or it returned
    None).

    Raises:
        ConfigError: naming ``field.drawing`` when it returns anything else.
    """
    drawing = getattr(constraint, "drawing", None)
    if drawing is None:
        return None
    shape = drawing() if callable(drawing) else drawing
    if shape is None or isinstance(shape, (Plane, Sphere)):
        return shape
    raise ConfigError(
        f"{field}.drawing",
        f"returned {type(shape).__name__}; allowed: qpucm.viz.drawings.Plane, "
        "qpucm.viz.drawings.Sphere or None",
    )


def draw_constraint_shape(vis: Any, shape: Plane | Sphere, plate: float) -> None:
    """Draw ``shape`` at the node ``vis`` (its transform set here); ``plate``: the wall
    plate's radius, m (a plane's default size)."""
    import meshcat.geometry as g

    material = g.MeshLambertMaterial(color=CONSTRAINT_COLOUR, opacity=CONSTRAINT_OPACITY)
    if isinstance(shape, Sphere):
        vis.set_object(g.Sphere(shape.radius), material)
        vis.set_transform(matrix(None, shape.centre))
        return
    side = shape.size or 2.0 * plate
    vis.set_object(g.Box([side, side, 1e-3 * side]), material)
    vis.set_transform(shape.frame())
