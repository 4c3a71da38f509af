"""Sweep specs: a base scenario, fixed overrides and axes, read strictly from YAML.

A spec (YAML, keys in the scenario's units)::

    name: noise-margin                   # names the result folder; [A-Za-z0-9._-]
    scenario: ucm-spiral-straight-7.3    # built-in name or a file (relative to the spec)
    controller: qp                       # optional (default: the scenario's)
    solver: daqp                         # optional (QP backend)
    set: {sensing.rate_hz: 20}           # fixed overrides, any key `qpucm run --set` takes
    axes:                                # each: a list, {range: [start, stop, step]},
      sensing.noise_position_mm: [0.05, 0.1]          # {uniform: [lo, hi]} (random only)
      qp.margin_mm: [0, 0.05, 0.1, 0.15]              # or {cases: {label: {key: value}}}
      seed: {range: [0, 10]}
    combine: grid                        # grid | zip | random
    samples: 100                         # random only: how many runs
    sample_seed: 0                       # random only: the draw's seed
    report: {x: qp.margin_mm, group: sensing.noise_position_mm}

An axis key is ``scenario``, ``controller``, ``solver`` or a ``--set`` key (``seed`` is
the scenario's seed, which seeds the camera noise). A ``cases`` axis has a free name (a
column of the results) and gives, per label, a mapping of such keys.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Any

from qpucm.exceptions import ConfigError
from qpucm.fields import Fields
from qpucm.scenarios.model import TOP_KEYS
from qpucm.scenarios.yaml_input import read_yaml_file

COMBINE = ("grid", "zip", "random")
RUN_KEYS = ("scenario", "controller", "solver")
NAME_RE = re.compile(r"^[A-Za-z0-9._-]+$")
MAX_RUNS = 100_000
"""Most runs of one spec (the grid's product, the zip's length or ``samples``), checked when
the spec is read, so by ``qpucm sweep --list`` too, before any run is built. Each run is
resolved on the client (its whole scenario mapping, a few kB) before it is shipped: 100,000
runs stay well under 1 GB, and more is a typo rather than a plan."""
MAX_SEED = 2**32 - 1
"""``sample_seed`` in 0 .. 2**32 - 1."""


@dataclass(frozen=True)
class Axis:
    """One axis of a sweep.

    Attributes:
        key: a run key (``scenario``, ``controller``, ``solver``), a ``--set`` key, or the
            free name of a cases axis.
        values: the values (for a cases axis: the labels).
        cases: label -> {key: value} for a cases axis, else empty.
        uniform: (lo, hi) for a continuous axis drawn by ``combine: random``, else None.
    """

    key: str
    values: tuple[Any, ...] = ()
    cases: dict[str, dict[str, Any]] = field(default_factory=dict)
    uniform: tuple[float, float] | None = None


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep spec (see the module docstring)."""

    name: str
    description: str
    scenario: str
    controller: str | None
    solver: str | None
    fixed: dict[str, Any]
    axes: tuple[Axis, ...]
    combine: str
    samples: int
    sample_seed: int
    report: dict[str, Any]
    base_dir: FsPath | None = None


def specs_dir() -> FsPath:
    return FsPath(__file__).parent / "specs"


def predefined_names() -> list[str]:
    return sorted(p.stem for p in specs_dir().glob("*.yaml"))


def load_sweep_spec(name_or_file: str) -> SweepSpec:
    """Read and validate a predefined spec name or a YAML file.

    A name is predefined only if it is one of :func:`predefined_names` (no path separator,
    no ``..``); anything else is a file name, which must exist."""
    if name_or_file in predefined_names():
        path = specs_dir() / f"{name_or_file}.yaml"
    else:
        path = FsPath(name_or_file)
        if "\x00" in name_or_file or not os.path.lexists(path):
            from qpucm.exceptions import UnknownNameError

            raise UnknownNameError("sweep spec", name_or_file, predefined_names() + ["<file>"])
    raw = read_yaml_file(path)  # bounded, like a scenario file (a regular file only)
    base = None if path.parent == specs_dir() else path.parent.resolve()
    return parse_sweep_spec(raw, base)


def parse_sweep_spec(raw: Any, base_dir: FsPath | None = None) -> SweepSpec:
    """Validate a spec mapping; raises a one-line ConfigError naming the first bad key."""
    top = Fields(raw, "")
    name = top.string("name")
    if not NAME_RE.match(name):
        raise ConfigError("name", f"must match [A-Za-z0-9._-]+, got {name!r}")
    scenario = top.string("scenario")
    if base_dir is not None and (base_dir / scenario).is_file():
        scenario = str(base_dir / scenario)
    controller = _optional_string(top, "controller")
    solver = _optional_string(top, "solver")
    fixed = {k: v for k, v in top.section("set", {}).spec.items()}
    for key in fixed:
        _check_key(f"set.{key}", key)
    combine = top.string("combine", "grid", COMBINE)
    axes = _axes(top.section("axes", {}), combine)
    samples = top.integer("samples", 0, minimum=0)
    if samples > MAX_RUNS:
        raise ConfigError(
            "samples", f"must be <= {MAX_RUNS} (the most runs of one sweep), got {samples}"
        )
    sample_seed = top.integer("sample_seed", 0, minimum=0, maximum=MAX_SEED)
    if combine == "random" and samples < 1:
        raise ConfigError("samples", "combine: random needs samples >= 1")
    check_run_count(axes, combine, samples)
    spec = SweepSpec(
        name=name,
        description=top.string("description", ""),
        scenario=scenario,
        controller=controller,
        solver=solver,
        fixed=fixed,
        axes=axes,
        combine=combine,
        samples=samples,
        sample_seed=sample_seed,
        report=dict(top.section("report", {}).spec),
        base_dir=base_dir,
    )
    top.done()
    _check_report(spec)
    return spec


def run_count(axes: tuple[Axis, ...], combine: str, samples: int) -> int:
    """How many runs the axes give (before duplicates are merged), without building any."""
    if not axes:
        return 1
    if combine == "random":
        return samples
    if combine == "zip":
        return len(axes[0].values)
    total = 1
    for a in axes:
        total *= len(a.values)  # exact: Python integers do not overflow
    return total


def check_run_count(axes: tuple[Axis, ...], combine: str, samples: int) -> None:
    """ConfigError naming the axes when they give more than :data:`MAX_RUNS` runs."""
    total = run_count(axes, combine, samples)
    if total > MAX_RUNS:
        what = "samples" if combine == "random" else "axes"
        raise ConfigError(
            what, f"the {combine} gives {total:,} runs; at most {MAX_RUNS:,} runs are allowed"
        )


def _optional_string(f: Fields, key: str) -> str | None:
    v = f.raw(key, None)
    if v is not None and not isinstance(v, str):
        raise ConfigError(key, f"must be a string, got {v!r}")
    return v


def _check_key(where: str, key: str) -> None:
    """``key`` must be a run key or a ``--set`` key whose first part is a scenario key."""
    if key in RUN_KEYS:
        return
    top = key.split(".")[0]
    if top not in TOP_KEYS or any(not p for p in key.split(".")):
        raise ConfigError(
            where, f"is not a scenario key; allowed: {', '.join(RUN_KEYS + TOP_KEYS)} (dotted)"
        )


def _axes(f: Fields, combine: str) -> tuple[Axis, ...]:
    axes = [_axis(f, key, combine) for key in list(f.spec)]
    f.done()
    if combine == "zip" and len({len(a.values) for a in axes}) > 1:
        sizes = ", ".join(f"{a.key}: {len(a.values)}" for a in axes)
        raise ConfigError("axes", f"combine: zip needs axes of equal length, got {sizes}")
    return tuple(axes)


def _axis(f: Fields, key: str, combine: str) -> Axis:
    where = f.name(key)
    v = f.raw(key)
    if isinstance(v, dict) and "cases" in v:
        return _cases_axis(Fields(v, where), key)
    _check_key(where, key)
    if isinstance(v, list):
        if not v:
            raise ConfigError(where, "must list at least one value")
        if len({repr(x) for x in v}) < len(v):
            raise ConfigError(where, f"has repeated values: {v!r}")
        return Axis(key, tuple(v))
    if not isinstance(v, dict):
        raise ConfigError(where, "must be a list, {range: [...]}, {uniform: [...]} or {cases}")
    g = Fields(v, where)
    if g.has("range"):
        bounds = g.raw("range")
        g.done()
        return Axis(key, tuple(_range(where + ".range", bounds)))
    lo, hi = g.vector("uniform", size=2)
    g.done()
    if combine != "random":
        raise ConfigError(where + ".uniform", "is only allowed with combine: random")
    if not lo < hi:
        raise ConfigError(where + ".uniform", f"needs lo < hi, got [{lo:g}, {hi:g}]")
    return Axis(key, (), uniform=(float(lo), float(hi)))


def _range(where: str, bounds: Any) -> range:
    ok = isinstance(bounds, list) and 1 <= len(bounds) <= 3
    ok = ok and all(isinstance(b, int) and not isinstance(b, bool) for b in bounds)
    if not ok:
        raise ConfigError(where, f"must be [stop], [start, stop] or [start, stop, step] integers, "
                          f"got {bounds!r}")  # fmt: skip
    if len(bounds) == 3 and bounds[2] == 0:
        raise ConfigError(where, "step must not be 0")
    r = range(*bounds)
    try:
        n = len(r)
    except OverflowError:  # more values than a C size: far beyond the bound
        n = MAX_RUNS + 1
    if n == 0 or n > MAX_RUNS:
        raise ConfigError(where, f"must give 1 to {MAX_RUNS:,} values, got {n:,}")
    return r


def _cases_axis(f: Fields, key: str) -> Axis:
    cases_f = f.section("cases")
    f.done()
    if key in RUN_KEYS or key.split(".")[0] in TOP_KEYS:
        raise ConfigError(f.field, "a cases axis needs a free name (not a scenario key)")
    cases: dict[str, dict[str, Any]] = {}
    for label in list(cases_f.spec):
        case = cases_f.section(label)
        for k in case.spec:
            _check_key(case.name(k), k)
        cases[label] = dict(case.spec)
    cases_f.done()
    if not cases:
        raise ConfigError(cases_f.field, "must give at least one case")
    return Axis(key, tuple(cases), cases=cases)


def _check_report(spec: SweepSpec) -> None:
    """``report.x`` / ``report.group`` must be axes; ``report.metrics`` a list of names."""
    f = Fields(spec.report, "report")
    names = [a.key for a in spec.axes]
    for key in ("x", "group"):
        v = f.raw(key, None)
        if v is not None and v not in names:
            raise ConfigError(f.name(key), f"{v!r} is not an axis; axes: {', '.join(names)}")
    metrics = f.raw("metrics", [])
    if not isinstance(metrics, list) or not all(isinstance(m, str) for m in metrics):
        raise ConfigError("report.metrics", f"must be a list of metric names, got {metrics!r}")
    f.raw("title", "")
    f.done()
