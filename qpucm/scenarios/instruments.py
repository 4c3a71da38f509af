"""Scenarios of several instruments and the anatomy (issue 27): the ``instruments:``,
``obstacles:`` and ``clearance:`` keys, read into a :class:`MultiScenario` (SI).

Two forms, in the units of :mod:`qpucm.scenarios.model` (mm, degrees)::

    # form A: 1 to 4 instruments; the keys above the list are shared by all of them
    name: two-tools
    controller: qp
    Te_s: 0.01
    qp: {coupling: coupled}           # or independent: one QP per instrument, blind to others
    gains: {lambda: 1}                # an entry's gains, qp and paper merge over these
    clearance: {tools_mm: 0.5, eta_per_s: 5}
    instruments:
      - {name: left, robot: ideal, tool: {...}, incision: {...}, path: {...}, start: {...}}
      - {name: right, robot: panda, tool: {...}, incision: {...}, path: {...}}
      - {name: scope, hold: true, robot: ideal, tool: {...}, incision: {...},
         start: {tip_offset_mm: [0, 0, -60]}}   # kept where it starts: no path
    obstacles:
      - {type: sphere, name: vessel, centre_mm: [-3, 0, -6], radius_mm: 1, clearance_mm: 0.3}

    # form B: today's single form (tool, incision, path... at the top) with obstacles:
    # and/or clearance:, one instrument named "main"

Each instrument is a single-instrument :class:`~qpucm.scenarios.model.Scenario` built by
:func:`~qpucm.scenarios.model.parse_scenario` from the shared keys and its entry, named
``f"{name}/{instrument}"``; its errors name ``instruments[k].<key>`` (or the shared key).
Obstacles are :mod:`qpucm.scenarios.obstacles_spec` entries. ``clearance.tools_mm`` (default
0.5 mm, in [0, 100]) is kept between every pair of tool bodies; ``eta_per_s`` (default
5 1/s, at most 1/Te_s) is the vector-field gain: a distance ``d`` may shrink at most at
``eta * (d - d_safe)``. The built-in scenarios of this form (``instrument_scenario_names``)
live in ``qpucm/scenarios/builtin_instruments``.
"""

from __future__ import annotations

import copy
import os
import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from qpucm.anatomy import Obstacle
from qpucm.exceptions import QUOTE_CHARS, ConfigError, UnknownNameError, quote
from qpucm.fields import Fields
from qpucm.scenarios.model import (
    CONTROLLERS,
    MAX_SEED,
    MAX_TE_S,
    MAX_TIME_S,
    TOP_KEYS,
    Scenario,
    apply_overrides,
    builtin_names,
    check_steps,
    load_spec,
    parse_scenario,
)
from qpucm.scenarios.obstacles_spec import CLEARANCE_MM, NAME_PATTERN, make_obstacles
from qpucm.scenarios.yaml_input import read_yaml_file
from qpucm.units import M_PER_MM, MM_PER_M

MULTI_KEYS = ("instruments", "obstacles", "clearance")
"""The keys that make a scenario one of several instruments or of the anatomy."""
SHARED_KEYS = (
    "name",
    "description",
    "controller",
    "Te_s",
    "max_time_s",
    "seed",
    "gains",
    "paper",
    "qp",
    "safety",
    "sensing",
    "limit_policy",
)
"""Form A's keys above the ``instruments:`` list, shared by every instrument."""
ENTRY_KEYS = ("robot", "tool", "incision", "path", "start", "constraints", "gains", "qp", "paper")
"""An ``instruments:`` entry's keys besides ``name`` and ``hold``."""
MERGED_KEYS = ("gains", "qp", "paper")
"""Sections an entry merges, key by key, over the shared ones."""
COUPLINGS = ("coupled", "independent")
MAX_INSTRUMENTS = 4
SINGLE_NAME = "main"
"""The instrument of form B."""
TOOLS_CLEARANCE_MM = 0.5
"""Default ``clearance.tools_mm``."""
ETA_PER_S = 5.0
"""Default ``clearance.eta_per_s``."""
SAME_CENTRE_M = 1e-6
"""Two incision centres closer than this are one: refused whatever the slack of a UCM."""


@dataclass(frozen=True)
class InstrumentSpec:
    """One instrument: its name and its own single-instrument scenario (SI).

    Attributes:
        hold: the instrument keeps its start pose (``hold: true``, no ``path``): a retractor
            or an endoscope held in place, graded like the others and an obstacle to them.
    """

    name: str
    scenario: Scenario
    hold: bool = False


@dataclass(frozen=True)
class MultiScenario:
    """A validated scenario of several instruments and obstacles (SI units).

    Attributes:
        name, description: the file's.
        instruments: 1 to 4, in the file's order; each scenario's name is
            ``f"{name}/{instrument}"`` and its ``qp`` section holds no ``coupling``.
        obstacles: the anatomy, world frame, at rest.
        tool_clearance_m: required distance between every pair of tool bodies, m.
        eta_per_s: the vector-field gain of the distance rows, 1/s (``eta * dt <= 1``).
        dt: the control period Te, s. max_time: s. seed: the shared seed.
        controller: ``paper`` or ``qp``. coupling: ``coupled`` (one QP over all the joints)
            or ``independent`` (one QP per instrument, each blind to the others).
        spec: the mapping as read (mm and degrees).
    """

    name: str
    description: str
    instruments: tuple[InstrumentSpec, ...]
    obstacles: tuple[Obstacle, ...]
    tool_clearance_m: float
    eta_per_s: float
    dt: float
    max_time: float
    seed: int
    controller: str
    coupling: str
    spec: dict[str, Any] = field(repr=False)

    @property
    def instrument_names(self) -> tuple[str, ...]:
        return tuple(i.name for i in self.instruments)


def is_multi(spec: Any) -> bool:
    """Whether a scenario mapping uses any of :data:`MULTI_KEYS`."""
    return isinstance(spec, dict) and any(key in spec for key in MULTI_KEYS)


def builtin_instruments_dir() -> FsPath:
    return FsPath(str(resources.files("qpucm.scenarios") / "builtin_instruments"))


def instrument_scenario_names() -> list[str]:
    """Names of the built-in scenarios of several instruments or of the anatomy."""
    return sorted(p.stem for p in builtin_instruments_dir().glob("*.yaml"))


def load_multi_spec(name_or_file: str) -> tuple[dict[str, Any], FsPath | None]:
    """The raw mapping of a built-in name (:func:`instrument_scenario_names`, or a
    single-instrument built-in, read as form B) or of a YAML file, and the folder its
    relative file names are taken from."""
    if name_or_file in instrument_scenario_names():
        path = builtin_instruments_dir() / f"{name_or_file}.yaml"
    elif name_or_file in builtin_names():
        return load_spec(name_or_file), None
    else:
        path = FsPath(name_or_file)
        if "\x00" in name_or_file or not os.path.lexists(path):
            valid = instrument_scenario_names() + builtin_names() + ["<file.yaml>"]
            raise UnknownNameError("scenario", name_or_file, valid)
    spec = read_yaml_file(path)
    if not isinstance(spec, dict):
        raise ConfigError(str(path), "must contain a mapping of scenario keys")
    spec.setdefault("name", path.stem)
    return spec, path.parent


def load_multi_scenario(
    name_or_file: str, overrides: list[str] | tuple[str, ...] = ()
) -> MultiScenario:
    """Load, override (``--set key=value``, file units) and validate a scenario of several
    instruments (a built-in name or a YAML file).

    Raises:
        ConfigError: naming the key and what it allows.
    """
    spec, base_dir = load_multi_spec(name_or_file)
    return parse_multi_scenario(apply_overrides(spec, overrides), base_dir)


def parse_multi_scenario(spec: Any, base_dir: FsPath | None = None) -> MultiScenario:
    """Validate a scenario mapping of either form (module docstring).

    ``base_dir`` resolves relative file names (a mesh, a CSV path, a robot model).

    Raises:
        ConfigError: naming the first bad field (``instruments[1].tool.length_mm``,
            ``obstacles[0].radius_mm``, ``clearance.eta_per_s``) and what is allowed.
    """
    if not isinstance(spec, dict):
        raise ConfigError("", f"a scenario must be a mapping, got {type(spec).__name__}")
    form_a = "instruments" in spec
    _refuse_unknown_keys(spec, form_a)
    top = Fields(spec, "")
    name = top.string("name")
    dt = top.number("Te_s", 0.01, positive=True, maximum=MAX_TE_S, unit="s")
    max_time = top.number("max_time_s", 120.0, positive=True, maximum=MAX_TIME_S, unit="s")
    check_steps(max_time, dt)
    controller = top.string("controller", "paper", CONTROLLERS)
    coupling, qp = _coupling(top.raw("qp", {}))
    tools_m, eta = _clearance(top.section("clearance", {}), dt)
    shared = {key: spec[key] for key in SHARED_KEYS if key in spec} | {"qp": qp}
    if form_a:
        instruments = _instruments(top.raw("instruments"), shared, base_dir)
    else:
        single = {key: v for key, v in spec.items() if key not in MULTI_KEYS} | {"qp": qp}
        single["name"] = f"{name}/{SINGLE_NAME}"
        instruments = (InstrumentSpec(SINGLE_NAME, parse_scenario(single, base_dir)),)
    obstacles = make_obstacles(top.raw("obstacles", []), "obstacles", base_dir)
    _check_names(instruments, obstacles)
    _check_ports(instruments, tools_m)
    return MultiScenario(
        name=name,
        description=top.string("description", ""),
        instruments=instruments,
        obstacles=obstacles,
        tool_clearance_m=tools_m,
        eta_per_s=eta,
        dt=dt,
        max_time=max_time,
        seed=top.integer("seed", 0, minimum=0, maximum=MAX_SEED),
        controller=controller,
        coupling=coupling,
        spec=spec,
    )


def _refuse_unknown_keys(spec: dict[str, Any], form_a: bool) -> None:
    allowed = (*SHARED_KEYS, *MULTI_KEYS) if form_a else (*TOP_KEYS, *MULTI_KEYS[1:])
    for key in spec:
        if key in allowed:
            continue
        hint = ""
        if form_a and key in ENTRY_KEYS:
            hint = f" ({key} belongs to each instruments[k] entry)"
        why = "must be a string" if not isinstance(key, str) else "unknown key"
        raise ConfigError(str(key), f"{why}{hint}; allowed: {', '.join(allowed)}")


def _coupling(raw: Any) -> tuple[str, dict[str, Any]]:
    """``qp.coupling`` and the ``qp`` section without it (the instruments' own)."""
    f = Fields(raw, "qp")
    coupling = f.string("coupling", COUPLINGS[0], COUPLINGS)
    return coupling, {key: v for key, v in raw.items() if key != "coupling"}


def _clearance(f: Fields, dt: float) -> tuple[float, float]:
    """(tools clearance, m; eta, 1/s) of the ``clearance:`` section."""
    tools = f.number("tools_mm", TOOLS_CLEARANCE_MM, minimum=0.0, maximum=CLEARANCE_MM, unit="mm")
    # eta * Te <= 1: a larger gain would let a distance jump past its bound in one step
    eta = f.number(
        "eta_per_s", ETA_PER_S, positive=True, maximum=1.0 / dt, unit="1/s, i.e. up to 1/Te_s"
    )
    f.done()
    return tools * M_PER_MM, eta


def _instruments(
    raw: Any, shared: dict[str, Any], base_dir: FsPath | None
) -> tuple[InstrumentSpec, ...]:
    if not isinstance(raw, list) or not 1 <= len(raw) <= MAX_INSTRUMENTS:
        raise ConfigError(
            "instruments",
            f"must be a list of 1 to {MAX_INSTRUMENTS} instruments, got {quote(raw)}",
        )
    out: list[InstrumentSpec] = []
    for k, entry in enumerate(raw):
        instrument = _instrument(k, entry, shared, base_dir)
        if instrument.name in (i.name for i in out):
            raise ConfigError(
                f"instruments[{k}].name", f"{quote(instrument.name)} names another instrument"
            )
        out.append(instrument)
    return tuple(out)


def _instrument(
    k: int, entry: Any, shared: dict[str, Any], base_dir: FsPath | None
) -> InstrumentSpec:
    """The instrument of ``instruments[k]``: its entry composed over the shared keys."""
    where = f"instruments[{k}]"
    f = Fields(entry, where)
    name = f.string("name", f"i{k}")
    if not NAME_PATTERN.fullmatch(name):
        raise ConfigError(
            f.name("name"), f"{quote(name)}: allowed: 1 to 32 letters, digits, '_' or '-'"
        )
    hold = f.boolean("hold", False)
    if hold and "path" in entry:
        raise ConfigError(f.name("hold"), "an instrument that holds its pose has no path")
    if not hold and "path" not in entry:
        raise ConfigError(f.name("path"), "is required (or hold: true to keep the start pose)")
    for key in ENTRY_KEYS:  # read, so that an unknown key's error lists them all
        f.raw(key, None)
    f.done()
    own = {key: entry[key] for key in ENTRY_KEYS if key in entry}
    single = dict(shared)
    for key, value in own.items():
        single[key] = (
            _merged(f"{where}.{key}", shared.get(key), value) if key in MERGED_KEYS else value
        )
    single["name"] = f"{shared['name']}/{name}"
    if hold:
        _held_at_start(single, where)
    try:  # on a copy: YAML aliases share nodes between the entries and the shared keys
        scenario = parse_scenario(copy.deepcopy(single), base_dir)
    except ConfigError as err:
        raise ConfigError(_blamed(err.field, where, own), _message(err)) from err
    return InstrumentSpec(name, scenario, hold)


#: The held instrument's path: a line this long (mm) from its tip inwards, never followed.
HELD_PATH_MM = 0.001


def _held_at_start(single: dict[str, Any], where: str) -> None:
    """A held instrument's mapping, in place: its tip at the incision centre plus
    ``start.tip_offset_mm`` (inside the body), its path a point there (a line of
    :data:`HELD_PATH_MM` along the insertion), so that its start is an inside one."""
    start = dict(single.get("start") or {})
    if start.get("phase", "inside") != "inside":
        raise ConfigError(f"{where}.start.phase", "a held instrument starts inside: phase inside")
    incision = single.get("incision") or {}
    centre = incision.get("centre_mm", [0.0, 0.0, 0.0])
    normal = incision.get("normal", [0.0, 0.0, -1.0])
    offset = start.pop("tip_offset_mm", [0.0, 0.0, 0.0])
    try:
        tip = [float(c) + float(o) for c, o in zip(centre, offset, strict=True)]
    except (TypeError, ValueError) as err:
        raise ConfigError(
            f"{where}.start.tip_offset_mm", f"must be 3 numbers in mm, got {quote(offset)}"
        ) from err
    single["path"] = {"type": "line", "start_mm": tip, "direction": normal,
                      "length_mm": HELD_PATH_MM}  # fmt: skip
    single["start"] = {**start, "phase": "inside"}


def _merged(where: str, shared: Any, own: Any) -> dict[str, Any]:
    """An entry's section merged key by key over the shared one."""
    if not isinstance(own, dict):
        raise ConfigError(where, f"must be a mapping, got {type(own).__name__}")
    if where.endswith(".qp") and "coupling" in own:
        raise ConfigError(
            f"{where}.coupling", "is shared by every instrument: set it in the top qp section"
        )
    if shared is None:
        return dict(own)
    if not isinstance(shared, dict):  # the shared section's own error, under its name
        raise ConfigError(
            where.rsplit(".", 1)[1], f"must be a mapping, got {type(shared).__name__}"
        )
    return {**shared, **own}


def _blamed(field_name: str, where: str, own: dict[str, Any]) -> str:
    """The name of ``field_name`` of an instrument's scenario in the whole file: under
    ``where`` when the value came from the entry, the shared key otherwise."""
    parts = re.split(r"[.\[]", field_name, maxsplit=2)
    head = parts[0]
    from_shared = head in SHARED_KEYS and head not in own
    if head in MERGED_KEYS and head in own and len(parts) > 1:
        from_shared = isinstance(own[head], dict) and parts[1] not in own[head]
    if from_shared:
        return field_name
    return f"{where}.{field_name}" if field_name else where


def _message(err: ConfigError) -> str:
    """The message of ``err`` without its field (ConfigError prefixes ``field: ``)."""
    text = str(err)
    shown = err.field if len(err.field) <= QUOTE_CHARS else err.field[: QUOTE_CHARS - 3] + "..."
    return text.removeprefix(f"{shown}: ") if err.field else text


def _check_names(instruments: tuple[InstrumentSpec, ...], obstacles: tuple[Obstacle, ...]) -> None:
    """Instrument and obstacle names are one namespace: they make the pairs' keys."""
    tools = {i.name for i in instruments}
    for k, obstacle in enumerate(obstacles):
        if obstacle.name in tools:
            raise ConfigError(
                f"obstacles[{k}].name", f"{quote(obstacle.name)} is already an instrument's name"
            )


def _check_ports(instruments: tuple[InstrumentSpec, ...], tools_m: float) -> None:
    """Refuse two ports so close that their tools cannot keep their clearance.

    An RCM tool's axis passes through its incision centre, a UCM one within ``d_max`` of
    it: two tools' axes are at most ``|c_a - c_b| + slack_a + slack_b`` apart there, so their
    bodies keep the clearance only if that reaches ``r_a + r_b + tools_m``."""
    for b in range(len(instruments)):
        for a in range(b):
            sa, sb = instruments[a].scenario, instruments[b].scenario
            gap = float(np.linalg.norm(sa.incision.centre - sb.incision.centre))
            reach = gap + _slack(sa) + _slack(sb)
            need = 0.5 * (sa.tool.diameter + sb.tool.diameter) + tools_m
            if reach < need or gap < SAME_CENTRE_M:
                raise ConfigError(
                    f"instruments[{b}].incision.centre_mm",
                    f"{gap * MM_PER_M:.6g} mm from the incision of instruments[{a}] "
                    f"({instruments[a].name}): their tools cannot pass {need * MM_PER_M:.6g} mm "
                    f"apart (radii and clearance.tools_mm); move the ports apart",
                )


def _slack(sc: Scenario) -> float:
    """How far a tool's axis may pass from its incision centre, m."""
    return sc.incision.d_max if sc.incision.mode == "ucm" else 0.0
