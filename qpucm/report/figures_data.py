"""The committed results as data for the generated texts (README's Results section and
``benchmarks/results/paper_vs_qpucm.md``), and the formatting rules of their figures.

Reads ``benchmarks/results/compare/metrics.json`` (every run of ``qpucm compare``), the
header line of its ``report.md`` (machine, run count, wall time: metrics.json does not hold
the wall time of the whole comparison), ``benchmarks/results/bench.json`` (``qpucm bench``),
and the built-in scenarios' and the hexapod's parameter files for the few figures that are
inputs, not results (the helix's PF floor, the hexapod's speed limits).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from qpucm.exceptions import QpucmError
from qpucm.report.compare_instruments import VARIANT as INSTRUMENTS_VARIANT

COMPARE_DIR = Path("benchmarks") / "results" / "compare"
BENCH_JSON = Path("benchmarks") / "results" / "bench.json"
BENCH_INSTRUMENTS_JSON = Path("benchmarks") / "results" / "bench_instruments.json"
HEADLINE_LAM = 1.0  # the lambda of the README's single-lambda figures
_HEADER = re.compile(r"^Machine: (?P<machine>.*)\. (?P<runs>\d+) runs in (?P<wall>[\d.]+) s\.$")


class FiguresError(QpucmError):
    """The results files lack a figure the generated text needs."""


def repo_root() -> Path:
    """The repository holding this package (a source checkout), else the working folder."""
    here = Path(__file__).resolve().parents[2]
    return here if (here / "README.md").is_file() and (here / "benchmarks").is_dir() else Path()


# --- formatting rules -------------------------------------------------------------------


def sci(x: float, digits: int = 1) -> str:
    """``1.2e-6``: scientific, no leading zero nor plus in the exponent; ``0`` for zero."""
    if x == 0:
        return "0"
    mantissa, exponent = f"{x:.{digits}e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def sig(x: float, digits: int = 3) -> str:
    """``4.32``: ``digits`` significant figures, plain notation down to 1e-3, else :func:`sci`."""
    if x != 0 and abs(x) < 1e-3:
        return sci(x, digits - 1)
    return f"{x:.{digits}g}"


def um(x_mm: float) -> str:
    """A length given in mm, written in µm with 3 significant figures."""
    return sig(x_mm * 1e3)


def us(x: float) -> str:
    """A step time in µs: one decimal below 100, whole above."""
    return f"{x:.1f}" if x < 100 else f"{x:.0f}"


def secs(x: float) -> str:
    """Seconds: one decimal from 10 s, two below."""
    return f"{x:.1f}" if abs(x) >= 10 else f"{x:.2f}"


def count(n: float) -> str:
    """An integer count with thousands separators: ``8,113``."""
    return f"{int(n):,}"


def pct(p: float) -> str:
    """A fraction written as a whole percentage: ``31 %``."""
    return f"{100 * p:.0f} %"


def lam_text(lam: float) -> str:
    return f"{lam:g}"


def span(values: Iterable[float], fmt: Callable[[float], str], sep: str = "–") -> str:
    """``lo–hi`` in ``fmt``, or the single figure when both ends print alike."""
    vals = list(values)
    if not vals:
        raise FiguresError("no value for a range")
    lo, hi = fmt(min(vals)), fmt(max(vals))
    return lo if lo == hi else f"{lo}{sep}{hi}"


def trend(values: Sequence[float]) -> str:
    """``falls``, ``rises`` or ``changes`` over ``values`` (in the order of lambda)."""
    pairs = list(zip(values, values[1:], strict=False))
    if pairs and all(b < a for a, b in pairs):
        return "falls"
    if pairs and all(b > a for a, b in pairs):
        return "rises"
    return "changes"


def plural(n: float, noun: str) -> str:
    """``1 step``, ``2 steps``, ``0 steps``."""
    return noun if n == 1 else f"{noun}s"


def upto(n: int, noun: str, tail: str = "") -> str:
    """``0 steps past d_max``, ``up to 1 step past d_max``: ``noun`` singular."""
    what = f"{plural(n, noun)}{tail}"
    return f"0 {what}" if n == 0 else f"up to {count(n)} {what}"


# --- compare runs -----------------------------------------------------------------------


@dataclass(frozen=True)
class Run:
    """One run of ``metrics.json``: its job and its metrics."""

    raw: dict[str, Any]

    @property
    def scenario(self) -> str:
        return str(self.raw["job"]["scenario"])

    @property
    def label(self) -> str:
        return str(self.raw["job"]["label"])

    @property
    def controller(self) -> str:
        return str(self.raw["job"]["controller"])

    @property
    def lam(self) -> float:
        return float(self.raw["job"]["lam"])

    @property
    def variant(self) -> str:
        return str(self.raw["job"]["variant"])

    @property
    def overrides(self) -> tuple[str, ...]:
        return tuple(self.raw["job"]["overrides"])

    @property
    def m(self) -> dict[str, Any]:
        return dict(self.raw["metrics"] or {})

    @property
    def inside(self) -> dict[str, Any]:
        return dict(self.m.get("inside") or {})

    def stat(self, metric: str, key: str) -> float:
        """``inside[metric][key]`` (e.g. ``lateral_mm``, ``max``); raises when absent."""
        v = (self.inside.get(metric) or {}).get(key)
        if v is None or (isinstance(v, float) and math.isnan(v)):
            raise FiguresError(f"{self.scenario} {self.label} lambda {self.lam:g}: no {metric}")
        return float(v)

    @property
    def ucm(self) -> int:
        return int(self.inside.get("ucm_violations") or 0)

    @property
    def limits(self) -> int:
        return int(self.inside.get("joint_limit_violations") or 0)

    @property
    def completed(self) -> bool:
        return bool(self.m.get("completed"))

    @property
    def where(self) -> str:
        return f"{self.scenario}, {self.label}" + (f", {self.variant}" if self.variant else "")


def _instrument_targets(root: Path) -> list[dict[str, Any]]:
    path = root / BENCH_INSTRUMENTS_JSON
    if not path.exists():
        return []
    try:
        got = json.loads(path.read_text("utf-8"))
    except (OSError, ValueError) as e:
        raise FiguresError(f"cannot read {path}: {e}") from e
    return list((got.get("ratios") or {}).get("targets") or [])


class Results:
    """The committed results: compare runs, the compare header and the bench output."""

    def __init__(self, root: Path) -> None:
        self.root = root
        compare = root / COMPARE_DIR
        try:
            runs = json.loads((compare / "metrics.json").read_text("utf-8"))
            self.bench: dict[str, Any] = json.loads((root / BENCH_JSON).read_text("utf-8"))
            header = (compare / "report.md").read_text("utf-8").splitlines()
        except (OSError, ValueError) as e:
            raise FiguresError(f"cannot read the results under {root}: {e}") from e
        #: issue 27's speed targets from their own bench (``qpucm bench --instruments``),
        #: which is re-run without the whole bench; [] when the file is absent
        self.instrument_targets: list[dict[str, Any]] = _instrument_targets(root)
        # the figures are the single-instrument runs' (several instruments have their own
        # section: qpucm.report.compare_instruments); the header counts every run
        self.runs = [
            Run(r) for r in runs
            if not r.get("error") and r["job"].get("variant") != INSTRUMENTS_VARIANT
        ]  # fmt: skip
        self.n_runs = len(runs)
        found = [m for m in (_HEADER.match(line) for line in header[:5]) if m]
        if not found:
            raise FiguresError(f"{compare / 'report.md'}: no 'Machine: ... N runs in T s.' line")
        if int(found[0]["runs"]) != self.n_runs:
            raise FiguresError(
                f"report.md says {found[0]['runs']} runs, metrics.json holds {self.n_runs}"
            )
        self.compare_machine = found[0]["machine"]
        self.compare_wall = found[0]["wall"]  # as report.md prints it
        self._specs: dict[str, dict[str, Any]] = {}

    # selections

    def select(
        self,
        scenario: str | Sequence[str] | None = None,
        labels: Sequence[str] | None = None,
        controller: str | None = None,
        variant: str | None = "",
        lam: float | None = None,
    ) -> list[Run]:
        """Runs by scenario(s), label(s), controller, variant (``""``: the scenario as
        built; None: any, ``printed`` excluded unless it is named) and lambda."""
        names = [scenario] if isinstance(scenario, str) else scenario
        out = []
        for r in self.runs:
            if names is not None and r.scenario not in names:
                continue
            if labels is not None and r.label not in labels:
                continue
            if controller is not None and r.controller != controller:
                continue
            if variant is None and r.label.endswith("printed"):
                continue
            if variant is not None and r.variant != variant:
                continue
            if lam is not None and abs(r.lam - lam) > 1e-9:
                continue
            out.append(r)
        return out

    def need(self, runs: list[Run], what: str) -> list[Run]:
        if not runs:
            raise FiguresError(f"metrics.json has no run for {what}")
        return runs

    def one(self, scenario: str, label: str, lam: float | None = None) -> Run:
        """The run of ``label`` on ``scenario`` as built, at ``lam`` (default: the
        headline lambda when it ran, else the scenario's only or first lambda)."""
        runs = self.need(self.select(scenario, [label]), f"{scenario} {label}")
        if lam is None:
            lam = HEADLINE_LAM if any(abs(r.lam - HEADLINE_LAM) < 1e-9 for r in runs) else None
        at = [r for r in runs if lam is None or abs(r.lam - lam) < 1e-9]
        return self.need(at, f"{scenario} {label} lambda {lam}")[0]

    def by_lam(self, scenario: str, label: str) -> list[Run]:
        """The runs of ``label`` on ``scenario`` as built, one per lambda, lambda rising."""
        runs = self.need(self.select(scenario, [label]), f"{scenario} {label}")
        seen: dict[float, Run] = {}
        for r in runs:
            seen.setdefault(r.lam, r)
        return [seen[k] for k in sorted(seen)]

    def scenarios(self) -> list[str]:
        return list(dict.fromkeys(r.scenario for r in self.runs))

    def qp_labels(self) -> list[str]:
        """Every label of the QP (its UCM forms and hierarchies)."""
        return list(dict.fromkeys(r.label for r in self.runs if r.controller == "qp"))

    def variants(self) -> list[str]:
        """The stress variants, in the order of the runs (``printed`` is a hierarchy)."""
        found = (r.variant for r in self.runs if r.variant and not r.label.endswith("printed"))
        return list(dict.fromkeys(found))

    # inputs

    def spec(self, scenario: str) -> dict[str, Any]:
        """The built-in scenario's file, as written (mm, deg)."""
        if scenario not in self._specs:
            from qpucm.scenarios.model import load_spec

            self._specs[scenario] = load_spec(scenario)
        return self._specs[scenario]

    def robot_of(self, scenario: str) -> str:
        return str(self.spec(scenario).get("robot", ""))

    def is_rcm(self, scenario: str) -> bool:
        return str((self.spec(scenario).get("incision") or {}).get("mode", "")) == "rcm"

    def helix_floor_mm(self, scenario: str) -> float:
        """kappa v^2 Te / (2 |beta|) of a helix scenario (notes item 13), mm."""
        s = self.spec(scenario)
        path, gains = s["path"], s["gains"]
        r, c = float(path["radius_mm"]), float(path["pitch_mm"]) / (2 * math.pi)
        kappa = r / (r * r + c * c)  # 1/mm
        v = float(gains["v_tis_mm_s"])
        return kappa * v * v * float(s["Te_s"]) / (2 * abs(float(gains["beta"])))

    def hexapod_speeds_mm_s(self) -> list[float]:
        """The speed limits of the hexapod's actuators (its parameter file), mm/s."""
        from qpucm.robots.data import robot_data_dir

        params = yaml.safe_load((robot_data_dir("spacefab") / "params.yaml").read_text("utf-8"))
        return [float(v) for leg in params["legs"] for v in leg["speed_mm_s"]]

    # bench

    def per_step(self, robot: str, engine: str | None, solver: str | None) -> list[dict]:
        """The bench's per-step rows of ``robot`` for ``engine``/``solver`` (None: paper)."""
        rows = [
            r
            for r in self.bench.get("per_step") or []
            if r["robot"] == robot and r.get("engine") == engine and r.get("solver") == solver
        ]
        if not rows:
            raise FiguresError(f"bench.json: no per-step row for {robot} {engine} {solver}")
        return rows

    def bench_robots(self) -> list[str]:
        return list(dict.fromkeys(r["robot"] for r in self.bench.get("per_step") or []))


def margin_of(run: Run) -> float | None:
    """The ``qp.margin_mm`` override of a run, or None."""
    for o in run.overrides:
        key, _, value = o.partition("=")
        if key.strip() == "qp.margin_mm":
            return float(value)
    return None
