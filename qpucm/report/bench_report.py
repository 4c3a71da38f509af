"""What ``qpucm bench`` says: the ratios and targets, and the markdown, all from the rows of
one run (nothing here is measured or hard-coded)."""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable
from typing import Any

from qpucm.report.bench_instruments import instrument_figures, instrument_lines
from qpucm.report.bench_walls import label as wall_label

#: The targets of issue 12: (key, statement, limit, True when the figure must be <= limit).
TARGETS = {
    "hexapod_compiled_daqp_us": ("hexapod curved UCM, compiled daqp, median step (us)", 30.0),
    "pink_over_qp": ("pink / qp (compiled daqp) on the Panda, medians", 4.0),
    "wall_6000_compiled_s": ("6,000-step run, qp compiled daqp, wall (s)", 0.5),
    "qp_over_paper": ("qp (best native, compiled) / paper, median step", 1.0),
    "qpsolvers_over_native_osqp": (
        "qpsolvers:osqp / native osqp (both on the reference step), median step",
        3.0,
    ),
    "cold_start_s": ("cold start, compiled engine, wall (s)", 20.0),
    "python_constraint_extra_us": (
        "hexapod curved UCM, compiled: step with a plain-Python half-space minus the step "
        "without it minus the constraint's own rows+margin time (us)",
        5.0,
    ),
    "kernel_constraint_ratio": (
        "hexapod curved UCM, compiled: step with the half-space as a KernelConstraint / "
        "the step without it, medians",
        1.2,
    ),
    "solver_rest_over_daqp_us": (
        "every backend on the compiled step: (step - solver time) minus DAQP's, the worst "
        "scene and backend (us)",
        10.0,
    ),
    "warm_minus_baseline_s": ("warm start minus baseline (s)", 1.0),
    # issue 27 (qpucm.report.bench_instruments)
    "two_over_one_instrument": (
        "a step with two instruments / a step with one, medians, on the fast engine",
        2.5,
    ),
    "mesh_adds_us": (
        "what a mesh obstacle adds to a step: median with it minus without (us)",
        100.0,
    ),
    # issue 25's walls (qpucm.report.bench_walls)
    "wall_over_default": (
        "a walls row's step over the ideal robot's default step (ucm-word-6.3), medians",
        2.5,
    ),
}
#: Outcomes of a row whose figures are over part of its run only: said beside them.
SHORT = ("capped", "stopped", "error")
AT_LEAST = {"pink_over_qp", "qpsolvers_over_native_osqp"}


def _row(rows: Iterable[dict[str, Any]], **match: Any) -> dict[str, Any] | None:
    return next((r for r in rows if all(r.get(k) == v for k, v in match.items())), None)


def _med(row: dict[str, Any] | None) -> float:
    return float(row["step_us"]["median"]) if row and row.get("steps") else math.nan


def _scenes(rows: list[dict[str, Any]]) -> list[str]:
    return list(dict.fromkeys(r["scene"] for r in rows))


def scene_ratios(rows: list[dict[str, Any]], scene: str) -> dict[str, Any]:
    mine = [r for r in rows if r["scene"] == scene]
    native = [r for r in mine if r["controller"] == "qp" and r.get("steps")
              and not str(r["solver"]).startswith("qpsolvers:")]  # fmt: skip
    compiled = [r for r in native if r["engine"] == "compiled"]
    best = min(compiled, key=_med, default=None)
    paper = _med(_row(mine, controller="paper"))
    out: dict[str, Any] = {
        "paper_us": paper,
        "best_native_compiled": best["solver"] if best else None,
        "best_native_compiled_us": _med(best),
        "qp_over_paper": _med(best) / paper,
        "qpsolvers_over_native": {},
    }
    for r in native:
        other = _row(mine, solver=f"qpsolvers:{r['solver']}")
        if other is not None:
            key = f"{r['solver']} ({r['engine']})"
            out["qpsolvers_over_native"][key] = _med(other) / _med(r)
    return out


def open_ratios(out: dict[str, Any]) -> dict[str, Any]:
    """The open engine's figures (issue 25): a user constraint's cost on the compiled step,
    and each backend's engine share against DAQP's, all from rows of this run."""
    res: dict[str, Any] = {}
    rows = out.get("open_engine") or []
    base = _row(rows, engine="compiled", constraint="")
    python = _row(rows, engine="compiled", constraint="python half-space")
    kernel = _row(rows, engine="compiled", constraint="kernel half-space")
    if base and python:
        own = float(python["constraint_own_us"])
        res["python_constraint_us"] = {
            "step_without": _med(base), "step_with": _med(python), "own_rows_margin": own,
            "extra": _med(python) - _med(base) - own, "engine_used": python["engine_used"],
        }  # fmt: skip
    if base and kernel:
        res["kernel_constraint_ratio"] = _med(kernel) / _med(base)
    rest: dict[str, float] = {}
    for r in out.get("per_step", []):
        if r["controller"] != "qp" or r["engine"] != "compiled" or not r.get("steps"):
            continue
        daqp = _row(out["per_step"], scene=r["scene"], solver="daqp", engine="compiled")
        if daqp and r["solver"] != "daqp":
            rest[f"{r['scene']}: {r['solver']}"] = float(r["rest_us"]) - float(daqp["rest_us"])
    if rest:
        res["solver_rest_over_daqp_us"] = rest
    return res


def wall_figures(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Each walls row's median over the default step's (the first row, same run), with the
    engine it ran on (:mod:`qpucm.report.bench_walls`)."""
    if not rows:
        return {}
    base = _med(rows[0])
    return {
        wall_label(r): {"step_us": _med(r), "over_default": _med(r) / base,
                        "engine_used": r.get("engine_used") or "?"}
        for r in rows[1:]
    }  # fmt: skip


def wall_targets(figures: dict[str, Any]) -> list[dict[str, Any]]:
    """One target per walls row: its median over the default step's, <= 2.5."""
    return [
        _check("wall_over_default", f["over_default"], f"{label}, engine {f['engine_used']}")
        for label, f in figures.items()
    ]


def _pink_pairs(out: dict[str, Any]) -> dict[str, tuple[Any, Any]]:
    """The pink comparison's rows with the tip half-space, each beside its row without it
    (qpucm's python and kernel forms both beside the compiled row without)."""
    plain = [r for r in out.get("pink") or [] if "step_us" in r]
    extra = [r for r in out.get("pink_constraint") or [] if "step_us" in r]
    pairs = {}
    for r in extra:
        key = r["library"] + (f" {r['engine']}, {r['constraint']}" if r.get("engine") else "")
        pairs[key] = (r, _row(plain, library=r["library"], engine=r.get("engine")))
    return pairs


def pink_constraint_ratios(out: dict[str, Any]) -> dict[str, Any]:
    """pink / qpucm with the same extra constraint (the tool tip's half-space), and what the
    constraint costs each (with / without), medians of this run's rows."""
    pairs = _pink_pairs(out)
    if "pink" not in pairs:
        return {}
    pink_with = _med(pairs["pink"][0])
    ours = {k: v[0] for k, v in pairs.items() if k != "pink"}
    return {
        "pink_constraint_panda": {
            "pink_over_qp": {k: pink_with / _med(r) for k, r in ours.items()},
            "with_over_without": {k: _med(w) / _med(wo) for k, (w, wo) in pairs.items()},
        }
    }


def ratios(out: dict[str, Any]) -> dict[str, Any]:
    """The ratios the targets are stated in, all from rows of this run."""
    rows = out["per_step"]
    res: dict[str, Any] = {"per_scene": {s: scene_ratios(rows, s) for s in _scenes(rows)}}
    pink = [p for p in out.get("pink") or [] if "step_us" in p]
    if len(pink) == 3:  # pink's loop, then qpucm's with the reference and compiled engines
        res["pink_over_qp_panda"] = {
            "reference": pink[0]["step_us"]["median"] / pink[1]["step_us"]["median"],
            "compiled": pink[0]["step_us"]["median"] / pink[2]["step_us"]["median"],
        }
    res.update(pink_constraint_ratios(out))
    res.update(open_ratios(out))
    if out.get("walls"):
        res["walls"] = wall_figures(out["walls"])
    if out.get("instruments"):
        res["instruments"] = instrument_figures(out["instruments"])
    res["wall_6000_steps_s"] = {
        f"{r['label']}": r["wall_s"] for r in out.get("wall_6000_steps") or []
    }
    st = out.get("startup")
    if st:
        res["startup_s"] = {
            "cold": st["cold"]["wall_s"],
            "warm": st["warm"]["wall_s"],
            "baseline": st["baseline"]["wall_s"],
            "warm_minus_baseline": st["warm_minus_baseline_s"],
        }
    res["targets"] = targets(out, res)
    return res


def _check(key: str, figure: float, where: str = "", note: str = "") -> dict[str, Any]:
    what, limit = TARGETS[key]
    if where:
        what = f"{what}, {where}"
    if not math.isfinite(figure):
        return {"target": what, "figure": None, "met": None, "text": f"not measured {note}"}
    met = figure >= limit if key in AT_LEAST else figure <= limit
    sign = ">=" if key in AT_LEAST else "<="
    word = "met" if met else "NOT met"
    return {"target": what, "figure": figure, "met": met,
            "text": f"{word}: {figure:.3g} (target {sign} {limit:g}){note}"}  # fmt: skip


def _run_note(row: dict[str, Any] | None, quick: bool) -> str:
    if row is None:
        return " (row not run)"
    if row.get("outcome") in SHORT:
        return f"; row: {row['run']}"
    return " (quick window)" if quick else ""


def _turns(row: dict[str, Any] | None) -> str:
    """The spread of a row's per-turn medians (its steps run in turns with the other rows')."""
    turns = (row or {}).get("turn_medians_us") or []
    if len(turns) < 2:
        return ""
    return f"; the medians of its {len(turns)} turns: {min(turns):.1f}-{max(turns):.1f} us"


def targets(out: dict[str, Any], res: dict[str, Any]) -> list[dict[str, Any]]:
    rows, quick = out["per_step"], bool(out.get("quick"))
    hexa = _row(rows, robot="spacefab", controller="qp", solver="daqp", engine="compiled")
    got = [
        _check("hexapod_compiled_daqp_us", _med(hexa), "", _run_note(hexa, quick) + _turns(hexa))
    ]
    pink = res.get("pink_over_qp_panda", {}).get("compiled", math.nan)
    got.append(_check("pink_over_qp", pink, "", " (quick window)" if quick else ""))
    wall = _row(out.get("wall_6000_steps") or [], solver="daqp", engine="compiled")
    w = wall["wall_s"] if wall and not quick and wall.get("limit") == 6000 else math.nan
    got.append(_check("wall_6000_compiled_s", w, "", "(quick: a window, not 6,000 steps)"
                      if quick else _run_note(wall, quick)))  # fmt: skip
    for scene, r in res["per_scene"].items():
        best = _row(rows, scene=scene, solver=r["best_native_compiled"], engine="compiled")
        got.append(_check("qp_over_paper", r["qp_over_paper"], scene, _run_note(best, quick)))
        # the compiled step runs DAQP: native OSQP and qpsolvers' are compared on the
        # reference step, both the same work
        osqp = r["qpsolvers_over_native"].get("osqp (reference)", math.nan)
        native = _row(rows, scene=scene, solver="osqp", engine="reference")
        got.append(_check("qpsolvers_over_native_osqp", osqp, scene, _run_note(native, quick)))
    got += _open_targets(res)
    got += wall_targets(res.get("walls") or {})
    got += instrument_targets(res)
    st = res.get("startup_s", {})
    got.append(_check("cold_start_s", st.get("cold", math.nan)))
    got.append(_check("warm_minus_baseline_s", st.get("warm_minus_baseline", math.nan)))
    return got


def _open_targets(res: dict[str, Any]) -> list[dict[str, Any]]:
    """The open engine's targets (issue 25), from :func:`open_ratios`."""
    py = res.get("python_constraint_us", {})
    got = [
        _check("python_constraint_extra_us", py.get("extra", math.nan)),
        _check("kernel_constraint_ratio", res.get("kernel_constraint_ratio", math.nan)),
    ]
    rest = res.get("solver_rest_over_daqp_us", {})
    if rest:
        worst = max(rest, key=lambda k: rest[k])
        got.append(_check("solver_rest_over_daqp_us", rest[worst], worst))
    return got


def instrument_targets(res: dict[str, Any]) -> list[dict[str, Any]]:
    """Issue 27's speed targets, from :func:`~qpucm.report.bench_instruments.instrument_figures`
    (``res["instruments"]``)."""
    figs = res.get("instruments") or {}
    two, mesh = figs.get("two_instruments", {}), figs.get("mesh", {})
    canal = "with" if two.get("one_fast_with_canal") else "without"
    where_two = (
        f"endonasal-2: the coupled QP on the {two.get('coupled_engine') or '?'} step over one "
        f"instrument on the compiled step, {canal} its cone canal"
    )
    like = two.get("coupled_over_one_reference", math.nan)
    note = f"; both on the reference step: {like:.3g}" if math.isfinite(like) else ""
    where_mesh = (
        f"anatomy-vessel, {mesh.get('triangles', 0):,} triangles, engines "
        f"{'/'.join(mesh.get('engine_used') or []) or '?'}"
    )
    return [
        _check("two_over_one_instrument", two.get("coupled_over_one_fast", math.nan),
               where_two, note),
        _check("mesh_adds_us", mesh.get("adds_us", math.nan), where_mesh),
    ]  # fmt: skip


def _open_engine(out: dict[str, Any]) -> list[str]:
    """The open engine's rows (issue 25)."""
    rows = out.get("open_engine") or []
    if not rows:
        return []
    lines = ["## The open engine: a user constraint on the compiled step (us)", "",
             "The hexapod's curved UCM run; the half-space lies 200 mm below the incision (its "
             "row is in every QP and never binds). Own: the Python constraint's rows + margin "
             "per step, timed inside the row.", "",
             "| row | engine used | run | step median | p99 | step - solve | own |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        lines.append(
            f"| {r['label']} | {r.get('engine_used') or '-'} | {r['run']} | "
            f"{_f(r['step_us']['median'], '.1f')} | {_f(r['step_us']['p99'], '.1f')} | "
            f"{_f(r.get('rest_us'), '.1f')} | {_f(r.get('constraint_own_us'), '.1f')} |"
        )
    return [*lines, ""]


def wall_lines(rows: list[dict[str, Any]]) -> list[str]:
    """The walls rows' markdown section (:mod:`qpucm.report.bench_walls`)."""
    if not rows:
        return []
    base = _med(rows[0])
    lines = [
        "## Walls, canal, cone, the lexicographic hierarchy and the damper UCM (issue 25; us)", "",
        "In turns in one process; `auto` runs the compiled step where it can. Ratio: the "
        "row's median over the first row's (the ideal robot's default step).", "",
        "| scenario | engine used | run | steps | step median | p90 | p99 | ratio |",
        "|---|---|---|---|---|---|---|---|",
    ]  # fmt: skip
    for r in rows:
        st = r["step_us"]
        lines.append(
            f"| {wall_label(r)} | {r.get('engine_used') or '-'} | {r['run']} | "
            f"{r.get('steps', 0)} | {_f(st['median'], '.1f')} | {_f(st['p90'], '.1f')} | "
            f"{_f(st['p99'], '.1f')} | {_f(_med(r) / base, '.2f')} |"
        )
    return [*lines, ""]


# -- markdown ------------------------------------------------------------------------------


def _f(x: Any, fmt: str = ".0f") -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def _its(x: Any) -> str:
    """An iteration count; the backends that do not report one give -1."""
    return "n/a" if x is None or not math.isfinite(x) or x < 0 else format(x, "g")


def _mode_line(out: dict[str, Any]) -> str:
    if out.get("window_steps"):
        head = f"QUICK mode: each row is a window of the first {out['window_steps']} steps "
        head += "of its scenario, not a whole run"
    else:
        head = "Whole runs: each row runs its scenario to its end (its own time limit)"
    return (
        f"{head}; every step is timed. A row is stopped after {out['cap_s']:g} s of wall "
        f'clock and then says "capped after N steps" (its figures are over those steps). '
        f"Before each row, {out['warmup_steps']} untimed steps of a separate instance "
        f"take the first-call costs (the compiled kernels' loading is measured under "
        f"Start-up). Interleaving: {out['interleave']}."
    )


PER_STEP_HEAD = [
    "| scene | controller | engine | solver | run | steps | step median | p90 | p99 | "
    "solve share | solve | step - solve | geometry | build | "
    "last solve's iterations (median / p90) | "
    "solves a step (median / p90) | all its solves' iterations (median / p90) | "
    "worst residual (mm) | UCM viol. | failures | wall (s) |",
    "|" + "---|" * 21,
]


def _per_step_line(r: dict[str, Any]) -> str:
    s = r["step_us"]
    return (
        f"| {r['scene']} | {r['controller']} | {r['engine'] or '-'} | {r['solver'] or '-'} | "
        f"{r['run']} | {r['steps']} | {_f(s['median'])} | {_f(s['p90'])} | {_f(s['p99'])} | "
        f"{_f(r['solve_share'], '.0%')} | {_f(r['solve_us'])} | {_f(r.get('rest_us'), '.1f')} | "
        f"{_f(r['geometry_us'])} | "
        f"{_f(r['build_us'])} | {_its(r['iterations'])} / {_its(r['iterations_p90'])} | "
        f"{_its(r['solves'])} / {_its(r['solves_p90'])} | "
        f"{_its(r['iterations_total'])} / {_its(r['iterations_total_p90'])} | "
        f"{_f(r['residual_max'], '.1e')} | {r['ucm_violations']} | {r['failures']} | "
        f"{_f(r['wall_s'], '.2f')} |"
    )


def _ranked(rows: list[dict[str, Any]], keep: Callable[[dict[str, Any]], bool]) -> str:
    got = sorted((r for r in rows if keep(r) and r.get("steps")), key=_med)
    parts = []
    for r in got:
        flag = f" [{r['run']}]" if r.get("outcome") in SHORT else ""
        parts.append(
            f"{r['solver']} {_med(r):.0f} us ({_its(r['iterations'])} iterations in the step's "
            f"last solve, {_its(r['iterations_total'])} in its "
            f"{_its(r['solves'])} solves, medians; solve {_f(r['solve_share'], '.0%')} "
            f"of the step){flag}"
        )
    return " < ".join(parts) if parts else "no row ran"


def order_paragraph(rows: list[dict[str, Any]]) -> list[str]:
    """The order of the solvers per scene, read off this run's medians."""
    lines = ["## Order of the solvers (from this run's medians)", ""]
    for scene in _scenes(rows):
        mine = [r for r in rows if r["scene"] == scene]
        ref = _ranked(mine, lambda r: r["controller"] == "qp" and r["engine"] == "reference")
        comp = _ranked(mine, lambda r: r["controller"] == "qp" and r["engine"] == "compiled")
        paper = _row(mine, controller="paper")
        lines.append(
            f"- **{scene}**: reference engine, fastest first: {ref}. Compiled engine: {comp}. "
            f"The paper's controller: {_f(_med(paper))} us."
        )
    return [*lines, ""]


def render_markdown(out: dict[str, Any]) -> str:
    lines = ["# qpucm bench", "", f"Machine: {out['machine']}.", "", _mode_line(out), ""]
    lines += ["## Per step (us): whole step median / p90 / p99, then its parts", ""]
    lines += [
        "Solve share: median over the steps of solve time / step time. Every QP row solves "
        "the same problem (the scenario's `qp:` section); paper has no QP (its solve is "
        "its own velocity law). Iterations: those of the step's last solve (a step solves "
        "once, then its refinements and corrections, warm-started: the first solves of a "
        "step can take many more), then the step's solves (a backend's retry counts in the "
        "solve it retries) and their iterations summed; n/a: the qpsolvers adapters do not "
        "report iterations. "
        "Run: how the row ended (end of path, the time limit, a stop, or the cap).",
        "",
        *PER_STEP_HEAD,
    ]
    lines += [_per_step_line(r) for r in out["per_step"]]
    lines += ["", *order_paragraph(out["per_step"])]
    lines += _open_engine(out) + wall_lines(out.get("walls") or []) + instrument_lines(out)
    lines += _scaling(out) + _walls(out) + _pink(out) + _pink_constraint(out) + _startup(out)
    lines += ["## Targets", ""]
    lines += [f"- {t['target']}: {t['text']}" for t in out["ratios"]["targets"]]
    shown = {k: v for k, v in out["ratios"].items() if k != "targets"}
    lines += ["", "## Ratios (same run)", "", "```", json.dumps(shown, indent=2), "```"]
    return "\n".join(lines) + "\n"


def instrument_ratios(out: dict[str, Any]) -> dict[str, Any]:
    """The figures and targets of ``qpucm bench --instruments`` (its rows only)."""
    res: dict[str, Any] = {"instruments": instrument_figures(out.get("instruments") or [])}
    res["targets"] = instrument_targets(res)
    return res


#: Said by the mode line of the whole bench, which has a start-up section.
STARTUP_NOTE = " (the compiled kernels' loading is measured under Start-up)"


def render_instruments_markdown(out: dict[str, Any]) -> str:
    """``qpucm bench --instruments``: the rows of several instruments and the anatomy."""
    lines = ["# qpucm bench --instruments", "", f"Machine: {out['machine']}.", "",
             _mode_line(out).replace(STARTUP_NOTE, ""), "", *instrument_lines(out),
             "## Targets", ""]  # fmt: skip
    lines += [f"- {t['target']}: {t['text']}" for t in out["ratios"]["targets"]]
    shown = out["ratios"]["instruments"]
    lines += ["", "## Figures (same run)", "", "```", json.dumps(shown, indent=2), "```"]
    return "\n".join(lines) + "\n"


def _scaling(out: dict[str, Any]) -> list[str]:
    if not out.get("scaling"):
        return []
    lines = ["## Scaling (ucm-word-6.3, ideal robot, reference engine; us)", "",
             "| axis | value | controller | solver | run | step median | p99 |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in out["scaling"]:
        lines.append(
            f"| {r['axis']} | {r['value']} | {r['controller']} | {r['solver'] or '-'} | "
            f"{r['run']} | {_f(r['step_us']['median'])} | {_f(r['step_us']['p99'])} |"
        )
    return [*lines, ""]


def _walls(out: dict[str, Any]) -> list[str]:
    if not out.get("wall_6000_steps"):
        return []
    lines = ["## Whole scenario: rcm-helix-6.2 at 0.5 mm/s, 6,000 steps (wall of the loop)", "",
             "| controller | engine | solver | run | steps | step median | wall (s) |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in out["wall_6000_steps"]:
        lines.append(
            f"| {r['controller']} | {r['engine'] or '-'} | {r['solver'] or '-'} | {r['run']} | "
            f"{r['steps']} | {_f(r['step_us']['median'])} | {_f(r['wall_s'], '.2f')} |"
        )
    return [*lines, ""]


def _pink(out: dict[str, Any]) -> list[str]:
    if not out.get("pink"):
        return []
    lines = ["## External reference: pink.solve_ik on the Panda (rcm-helix-6.2)", "",
             "pink's loop and qpucm's run in turns in one process, "
             "the same task to its end.", ""]  # fmt: skip
    for r in out["pink"]:
        if "step_us" in r:
            s = r["step_us"]
            lines.append(
                f"- {r['name']}: {r['run']}; step median {_f(s['median'])} us (p90 "
                f"{_f(s['p90'])}, p99 {_f(s['p99'])}); {r.get('note', '')}"
            )
        else:
            lines.append(f"- not measured: {r.get('note', '')}")
    return [*lines, ""]


def _pink_constraint(out: dict[str, Any]) -> list[str]:
    """The pink comparison with one extra constraint (issue 25): every row of the group, with
    the plane's grading at the poses each loop reached."""
    extra = out.get("pink_constraint") or []
    rows = [r for r in (out.get("pink") or []) + extra if "half_space" in r]
    if not rows:
        return [f"- not measured: {extra[0].get('note', '')}", ""] if extra else []
    hs = rows[0]["half_space"]
    n = ", ".join(f"{c:g}" for c in hs["normal_world"])
    lines = [
        "## pink and qpucm with one extra constraint: the tool tip's half-space", "",
        f"The same loop, the {len(rows)} rows in turns with each other: the tip must stay "
        f"where n . O_t <= h (world), n = ({n}), h = {hs['offset_mm']:.3f} mm, a plane that "
        f"cuts {hs['cut_into_path_mm']:g} mm into every turn of the helix. In pink a hard "
        "Limit row (G dq <= h, beside its configuration and velocity limits; not a barrier); "
        "in qpucm a plain-Python constraint or a qpucm.KernelConstraint, the same row in mm "
        "of motion over one step. On the plane: steps whose reached pose is within "
        f"{hs['active_within_mm']:g} mm of it or beyond; held: no reached pose beyond it by "
        f"more than {hs['tolerance_mm']:g} mm. The rows without it show how far the tip "
        "would go. Its own: the Python form's rows + margin (pink: its Limit's rows) a step, "
        "timed inside the step (us); a kernel's cannot be timed apart.", "",
        "| row | constraint | run | step median | p90 | p99 | its own (Python) | "
        "on or beyond the plane | worst margin (mm) | held |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]  # fmt: skip
    for r in rows:
        s, h = r["step_us"], r["half_space"]
        lines.append(
            f"| {r['name']} | {r.get('constraint') or 'none'} | {r['run']} | "
            f"{_f(s['median'])} | {_f(s['p90'])} | {_f(s['p99'])} | "
            f"{_f(r.get('constraint_own_us'), '.1f')} | {h['active_steps']} | "
            f"{_f(h['worst_margin_mm'], '.2e')} | {'yes' if h['held'] else 'no'} |"
        )
    got = pink_constraint_ratios(out).get("pink_constraint_panda", {})
    for what, key in (("pink / qpucm, both with it", "pink_over_qp"),
                      ("with it / without it", "with_over_without")):  # fmt: skip
        figs = "; ".join(f"{k} {v:.2f}" for k, v in got.get(key, {}).items())
        lines.append(f"- {what} (medians): {figs or 'not measured'}")
    lines.append("- (the target pink / qp >= 4 above is the loop's without the half-space)")
    return [*lines, ""]


def _startup(out: dict[str, Any]) -> list[str]:
    st = out.get("startup")
    if not st:
        return []
    lines = [
        "## Start-up (fresh processes)",
        "",
        f"Each process imports qpucm and runs {st['scenario']} for {st['steps']} steps; "
        "NUMBA_CACHE_DIR is a new empty folder for the cold one, the same folder for the "
        "warm one and the baseline (reference engine), which runs after an untimed "
        "reference process (the reference objects' own few kernels, linalg's products, "
        "then cached).",
        "",
        '| process | engine | wall (s) | ok | stderr said "compiling kernels" |',
        "|---|---|---|---|---|",
    ]
    for name in ("cold", "warm", "baseline"):
        p = st[name]
        ok = "yes" if p["ok"] else f"no: {p.get('error', '')}"
        lines.append(
            f"| {name} | {p['engine']} | {p['wall_s']:.2f} | {ok} | "
            f"{'yes' if p['compiling_notice'] else 'no'} |"
        )
    lines += ["", f"Warm minus baseline: {st['warm_minus_baseline_s']:+.2f} s.", ""]
    return lines
