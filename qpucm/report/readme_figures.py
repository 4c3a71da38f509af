"""README.md's Results figures and ``benchmarks/results/paper_vs_qpucm.md``, generated from
the committed results (see :mod:`qpucm.report.figures_data` for the files read).

README.md holds the generated text between marker comments, ``<!-- figures:NAME:begin -->``
and ``<!-- figures:NAME:end -->`` for NAME in :data:`BLOCKS`; the rest of the file is left
as it is. ``paper_vs_qpucm.md`` is generated whole (:mod:`qpucm.report.paper_vs`).

    python -m qpucm.report.readme_figures           # rewrite the blocks and paper_vs_qpucm.md
    python -m qpucm.report.readme_figures --check   # exit 1 and print a diff if they differ
"""

from __future__ import annotations

import argparse
import difflib
import re
import sys
from pathlib import Path

from qpucm.io import atomic_write_text
from qpucm.report.figures_data import (
    FiguresError,
    Results,
    Run,
    count,
    lam_text,
    margin_of,
    pct,
    plural,
    repo_root,
    sci,
    secs,
    sig,
    span,
    trend,
    um,
    upto,
    us,
)
from qpucm.report.paper_vs import PAPER_VS, render_paper_vs

README = Path("README.md")
HELIX, WORD = "rcm-helix-6.2", "ucm-word-6.3"
PAPER, PRINTED, QP = "paper", "paper printed", "qp"
ROBOT_NAMES = {"ideal": "the ideal robot", "spacefab": "the hexapod", "panda": "the Panda"}
SCENE_NOTES = {"ucm-spiral-curved-7.3": "with the curved tool and UCM"}
_TURN = re.compile(r"(\d+) steps each turn")


def _lams(runs: list) -> str:
    return " / ".join(lam_text(r.lam) for r in runs)


def _per_lam(values: list[str], unit: str, lams: str) -> str:
    """``a / b / c mm for λ = 0.1 / 1 / 10``, or ``a mm for every λ (...)`` when all alike."""
    if len(set(values)) == 1:
        return f"{values[0]} {unit} for every λ ({lams})"
    return f"{' / '.join(values)} {unit} for λ = {lams}"


# --- accuracy -------------------------------------------------------------------------


def _helix_row(res: Results) -> str:
    paper = res.by_lam(HELIX, PAPER)
    qp = res.by_lam(HELIX, QP)
    head = res.one(HELIX, PAPER)
    means = [r.stat("rcm_angle_deg", "mean") for r in paper]
    floor = res.helix_floor_mm(HELIX)
    left = (
        f"RCM angle mean {sci(head.stat('rcm_angle_deg', 'mean'))} deg ({trend(means)} "
        f"{' → '.join(sci(x) for x in means)} with λ = {' → '.join(lam_text(r.lam) for r in paper)}"
        f"); PF median {um(head.stat('pf_error_mm', 'median'))} µm, the first-order floor "
        f"κ v² Te / 2\\|β\\| = {um(floor)} µm"
    )
    lat = [sci(r.stat("lateral_mm", "max")) for r in qp]
    right = (
        f"lateral max {_per_lam(lat, 'mm', _lams(qp))}; PF "
        f"{um(res.one(HELIX, QP).stat('pf_error_mm', 'median'))} µm (lower with "
        "`qp.feedforward`: `tests/test_qp_controller.py`)"
    )
    return f"| {HELIX}, λ = {lam_text(head.lam)} | {left} | {right} |"


def _word_row(res: Results) -> str:
    paper = res.by_lam(WORD, PAPER)
    medians = [sig(r.stat("lateral_mm", "median")) for r in paper]
    left = (
        f"lateral median {' / '.join(medians)} mm for λ = {_lams(paper)}, "
        f"{upto(max(r.ucm for r in paper), 'step', ' past d_max')}"
    )
    qp_all = res.need(res.select(WORD, res.qp_labels()), f"{WORD} qp")
    n = max(r.ucm for r in qp_all)
    steps = (
        "0 steps past d_max for every λ and UCM form"
        if n == 0
        else (f"up to {count(n)} steps past d_max over the λ's and UCM forms")
    )
    qp, base = res.one(WORD, QP), res.one(WORD, PAPER)
    right = (
        f"{steps}; PF median {um(qp.stat('pf_error_mm', 'median'))} µm against the baseline's "
        f"{um(base.stat('pf_error_mm', 'median'))} µm (λ = {lam_text(qp.lam)})"
    )
    return f"| {WORD} | {left} | {right} |"


def hexapod_scenarios(res: Results) -> list[str]:
    return [s for s in res.scenarios() if res.robot_of(s) == "spacefab"]


def _hexapod_row(res: Results) -> str:
    names = hexapod_scenarios(res)
    paper = res.need(res.select(names, [PAPER]), "the hexapod's paper runs")
    limits = [r.limits for r in paper]
    rcm = [s for s in names if res.is_rcm(s)]
    ucm = [s for s in names if not res.is_rcm(s)]
    parts = []
    if min(limits) > 0:
        parts.append(
            f"drives the actuators into their speed limits: {span(limits, count)} limit "
            "events a run"
        )
    else:
        parts.append(f"{span(limits, count)} limit events a run")
    if rcm:
        lat = max(r.stat("lateral_mm", "max") for r in paper if r.scenario in rcm)
        parts.append(f"RCM {'lost' if lat > 1e-3 else 'held'} (lateral up to {sig(lat, 2)} mm)")
    if ucm:
        viol = [r.ucm for r in paper if r.scenario in ucm]
        parts.append(f"UCM {span(viol, count)} steps past d_max")
    qp = res.need(res.select(names, res.qp_labels()), "the hexapod's QP runs")
    right = [
        f"{upto(max(r.limits for r in qp), 'limit violation')}",
        f"{upto(max(r.ucm for r in qp), 'UCM violation')}",
    ]
    if rcm:
        lat = max(r.stat("lateral_mm", "max") for r in qp if r.scenario in rcm)
        right.append(f"RCM within {sci(lat)} mm")
    done = sum(r.completed for r in qp)
    tail = "every run to the end of its path" if done == len(qp) else f"{done} of {len(qp)} runs"
    return (
        f"| Sec. 7 on the hexapod ({', '.join(names)}) | {', '.join(parts)} | "
        f"{', '.join(right)}, on every scenario, λ and UCM form ({tail}) |"
    )


def _stress_row(res: Results) -> str:
    variants = res.variants()
    paper = res.need(res.select(labels=[PAPER], variant=None), "the paper's runs")
    paper = [r for r in paper if r.variant]
    qp = [r for r in res.select(labels=res.qp_labels(), variant=None) if r.variant]
    res.need(paper, "the paper's stress variants")
    res.need(qp, "the QP's stress variants")
    n = max(r.ucm for r in qp)
    right = upto(n, "step", " past d_max")
    if n:
        worst = [r.where for r in qp if r.ucm == n]
        right += f" ({'; '.join(worst)})"
    margins = {m for r in qp if (m := margin_of(r)) is not None}
    if margins:
        right += f", with a {span(margins, sig)} mm margin under the camera"
    stopped = [r for r in qp if not r.completed]
    if stopped:
        where = sorted({r.variant for r in stopped})
        why = " or ".join(dict.fromkeys(_stop_cause(str(r.m.get("reason", ""))) for r in stopped))
        right += (
            f"; {len(stopped)} of its {len(qp)} runs stop before the end "
            f"({', '.join(where)}: {why})"
        )
    return (
        f"| stress variants ({', '.join(variants)}) | "
        f"{upto(max(r.ucm for r in paper), 'step', ' past d_max')} | {right} |"
    )


def _stop_cause(reason: str) -> str:
    """A stopped run's reason, in a few words."""
    if "breached" in reason:
        return "a monitor breach"
    if "infeasible" in reason.lower():
        return "an infeasible QP"
    if "no progress" in reason:
        return "no progress"
    if "time limit" in reason:
        return "the time limit"
    return reason.split(":")[0] or "a stop"


def _printed_text(res: Results) -> str:
    helix, word = res.one(HELIX, PRINTED), res.one(WORD, PRINTED)
    hm, wm = helix.m, word.m
    entry = float((res.spec(HELIX).get("path") or {}).get("entry_mm", float("nan")))
    if helix.completed:
        first = f"completes the helix ({pct(hm['path_progress'])} of the path)"
    else:
        at = "at the helix's entrance" if abs(hm["stall_s_mm"] - entry) < 0.5 else "on the helix"
        first = (
            f"stalls {at} ({pct(hm['path_progress'])} of the path, s = {hm['stall_s_mm']:.1f} mm)"
        )
    d_min, d_max, d_cri = (float(x) for x in wm["d_bounds_mm"])
    med = word.stat("lateral_mm", "median")
    if med > d_cri:
        where = "past d_cri"
    elif med > d_max:
        where = "between d_max and d_cri"
    else:
        where = "within d_max"
    how = (
        f"stalls at {pct(wm['path_progress'])} of the path"
        if not word.completed
        else "completes the path"
    )
    second = (
        f"on the word it holds the tool {where} (lateral median {sig(med)} mm; d_max "
        f"{sig(d_max)}, d_cri {sig(d_cri)} mm), {count(word.ucm)} "
        f"{plural(word.ucm, 'step')} past d_max, and {how}"
    )
    return f"The `printed` hierarchy (eqs. 46-49 as printed) {first}; {second}."


def accuracy_block(res: Results) -> str:
    lines = [
        f"**Accuracy** (`qpucm compare`, {res.n_runs} runs in {res.compare_wall} s; inside "
        "phase; from `benchmarks/results/compare/metrics.json`):",
        "",
        "| scenario | paper's controller (ours) | QP |",
        "|---|---|---|",
        _helix_row(res),
        _word_row(res),
        _hexapod_row(res),
        _stress_row(res),
        "",
        _printed_text(res),
    ]
    return "\n".join(lines)


# --- speed ----------------------------------------------------------------------------


def _cpu(machine: str) -> str:
    m = re.search(r"CPU (.+?) \((\d+) cores\)", machine)
    return f"{m[2]}-core {m[1]}" if m else machine


def _medians(res: Results, robot: str, engine: str | None, solver: str | None) -> str:
    return span((r["step_us"]["median"] for r in res.per_step(robot, engine, solver)), us, "-")


def speed_block(res: Results) -> str:
    b = res.bench
    robots = res.bench_robots()
    fast = {rb: res.per_step(rb, "compiled", "daqp") for rb in robots}
    hexa = fast["spacefab"][0] if "spacefab" in fast else None
    where = []
    for rb in robots:
        text = f"{_medians(res, rb, 'compiled', 'daqp')} µs on {ROBOT_NAMES.get(rb, rb)}"
        if rb == "spacefab" and hexa is not None:
            note = SCENE_NOTES.get(hexa["scenario"], f"on {hexa['scenario']}")
            turns = hexa["turn_medians_us"]
            each = _TURN.search(str(b.get("interleave", "")))
            of = f" of {each[1]} steps" if each else ""
            text += (
                f" {note} (the medians of its {len(turns)} turns{of} in that run: "
                f"{span(turns, us, '-')} µs)"
            )
        where.append(text)
    ref = ", ".join(_medians(res, rb, "reference", "daqp") for rb in robots)
    paper = ", ".join(_medians(res, rb, None, None) for rb in robots)
    rows = [r for rb in robots for r in fast[rb]]
    shares = [r["solve_share"] for r in rows]
    solves = span((r["solves"] for r in rows), lambda x: f"{x:g}", "-")
    iters = span((r["iterations_total"] / r["solves"] for r in rows), lambda x: f"{x:g}", "-")
    it_word = "iteration" if iters == "1" else "iterations"
    pink = {p["name"]: p for p in b["pink"]}
    pink_ref = next(p for n, p in pink.items() if n.startswith("pink"))
    pink_qp = next(p for n, p in pink.items() if "compiled" in n)
    ratios = b["ratios"]
    wall = next(r for r in b["wall_6000_steps"] if r.get("engine") == "compiled")
    osqp = [s["qpsolvers_over_native"]["osqp (reference)"] for s in ratios["per_scene"].values()]
    st = b["startup"]
    extra = st["warm_minus_baseline_s"]
    missed = [t for t in _targets(ratios["targets"], res.instrument_targets) if not t["met"]]
    outside = [r["wall_s"] / r["steps"] * 1e6 - r["step_us"]["median"] for r in rows]
    parts = "; ".join(
        f"{ROBOT_NAMES.get(r['robot'], r['robot'])} ({r['scenario']}) "
        f"{us(r['solve_us'])} / {us(r['geometry_us'])} / {us(r['build_us'])}"
        for r in rows
    )
    lines = [
        f"**Speed** (`qpucm bench`, whole runs, every step timed, medians of the same run on "
        f"a {_cpu(b['machine'])}; from `benchmarks/results/bench.json`): the compiled QP step "
        f"with DAQP takes {', '.join(where)} (the reference step: {ref} µs; the paper's "
        f"controller: {paper} µs). A usual compiled step is one kernel call (two on the "
        "Panda, whose Pinocchio kinematics is Python's), which calls DAQP's C solver directly "
        "and counts the step in the progress watch, so DAQP is "
        f"{span((100 * s for s in shares), lambda x: f'{x:.0f}', '-')} % of the step ({solves} "
        f"solves a step, {iters} {it_word} each). Both engines take the QP's matrix products "
        "in the same loops (`qpucm.kernels.linalg`), not BLAS: the same floats (exactly (==), "
        "`tests/test_linalg_products.py`). On the "
        f"same Panda loop pink.solve_ik takes {us(pink_ref['step_us']['median'])} µs and the "
        f"compiled QP {us(pink_qp['step_us']['median'])} µs "
        f"({ratios['pink_over_qp_panda']['compiled']:.1f}×); a {count(wall['steps'])}-step "
        f"run of {wall['scenario']} takes {secs(wall['wall_s'])} s. Native OSQP is "
        f"{span(osqp, lambda x: f'{x:.1f}', '-')}× faster than through qpsolvers. A fresh "
        f"process (an empty kernel cache) runs {st['cold']['steps']} steps of {st['scenario']} "
        f"on the compiled engine in {secs(st['cold']['wall_s'])} s, compiling the kernels; a "
        f"later process with the compiled engine runs them in {secs(st['warm']['wall_s'])} s, "
        f"{secs(abs(extra))} s {'more' if extra >= 0 else 'less'} than one with the reference "
        "engine (both load cached kernels).",
        "Missed targets, as measured: "
        + (
            " ".join(f"({i}) {_target(t)}." for i, t in enumerate(missed, 1)) if missed else "none."
        )  # fmt: skip
        + " The compiled step's parts (medians, µs: solve / geometry / build): "
        + parts
        + "; the simulator's loop outside the controller's step adds about "
        + span(outside, lambda x: f"{x:.0f}", "-")
        + " µs a step (a row's wall over its steps, less its step median; "
        "`benchmarks/results/bench.md` has the rest).",
    ]
    return "\n".join(lines)


def _targets(bench: list[dict], instruments: list[dict]) -> list[dict]:
    """bench.json's targets, each of issue 27's (several instruments, a mesh) replaced by
    its figure in bench_instruments.json when that file holds it (its own bench, re-run
    without the whole one), marked with its source."""
    own = {_kind(t): {**t, "source": "benchmarks/results/bench_instruments.json"}
           for t in instruments}  # fmt: skip
    return [own.get(_kind(t), t) for t in bench]


def _kind(t: dict) -> str:
    return str(t["target"]).split(":")[0]


def _target(t: dict) -> str:
    text = str(t["text"]).removeprefix("NOT met: ")
    text = text.replace("<=", "≤").replace(">=", "≥").replace(" us", " µs")
    name = str(t["target"]).replace("(us)", "(µs)")
    source = f" (`{t['source']}`)" if t.get("source") else ""
    return f"{name}: {text}{source}"


# --- robustness -----------------------------------------------------------------------


def _camera(run: Run) -> str:
    """``0.05 mm at 20 Hz`` from a run's ``sensing=`` override, or ``""``."""
    for o in run.overrides:
        noise = re.search(r"noise_position_mm:\s*([\d.eE+-]+)", o)
        rate = re.search(r"rate_hz:\s*([\d.eE+-]+)", o)
        if o.startswith("sensing=") and noise and rate:
            return f"{sig(float(noise[1]))} mm at {sig(float(rate[1]))} Hz"
    return ""


def robustness_block(res: Results) -> str:
    camera = [
        r
        for r in res.select(labels=res.qp_labels(), variant=None)
        if margin_of(r) is not None and not res.is_rcm(r.scenario)
    ]
    res.need(camera, "the QP under the camera")
    noise = " / ".join(sorted({_camera(r) for r in camera} - {""})) or "the camera's"
    variants = ", ".join(f"`{v}`" for v in sorted({r.variant for r in camera}))
    clean = [s for s in dict.fromkeys(r.scenario for r in camera)
             if not any(r.ucm for r in camera if r.scenario == s)]  # fmt: skip
    noisy = [r for r in camera if r.ucm]
    text = (
        f"From the compare report: with camera noise of {noise} (the "
        f"{variants} variant) the QP with a "
        f"{span({margin_of(r) or 0.0 for r in camera}, sig)} mm margin has 0 UCM violations, "
        f"measured on the true pose, on {', '.join(clean) or 'no scenario'}, for each of its "
        f"UCM forms ({', '.join(dict.fromkeys(r.label for r in camera))})"
    )
    if noisy:
        text += "; " + "; ".join(
            f"{count(r.ucm)} {plural(r.ucm, 'step')} past d_max on {r.scenario} ({r.label})"
            for r in noisy
        )
    return text + "."


# --- the files ------------------------------------------------------------------------

BLOCKS = {"accuracy": accuracy_block, "speed": speed_block, "robustness": robustness_block}


WIDTH = 92  # README's prose lines
_LINE_START = re.compile(r"^(\d+[.)]|[-+*]|#+|>|\|)$")  # would start a list, heading...
_UNIT = re.compile(r"^(µs|µm|mm|s|%|deg|Hz)\W*$")  # stays with its figure


def wrap(text: str, width: int = WIDTH) -> str:
    """Prose lines of ``text`` wrapped at ``width`` (table rows and blank lines kept); a word
    that would open a Markdown list, heading, quote or table at a line's start stays on
    the line before."""
    out: list[str] = []
    for line in text.split("\n"):
        if not line or line.startswith("|"):
            out.append(line)
            continue
        cur = ""
        for word in line.split(" "):
            if (
                cur
                and len(cur) + 1 + len(word) > width
                and not _LINE_START.match(word)
                and not _UNIT.match(word)
            ):
                out.append(cur)
                cur = word
            else:
                cur = f"{cur} {word}" if cur else word
        out.append(cur)
    return "\n".join(out)


def _marker(name: str, end: str) -> str:
    return f"<!-- figures:{name}:{end} -->"


def fill_readme(text: str, res: Results) -> str:
    """``text`` with every block of :data:`BLOCKS` regenerated (each must be present)."""
    for name, render in BLOCKS.items():
        begin, end = _marker(name, "begin"), _marker(name, "end")
        pattern = re.compile(re.escape(begin) + r"\n.*?\n" + re.escape(end), re.S)
        found = list(pattern.finditer(text))
        if len(found) != 1:
            raise FiguresError(f"README.md: need exactly one {begin} ... {end} block")
        block = f"{begin}\n{wrap(render(res))}\n{end}"
        text = text[: found[0].start()] + block + text[found[0].end() :]
    return text


def expected(root: Path) -> dict[Path, tuple[str, str]]:
    """``{file: (committed text, generated text)}`` of the generated files under ``root``."""
    res = Results(root)
    readme = (root / README).read_text("utf-8")
    paper_vs = root / PAPER_VS
    old = paper_vs.read_text("utf-8") if paper_vs.is_file() else ""
    return {
        root / README: (readme, fill_readme(readme, res)),
        paper_vs: (old, render_paper_vs(res)),
    }


def check(root: Path) -> list[str]:
    """The unified diffs of the files whose committed text is not the generated one."""
    diffs = []
    for path, (old, new) in expected(root).items():
        if old != new:
            diffs.append(
                "".join(
                    difflib.unified_diff(
                        old.splitlines(True),
                        new.splitlines(True),
                        f"{path} (committed)",
                        f"{path} (from the results)",
                    )
                )
            )
    return diffs


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m qpucm.report.readme_figures", description=__doc__)
    ap.add_argument("--check", action="store_true", help="exit 1 with a diff if out of date")
    ap.add_argument("--root", type=Path, default=None, help="repository folder")
    args = ap.parse_args(argv)
    root = args.root or repo_root()
    try:
        if args.check:
            diffs = check(root)
            for d in diffs:
                print(d)
            if diffs:
                print("out of date: run python -m qpucm.report.readme_figures", file=sys.stderr)
            return 1 if diffs else 0
        for path, (old, new) in expected(root).items():
            if old != new:
                atomic_write_text(path, new)
                print(f"wrote {path}")
    except FiguresError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
