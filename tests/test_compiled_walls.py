"""The port, the canal and the direction cone on the compiled step (issue 25 item 2): each is
a plug-in with a second-order correction (:mod:`qpucm.kernels.ports`,
:mod:`qpucm.kernels.direction_cone`), which the reference step calls through the same
functions.

- Each built-in scenario with such a wall runs on the compiled engine (no fallback) and its
  commands equal the reference step's (the same functions in both: 1e-12 relative allowed,
  0 seen), with the same solves every step.
- Independently of both engines, the margins recorded at the reached poses are the walls'
  own, from the tool sampled at 20,001 points (``test_oracles.lateral_distances``) or, for
  the cone, from the straight tool's axis ``R e_y``.
- A plug-in whose correction is not finite stops the run, naming it, in both engines.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest
from test_oracles import lateral_distances

import qpucm
from qpucm.constraints.kernel import KernelConstraint
from qpucm.exceptions import ConfigError
from qpucm.report.bench_constraints import kernel_half_space
from qpucm.scenarios.runner import run_prepared

WALLS = ["ucm-two-walls", "ucm-canal", "ucm-cone"]
#: Agreement of a recorded margin with the oracle's, m (rad for the cone): both are exact
#: distances (angles) in doubles from the same pose (see test_oracles.LATERAL_TOL_M).
MARGIN_TOL = 1e-12


def _prepared(name: str, engine: str, constraints: tuple[object, ...] = ()):  # type: ignore[no-untyped-def]
    sc = qpucm.load_scenario(name, [f"qp.engine={engine}"])
    ctrl, drive = qpucm.prepare(sc, "qp", constraints=constraints)  # type: ignore[arg-type]
    return sc, ctrl, drive


@pytest.mark.parametrize("name", WALLS)
def test_each_wall_runs_on_the_compiled_step_and_commands_what_the_reference_does(name):
    sc, ref, d_ref = _prepared(name, "reference")
    _, fast, d_fast = _prepared(name, "compiled")
    assert fast.engine == "compiled" and ref.engine == "reference"  # type: ignore[attr-defined]
    worst, steps = 0.0, 0
    for _ in range(int(sc.max_time / sc.dt)):
        a, b = ref.step(d_ref.q), fast.step(d_fast.q)
        assert (a.stop, a.done, a.reason, a.solves) == (b.stop, b.done, b.reason, b.solves)
        if a.stop or a.done:
            break
        scale = max(float(np.max(np.abs(a.qdot))), 1e-300)
        worst = max(worst, float(np.max(np.abs(a.qdot - b.qdot))) / scale)
        d_ref.command(a.qdot, sc.dt)
        d_fast.command(b.qdot, sc.dt)
        steps += 1
    assert a.done, f"{name} did not reach the end of its path: {a.reason}"
    assert steps > 100
    assert worst <= 1e-12
    print(f"FIGURE {name}: {steps} steps, worst relative |qdot| difference {worst:.3g}")


def _compiled_run(name: str):  # type: ignore[no-untyped-def]
    sc, ctrl, drive = _prepared(name, "compiled")
    assert ctrl.engine == "compiled"  # type: ignore[attr-defined]
    walls = {c.name: c for c in ctrl.extra_constraints}  # type: ignore[attr-defined]
    return sc, walls, run_prepared(sc, ctrl, drive)


def test_the_recorded_port_margin_is_the_sampled_tools():
    sc, walls, rec = _compiled_run("ucm-two-walls")
    port = walls["membrane"]
    oracle = port.d_max - lateral_distances(sc.tool, rec.pose, port.incision.centre)
    recorded = rec.margin_series("membrane")
    assert rec.completed and len(recorded) > 100
    assert np.max(np.abs(recorded - oracle)) <= MARGIN_TOL
    assert float(np.min(recorded)) >= -1e-9  # held: the wall's true margin, at every pose
    print(f"FIGURE membrane: least margin {1e3 * np.min(recorded):.4f} mm")


def test_the_recorded_canal_margin_is_the_worst_sampled_station():
    sc, walls, rec = _compiled_run("ucm-canal")
    canal = walls["canal"]
    gaps = [
        port.d_max - lateral_distances(sc.tool, rec.pose, port.incision.centre)
        for port in canal.ports
    ]
    oracle = np.min(np.array(gaps), axis=0)
    recorded = rec.margin_series("canal")
    assert rec.completed and len(recorded) > 100
    assert np.max(np.abs(recorded - oracle)) <= MARGIN_TOL
    assert float(np.min(recorded)) >= -1e-9


def test_the_recorded_cone_margin_is_the_straight_tools_axis_angle():
    sc, walls, rec = _compiled_run("ucm-cone")
    cone = walls["cone"]
    axis = np.asarray(rec.pose)[:, :3, 1]  # a straight tool runs along R_e's +y
    cosine = np.clip(axis @ cone.incision.normal, -1.0, 1.0)
    oracle = cone.alpha - np.arccos(cosine)
    recorded = rec.margin_series("cone")
    assert rec.completed and len(recorded) > 100
    assert np.max(np.abs(recorded - oracle)) <= MARGIN_TOL
    assert float(np.min(recorded)) >= -1e-9
    print(f"FIGURE cone: least margin {math.degrees(np.min(recorded)):.4f} deg")


# -- a plug-in's correction -------------------------------------------------------------


@numba.njit
def _nan_correction(R, p, J, q, dt, params, M, v, Rn, pn, x, out):  # type: ignore[no-untyped-def]
    out[:] = math.nan


def _with_bad_correction(z0: float, tip: np.ndarray) -> KernelConstraint:
    good = kernel_half_space(z0, tip)
    return KernelConstraint(
        "bad-fix", "ineq", 1, good._rows, good._margin, good.params, correct=_nan_correction
    )


@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_a_correction_that_is_not_finite_stops_the_run_naming_the_constraint(engine):
    sc = qpucm.load_scenario("ucm-two-walls", [f"qp.engine={engine}"])
    bad = _with_bad_correction(float(sc.incision.centre[2]) - 0.2, sc.tool.tip)
    ctrl, drive = qpucm.prepare(sc, "qp", constraints=[bad])
    assert ctrl.engine == engine  # type: ignore[attr-defined]
    rec = ctrl.step(drive.q)
    assert rec.stop
    assert "'bad-fix'" in rec.reason and "nan" in rec.reason, rec.reason


def test_a_plug_in_without_a_correction_asks_for_no_rounds():
    plain = kernel_half_space(0.0, np.zeros(3))
    assert not plain.corrects and not hasattr(plain, "corrected")
    fixed = _with_bad_correction(0.0, np.zeros(3))
    assert fixed.corrects and callable(fixed.corrected)  # type: ignore[attr-defined]


def test_a_correction_that_is_not_a_function_is_refused():
    good = kernel_half_space(0.0, np.zeros(3))
    with pytest.raises(ConfigError, match="KernelConstraint.correct"):
        KernelConstraint("x", "ineq", 1, good._rows, good._margin, correct=3)  # type: ignore[arg-type]


# -- qpucm bench's rows of the walls ----------------------------------------------------


def test_the_bench_rows_of_the_walls_say_their_engine_and_ratio_to_the_default_step():
    from qpucm.report.bench import walls_rows
    from qpucm.report.bench_report import ratios, render_markdown
    from qpucm.report.bench_rows import Budget

    rows = walls_rows(Budget(window=20, cap_s=60.0, warmup=1), chunk=7)
    assert [r["scenario"] for r in rows] == ["ucm-word-6.3", *WALLS, *["ucm-word-6.3"] * 2]
    assert [r["engine_used"] for r in rows] == ["compiled"] * 6
    assert [r["variant"] for r in rows[-2:]] == ["lexicographic", "damper"]
    assert all(r["steps"] == 20 and r["failures"] == 0 for r in rows)
    out = {"machine": "m", "quick": True, "window_steps": 20, "cap_s": 60.0,
           "warmup_steps": 1, "interleave": "in turns", "per_step": [], "scaling": [],
           "wall_6000_steps": [], "pink": [], "walls": rows}  # fmt: skip
    out["ratios"] = ratios(out)
    figs = out["ratios"]["walls"]
    base = rows[0]["step_us"]["median"]
    for r in rows[1:]:
        got = figs[r["scenario"] + (f" ({r['variant']})" if r["variant"] else "")]
        assert got["over_default"] == pytest.approx(r["step_us"]["median"] / base)
        assert got["engine_used"] == "compiled"
    said = [t for t in out["ratios"]["targets"] if "default step" in t["target"]]
    assert len(said) == 5 and all(t["met"] in (True, False) for t in said)
    assert "## Walls, canal, cone" in render_markdown(out)


@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_a_port_the_tool_is_not_through_stops_the_run_with_its_precondition(engine):
    from qpucm.constraints.port import UCMPort

    sc = qpucm.load_scenario("ucm-word-6.3", [f"qp.engine={engine}"])
    inc = sc.incision
    beyond = UCMPort.at(inc.centre + 0.2 * inc.normal, inc.normal, 2e-3, "deep")
    ctrl, drive = qpucm.prepare(sc, "qp", constraints=[beyond], valid_start=False)
    assert ctrl.engine == engine  # type: ignore[attr-defined]
    rec = ctrl.step(drive.q)
    assert rec.stop and rec.reason.startswith("tool not through deep:"), rec.reason
    assert rec.reason.endswith("at step 0")


def test_the_readmes_walls_figures_are_the_committed_benchs():
    """README's ratios of the walls, the lexicographic and the damper word to the default
    step are those of ``benchmarks/results/bench_open_walls.json``, to the digit printed."""
    import json
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    text = " ".join((root / "README.md").read_text("utf-8").split())
    figs = json.loads((root / "benchmarks/results/bench_open_walls.json").read_text("utf-8"))
    ratios = {k: v["over_default"] for k, v in figs["ratios"]["walls"].items()}
    walls = [ratios[name] for name in WALLS]
    got = re.search(r"at ([\d.]+)-([\d.]+)x the ideal robot's default step", text)
    assert got, "the README's walls figure is missing"
    assert (got[1], got[2]) == (f"{min(walls):.1f}", f"{max(walls):.1f}")
    for variant in ("lexicographic", "damper"):
        said = re.search(rf"the {variant} word at ([\d.]+)x", text)
        assert said and said[1] == f"{ratios[f'ucm-word-6.3 ({variant})']:.1f}", variant
