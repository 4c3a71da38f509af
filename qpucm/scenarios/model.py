"""Scenarios: a tool, an incision, a path, gains, Te, a robot and a controller.

Scenario files are YAML, in mm and degrees (unit-suffixed keys); everything is converted
to SI on load. The built-in scenarios (``qpucm scenarios``) are files of the same format in
``qpucm/scenarios/builtin``. See ``docs`` in the README for every key.
"""

from __future__ import annotations

import copy
import math
import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path as FsPath
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from qpucm.constraints.monitor import SafetyOptions
from qpucm.controllers.base import Gains
from qpucm.exceptions import ConfigError, UnknownNameError
from qpucm.geometry.incision import Incision
from qpucm.geometry.tools import ArcTool, SplineTool, StraightTool, Tool
from qpucm.robots import ROBOT_NAMES
from qpucm.scenarios.schema import DEG, MM, Fields

if TYPE_CHECKING:
    from qpucm.geometry.paths import Path

CONTROLLERS = ("paper", "qp")
MAX_STEPS = 1e7  # 1e7 steps of records is about 5 GB: beyond it, a typo rather than a plan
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
    """A validated scenario (SI units). Build it with :func:`load_scenario`."""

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


class _Loader(yaml.SafeLoader):
    """YAML 1.1 reads ``1e-4`` (no dot) as a string; scenario values such as ``1e-4`` and
    ``5E3`` are numbers here, as every user expects."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^[-+]?(?:[0-9][0-9_]*)?(?:\.[0-9_]*)?[eE][-+]?[0-9]+$
        |^[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?$
        |^[-+]?\.[0-9_]+(?:[eE][-+]?[0-9]+)?$
        |^[-+]?\.(?:inf|Inf|INF)$|^\.(?:nan|NaN|NAN)$""",
        re.X,
    ),
    list("-+0123456789."),
)


def _yaml(text: str) -> Any:
    return yaml.load(text, Loader=_Loader)  # noqa: S506 - a SafeLoader subclass


def builtin_dir() -> FsPath:
    return FsPath(str(resources.files("qpucm.scenarios") / "builtin"))


def builtin_names() -> list[str]:
    """Names of the built-in scenarios, in the paper's order."""
    return sorted(p.stem for p in builtin_dir().glob("*.yaml"))


def load_spec(name_or_file: str) -> dict[str, Any]:
    """The raw mapping of a built-in scenario name or a YAML file path."""
    path = builtin_dir() / f"{name_or_file}.yaml"
    if not path.exists():
        path = FsPath(name_or_file)
        if not path.exists():
            raise UnknownNameError("scenario", name_or_file, builtin_names() + ["<file.yaml>"])
    try:
        spec = _yaml(path.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as err:
        raise ConfigError(str(path), f"is not valid YAML: {str(err).splitlines()[0]}") from None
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
            raise ConfigError("--set", f"expected key=value, got {item!r}")
        try:
            value = _yaml(text)
        except yaml.YAMLError:
            raise ConfigError(f"--set {key}", f"cannot parse value {text!r}") from None
        node = out
        parts = key.split(".")
        for i, part in enumerate(parts[:-1]):
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(".".join(parts[: i + 1]), "is not a section")
            node = child
        node[parts[-1]] = value
    return out


def load_scenario(name_or_file: str, overrides: list[str] | tuple[str, ...] = ()) -> Scenario:
    """Load, override and validate a scenario (a built-in name or a YAML file)."""
    spec = apply_overrides(load_spec(name_or_file), overrides)
    file = FsPath(name_or_file)
    base = file.parent if file.suffix in (".yaml", ".yml") and file.exists() else None
    return parse_scenario(spec, base)


def parse_scenario(spec: dict[str, Any], base_dir: FsPath | None = None) -> Scenario:
    """Validate a scenario mapping; raises ConfigError naming the first bad field.

    ``base_dir`` resolves relative file names (a CSV path) of a scenario file.
    """
    top = Fields(spec, "")
    name = top.string("name")
    tool = _tool(top.section("tool"))
    incision = _incision(top.section("incision"), tool)
    path = _path(top.raw("path", None), base_dir)
    start = _start(top.section("start", {}), path)
    gains = _gains(top.section("gains", {}))
    sc = Scenario(
        name=name,
        description=top.string("description", ""),
        robot=top.string("robot", "ideal", ROBOT_NAMES),
        controller=top.string("controller", "paper", CONTROLLERS),
        dt=top.number("Te_s", 0.01, positive=True),
        max_time=top.number("max_time_s", 120.0, positive=True),
        seed=top.integer("seed", 0, minimum=0),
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
    )
    top.done()
    if sc.max_time / sc.dt > MAX_STEPS:
        raise ConfigError(
            "max_time_s",
            f"{sc.max_time:g} s at Te_s = {sc.dt:g} s is {sc.max_time / sc.dt:.3g} steps; "
            f"at most {MAX_STEPS:g} are allowed",
        )
    _check_reach(sc)
    _check_controller_sections(sc)
    return sc


def _check_controller_sections(sc: Scenario) -> None:
    """Validate the ``qp:`` and ``sensing:`` sections at load time, before any run."""
    from qpucm.controllers.qp import QPOptions
    from qpucm.sensing import camera_spec

    QPOptions.from_spec(sc.qp)
    camera_spec(sc.sensing)


def _tool(f: Fields) -> Tool:
    kind = f.string("type", choices=("straight", "arc", "spline"))
    diameter = f.number("diameter_mm", 1.0, positive=True) * MM
    tool: Tool
    if kind == "straight":
        tool = StraightTool(f.number("length_mm", positive=True) * MM, diameter)
    elif kind == "arc":
        tool = ArcTool(
            f.number("shaft_length_mm", minimum=0.0) * MM,
            f.number("radius_mm", positive=True) * MM,
            f.number("arc_angle_deg", positive=True) * DEG,
            f.vector("bend", [0.0, 0.0, 1.0]),
            diameter,
        )
    else:
        pts = np.asarray(f.raw("points_mm"), dtype=object)
        try:
            pts = np.asarray(pts.tolist(), float) * MM
        except (TypeError, ValueError):
            raise ConfigError(f.name("points_mm"), "must be a list of [x, y, z]") from None
        tool = SplineTool(pts, diameter, f.integer("samples", 200, minimum=8))
    f.done()
    return tool


def _incision(f: Fields, tool: Tool) -> Incision:
    centre = f.vector("centre_mm", [0.0, 0.0, 0.0]) * MM
    normal = f.vector("normal", [0.0, 0.0, -1.0])
    mode = f.string("mode", "rcm", ("rcm", "ucm"))
    if mode == "rcm":
        f.done()
        return Incision(centre, normal, "rcm")
    if f.has("hole_radius_mm"):
        hole = f.number("hole_radius_mm", positive=True) * MM
        tool_r = f.number("tool_radius_mm", tool.diameter / 2 / MM, positive=True) * MM
        inc = Incision.from_hole(centre, normal, hole, tool_r)
        f.done()
        return inc
    d_min = f.number("d_min_mm", minimum=0.0) * MM
    d_max = f.number("d_max_mm", positive=True) * MM
    d_cri = f.number("d_cri_mm", positive=True) * MM
    f.done()
    return Incision(centre, normal, "ucm", d_min, d_max, d_cri)


def _path(spec: Any, base_dir: FsPath | None) -> Path | None:
    if spec is None:
        return None
    from qpucm.geometry.paths import build_path

    return build_path(spec, "path", base_dir=base_dir)


def _start(f: Fields, path: Path | None) -> StartSpec:
    phase = f.string("phase", "inside" if path is not None else "outside", ("outside", "inside"))
    if phase == "inside" and path is None:
        raise ConfigError(f.name("phase"), "an inside start needs a path")
    spec = StartSpec(
        phase,
        f.vector("tip_offset_mm", [0.0, 0.0, 0.0]) * MM,
        f.vector("tilt_deg", [0.0, 0.0, 0.0]) * DEG,
        f.number("roll_deg", 0.0) * DEG,
    )
    f.done()
    return spec


def _gains(f: Fields) -> Gains:
    g = Gains(
        lam=f.number("lambda", 1.0, positive=True),
        gamma=f.number("gamma", 1.0, positive=True),
        v_tis=f.number("v_tis_mm_s", 2.0, positive=True) * MM,
        beta=f.number("beta", -3.0, negative=True),
        approach_tolerance=f.number("approach_tolerance_mm", 0.05, positive=True) * MM,
        window=f.number("window_mm", 1.0, positive=True) * MM,
    )
    f.done()
    return g


def _safety(f: Fields) -> SafetyOptions:
    """The ``safety:`` section: the monitor of the true constraint state."""
    d = SafetyOptions()
    stop = f.raw("stop_on_breach", None)
    if stop is not None and not isinstance(stop, bool):
        raise ConfigError(f.name("stop_on_breach"), f"must be true or false, got {stop!r}"[:120])
    opts = SafetyOptions(
        breach_tolerance=f.number("breach_tolerance_mm", 1e3 * d.breach_tolerance, minimum=0.0)
        * MM,
        stop_on_breach=stop,
        no_progress_s=f.number("no_progress_s", d.no_progress_s, positive=True),
        check_jacobian=f.boolean("check_jacobian", d.check_jacobian),
    )
    f.done()
    return opts


def _paper(f: Fields) -> dict[str, Any]:
    out = {
        "priority": f.string("priority", "exact", ("exact", "printed")),
        "lateral": f.string("lateral", "chord", ("chord", "closest")),
        "steepness": f.number("spring_steepness", 10.0, positive=True),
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
            f"too short to reach the hole and the path: {sc.tool.length / MM:.3g} mm long, "
            f"but the path goes {depth / MM:.3g} mm from the incision centre",
        )
    if not math.isfinite(depth):
        raise ConfigError("path", "has non-finite points")
