"""Several instruments in one QP (issue 27): the built-in scenarios held under the coupled QP
and breached by the blind baselines, a QP over two robots of different joint counts, one
instrument coupled equal to the single QP, a shared stop, the record, the CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from qpucm.cli import main
from qpucm.constraints.base import Margin, Rows
from qpucm.instruments.compiled_coupled import CompiledCoupledQP
from qpucm.instruments.coupled import Held
from qpucm.instruments.record import MultiRunRecord, multi_exit_status
from qpucm.instruments.run import MultiRun, run_instruments
from qpucm.scenarios import load_scenario, run_scenario
from qpucm.scenarios.instruments import (
    instrument_scenario_names,
    load_multi_scenario,
    parse_multi_scenario,
)

UM = 1e-3  # 1 um in mm: the issue's floor on every clearance


@pytest.fixture(scope="module")
def coupled_runs() -> dict[str, MultiRunRecord]:
    return {name: run_instruments(load_multi_scenario(name)) for name in NAMES}


NAMES = ("endonasal-2", "bimanual-curved", "anatomy-vessel")


def test_the_built_ins_are_the_three_of_the_issue():
    assert sorted(instrument_scenario_names()) == sorted(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_every_new_scenario_holds_under_the_coupled_qp(coupled_runs, name):
    rec = coupled_runs[name]
    assert rec.mode == "coupled"
    assert rec.completed, rec.reason
    assert rec.breaches() == 0 and rec.collisions() == 0
    for pair, c in rec.clearance_mm().items():
        assert c["min"] >= -UM, (pair, c)
    assert multi_exit_status(rec) == 0
    for run in rec.runs.values():  # each instrument went the whole way along its own path
        assert run.meta["path_progress"] > 0.999


@pytest.mark.parametrize("name", NAMES)
def test_the_constraints_are_active(coupled_runs, name):
    """Each scenario's tightest pair comes to its clearance (within 0.05 mm): a constraint
    that never comes near its bound would show nothing."""
    tightest = min(c["min"] for c in coupled_runs[name].clearance_mm().values())
    assert tightest < 0.05


@pytest.mark.parametrize(("name", "mode"), [("endonasal-2", "independent"),
                                            ("bimanual-curved", "independent"),
                                            ("anatomy-vessel", "paper")])  # fmt: skip
def test_the_blind_baselines_collide(name, mode):
    rec = run_instruments(load_multi_scenario(name), mode)
    assert rec.mode == mode
    assert rec.collisions() > 0
    worst = min(c["min"] for c in rec.clearance_mm().values())
    assert worst < -0.05  # mm: well past the clearance, not a rounding
    assert multi_exit_status(rec) == 3


def test_independent_is_a_set_override():
    ms = load_multi_scenario("endonasal-2", ["qp.coupling=independent"])
    assert ms.coupling == "independent"
    assert all("coupling" not in inst.scenario.qp for inst in ms.instruments)


TWO_ROBOTS = {
    "name": "two-robots",
    "controller": "qp",
    "Te_s": 0.01,
    "max_time_s": 6,
    "gains": {"lambda": 1, "v_tis_mm_s": 2, "beta": -3},
    "clearance": {"tools_mm": 0.5},
    "instruments": [
        {
            "name": "arm",
            "robot": "panda",
            "tool": {"type": "straight", "length_mm": 120, "diameter_mm": 1.5},
            "incision": {"centre_mm": [-4, 0, 0], "normal": [0, 0, -1], "mode": "rcm"},
            "path": {"type": "line", "start_mm": [-3, -1, -80], "direction": [1, 0, 0],
                     "length_mm": 6},
            "start": {"phase": "inside"},
        },
        {
            "name": "free",
            "robot": "ideal",
            "tool": {"type": "straight", "length_mm": 120, "diameter_mm": 1.5},
            "incision": {"centre_mm": [4, 0, 0], "normal": [0, 0, -1], "mode": "rcm"},
            "path": {"type": "line", "start_mm": [1, -4, -84], "direction": [0, 1, 0],
                     "length_mm": 8},
            "start": {"phase": "inside"},
        },
    ],
}  # fmt: skip


def test_one_qp_over_two_robots_of_different_joint_counts():
    ms = parse_multi_scenario(json.loads(json.dumps(TWO_ROBOTS)))
    run = MultiRun(ms, "coupled")
    assert [c.robot.nv for c in run.controllers] == [7, 6]
    rec = run.run()
    assert rec.completed, rec.reason
    assert rec.breaches() == 0 and rec.collisions() == 0
    assert rec.clearance_mm()["arm~free"]["min"] >= -UM
    assert rec.runs["arm"].qdot_cmd.shape[1] == 7 and rec.runs["free"].qdot_cmd.shape[1] == 6


@pytest.mark.parametrize("name", ["ucm-word-6.3", "ucm-canal", "rcm-spiral-7.2"])
def test_one_instrument_coupled_is_the_single_qp(name):
    """The coupled QP of one instrument, no pair, no obstacle, gives the single QP's
    reference step's commands (1e-9): the stacking adds nothing of its own."""
    over = ["max_time_s=3", "qp.engine=reference"]
    single = run_scenario(load_scenario(name, over), "qp")
    ms = load_multi_scenario(name, [*over, "clearance.tools_mm=0.5"])
    assert len(ms.instruments) == 1 and not ms.obstacles
    multi = run_instruments(ms, "coupled").runs["main"]
    assert multi.steps == single.steps
    assert np.max(np.abs(multi.qdot_cmd - single.qdot_cmd)) <= 1e-9
    assert np.max(np.abs(multi.q - single.q)) <= 1e-9


@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_a_pair_breach_stops_every_instrument(engine):
    run = MultiRun(load_multi_scenario("endonasal-2", [f"qp.engine={engine}"]), "coupled")
    assert run.coupled is not None
    assert isinstance(run.coupled, CompiledCoupledQP) == (engine == "compiled")
    held = [run._held(i) for i in range(2)]
    breach = Margin("left~right", "distance", 0.0001, 0.0005, -0.0004, "m", "clearance")
    run.coupled.step_all(held, breach, 0)
    for i, h in enumerate(held):
        rec = run.coupled.record_of(i, h.q)
        assert rec.stop and "LEFT~RIGHT breached" in rec.reason
        assert not np.any(rec.qdot)


def test_a_start_with_overlapping_tools_is_refused():
    spec = json.loads(json.dumps(TWO_ROBOTS))
    spec["clearance"]["tools_mm"] = 5.0  # the ports are 8 mm apart: the tips are 5 mm apart
    with pytest.raises(Exception, match="instruments"):
        MultiRun(parse_multi_scenario(spec), "coupled")


def test_the_held_instrument_is_static_in_the_others_rows():
    run = MultiRun(load_multi_scenario("endonasal-2"), "coupled")
    coupled = run.coupled
    assert coupled is not None
    held = [run._held(0), Held(run._held(1).q, run._held(1).pose, False)]
    starts = {0: coupled.controllers[0].begin_step(held[0].q)}
    state = coupled._state(held, starts)
    assert state.nx == 6 and state.instruments[1].columns == slice(6, 6)
    rows = coupled.pairs[0].rows(state)
    assert rows.M.shape == (1, 6)


def test_the_record_saves_and_loads(coupled_runs, tmp_path):
    rec = coupled_runs["endonasal-2"]
    back = MultiRunRecord.load(rec.save(tmp_path / "run.npz"))
    assert list(back.runs) == ["left", "right"]
    for name in back.runs:
        assert np.array_equal(back.runs[name].q, rec.runs[name].q)
        assert np.array_equal(back.runs[name].pose, rec.runs[name].pose)
    assert back.clearance_mm() == rec.clearance_mm()
    assert back.metrics()["clearance_mm"] == rec.metrics()["clearance_mm"]


def test_cli_json_has_every_instrument_and_clearance(tmp_path, capsys):
    out = tmp_path / "m.json"
    saved = tmp_path / "r.npz"
    code = main(["run", "bimanual-curved", "--json", str(out), "--save", str(saved), "--quiet"])
    assert code == 0
    m = json.loads(out.read_text())
    assert set(m["instruments"]) == {"left", "right"}
    c = m["clearance_mm"]["left~right"]
    assert c["min"] >= -UM and c["median"] >= c["min"]
    assert MultiRunRecord.load(saved).runs["left"].steps == m["instruments"]["left"]["steps"]


def test_cli_blind_run_exits_3_and_says_collisions(tmp_path, capsys):
    out = tmp_path / "m.json"
    code = main(["run", "endonasal-2", "--set", "qp.coupling=independent", "--json", str(out)])
    assert code == 3
    m = json.loads(out.read_text())
    assert m["mode"] == "independent" and m["collision_steps"] > 0
    printed = capsys.readouterr().out
    assert "left~right" in printed and "collisions" in printed


def test_cli_plots_the_tips_and_the_clearances(tmp_path, capsys):
    assert main(["run", "endonasal-2", "--plot", str(tmp_path), "--quiet"]) == 0
    png = tmp_path / "endonasal-2.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_refuses_what_several_instruments_do_not_take(capsys):
    assert main(["run", "endonasal-2", "--link", "tcp://127.0.0.1:1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--link" in err


def test_cli_check_names_the_instruments(capsys):
    assert main(["run", "endonasal-2", "--check"]) == 0
    assert "2 instruments: left, right" in capsys.readouterr().out


def test_a_moving_obstacle_is_graded_at_the_time_of_each_step(coupled_runs):
    rec = coupled_runs["anatomy-vessel"]
    pair = rec.pairs[0]
    assert pair.name == "main~vessel" and pair.kind == "obstacle"
    run = rec.runs["main"]
    margin = run.margin_series("vessel")  # the instrument's own monitor graded it too
    assert np.allclose(margin[: len(pair.margin_m)], pair.margin_m[: len(margin)], atol=1e-12)
    assert math.isfinite(float(np.nanmin(margin)))


def _pose_at(run, k: int):
    from qpucm.geometry.se3 import Pose

    T = run.pose[k]
    return Pose(T[:3, :3], T[:3, 3])


@pytest.mark.parametrize("name", ["endonasal-2", "bimanual-curved"])
def test_recorded_tool_distances_are_the_brute_force_ones(coupled_runs, name):
    """The monitor's tool-to-tool distance at the poses reached, against both centre
    curves sampled and zoomed (no code of qpucm's distance), to 1 um."""
    from test_clearance_constraints import brute_tool_distance

    rec = coupled_runs[name]
    tools = [inst.scenario.tool for inst in load_multi_scenario(name).instruments]
    pair, (a, b) = rec.pairs[0], rec.runs.values()
    n = min(a.steps, b.steps)  # the poses both records hold (not an ended one's last move)
    steps = sorted({*range(0, n, max(1, n // 8)), int(np.argmin(pair.distance_m[:n]))})
    for k in steps:
        brute = brute_tool_distance(tools[0], _pose_at(a, k), tools[1], _pose_at(b, k))
        assert abs(brute - pair.distance_m[k]) <= 1e-6, (k, brute, pair.distance_m[k])


def test_recorded_mesh_distances_are_the_sampled_ones(coupled_runs):
    """The vessel's distance at the poses reached, against points sampled every 4 um on the
    mesh's triangles near the witness and the tool's exact closest points, less the wall's
    pulse at that step's time, to 1 um."""
    from test_clearance_constraints import sampled_mesh_distance

    rec = coupled_runs["anatomy-vessel"]
    ms = load_multi_scenario("anatomy-vessel")
    vessel, tool = ms.obstacles[0], ms.instruments[0].scenario.tool
    assert len(vessel.mesh.triangles) >= 20_000
    pair, run = rec.pairs[0], rec.runs["main"]
    n = len(pair.distance_m)
    for k in sorted({0, n // 3, int(np.argmin(pair.distance_m)), n - 1}):
        sampled = sampled_mesh_distance(tool, _pose_at(run, k), vessel.mesh, pair.point_second_w[k])
        sampled -= vessel.motion.offset(k * ms.dt)
        assert abs(sampled - pair.distance_m[k]) <= 1e-6, (k, sampled, pair.distance_m[k])


def _with_a_held_endoscope() -> dict:
    spec = load_multi_scenario("endonasal-2").spec
    spec = json.loads(json.dumps(spec))
    spec["instruments"].append(
        {
            "name": "scope",
            "hold": True,
            "robot": "ideal",
            "tool": {"type": "straight", "length_mm": 120, "diameter_mm": 2.0},
            "incision": {"centre_mm": [0, 9, 0], "normal": [0, 0, -1], "mode": "rcm"},
            "start": {"phase": "inside", "tip_offset_mm": [0, -1, -60]},
        }
    )
    return spec


def test_a_held_instrument_keeps_its_pose_and_the_others_keep_clear_of_it():
    ms = parse_multi_scenario(_with_a_held_endoscope())
    assert [i.hold for i in ms.instruments] == [False, False, True]
    rec = run_instruments(ms, "coupled")
    assert rec.completed, rec.reason
    scope = rec.runs["scope"]
    assert scope.reason == "held its pose" and scope.steps == rec.steps
    assert not np.any(scope.qdot_cmd) and np.allclose(scope.q, scope.q[0], atol=0.0)
    assert {"left~scope", "right~scope", "left~right"} <= set(rec.clearance_mm())
    for c in rec.clearance_mm().values():
        assert c["min"] >= -UM
    assert rec.breaches() == 0  # the held tool's own RCM graded at every step, and held


def test_a_held_instrument_has_no_path():
    spec = _with_a_held_endoscope()
    spec["instruments"][2]["path"] = spec["instruments"][0]["path"]
    with pytest.raises(Exception, match=r"instruments\[2\].hold: an instrument that holds"):
        parse_multi_scenario(spec)


def test_compare_runs_a_scenario_against_its_baselines(tmp_path, capsys):
    from types import SimpleNamespace

    from qpucm.report.compare import compare_main

    args = SimpleNamespace(scenario=["endonasal"], quick=False, out=str(tmp_path), jobs=1)
    assert compare_main(args) == 0
    report = (tmp_path / "report.md").read_text()
    assert "## Several instruments and the anatomy" in report
    rows = [line for line in report.splitlines() if line.startswith("| endonasal-2 |")]
    assert [r.split(" | ")[1] for r in rows] == ["qp coupled", "qp blind", "paper"]
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    by_label = {m["job"]["label"]: m["metrics"] for m in metrics}
    assert by_label["qp coupled"]["collision_steps"] == 0
    assert by_label["qp blind"]["collision_steps"] > 0
    assert "| endonasal-2 | qp coupled |" in capsys.readouterr().out


class CorrectionTurnsBad:
    """A user's inequality that never binds, whose own correction (``corrected``) returns a
    bound that is not a number from its ``bad_from``-th call on."""

    name = "organ"

    def __init__(self, bad_from: int) -> None:
        self.bad_from, self.calls = bad_from, 0

    def rows(self, state):
        return Rows("ineq", np.zeros((1, state.nx)), np.array([1e3]))

    def margin(self, state):
        return Margin(self.name, "height", 0.0, 1.0, 1.0, "m", "bound")

    def corrected(self, rows, state, x, after):
        self.calls += 1
        if self.calls < self.bad_from:
            return rows
        return Rows("ineq", rows.M, np.array([math.nan]))


def test_a_bad_correction_in_the_coupled_rounds_stops_every_instrument(monkeypatch):
    """A correction round's rows are checked as the first build's are: a bound that is not a
    number stops every instrument with the constraint's name, never an exception out of
    the run (the reference coupled QP: the compiled one refuses plain-Python constraints)."""
    bad = CorrectionTurnsBad(bad_from=30)
    prepare = MultiRun._prepare

    def with_organ(sc, mode, solver, extra):
        first = not getattr(with_organ, "done", False)
        with_organ.done = True
        return prepare(sc, mode, solver, [*extra, bad] if first else extra)

    monkeypatch.setattr(MultiRun, "_prepare", staticmethod(with_organ))
    rec = MultiRun(load_multi_scenario("endonasal-2", ["qp.engine=reference"]), "coupled").run()
    assert bad.calls >= 30  # its correction ran in the rounds, and turned bad
    for name, run in rec.runs.items():
        assert not run.completed, name
        assert "left.organ" in run.reason and "holds nan" in run.reason, (name, run.reason)
