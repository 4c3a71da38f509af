"""The figure of a run of several instruments (issue 27, item 7): the plan view of every tip
and path, each pair's clearance margin over time with the zero line, the collisions shaded;
read back from the figure's artists (their data, not pixels), on a synthetic record whose
series are known and on a short real run."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from qpucm.exceptions import ConfigError
from qpucm.geometry.paths_shapes import LinePath
from qpucm.instruments.record import MultiRunRecord, PairTrace
from qpucm.instruments.run import run_instruments
from qpucm.scenarios.instruments import load_multi_scenario
from qpucm.simulation.record import RunRecord
from qpucm.viz.instrument_plots import BOUND_GID, COLLISION_GID, plot_instruments

DT_S = 0.05
STEPS = {"left": 40, "right": 30}  # the right instrument ends first
CLEARANCE_M = 0.5e-3
#: Steps of the tool pair in collision: two episodes, the second one step long.
HIT_STEPS = (*range(5, 10), 20)


def _run(name: str, steps: int, x0: float) -> RunRecord:
    t = DT_S * np.arange(steps)
    s = np.linspace(0.0, 1.0, steps)
    tip = np.stack([np.full(steps, x0) + 1e-3 * s, 4e-3 * s - 2e-3, np.full(steps, -0.01)], -1)
    return RunRecord(
        f"synthetic/{name}", "qp", None, DT_S, "rcm", 0.0, 0.0, 0.0, True, "end of path",
        t_s=t, tip_world_m=tip,
    )  # fmt: skip


def _record() -> MultiRunRecord:
    """Two instruments and a tool pair whose margin dips below zero at :data:`HIT_STEPS`
    (and to -0.5 um, within the collision tolerance, at step 30), and two tool-obstacle
    pairs, one obstacle, that never collide."""
    runs = {
        "left": _run("left", STEPS["left"], -2e-3),
        "right": _run("right", STEPS["right"], 2e-3),
    }
    n = max(STEPS.values())
    margin = 1e-3 * np.ones(n)
    margin[list(HIT_STEPS)] = -0.2e-3
    margin[30] = -0.5e-6
    tools = PairTrace("left~right", "tools", "left", "right", CLEARANCE_M, margin + CLEARANCE_M,
                      np.zeros((n, 3)), np.zeros((n, 3)))  # fmt: skip
    near = np.column_stack([np.linspace(-1e-3, 1e-3, n), np.full(n, 3e-3), np.full(n, -0.01)])
    ball = PairTrace("left~ball", "obstacle", "left", "ball", 0.3e-3,
                     0.3e-3 + np.linspace(2e-3, 0.1e-3, n), np.zeros((n, 3)), near)  # fmt: skip
    far = PairTrace("right~ball", "obstacle", "right", "ball", 0.3e-3, np.full(n, 4e-3),
                    np.zeros((n, 3)), near + [1e-3, 0.0, 0.0])  # fmt: skip
    return MultiRunRecord("synthetic", "independent", runs, [tools, ball, far], True, "done")


def _paths() -> list[SimpleNamespace]:
    return [
        SimpleNamespace(path=LinePath([-2e-3, -2e-3, -0.01], [1.0, 4.0, 0.0], 4.1e-3)),
        SimpleNamespace(path=LinePath([2e-3, -2e-3, -0.01], [1.0, 4.0, 0.0], 4.1e-3)),
    ]


def _line(ax, label):
    found = [ln for ln in ax.get_lines() if ln.get_label() == label]
    assert len(found) == 1, [ln.get_label() for ln in ax.get_lines()]
    return found[0]


def _spans(ax, pair):
    return [p for p in ax.patches if p.get_gid() == f"{COLLISION_GID}:{pair}"]


@pytest.fixture(scope="module")
def figure():
    return plot_instruments(_record(), scenarios=_paths())


def test_the_plan_view_draws_every_tip_and_path_in_mm(figure):
    plan = figure.axes[0]
    rec, paths = _record(), _paths()
    for (name, run), given in zip(rec.runs.items(), paths, strict=True):
        tip = _line(plan, f"{name} tip")
        np.testing.assert_allclose(tip.get_xdata(), 1e3 * run.tip_world_m[:, 0])
        np.testing.assert_allclose(tip.get_ydata(), 1e3 * run.tip_world_m[:, 1])
        path = _line(plan, f"{name} path")
        ends = np.array([given.path.start(), given.path.point(given.path.length)])
        got = np.column_stack([path.get_xdata(), path.get_ydata()])[[0, -1]]
        np.testing.assert_allclose(got, 1e3 * ends[:, :2], atol=1e-9)
    near = _line(plan, "ball: nearest points")  # one legend entry an obstacle
    np.testing.assert_allclose(near.get_xdata(), 1e3 * rec.pairs[1].point_second_w[:, 0])
    other = _line(plan, "_ball: nearest points")
    np.testing.assert_allclose(other.get_xdata(), 1e3 * rec.pairs[2].point_second_w[:, 0])
    assert plan.get_xlabel() == "x (mm)" and plan.get_ylabel() == "y (mm)"


def test_each_pair_margin_is_a_line_in_mm_on_the_run_time_line(figure):
    ax = figure.axes[1]
    rec = _record()
    t = rec.runs["left"].t_s  # the longest instrument's
    for pair in rec.pairs:
        line = _line(ax, pair.name)
        np.testing.assert_allclose(line.get_xdata(), t)
        np.testing.assert_allclose(line.get_ydata(), 1e3 * (pair.distance_m - pair.clearance_m))
    bound = [ln for ln in ax.get_lines() if ln.get_gid() == BOUND_GID]
    assert len(bound) == 1 and list(bound[0].get_ydata()) == [0.0, 0.0]
    assert ax.get_ylabel() == "margin (mm)" and ax.get_xlabel() == "time (s)"


def test_each_collision_episode_is_shaded_over_its_steps(figure):
    """Steps 5..9 and 20 of the tool pair, each to the next step; -0.5 um is within the
    tolerance (not shaded); the obstacle pairs never collide."""
    ax = figure.axes[1]
    t = _record().runs["left"].t_s
    got = sorted((p.get_x(), p.get_x() + p.get_width()) for p in _spans(ax, "left~right"))
    want = [(t[5], t[9] + DT_S), (t[20], t[20] + DT_S)]
    np.testing.assert_allclose(got, want)
    assert _spans(ax, "left~ball") == [] and _spans(ax, "right~ball") == []


def test_the_png_is_written_and_no_pyplot_figure_is_left_open(tmp_path):
    import matplotlib.pyplot as plt

    before = plt.get_fignums()
    out = tmp_path / "runs.png"
    fig = plot_instruments(_record(), out, _paths())
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(fig.axes) == 2 and plt.get_fignums() == before


@pytest.mark.parametrize(
    ("change", "field"),
    [
        (lambda rec, paths: (rec, paths[:1]), "scenarios"),
        (lambda rec, paths: (_cut_pair(rec), paths), "record.pairs[0].distance_m"),
        (lambda rec, paths: (MultiRunRecord("empty", "coupled", {}), None), "record.runs"),
    ],
)
def test_bad_input_names_its_field(change, field):
    rec, paths = change(_record(), _paths())
    with pytest.raises(ConfigError) as err:
        plot_instruments(rec, scenarios=paths)
    assert err.value.field == field


def _cut_pair(rec: MultiRunRecord) -> MultiRunRecord:
    rec.pairs[0].distance_m = rec.pairs[0].distance_m[:-1]
    return rec


def test_a_real_run_draws_its_scenario_paths_and_its_collisions():
    """1.5 s of bimanual-curved, blind: the paths rebuilt from the record are the
    scenario's, and the spans cover exactly the steps below the clearance."""
    ms = load_multi_scenario("bimanual-curved", ["max_time_s=1.5"])
    rec = run_instruments(ms, "independent")
    rebuilt, given = plot_instruments(rec), plot_instruments(rec, scenarios=ms)
    for inst in ms.instruments:
        a = _line(rebuilt.axes[0], f"{inst.name} path")
        b = _line(given.axes[0], f"{inst.name} path")
        np.testing.assert_allclose(a.get_xydata(), b.get_xydata())
        np.testing.assert_allclose(a.get_xydata()[0], 1e3 * inst.scenario.path.start()[:2])
    pair = rec.pairs[0]
    steps = [p.get_width() / rec.runs["left"].dt_s for p in _spans(given.axes[1], pair.name)]
    assert rec.collisions() > 0
    assert round(sum(steps)) == rec.collisions() == int(np.sum(pair.margin_m < -1e-6))
