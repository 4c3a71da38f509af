"""Scenarios: a tool, an incision, a path, gains, Te, a robot and a controller.

Scenario files are YAML, in mm and degrees (unit-suffixed keys); everything is converted
to SI on load. The built-in scenarios (``qpucm scenarios``) are files of the same format in
``qpucm/scenarios/builtin``. See ``docs`` in the README for every key.
"""

from __future__ import annotations

import copy
import math
import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path as FsPath
from typing import TYPE_CHECKING, Any

import numpy as np

from qpucm.constraints.monitor import SafetyOptions
from qpucm.controllers.base import GAIN_MAX_SI, Gains
from qpucm.exceptions import ConfigError, UnknownNameError, quote
from qpucm.fields import REQUIRED, Fields
from qpucm.geometry.incision import (
    D_CRI_MAX_M,
    D_MAX_M,
    HOLE_RADIUS_MAX_M,
    Incision,
    ucm_order_problem,
)
from qpucm.geometry.tools import (
    TOOL_DIAMETER_M,
    TOOL_LENGTH_M,
    ArcTool,
    SplineTool,
    StraightTool,
    Tool,
)
from qpucm.robots.spec import RobotSpec, parse_robot
from qpucm.scenarios.yaml_input import MAX_DEPTH, parse_yaml, read_yaml_file
from qpucm.units import M_PER_MM, MM_PER_M, RAD_PER_DEG

if TYPE_CHECKING:
    from qpucm.geometry.paths import Path

CONTROLLERS = ("paper", "qp")
MAX_STEPS = 1_000_000
"""Most control steps of a run, ``ceil(max_time_s / Te_s)``. The simulator preallocates its
record, about 550 bytes a step (ideal robot: 12 joints), and copies it once at the end
(about 680 bytes a step more): at most about 1.2 GB, checked at load (so by ``--check``)
before anything is allocated. E.g. 10000 s at the default Te_s = 0.01 s."""
OUTSIDE_MARGIN_MM = 0.001
"""An outside start's tip may be at most this far under the skin plane (the plane of the
incision centre, normal to ``incision.normal``): an outside tool has not entered yet."""

# Physical ranges of the scenario keys, in the key's unit (beyond them, surely a typo). Every
# number is checked against one of them before it is converted to SI.
MAX_TE_S = 1.0
"""``Te_s`` in (0, 1] s."""
MAX_TIME_S = 86_400.0
"""``max_time_s`` in (0, 86400] s (and at most MAX_STEPS steps)."""
MAX_SEED = 2**32 - 1
"""``seed`` in 0 .. 2**32 - 1."""
MAX_LENGTH_MM = 5_000.0
"""Tool lengths and radii, incision centre coordinates, points: (0, 5000] mm."""
# The YAML ranges of the tool, the incision and the gains are the Python API's plausible SI
# ranges, in mm: a value outside them is refused here, naming the YAML key, before the
# constructor would refuse it naming its Python argument.
TOOL_LENGTH_MM = (TOOL_LENGTH_M[0] * MM_PER_M, TOOL_LENGTH_M[1] * MM_PER_M)
"""``tool.length_mm``, ``radius_mm`` in [1, 2000] mm; ``shaft_length_mm`` in [0, 2000]."""
TOOL_DIAMETER_MM = (TOOL_DIAMETER_M[0] * MM_PER_M, TOOL_DIAMETER_M[1] * MM_PER_M)
"""``tool.diameter_mm`` and ``incision.tool_radius_mm`` in [0.01, 50] mm."""
MAX_DIAMETER_MM = TOOL_DIAMETER_MM[1]
D_MAX_MM = (D_MAX_M[0] * MM_PER_M, D_MAX_M[1] * MM_PER_M)
"""``incision.d_max_mm`` in [0.01, 20] mm."""
MAX_HOLE_MM = D_CRI_MAX_M * MM_PER_M
"""``d_min_mm`` in [0, 50], ``d_cri_mm`` in (0, 50] mm."""
MAX_HOLE_RADIUS_MM = HOLE_RADIUS_MAX_M * MM_PER_M
"""``incision.hole_radius_mm`` in (0, 25] mm."""
MAX_OFFSET_MM = 1_000.0
"""``start.tip_offset_mm`` components in [-1000, 1000] mm."""
MAX_ARC_ANGLE_DEG = 180.0
"""``tool.arc_angle_deg`` in (0, 180) deg (open: less than a half turn)."""
MAX_SPEED_MM_S = GAIN_MAX_SI["v_tis"] * MM_PER_M
"""``gains.v_tis_mm_s`` in (0, 100] mm/s."""
MAX_APPROACH_TOLERANCE_MM = GAIN_MAX_SI["approach_tolerance"] * MM_PER_M
"""``gains.approach_tolerance_mm`` in (0, 10] mm."""
MAX_WINDOW_MM = GAIN_MAX_SI["window"] * MM_PER_M
"""``gains.window_mm`` in (0, 100] mm."""
MAX_DIRECTION = 1e6
"""Components of direction vectors (``normal``, ``bend``): non-zero, in [-1e6, 1e6]."""
MAX_POINTS = 100_000
"""Points of a spline tool or a polyline path given in the scenario."""
MAX_TOOL_SAMPLES = 100_000
"""``tool.samples`` in 8 .. 100000."""
TOP_KEYS = (
    "name",
    "description",
    "robot",
    "controller",
    "Te_s",
    "max_time_s",
    "seed",
    "tool",
    "incision",
    "path",
    "start",
    "gains",
    "paper",
    "qp",
    "sensing",
    "limit_policy",
    "safety",
    "constraints",
)


@dataclass(frozen=True)
class StartSpec:
    """Where the run starts.

    Attributes:
        phase: ``"outside"`` (approach the incision first) or ``"inside"``.
        tip_offset: world offset (3,), m, of the tip from the incision centre (outside) or
            from the path's start (inside).
        tilt: rotation vector (3,), rad, applied about the tip to the aligned orientation.
        roll: rotation about the insertion direction of the aligned orientation, rad.
    """

    phase: str
    tip_offset: np.ndarray
    tilt: np.ndarray
    roll: float


@dataclass(frozen=True)
class Scenario:
    """A validated scenario (SI units). Build it with :func:`load_scenario`.

    Attributes:
        name, description: the file's ``name`` and ``description``.
        robot, controller: the robot's name (``ideal``, ``spacefab``, ``panda`` or a declared
            arm) and the default controller (``paper`` or ``qp``).
        dt: the control period Te, s (the file's ``Te_s``). max_time: the time limit, s.
        seed: seeds the camera noise of ``sensing``.
        limit_policy: the drive's ``saturate`` or ``stop`` at a joint limit.
        tool: the tool, a curve in R_e, m. incision: the hole, world frame, m.
        path: the tip's path, world frame, m (None: an approach only).
        start: where the run starts. gains: the controllers' gains, SI.
        paper, qp, sensing: those sections as written, in the file's units (``margin_mm``,
            ``noise_position_mm``): the runner converts them when it builds the parts.
        spec: the validated mapping as read (mm and degrees, the file's units).
        safety: the monitor's options, SI. constraints: the extra constraints' entries, in
            the file's units.
    """

    name: str
    description: str
    robot: str
    controller: str
    dt: float
    max_time: float
    seed: int
    limit_policy: str
    tool: Tool
    incision: Incision
    path: Path | None
    start: StartSpec
    gains: Gains
    paper: dict[str, Any]
    qp: dict[str, Any]
    sensing: dict[str, Any]
    spec: dict[str, Any] = field(repr=False)
    safety: SafetyOptions = field(default_factory=SafetyOptions)
    constraints: tuple[dict[str, Any], ...] = ()
    #: the ``robot:`` entry in full (``robot`` is its name); None: the built-in ``robot``
    robot_spec: RobotSpec | None = None


def builtin_dir() -> FsPath:
    return FsPath(str(resources.files("qpucm.scenarios") / "builtin"))


def builtin_names() -> list[str]:
    """Names of the built-in scenarios, in the paper's order."""
    return sorted(p.stem for p in builtin_dir().glob("*.yaml"))


def load_spec(name_or_file: str) -> dict[str, Any]:
    """The raw mapping of a built-in scenario name or a YAML file path.

    A name is a built-in only if it is one of :func:`builtin_names` (so it holds no path
    separator and no ``..``); anything else is a file name, which must exist."""
    if name_or_file in builtin_names():
        path = builtin_dir() / f"{name_or_file}.yaml"
    else:
        path = FsPath(name_or_file)
        if not os.path.lexists(path) or "\x00" in name_or_file:
            raise UnknownNameError("scenario", name_or_file, builtin_names() + ["<file.yaml>"])
    spec = read_yaml_file(path)
    if not isinstance(spec, dict):
        raise ConfigError(str(path), "must contain a mapping of scenario keys")
    spec.setdefault("name", path.stem)
    return spec


def apply_overrides(spec: dict[str, Any], overrides: list[str] | tuple[str, ...]) -> dict[str, Any]:
    """A copy of ``spec`` with ``key.sub=value`` overrides (values parsed as YAML)."""
    out = copy.deepcopy(spec)
    for item in overrides:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ConfigError("--set", f"expected key=value, got {quote(item)}")
        parts = key.split(".")
        if len(parts) > MAX_DEPTH or not all(parts):
            raise ConfigError(
                "--set", f"expected a dotted key such as gains.lambda, got {quote(key)}"
            )
        value = parse_yaml(text, f"--set {key}")
        node = out
        for i, part in enumerate(parts[:-1]):
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(".".join(parts[: i + 1]), "is not a section")
            node = child
        node[parts[-1]] = value
    return out


def load_scenario(name_or_file: str, overrides: list[str] | tuple[str, ...] = ()) -> Scenario:
    """Load, override and validate a scenario (a built-in name or a YAML file).

    ``overrides`` are ``--set`` items, ``"key=value"`` in the file's units (mm, degrees):
    ``"gains.lambda=10"``, ``"incision.d_max_mm=1.5"``. The returned scenario is SI.

    Raises:
        ConfigError: naming the key and what it allows.
    """
    spec = apply_overrides(load_spec(name_or_file), overrides)
    file = FsPath(name_or_file)
    base = file.parent if file.suffix in (".yaml", ".yml") and file.exists() else None
    return parse_scenario(spec, base)


def parse_scenario(spec: dict[str, Any], base_dir: FsPath | None = None) -> Scenario:
    """Validate a scenario mapping; raises ConfigError naming the first bad field.

    Every number must be finite and within the range stated by the ``MAX_*`` constants of this
    module (in the key's unit); gains are also bounded by the control period (``lambda <= 1/Te_s``).
    ``base_dir`` resolves relative file names (a CSV path) of a scenario file.
    """
    top = Fields(spec, "")
    name = top.string("name")
    dt = top.number("Te_s", 0.01, positive=True, maximum=MAX_TE_S, unit="s")
    max_time = top.number("max_time_s", 120.0, positive=True, maximum=MAX_TIME_S, unit="s")
    check_steps(max_time, dt)
    tool = _tool(top.section("tool"))
    incision = _incision(top.section("incision"), tool)
    path = _path(top.raw("path", None), base_dir, incision.centre)
    start = _start(top.section("start", {}), path, incision)
    gains = _gains(top.section("gains", {}), dt)
    robot = parse_robot(top.raw("robot", "ideal"), base_dir)
    sc = Scenario(
        name=name,
        description=top.string("description", ""),
        robot=robot.name,
        robot_spec=robot,
        controller=top.string("controller", "paper", CONTROLLERS),
        dt=dt,
        max_time=max_time,
        seed=top.integer("seed", 0, minimum=0, maximum=MAX_SEED),
        limit_policy=top.string("limit_policy", "saturate", ("saturate", "stop")),
        tool=tool,
        incision=incision,
        path=path,
        start=start,
        gains=gains,
        paper=_paper(top.section("paper", {})),
        qp=dict(top.section("qp", {}).spec),
        sensing=dict(top.section("sensing", {}).spec),
        spec=spec,
        safety=_safety(top.section("safety", {})),
        constraints=_constraint_specs(top.raw("constraints", []), incision),
    )
    top.done()
    _check_reach(sc)
    _check_controller_sections(sc)
    return sc


def check_steps(max_time: float, dt: float) -> int:
    """The number of steps of a run, ``ceil(max_time / dt)``; ConfigError naming
    ``max_time_s`` beyond :data:`MAX_STEPS`."""
    ratio = max_time / dt  # inf when Te_s is tiny: refused below, never converted
    if not ratio - 1e-9 <= MAX_STEPS:
        raise ConfigError(
            "max_time_s",
            f"{max_time:g} s at Te_s = {dt:g} s is "
            f"{f'{math.ceil(ratio):,}' if math.isfinite(ratio) else 'too many'} steps; "
            f"at most {MAX_STEPS:,} "
            f"steps are allowed (a run's record is kept in memory): shorten max_time_s "
            f"to at most {MAX_STEPS * dt:g} s or raise Te_s",
        )
    return max(1, math.ceil(ratio - 1e-9))


def _check_controller_sections(sc: Scenario) -> None:
    """Validate the ``qp:`` and ``sensing:`` sections at load time, before any run."""
    from qpucm.scenarios.qp_options import qp_options_from_spec
    from qpucm.sensing import camera_spec

    qp_options_from_spec(sc.qp)
    camera_spec(sc.sensing)


def _tool(f: Fields) -> Tool:
    kind = f.string("type", choices=("straight", "arc", "spline"))
    diameter = _mm(f, "diameter_mm", 1.0, TOOL_DIAMETER_MM[1], TOOL_DIAMETER_MM[0])
    tool: Tool
    if kind == "straight":
        tool = StraightTool(_mm(f, "length_mm", REQUIRED, *_LENGTH), diameter)
    elif kind == "arc":
        tool = ArcTool(
            f.number("shaft_length_mm", minimum=0.0, maximum=_LENGTH[0], unit="mm") * M_PER_MM,
            _mm(f, "radius_mm", REQUIRED, *_LENGTH),
            _arc_angle(f) * RAD_PER_DEG,
            f.vector("bend", [0.0, 0.0, 1.0], bound=MAX_DIRECTION, nonzero=True),
            diameter,
        )
    else:
        pts = f.points("points_mm", bound=MAX_LENGTH_MM, max_count=MAX_POINTS, unit="mm")
        samples = f.integer("samples", 200, minimum=8, maximum=MAX_TOOL_SAMPLES)
        tool = SplineTool(pts * M_PER_MM, diameter, samples)
    f.done()
    return tool


def _arc_angle(f: Fields) -> float:
    """``arc_angle_deg`` in (0, 180) deg: an arc tool bends by less than a half turn."""
    try:
        deg = f.number("arc_angle_deg", positive=True, maximum=MAX_ARC_ANGLE_DEG, unit="deg")
    except ConfigError:
        deg = MAX_ARC_ANGLE_DEG  # refused below, with the open range
    if deg >= MAX_ARC_ANGLE_DEG:
        raise ConfigError(
            f.name("arc_angle_deg"),
            f"must be a number in (0, {MAX_ARC_ANGLE_DEG:g}) deg (less than a half turn), "
            f"got {quote(f.raw('arc_angle_deg'))}",
        )
    return deg


_LENGTH = (TOOL_LENGTH_MM[1], TOOL_LENGTH_MM[0])  # (maximum, minimum), _mm's order


def _mm(f: Fields, key: str, default: Any, maximum: float, minimum: float = 0.0) -> float:
    """A length in (0, maximum] mm, or [minimum, maximum] when ``minimum`` > 0, in metres."""
    if minimum > 0.0:
        return f.number(key, default, minimum=minimum, maximum=maximum, unit="mm") * M_PER_MM
    return f.number(key, default, positive=True, maximum=maximum, unit="mm") * M_PER_MM


def _incision(f: Fields, tool: Tool) -> Incision:
    centre = f.vector("centre_mm", [0.0, 0.0, 0.0], bound=MAX_LENGTH_MM, unit="mm") * M_PER_MM
    normal = f.vector("normal", [0.0, 0.0, -1.0], bound=MAX_DIRECTION, nonzero=True)
    mode = f.string("mode", "rcm", ("rcm", "ucm"))
    if mode == "rcm":
        f.done()
        return Incision(centre, normal, "rcm")
    if f.has("hole_radius_mm"):
        hole = _mm(f, "hole_radius_mm", REQUIRED, MAX_HOLE_RADIUS_MM)
        tool_r = _mm(f, "tool_radius_mm", tool.diameter / 2 * MM_PER_M, MAX_DIAMETER_MM)
        if hole <= tool_r:  # checked here to name the keys (Incision names its arguments)
            raise ConfigError(
                f.name("hole_radius_mm"),
                f"the hole ({hole * MM_PER_M:g} mm) must be wider than the tool "
                f"({tool_r * MM_PER_M:g} mm radius)",
            )
        inc = Incision.from_hole(centre, normal, hole, tool_r)
        f.done()
        return inc
    d_min = f.number("d_min_mm", minimum=0.0, maximum=MAX_HOLE_MM, unit="mm") * M_PER_MM
    d_max = _mm(f, "d_max_mm", REQUIRED, D_MAX_MM[1], D_MAX_MM[0])
    d_cri = _mm(f, "d_cri_mm", REQUIRED, MAX_HOLE_MM)
    f.done()
    why = ucm_order_problem(d_min, d_max, d_cri)  # here to name the keys, not Incision's
    if why:
        raise ConfigError(f.name(f"{why[0]}_mm"), why[1])
    return Incision(centre, normal, "ucm", d_min, d_max, d_cri)


def _path(spec: Any, base_dir: FsPath | None, origin: np.ndarray) -> Path | None:
    if spec is None:
        return None
    from qpucm.scenarios.paths_spec import path_from_spec

    return path_from_spec(spec, "path", base_dir=base_dir, origin=origin)


def _start(f: Fields, path: Path | None, incision: Incision) -> StartSpec:
    phase = f.string("phase", "inside" if path is not None else "outside", ("outside", "inside"))
    if phase == "inside" and path is None:
        raise ConfigError(f.name("phase"), "an inside start needs a path")
    spec = StartSpec(
        phase,
        f.vector("tip_offset_mm", [0.0, 0.0, 0.0], bound=MAX_OFFSET_MM, unit="mm") * M_PER_MM,
        f.vector("tilt_deg", [0.0, 0.0, 0.0], bound=180.0, unit="deg") * RAD_PER_DEG,
        f.number("roll_deg", 0.0, minimum=-360.0, maximum=360.0, unit="deg") * RAD_PER_DEG,
    )
    f.done()
    check_outside_start(spec, incision, f.name("tip_offset_mm"))
    return spec


def check_outside_start(start: StartSpec, incision: Incision, where: str = "start") -> None:
    """An outside start's tip must not be under the skin: at most :data:`OUTSIDE_MARGIN_MM`
    beyond the plane of the incision centre along ``incision.normal`` (which points into
    the body). A tip there but beside the hole would already have pierced the tissue."""
    if start.phase != "outside":
        return
    depth = float(np.dot(start.tip_offset, incision.normal))  # > 0: under the skin
    if depth > OUTSIDE_MARGIN_MM * M_PER_MM:
        lateral = start.tip_offset - depth * incision.normal
        raise ConfigError(
            where,
            f"an outside start puts the tip {depth * MM_PER_M:.6g} mm under the skin "
            f"({float(np.linalg.norm(lateral)) * MM_PER_M:.6g} mm from the incision centre): "
            "the tip must be on the outer side of the incision plane (tip_offset_mm . normal "
            f"<= {OUTSIDE_MARGIN_MM:g} mm); use phase: inside for a tool already in",
        )


def _gains(f: Fields, dt: float) -> Gains:
    """Gains bounded by the period: a rate above 1/Te_s overshoots in one step."""
    rate = 1.0 / dt
    per_te = "1/s, i.e. up to 1/Te_s"
    g = Gains(
        lam=f.number("lambda", 1.0, positive=True, maximum=rate, unit=per_te),
        gamma=f.number("gamma", 1.0, positive=True, maximum=rate, unit=per_te),
        v_tis=f.number("v_tis_mm_s", 2.0, positive=True, maximum=MAX_SPEED_MM_S, unit="mm/s")
        * M_PER_MM,
        beta=f.number("beta", -3.0, minimum=-rate, negative=True, unit=per_te),
        approach_tolerance=_mm(f, "approach_tolerance_mm", 0.05, MAX_APPROACH_TOLERANCE_MM),
        window=_mm(f, "window_mm", 1.0, MAX_WINDOW_MM),
    )
    f.done()
    return g


def _constraint_specs(specs: Any, incision: Incision) -> tuple[dict[str, Any], ...]:
    """The ``constraints:`` list (a second wall, a canal, a cone of directions), each
    entry built once here so that a bad one is refused at load."""
    from qpucm.scenarios.extra_constraints import make_extra_constraint

    if not isinstance(specs, list) or len(specs) > 32:
        raise ConfigError(
            "constraints", f"must be a list of at most 32 entries, got {quote(specs)}"
        )
    for k, spec in enumerate(specs):
        make_extra_constraint(spec, f"constraints[{k}]", incision)
    return tuple(specs)


def _safety(f: Fields) -> SafetyOptions:
    """The ``safety:`` section: the monitor of the true constraint state.

    ``breach_tolerance_mm`` in [0, 10] mm (default 0.001), ``stop_on_breach`` true/false
    (default: the controller's own, the QP stops and the paper's records),
    ``no_progress_s`` in (0, 3600] s (default 2), ``check_jacobian`` (default true)."""
    d = SafetyOptions()
    stop = f.raw("stop_on_breach", None)
    if stop is not None and not isinstance(stop, bool):
        raise ConfigError(f.name("stop_on_breach"), f"must be true or false, got {quote(stop)}")
    tol_mm = f.number(
        "breach_tolerance_mm", MM_PER_M * d.breach_tolerance, minimum=0.0, maximum=10.0, unit="mm"
    )
    opts = SafetyOptions(
        breach_tolerance=tol_mm * M_PER_MM,
        stop_on_breach=stop,
        no_progress_s=f.number(
            "no_progress_s", d.no_progress_s, positive=True, maximum=3600.0, unit="s"
        ),
        check_jacobian=f.boolean("check_jacobian", d.check_jacobian),
    )
    f.done()
    return opts


def _paper(f: Fields) -> dict[str, Any]:
    out = {
        "priority": f.string("priority", "exact", ("exact", "printed")),
        "lateral": f.string("lateral", "chord", ("chord", "closest")),
        "steepness": f.number("spring_steepness", 10.0, positive=True, maximum=1e6),
    }
    f.done()
    return out


def _check_reach(sc: Scenario) -> None:
    """The tool must be long enough to pass the hole and reach every point of the path."""
    if sc.path is None:
        return
    pts = sc.path.sample(max(64, int(sc.path.length / 1e-4)))
    depth = float(np.max(np.linalg.norm(pts - sc.incision.centre, axis=1)))
    if depth >= sc.tool.length:
        raise ConfigError(
            "tool",
            f"too short to reach the hole and the path: {sc.tool.length * MM_PER_M:.3g} mm long, "
            f"but the path goes {depth * MM_PER_M:.3g} mm from the incision centre",
        )
    if not math.isfinite(depth):
        raise ConfigError("path", "has non-finite points")
