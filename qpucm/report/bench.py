"""``qpucm bench``: per-step timings of the controllers and QP backends, and scaling.

Every figure is a median (with p90/p99) over the steps of a closed-loop run, measured in the
same process, so ratios between rows are meaningful. Timed here, never in tests.
"""

from __future__ import annotations

import json
import math
import sys
import time
from typing import Any

import numpy as np

from qpucm.exceptions import QpucmError
from qpucm.geometry.tools import ArcTool
from qpucm.io import atomic_write_text
from qpucm.report.markdown import machine_line
from qpucm.report.pink_ref import pink_rows
from qpucm.report.timing import percentiles_us, scenario_for_steps
from qpucm.scenarios import run_scenario
from qpucm.solvers import available_solvers

#: Robot -> (scenario, extra overrides): the UCM scenario each robot is benchmarked on.
ROBOT_SCENES: dict[str, tuple[str, tuple[str, ...]]] = {
    "ideal": ("ucm-word-6.3", ()),
    "spacefab": ("ucm-spiral-curved-7.3", ()),
    "panda": ("ucm-word-6.3", ("robot=panda",)),
}


def _timed_run(
    scenario: str, overrides: tuple[str, ...], controller: str, solver: str | None, steps: int
) -> dict[str, Any]:
    sc = scenario_for_steps(scenario, overrides, steps)
    t0 = time.perf_counter()
    rec = run_scenario(sc, controller, solver)
    wall = time.perf_counter() - t0
    failures = sum(1 for e in rec.events if e["kind"] == "stop")
    step = percentiles_us(rec.step_time_s)
    return {
        "steps": rec.steps,
        "step_us": step,
        "geometry_us": percentiles_us(rec.geometry_s)["median"],
        "build_us": percentiles_us(rec.build_s)["median"],
        "solve_us": percentiles_us(rec.solve_s)["median"],
        "iterations": float(np.median(rec.iterations)) if rec.steps else math.nan,
        "residual_max": float(np.max(rec.residual)) if rec.steps else math.nan,
        "ucm_violations": int(rec.ucm_violation_mask().sum()),
        "failures": failures,
        "wall_s": wall,
        "samples_us": (1e6 * rec.step_time_s[:: max(1, rec.steps // 400)]).tolist(),
    }


def _safe_run(*args: Any) -> dict[str, Any]:
    """:func:`_timed_run`, or a row of NaNs with the error when the run cannot start."""
    try:
        return _timed_run(*args)
    except QpucmError as err:
        nan = {"median": math.nan, "p90": math.nan, "p99": math.nan}
        return {
            "steps": 0,
            "step_us": nan,
            "geometry_us": math.nan,
            "build_us": math.nan,
            "solve_us": math.nan,
            "iterations": math.nan,
            "residual_max": math.nan,
            "ucm_violations": 0,
            "failures": 1,
            "wall_s": 0.0,
            "samples_us": [],
            "error": str(err),
        }


def per_step_rows(steps: int, progress: bool = True) -> list[dict[str, Any]]:
    """Every controller x backend x robot."""
    jobs: list[tuple[str, str, str | None, tuple[str, ...]]] = []
    for robot in ROBOT_SCENES:
        jobs.append((robot, "paper", None, ()))
        for name in available_solvers():
            cone = name == "clarabel"  # qpsolvers' clarabel adapter takes no cones
            jobs.append((robot, "qp", name, ("qp.ucm_form=soc",) if cone else ()))
        jobs.append((robot, "qp lexicographic", "daqp", ("qp.hierarchy=lexicographic",)))
        jobs.append((robot, "qp first-order", "daqp", ("qp.corrections=0",)))
    rows = []
    for i, (robot, label, solver, extra) in enumerate(jobs):
        scenario, base = ROBOT_SCENES[robot]
        ctrl = "paper" if label == "paper" else "qp"
        if progress:
            print(f"bench {i + 1}/{len(jobs)}: {robot} {label} {solver or ''}", file=sys.stderr)
        row = _safe_run(scenario, (*base, *extra), ctrl, solver, steps)
        rows.append(
            {"robot": robot, "scenario": scenario, "controller": label, "solver": solver, **row}
        )
    return rows


def scaling_rows(steps: int) -> list[dict[str, Any]]:
    """UCM facets m, spline-tool sample points, robot DOF (the per-robot rows)."""
    rows = []
    for m in (4, 8, 16, 32, 64):
        r = _timed_run("ucm-word-6.3", (f"qp.facets={m}",), "qp", "daqp", steps)
        rows.append({"axis": "facets", "value": m, "controller": "qp", "solver": "daqp", **r})
    arc = ArcTool(0.040, 0.016, math.pi / 3)
    for n in (10, 25, 50, 100):
        pts = [[round(1e3 * c, 6) for c in arc.point(s)] for s in np.linspace(0, arc.length, n)]
        spec = "tool={type: spline, diameter_mm: 1, points_mm: " + json.dumps(pts) + "}"
        for ctrl in ("paper", "qp"):
            r = _timed_run("ucm-word-6.3", (spec,), ctrl, "daqp" if ctrl == "qp" else None, steps)
            rows.append(
                {
                    "axis": "spline points",
                    "value": n,
                    "controller": ctrl,
                    "solver": "daqp" if ctrl == "qp" else None,
                    **r,
                }
            )
    return rows


def wall_rows() -> list[dict[str, Any]]:
    """A 6,000-step run (rcm-helix-6.2 at v_tis 0.5 mm/s, stopped at 60 s) per controller."""
    rows = []
    for ctrl, solver in (("paper", None), ("qp", "daqp"), ("qp", "proxqp")):
        r = _timed_run("rcm-helix-6.2", ("gains.v_tis_mm_s=0.5",), ctrl, solver, 6000)
        rows.append({"controller": ctrl, "solver": solver, **r})
    return rows


def run_bench(quick: bool = False, progress: bool = True) -> list[dict[str, Any]]:
    """The per-step rows (a list of dicts with ``robot``, ``controller``, ``solver``,
    ``step_us`` {median, p90, p99}, ``samples_us`` ...), as the notebooks use them."""
    return per_step_rows(150 if quick else 600, progress)


def bench_all(quick: bool, progress: bool = True) -> dict[str, Any]:
    steps = 150 if quick else 600
    out: dict[str, Any] = {"machine": machine_line(), "steps_per_row": steps}
    out["per_step"] = per_step_rows(steps, progress)
    out["scaling"] = scaling_rows(steps // 2)
    out["wall_6000_steps"] = wall_rows()
    out["pink"] = pink_rows(steps)
    out["ratios"] = ratios(out)
    return out


def _median(rows: list[dict[str, Any]], **match: Any) -> float:
    for r in rows:
        if all(r.get(k) == v for k, v in match.items()):
            return float(r["step_us"]["median"])
    return math.nan


def ratios(out: dict[str, Any]) -> dict[str, Any]:
    """The ratios the targets are stated in, all from rows of this run."""
    rows = out["per_step"]
    res: dict[str, Any] = {}
    for robot in ROBOT_SCENES:
        qp = {
            r["solver"]: r["step_us"]["median"]
            for r in rows
            if r["robot"] == robot and r["controller"] == "qp"
        }
        best = min((v, k) for k, v in qp.items() if not k.startswith("qpsolvers:"))
        paper = _median(rows, robot=robot, controller="paper")
        res[robot] = {
            "best_native": best[1],
            "best_native_step_us": best[0],
            "qp_over_paper": best[0] / paper,
            "native_vs_qpsolvers": {
                s: qp.get(f"qpsolvers:{s}", math.nan) / qp[s]
                for s in ("proxqp", "osqp", "daqp")
                if s in qp
            },
        }
    pink = out.get("pink") or []
    if len(pink) == 2 and "step_us" in pink[0]:  # pink's loop and ours, same task, same arm
        res["pink_over_qp_panda"] = pink[0]["step_us"]["median"] / pink[1]["step_us"]["median"]
    wall = {
        f"{r['controller']} {r['solver'] or ''}".strip(): r["wall_s"]
        for r in out["wall_6000_steps"]
    }
    res["wall_6000_steps_s"] = wall
    return res


def render_markdown(out: dict[str, Any]) -> str:
    lines = [
        "# qpucm bench",
        "",
        f"Machine: {out['machine']}. {out['steps_per_row']} steps a row.",
        "",
    ]
    lines += ["## Per step (us): full step median / p90 / p99, then its parts (medians)", ""]
    lines += [
        "| robot | controller | solver | step median | p90 | p99 | geometry | build | solve | "
        "iterations | worst residual (mm) | UCM viol. | failures |",
        "|" + "---|" * 13,
    ]
    for r in out["per_step"]:
        s = r["step_us"]
        lines.append(
            f"| {r['robot']} | {r['controller']} | {r['solver'] or '-'} | {s['median']:.0f} | "
            f"{s['p90']:.0f} | {s['p99']:.0f} | {r['geometry_us']:.0f} | {r['build_us']:.0f} | "
            f"{r['solve_us']:.0f} | {r['iterations']:g} | {r['residual_max']:.1e} | "
            f"{r['ucm_violations']} | {r['failures']} |"
        )
    lines += [
        "",
        "## Scaling (ucm-word-6.3, ideal robot; step median, us)",
        "",
        "| axis | value | controller | solver | step median |",
        "|---|---|---|---|---|",
    ]
    for r in out["scaling"]:
        lines.append(
            f"| {r['axis']} | {r['value']} | {r['controller']} | {r['solver'] or '-'} | "
            f"{r['step_us']['median']:.0f} |"
        )
    lines += [
        "",
        "## Whole scenario: 6,000 steps",
        "",
        "| controller | solver | steps | wall (s) |",
        "|---|---|---|---|",
    ]
    for r in out["wall_6000_steps"]:
        lines.append(
            f"| {r['controller']} | {r['solver'] or '-'} | {r['steps']} | {r['wall_s']:.2f} |"
        )
    lines += ["", "## External reference: pink.solve_ik on the Panda", ""]
    for r in out["pink"]:
        if "step_us" in r:
            s = r["step_us"]
            lines.append(
                f"- {r['name']}: step median {s['median']:.0f} us (p90 {s['p90']:.0f}, "
                f"p99 {s['p99']:.0f}); {r.get('note', '')}"
            )
        else:
            lines.append(f"- not measured: {r.get('note', '')}")
    lines += ["", "## Ratios (same run)", "", "```", json.dumps(out["ratios"], indent=2), "```"]
    return "\n".join(lines) + "\n"


def bench_main(args: Any) -> int:
    out = bench_all(args.quick)
    md = render_markdown(out)
    if args.out:
        atomic_write_text(args.out, md)
    if args.json == "-":
        print(json.dumps(out, indent=2))
    else:
        print(md)
        if args.json:
            atomic_write_text(args.json, json.dumps(out, indent=2) + "\n")
    return 0
