"""Margins for everyone (issue 26, item 5): every hard constraint's true margin is recorded
at every step (the step record, the run record, ``--save``, ``--json``), drawn (the plots,
the replay, the scene), and a stall names the constraint that held the tool."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

import qpucm
from qpucm.cli import main
from qpucm.controllers.margins import MarginKeys, unique_names
from qpucm.controllers.progress import ProgressWatch
from qpucm.exceptions import ConfigError
from qpucm.scenarios.runner import run_prepared
from qpucm.simulation import RunRecord
from qpucm.tasks.geometry import point_velocity_matrix
from qpucm.viz.drawings import Plane, Sphere
from qpucm.viz.plots import errors_figure
from qpucm.viz.replay import build_replay, replay_html
from qpucm.viz.scene import Scene, SceneParts

#: The word scenario's path goes down from O_r to 13 mm deep along world -z, then writes.
FLOOR_DEEP_M = -13.5e-3  # below the word: never blocks it
FLOOR_BLOCKING_M = -12e-3  # above the word: the tip cannot get down to it
ENGINES = ("reference", "compiled")


class Floor:
    """A user's half-space: the tool tip stays on the side of the plane through ``point``
    (world, m) that ``normal`` points to. Its margin is the tip's signed height above the
    plane, m."""

    def __init__(self, point: list[float], normal: list[float], cushion: float = 1e-6) -> None:
        self.p = np.asarray(point, float)
        self.n = np.asarray(normal, float) / np.linalg.norm(normal)
        self.name, self.cushion = "floor", cushion  # the rows keep the cushion in hand, m

    def _height(self, state: qpucm.State) -> tuple[float, np.ndarray]:
        inst = state.main
        tip_rate = inst.pose.R @ point_velocity_matrix(inst.tool.tip) @ inst.J  # world
        return float(self.n @ (inst.pose.act(inst.tool.tip) - self.p)), self.n @ tip_rate

    def rows(self, state: qpucm.State) -> qpucm.Rows:
        h, rate = self._height(state)  # h + dt rate x >= cushion, in mm
        M = -1e3 * state.dt * state.widen(rate[None, :])
        return qpucm.Rows("ineq", M, np.array([1e3 * (h - self.cushion)]), name=self.name)

    def margin(self, state: qpucm.State) -> qpucm.Margin:
        h, _ = self._height(state)
        return qpucm.Margin(self.name, "tip height", h, 0.0, h, "m", "plane")

    def drawing(self) -> Plane:
        return Plane(self.p, self.n, size=0.02)


def _run(
    floor_z: float,
    max_time_s: float,
    controller: str = "qp",
    cushion: float = 1e-6,
    solver: str | None = None,
    engine: str = "auto",
) -> tuple:
    """(scenario, constraint, the step records, the run record) of the word scenario with a
    floor at ``floor_z`` (m)."""
    sc = qpucm.load_scenario("ucm-word-6.3", [f"max_time_s={max_time_s}", f"qp.engine={engine}"])
    floor = Floor([0.0, 0.0, floor_z], [0.0, 0.0, 1.0], cushion)
    ctrl, drive = qpucm.prepare(sc, controller, solver, constraints=[floor])
    steps = []
    step = ctrl.step

    def recorded(q: np.ndarray, pose: object = None) -> qpucm.StepRecord:
        rec = step(q, pose)
        steps.append(rec)
        return rec

    ctrl.step = recorded  # type: ignore[method-assign]
    return sc, floor, steps, run_prepared(sc, ctrl, drive)


@pytest.fixture(scope="module")
def deep() -> tuple:
    return _run(FLOOR_DEEP_M, 3.0)


def _height_from_poses(record: RunRecord, tool_tip: np.ndarray, z: float) -> np.ndarray:
    """The tip's height above the plane z (m) at every recorded pose, computed afresh."""
    R, p = record.pose[:, :3, :3], record.pose[:, :3, 3]
    return (R @ tool_tip + p)[:, 2] - z


def test_every_step_records_every_constraints_margin(deep):
    sc, _floor, steps, record = deep
    assert record.margin_names == ["ucm", "floor"] and record.margin_units == ["m", "m"]
    assert len(steps) == record.steps > 100
    assert all(set(s.margins) == {"ucm", "floor"} for s in steps)
    height = _height_from_poses(record, sc.tool.tip, FLOOR_DEEP_M)
    floor = record.margin_series("floor")
    np.testing.assert_allclose(floor, height, rtol=0, atol=1e-12)
    np.testing.assert_allclose([s.margins["floor"] for s in steps], height, rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        record.margin_series("ucm"), record.d_max_m - record.lateral_m, rtol=0, atol=1e-12
    )
    assert np.ptp(floor) > 1e-3  # it moved: a constant would not test the recording
    with pytest.raises(ConfigError, match="no constraint 'organ'.*ucm, floor"):
        record.margin_series("organ")


def test_margins_survive_save_and_load(deep, tmp_path):
    *_, record = deep
    back = RunRecord.load(record.save(tmp_path / "run.npz"))
    assert back.margin_names == record.margin_names
    assert back.margin_units == record.margin_units
    np.testing.assert_array_equal(back.constraint_margins, record.constraint_margins)
    assert back.metrics() == record.metrics()


def test_json_gives_each_constraints_minimum_in_mm(deep):
    *_, record = deep
    margins = json.loads(json.dumps(record.metrics()))["margins"]
    final = record.meta["final_pose"]["margins"]
    for name in ("ucm", "floor"):
        series = np.append(record.margin_series(name), final[name])
        assert margins[name]["min_mm"] == pytest.approx(1e3 * series.min(), abs=1e-12)
        assert margins[name]["step"] == int(np.argmin(series))


def test_cli_json_and_save_hold_a_scenario_constraints_margins(tmp_path, capsys):
    saved = tmp_path / "walls.npz"
    code = main(["run", "ucm-two-walls", "--quiet", "--set", "max_time_s=1", "--json", "-",
                 "--save", str(saved)])  # fmt: skip
    metrics = json.loads(capsys.readouterr().out)
    assert code in (0, 1)
    record = RunRecord.load(saved)
    assert "membrane" in record.margin_names and "membrane" in metrics["margins"]
    k = record.margin_names.index("membrane")
    low = np.nanmin(record.constraint_margins[:, k])
    assert metrics["margins"]["membrane"]["min_mm"] <= 1e3 * low + 1e-12
    assert metrics["margins"]["membrane"]["min_mm"] > 0.0


def test_the_errors_figure_has_a_margins_panel(deep):
    *_, record = deep
    fig = errors_figure(record)
    panel = [ax for ax in fig.axes if ax.get_title().startswith("constraint margins")]
    assert len(panel) == 1
    labels = [line.get_label() for line in panel[0].get_lines()]
    assert "floor (mm)" in labels and "ucm (mm)" in labels
    floor = next(line for line in panel[0].get_lines() if line.get_label() == "floor (mm)")
    np.testing.assert_allclose(floor.get_ydata(), 1e3 * record.margin_series("floor"))


def test_the_replay_charts_the_margins_and_draws_the_floor(deep):
    sc, floor, _steps, record = deep
    page = replay_html(record, sc, constraints=[floor])
    found = re.search(r'<script type="application/json" id="qpucm-margins">(.*?)</script>', page)
    assert found and 'id="qpucm-margin-chart"' in page and "floor min" in page
    data = json.loads(found.group(1))
    assert set(data["margins"]) == {"ucm", "floor"} and data["units"]["floor"] == "mm"
    rows = np.searchsorted(record.t_s, np.asarray(data["t_s"]) - 1e-9)
    np.testing.assert_allclose(
        data["margins"]["floor"], 1e3 * record.margin_series("floor")[rows], atol=1e-6
    )
    tree, *_ = build_replay(record, sc, constraints=[floor])
    node = tree.tree.children["meshcat"].children["qpucm"].children["constraints"]
    assert "floor" in node.children


def test_scene_draws_a_sphere_and_refuses_a_bad_drawing(deep):
    sc, floor, *_ = deep

    class Organ(Floor):
        def drawing(self):  # type: ignore[override]
            return Sphere([1.5e-3, 1.5e-3, -10.3e-3], 0.35e-3)

    class Wrong(Floor):
        def drawing(self):  # type: ignore[override]
            return "a plane"

    scene = Scene(
        SceneParts(sc.tool, sc.incision, sc.path, None, [floor, Organ([0, 0, 0], [0, 0, 1])])
    )
    assert [type(s).__name__ for s in scene.shapes.values()] == ["Plane", "Sphere"]
    assert list(scene.shapes) == ["floor", "floor#2"]  # one node each
    with pytest.raises(ConfigError, match=r"constraints\[0\]\.drawing.*allowed"):
        Scene(SceneParts(sc.tool, sc.incision, sc.path, None, [Wrong([0, 0, 0], [0, 0, 1])]))
    with pytest.raises(ConfigError, match="Plane.normal"):
        Plane([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    with pytest.raises(ConfigError, match="Sphere.radius"):
        Sphere([0.0, 0.0, 0.0], -1.0)


@pytest.mark.parametrize("cushion", [1e-6, 50e-6])
def test_a_stall_names_the_constraint_that_held_the_tool(cushion):
    """At its bound (1 um cushion: margin-based) or held 50 um away by its rows (which
    bind the command: row-based), the floor is named, and reach is not blamed."""
    sc, _floor, steps, record = _run(FLOOR_BLOCKING_M, 15.0, cushion=cushion)
    assert not record.completed and "no progress" in record.reason
    assert steps[-1].stop and steps[-1].margins["floor"] == pytest.approx(cushion, abs=1e-7)
    shown = f"{1e3 * steps[-1].margins['floor']:.4f} mm"
    assert f"held by the constraint floor (margin {shown})" in record.reason
    assert "out of the tool's reach" not in record.reason


def test_a_stall_with_another_solver_stops_both_engines_alike():
    """With OSQP, the compiled step counts its settled steps in the progress watch through
    the kernels' summary (as DAQP's step does): it stalls at the same step, for the same
    reason, as the reference step, its last margins equal to 1e-9 m."""
    runs = {e: _run(FLOOR_BLOCKING_M, 15.0, solver="osqp", engine=e) for e in ENGINES}
    (_, _, ref_steps, ref), (_, _, steps, got) = runs["reference"], runs["compiled"]
    assert "no progress" in ref.reason and got.reason == ref.reason
    assert len(steps) == len(ref_steps) and steps[-1].stop
    assert [s.solves for s in steps] == [s.solves for s in ref_steps]
    for name, m in ref_steps[-1].margins.items():
        assert steps[-1].margins[name] == pytest.approx(m, abs=1e-9)


def test_a_stall_away_from_any_constraint_still_blames_reach():
    """Only a constraint at its bound is named; with none, the same words as before."""
    keys = MarginKeys(["ucm", "floor"], ["stroke"], {"ucm": "m", "floor": "m", "stroke": "m"})
    assert keys.active({"ucm": 0.2e-3, "floor": 3e-3, "stroke": 0.0}) == []
    assert keys.active({"ucm": 0.2e-3, "floor": 2e-6}) == ["floor (margin 0.0020 mm)"]
    assert keys.active({"ucm": -1e-6, "floor": math.nan}) == ["ucm (margin -0.0010 mm)"]
    watch = ProgressWatch(2.0, 2e-3, 0.05)
    assert watch.reason(0.0, 3.0).endswith("(the path may be out of the tool's reach)")
    held = watch.reason(0.0, 3.0, keys.active({"ucm": 0.2e-3, "floor": 2e-6}))
    assert "held by the constraint floor (margin 0.0020 mm); no joint limit was active" in held
    assert "reach" not in held


def test_the_paper_controller_records_the_margins_too():
    _sc, _floor, steps, record = _run(FLOOR_DEEP_M, 1.0, "paper")
    assert record.margin_names == ["ucm", "floor"]
    assert not np.isnan(record.constraint_margins).any()
    assert steps[0].margins["floor"] == record.constraint_margins[0, 1]


@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_both_engines_record_the_strokes_margin(engine):
    """The compiled step reads its kernel monitor's figures: the same margins as the
    reference step's objects, the hexapod's strokes included."""
    sc = qpucm.load_scenario("ucm-spiral-straight-7.3", ["max_time_s=0.5", f"qp.engine={engine}"])
    ctrl, drive = qpucm.prepare(sc, "qp")
    assert ctrl.engine == engine
    record = run_prepared(sc, ctrl, drive)
    assert record.margin_names == ["ucm", "stroke"]
    assert ctrl.strokes is not None
    expected = [ctrl.strokes.margin_at(q).margin for q in record.q]
    np.testing.assert_allclose(record.margin_series("stroke"), expected, rtol=0, atol=1e-15)
    np.testing.assert_allclose(
        record.margin_series("ucm"), record.d_max_m - record.lateral_m, rtol=0, atol=1e-12
    )


def test_repeated_names_get_their_own_columns():
    assert unique_names(["port", "port", "cone", "port"]) == ["port", "port#2", "cone", "port#3"]
    assert unique_names(["a#2", "a", "a"]) == ["a#2", "a", "a#3"]
