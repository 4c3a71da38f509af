"""``qpucm bench``: per-step timings of the controllers and QP backends, and scaling.

Every row runs its scenario to the end and times every step (``--quick``: a window of
:data:`QUICK_WINDOW` steps, said in the output); the rows of one scene run in turns in one
process (:func:`qpucm.report.timing.run_in_turns`), so ratios between them are meaningful.
A wall-clock cap stops a row that crawls, and the row says so. Timed here, never in tests.
"""

from __future__ import annotations

import json
import math
import os
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from qpucm.exceptions import ConfigError
from qpucm.io import check_output_file, is_regular_output, write_output
from qpucm.report.bench_instruments import instrument_rows
from qpucm.report.bench_report import (
    instrument_ratios,
    ratios,
    render_instruments_markdown,
    render_markdown,
)
from qpucm.report.bench_rows import SCENES, Budget, RowRun, RowSpec, Scene, plan_rows
from qpucm.report.bench_walls import mark_variants, wall_specs
from qpucm.report.markdown import machine_line
from qpucm.report.pink_ref import pink_rows
from qpucm.report.timing import TURNS_NOTE, run_in_turns
from qpucm.solvers import available_solvers

#: Steps of a row in quick mode (the tests, the notebook).
QUICK_WINDOW = 300
#: Steps of a row in the notebook's quick rows.
NOTEBOOK_WINDOW = 150
#: Steps a turn of the interleaved rows.
CHUNK = 100
#: Wall-clock cap of a row, s (quick mode: QUICK_CAP_S).
CAP_S, QUICK_CAP_S = 60.0, 10.0
#: The whole-scenario wall rows: 6,000 steps (rcm-helix-6.2 at 0.5 mm/s stops at 60 s).
WALL_SCENE = Scene("ideal", "rcm-helix-6.2", ("gains.v_tis_mm_s=0.5",))


def run_group(
    specs: Sequence[RowSpec], budget: Budget, chunk: int = CHUNK, progress: bool = True
) -> list[dict[str, Any]]:
    """The rows of ``specs``, run in turns of ``chunk`` steps in this process."""
    runs = [RowRun(s, budget) for s in specs]
    if progress and specs:
        what = f"{specs[0].scene.label}: {len(specs)} rows in turns"
        print(f"bench {what}", file=sys.stderr)
    run_in_turns(runs, chunk)
    return [r.result() for r in runs]


def _matches(spec: RowSpec, only: Sequence[str]) -> bool:
    text = f"{spec.scene.label} {spec.label}"
    return not only or any(p in text for p in only)


def per_step_rows(
    budget: Budget,
    only: Sequence[str] = (),
    progress: bool = True,
    chunk: int = CHUNK,
    compiled_all: bool = True,
) -> list[dict[str, Any]]:
    """Every scene x controller x backend (x engine); ``only``: rows whose "scene label"
    text contains one of the patterns; ``compiled_all`` False: the compiled engine for
    DAQP only."""
    solvers = available_solvers()
    rows = []
    for scene in SCENES:
        specs = [s for s in plan_rows(scene, solvers, compiled_all) if _matches(s, only)]
        rows += run_group(specs, budget, chunk, progress)
    return rows


def scaling_rows(budget: Budget, chunk: int = CHUNK) -> list[dict[str, Any]]:
    """UCM facets m, spline-tool sample points (ucm-word-6.3, ideal robot, reference
    engine), each axis in turns."""
    from qpucm.geometry.tools import ArcTool

    scene = Scene("ideal", "ucm-word-6.3")
    facets = [(m, RowSpec(scene, "qp", "daqp", "reference", (f"qp.facets={m}",)))
              for m in (4, 8, 16, 32, 64)]  # fmt: skip
    arc = ArcTool(0.040, 0.016, math.pi / 3)
    spline = []
    for n in (10, 25, 50, 100):
        pts = [[round(1e3 * c, 6) for c in arc.point(s)] for s in np.linspace(0, arc.length, n)]
        spec = "tool={type: spline, diameter_mm: 1, points_mm: " + json.dumps(pts) + "}"
        spline += [(n, RowSpec(scene, "paper", extra=(spec,))),
                   (n, RowSpec(scene, "qp", "daqp", "reference", (spec,)))]  # fmt: skip
    rows = []
    for axis, group in (("facets", facets), ("spline points", spline)):
        got = run_group([s for _, s in group], budget, chunk, progress=False)
        rows += [{"axis": axis, "value": v, **r} for (v, _), r in zip(group, got, strict=True)]
    return rows


def wall_rows(quick: bool, cap_s: float, chunk: int = CHUNK) -> list[dict[str, Any]]:
    """The 6,000-step run (:data:`WALL_SCENE`) per controller, both engines for daqp."""
    specs = [
        RowSpec(WALL_SCENE, "paper"),
        RowSpec(WALL_SCENE, "qp", "daqp", "reference"),
        RowSpec(WALL_SCENE, "qp", "daqp", "compiled"),
        RowSpec(WALL_SCENE, "qp", "proxqp", "reference"),
    ]
    budget = Budget(QUICK_WINDOW if quick else None, cap_s)
    return run_group(specs, budget, chunk, progress=False)


#: The open engine's rows (issue 25): the hexapod's curved UCM run, compiled, without and
#: with one user constraint in each form (and the reference step with the Python one).
OPEN_SCENE = Scene("spacefab", "ucm-spiral-curved-7.3")


def open_rows(budget: Budget, chunk: int = CHUNK) -> list[dict[str, Any]]:
    """The open engine's rows (:data:`OPEN_SCENE`), in turns."""
    specs = [
        RowSpec(OPEN_SCENE, "qp", "daqp", "compiled"),
        RowSpec(OPEN_SCENE, "qp", "daqp", "compiled", constraint="python half-space"),
        RowSpec(OPEN_SCENE, "qp", "daqp", "compiled", constraint="kernel half-space"),
        RowSpec(OPEN_SCENE, "qp", "daqp", "reference", constraint="python half-space"),
    ]
    return run_group(specs, budget, chunk, progress=False)


def walls_rows(budget: Budget, chunk: int = CHUNK) -> list[dict[str, Any]]:
    """The walls' rows (:mod:`qpucm.report.bench_walls`), in turns."""
    specs = wall_specs()
    return mark_variants(run_group(specs, budget, chunk, progress=False), specs)


def run_bench(quick: bool = False, progress: bool = True) -> list[dict[str, Any]]:
    """The per-step rows (a list of dicts with ``robot``, ``controller``, ``solver``,
    ``engine``, ``step_us`` {median, p90, p99}, ``samples_us`` ...), as the notebooks use
    them; ``quick``: a window of :data:`NOTEBOOK_WINDOW` steps a row (ProxQP starts to crawl
    on the hexapod after about 250 steps)."""
    budget = Budget(NOTEBOOK_WINDOW, QUICK_CAP_S) if quick else _budget(False, None)
    return per_step_rows(budget, progress=progress, compiled_all=not quick)


def _budget(quick: bool, cap_s: float | None) -> Budget:
    cap = cap_s if cap_s is not None else (QUICK_CAP_S if quick else CAP_S)
    return Budget(QUICK_WINDOW if quick else None, cap)


def bench_all(
    quick: bool,
    progress: bool = True,
    *,
    only: Sequence[str] = (),
    cap_s: float | None = None,
    startup: bool = True,
    extras: bool = True,
    chunk: int = CHUNK,
) -> dict[str, Any]:
    """Everything ``qpucm bench`` reports. ``only`` filters the per-step rows; ``extras``
    False leaves out scaling, the 6,000-step runs, pink and the rows of several
    instruments and the anatomy (a pattern with "open", "instrument" or "pink" brings back
    those rows); ``startup`` False the fresh processes."""
    budget = _budget(quick, cap_s)
    out = _head(budget, quick, chunk)
    out["per_step"] = per_step_rows(budget, only, progress, chunk)
    wants_open = extras or any("open" in p for p in only)
    out["open_engine"] = open_rows(budget, chunk) if wants_open else []
    out["walls"] = walls_rows(budget, chunk) if wants_open else []
    wants_instruments = extras or any("instrument" in p for p in only)
    out["instruments"] = instrument_rows(budget, chunk) if wants_instruments else []
    out["scaling"] = scaling_rows(budget, chunk) if extras else []
    out["wall_6000_steps"] = wall_rows(quick, budget.cap_s, chunk) if extras else []
    wants_pink = extras or any("pink" in p for p in only)
    none: dict[str, list[dict[str, Any]]] = {"pink": [], "pink_constraint": []}
    out.update(pink_rows(budget.window, chunk, budget.cap_s) if wants_pink else none)
    if startup:
        from qpucm.report.startup import startup_rows

        out["startup"] = startup_rows()
    out["ratios"] = ratios(out)
    return out


def _head(budget: Budget, quick: bool, chunk: int) -> dict[str, Any]:
    """What every ``qpucm bench`` output says first: the machine and how rows ran."""
    return {
        "machine": machine_line(),
        "quick": quick,
        "window_steps": budget.window,
        "cap_s": budget.cap_s,
        "warmup_steps": budget.warmup,
        "interleave": TURNS_NOTE.format(chunk=chunk),
    }


def bench_instruments(
    quick: bool, cap_s: float | None = None, chunk: int = CHUNK, progress: bool = True
) -> dict[str, Any]:
    """``qpucm bench --instruments``: only the rows of several instruments and the anatomy
    (issue 27, :mod:`qpucm.report.bench_instruments`), their figures and targets."""
    budget = _budget(quick, cap_s)
    out = _head(budget, quick, chunk)
    if progress:
        print("bench: several instruments and the anatomy, in turns", file=sys.stderr)
    out["instruments"] = instrument_rows(budget, chunk)
    out["ratios"] = instrument_ratios(out)
    return out


def _clean(x: Any) -> Any:
    """NaN and inf as null: the JSON stays strict."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    return x


def check_bench_outputs(args: Any) -> None:
    """Raise ConfigError naming the option unless ``--out`` and ``--json`` can be written:
    checked before minutes of timing."""
    if args.out is not None:
        check_output_file(args.out, "--out")
    if args.json is not None:
        check_output_file(args.json, "--json", stdout=True)
    both = args.out and args.json and args.json != "-" and is_regular_output(args.out)
    if both and os.path.realpath(args.out) == os.path.realpath(args.json):
        raise ConfigError("--json", "writes the same file as --out")


def bench_main(args: Any) -> int:
    check_bench_outputs(args)
    only = getattr(args, "only", None) or ()
    if getattr(args, "instruments", False):
        out = bench_instruments(args.quick, getattr(args, "cap_s", None))
        md = render_instruments_markdown(out)
    else:
        out = bench_all(
            args.quick,
            only=only,
            cap_s=getattr(args, "cap_s", None),
            startup=not getattr(args, "no_startup", False),
            extras=not only,
        )
        md = render_markdown(out)
    text = json.dumps(_clean(out), indent=2)
    if args.out is not None:
        write_output(args.out, md, "--out")
    if args.json == "-":
        write_output("-", text + "\n", "--json")
    else:
        print(md)
        if args.json is not None:
            write_output(args.json, text + "\n", "--json")
    return 0
