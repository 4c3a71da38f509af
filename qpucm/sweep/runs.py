"""From a sweep spec to its runs: axis expansion (grid, zip, random), the resolved
configuration of each run, and its hash.

A run is (base scenario, ``--set`` overrides, controller, solver); the seed is the
scenario's ``seed`` key, one of the overrides. Its configuration hash is taken over the
resolved scenario mapping (the base file after every override), the controller and the
solver, so two runs with the same hash are the same computation, however they were spelt.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from qpucm.exceptions import ConfigError, QpucmError
from qpucm.scenarios.model import CONTROLLERS, apply_overrides, load_spec, parse_scenario
from qpucm.sweep.spec import MAX_RUNS, Axis, SweepSpec, run_count

#: Significant digits kept of a value drawn by ``combine: random`` (stable hashes).
DRAW_DIGITS = 12
MAX_RESOLVED_VALUES = 10_000_000
"""Most values (scalars, lists, mappings) of all the resolved scenario mappings of a sweep:
each run holds its own copy (about 100 bytes a value), so a large base scenario (a long
inline path) allows fewer runs than :data:`qpucm.sweep.spec.MAX_RUNS`. Checked by
:func:`expand` (so by ``--list``) before any run is built."""


@dataclass(frozen=True)
class RunConfig:
    """One run of a sweep, resolved on the client and shipped to a worker.

    Attributes:
        hash: 16 hex digits of the SHA-256 of (resolved spec, controller, solver).
        scenario: the base scenario (built-in name or file path).
        controller: ``paper`` or ``qp`` (resolved: never empty).
        solver: QP backend, ``""`` for the scenario's (or the default).
        overrides: the ``--set KEY=VALUE`` items (values as JSON), in order.
        labels: axis key -> value of this run (a cases axis gives its label).
        spec: the resolved scenario mapping (what runs).
        base_dir: folder of a scenario file, for its relative paths, or None.
    """

    hash: str
    scenario: str
    controller: str
    solver: str
    overrides: tuple[str, ...]
    labels: dict[str, Any] = field(default_factory=dict)
    spec: dict[str, Any] = field(default_factory=dict, repr=False)
    base_dir: str | None = None

    def command(self) -> str:
        """The ``qpucm run`` command line that reproduces this run."""
        parts = ["qpucm run", self.scenario, "--controller", self.controller]
        if self.solver:
            parts += ["--solver", self.solver]
        parts += [f"--set '{o}'" for o in self.overrides]
        return " ".join(parts)


def config_hash(spec: dict[str, Any], controller: str, solver: str) -> str:
    """16 hex digits identifying a resolved configuration (key order does not matter, nor
    does ``1`` against ``1.0``: the scenario reads both as the same number)."""
    text = json.dumps(
        _canonical({"spec": spec, "controller": controller, "solver": solver}),
        sort_keys=True,
        separators=(",", ":"),
        default=str,
    )
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def _canonical(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _canonical(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_canonical(v) for v in obj]
    if isinstance(obj, float) and obj.is_integer():
        return int(obj)
    return obj


def assignments(spec: SweepSpec) -> list[dict[str, Any]]:
    """Axis key -> value for each run, in the spec's order (before de-duplication)."""
    axes = spec.axes
    if not axes:
        return [{}]
    if spec.combine == "zip":
        return [
            dict(zip([a.key for a in axes], vals, strict=False))
            for vals in zip(*(a.values for a in axes), strict=False)
        ]
    if spec.combine == "random":
        rng = np.random.default_rng([spec.sample_seed, 0x5EE9])
        return [{a.key: _draw(a, rng) for a in axes} for _ in range(spec.samples)]
    total = int(np.prod([len(a.values) for a in axes], dtype=float))
    if total > MAX_RUNS:
        raise ConfigError("axes", f"the grid has {total} runs; at most {MAX_RUNS} are allowed")
    keys = [a.key for a in axes]
    return [
        dict(zip(keys, vals, strict=False)) for vals in itertools.product(*(a.values for a in axes))
    ]


def _draw(axis: Axis, rng: np.random.Generator) -> Any:
    if axis.uniform is not None:
        return float(f"{rng.uniform(*axis.uniform):.{DRAW_DIGITS}g}")
    return axis.values[int(rng.integers(len(axis.values)))]


def settings_of(spec: SweepSpec, assignment: dict[str, Any]) -> dict[str, Any]:
    """Every key -> value of one run: the fixed ``set``, then each axis in order."""
    out = dict(spec.fixed)
    cases = {a.key: a.cases for a in spec.axes if a.cases}
    for key, value in assignment.items():
        out.update(cases[key][value] if key in cases else {key: value})
    return out


class _Resolver:
    """Builds :class:`RunConfig` objects, reading each base scenario file once."""

    def __init__(self, spec: SweepSpec) -> None:
        self.spec = spec
        self._bases: dict[str, dict[str, Any]] = {}

    def run(self, assignment: dict[str, Any]) -> RunConfig:
        sp = self.spec
        settings = settings_of(sp, assignment)
        scenario = str(settings.pop("scenario", sp.scenario))
        controller = settings.pop("controller", sp.controller)
        solver = settings.pop("solver", sp.solver) or ""
        overrides = tuple(f"{k}={json.dumps(v)}" for k, v in settings.items())
        if scenario not in self._bases:
            self._bases[scenario] = load_spec(scenario)
        resolved = apply_overrides(self._bases[scenario], overrides)
        controller = str(controller or resolved.get("controller", "paper"))
        labels = {a.key: assignment[a.key] for a in sp.axes if a.key in assignment}
        labels.update(scenario=scenario, controller=controller, solver=solver)
        return RunConfig(
            hash=config_hash(resolved, controller, solver),
            scenario=scenario,
            controller=controller,
            solver=solver,
            overrides=overrides,
            labels=labels,
            spec=resolved,
            base_dir=_base_dir(scenario),
        )


def _base_dir(scenario: str) -> str | None:
    p = Path(scenario)
    return str(p.parent.resolve()) if p.suffix in (".yaml", ".yml") and p.is_file() else None


def expand(spec: SweepSpec) -> list[RunConfig]:
    """The distinct runs of ``spec`` (first occurrence of each hash kept), validated."""
    resolver = _Resolver(spec)
    validate(spec, resolver)
    _check_size(spec, resolver)
    runs: dict[str, RunConfig] = {}
    for a in assignments(spec):
        rc = resolver.run(a)
        runs.setdefault(rc.hash, rc)
    return list(runs.values())


def _values(obj: Any) -> int:
    """Values in a parsed YAML tree (bounded by the loader: at most 20,000)."""
    if isinstance(obj, dict):
        return 1 + sum(_values(v) for v in obj.values()) + len(obj)
    if isinstance(obj, list):
        return 1 + sum(_values(v) for v in obj)
    return 1


def _check_size(spec: SweepSpec, resolver: _Resolver) -> None:
    """ConfigError when the runs' resolved mappings would pass :data:`MAX_RESOLVED_VALUES`
    (the bases were read by :func:`validate`)."""
    per_run = max((_values(b) for b in resolver._bases.values()), default=1)
    runs = run_count(spec.axes, spec.combine, spec.samples)
    if runs * per_run > MAX_RESOLVED_VALUES:
        raise ConfigError(
            "axes",
            f"{runs:,} runs of a scenario of {per_run:,} values hold {runs * per_run:,} values; "
            f"at most {MAX_RESOLVED_VALUES:,} are allowed (fewer runs, or a shorter scenario: "
            "put long paths in a CSV file)",
        )


def validate(spec: SweepSpec, resolver: _Resolver | None = None) -> None:
    """Check the base with the fixed ``set``, then each axis value on its own (a range's
    ends only), so that an error names the axis key and the value."""
    resolver = resolver or _Resolver(spec)
    _check_run(resolver, {}, "set" if spec.fixed else "scenario")
    for axis in spec.axes:
        values = axis.values
        if _is_range(values):
            values = (values[0], values[-1])
        for v in values if axis.uniform is None else axis.uniform:
            _check_run(resolver, {axis.key: v}, f"axes.{axis.key}", v)


def _is_range(values: tuple[Any, ...]) -> bool:
    if len(values) < 3 or not all(type(v) is int for v in values):
        return False
    step = values[1] - values[0]
    return all(b - a == step for a, b in zip(values, values[1:], strict=False))


def _check_run(
    resolver: _Resolver, assignment: dict[str, Any], where: str, value: Any = None
) -> None:
    """Parse the run of ``assignment`` (only the axes given) as ``qpucm run`` would."""
    what = "" if value is None else f"value {value!r}: "
    try:
        rc = resolver.run(assignment)
        sc = parse_scenario(rc.spec, None if rc.base_dir is None else Path(rc.base_dir))
    except QpucmError as err:
        raise ConfigError(where, f"{what}{' '.join(str(err).split())}") from None
    try:
        _check_controller(rc, sc.qp)
    except QpucmError as err:
        if not assignment:  # the spec's own controller: / solver: keys
            raise
        raise ConfigError(where, f"{what}{' '.join(str(err).split())}") from None


def _check_controller(rc: RunConfig, qp_section: dict[str, Any]) -> None:
    if rc.controller not in CONTROLLERS:
        raise ConfigError(
            "controller", f"{rc.controller!r} is not allowed; allowed: {', '.join(CONTROLLERS)}"
        )
    if rc.controller == "qp" or rc.solver:
        from qpucm.scenarios.qp_options import qp_options_from_spec
        from qpucm.solvers import make_solver

        opts = qp_options_from_spec(qp_section, rc.solver or None)
        if opts.solver:
            try:
                make_solver(opts.solver)
            except QpucmError as err:
                raise ConfigError("solver", " ".join(str(err).split())) from None
