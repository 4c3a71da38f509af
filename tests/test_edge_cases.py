"""Bad input, singular geometry, infeasible problems, missing solvers, interrupted runs."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest
import yaml

from qpucm import solvers
from qpucm.cli import build_parser, main
from qpucm.constraints.monitor import SafetyOptions
from qpucm.controllers.base import Gains
from qpucm.controllers.paper import PaperController
from qpucm.controllers.qp import QPController
from qpucm.exceptions import ConfigError, GeometryError, SolverNotFound
from qpucm.geometry.incision import Incision
from qpucm.geometry.se3 import Pose, look_rotation
from qpucm.geometry.tools import ArcTool, StraightTool
from qpucm.robots import IdealRobot
from qpucm.scenarios import load_scenario, load_spec
from qpucm.scenarios.runner import prepare, run_prepared, run_scenario
from qpucm.simulation.record import RunRecord
from qpucm.simulation.simulator import simulate
from qpucm.tasks.geometry import closest_point_rate_matrix, snapshot


def _cli_one_line(capsys, argv: list[str]) -> str:
    """Run the CLI; assert a non-zero exit and ONE line on stderr, no traceback."""
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse errors
        code = exc.code
    err = capsys.readouterr().err
    assert code not in (0, None), err
    assert err.count("\n") == 1 and err.startswith("qpucm: error:"), err
    assert "Traceback" not in err
    return err


def _file(tmp_path: Path, text: str) -> str:
    path = tmp_path / "bad.yaml"
    path.write_text(text, encoding="utf-8")
    return str(path)


def _spec_file(tmp_path: Path, **changes) -> str:
    spec = load_spec("ucm-word-6.3")
    for dotted, value in changes.items():
        node = spec
        *parents, leaf = dotted.split("__")
        for part in parents:
            node = node[part]
        if value is _DELETE:
            node.pop(leaf)
        else:
            node[leaf] = value
    return _file(tmp_path, yaml.safe_dump(spec, allow_unicode=True))


_DELETE = object()

BAD_FILES = [
    ("unknown key", {"colour": "red"}, "colour: unknown key"),
    ("unknown sub-key", {"tool__colour": "red"}, "tool.colour: unknown key"),
    ("wrong type", {"Te_s": "fast"}, "Te_s: must be a number"),
    ("wrong type in a list", {"incision__centre_mm": [0, "x", 0]}, "incision.centre_mm"),
    ("negative radius", {"tool__radius_mm": -1}, "tool.radius_mm: must be >= 1"),
    ("d_min > d_max", {"incision__d_min_mm": 2}, "incision.d_min_mm"),
    ("d_max > d_cri", {"incision__d_max_mm": 1.6}, "incision.d_cri_mm"),
    ("zero-length path", {"path": {"type": "line", "length_mm": 0}}, "path.length_mm"),
    ("tool too short", {"tool__shaft_length_mm": 1, "tool__arc_angle_deg": 10}, "tool: too short"),
    ("unknown controller", {"controller": "magic"}, "controller: 'magic' is not allowed"),
    ("unknown robot", {"robot": "r2d2"}, "robot: 'r2d2' is not allowed"),
    ("missing section", {"tool": _DELETE}, "tool: is required"),
    ("section not a mapping", {"gains": [1, 2]}, "gains: must be a mapping"),
    ("NaN", {"gains__lambda": float("nan")}, "gains.lambda: must be finite"),
]


@pytest.mark.parametrize("what,changes,message", BAD_FILES, ids=[b[0] for b in BAD_FILES])
def test_bad_scenario_files_print_one_line(capsys, tmp_path, what, changes, message):
    err = _cli_one_line(capsys, ["run", _spec_file(tmp_path, **changes), "--quiet"])
    assert message in err


@pytest.mark.parametrize(
    "text,message",
    [
        ("tool: [1, 2\n  - : :", "is not valid YAML"),
        ("- just\n- a list\n", "must contain a mapping"),
        ("42\n", "must contain a mapping"),
        ("", "must contain a mapping"),
        ("\x00\x01", "is not valid YAML"),
    ],
)
def test_bad_yaml_and_non_mappings_print_one_line(capsys, tmp_path, text, message):
    assert message in _cli_one_line(capsys, ["run", _file(tmp_path, text), "--quiet"])


@pytest.mark.parametrize(
    "argv,message",
    [
        (["--controller", "magic"], "unknown controller 'magic'"),
        (["--controller", "qp", "--solver", "nosuch"], "unknown solver 'nosuch'"),
        (["--controller", "qp", "--solver", "qpsolvers:nosuch"], "nosuch"),
        (["--set", "qp.margin_mm=-1", "--controller", "qp"], "qp.margin_mm: must be >= 0"),
    ],
)
def test_bad_run_options_print_one_line(capsys, argv, message):
    assert message in _cli_one_line(capsys, ["run", "ucm-word-6.3", "--quiet", *argv])


def test_a_start_beyond_the_hexapods_reach_prints_one_line(capsys):
    err = _cli_one_line(
        capsys, ["run", "rcm-spiral-7.2", "--quiet", "--set", "start.tilt_deg=[30, 0, 0]"]
    )
    assert "cannot reach" in err or "stroke" in err


def test_a_solver_that_is_not_installed_names_its_install_command(monkeypatch, capsys):
    monkeypatch.setitem(
        solvers.NATIVE, "proxqp", ("no_such_module_xyz", "X", "pip install proxsuite")
    )
    solvers._native_class.cache_clear()
    try:
        with pytest.raises(SolverNotFound, match="pip install proxsuite"):
            solvers.make_solver("proxqp")
        err = _cli_one_line(
            capsys, ["run", "ucm-word-6.3", "--quiet", "--controller", "qp", "--solver", "proxqp"]
        )
        assert "pip install proxsuite" in err
    finally:
        monkeypatch.undo()
        solvers._native_class.cache_clear()


# -- loader and geometry bugs found by fuzzing, fixed ------------------------------------


def test_a_huge_integer_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="Te_s"):
        load_scenario(_spec_file(tmp_path, Te_s=10**400))


def test_an_absurd_number_of_steps_is_a_config_error():
    with pytest.raises(ConfigError, match="max_time_s"):
        load_scenario("outside-6.1", ["Te_s=1.0e-300"])


def test_arc_closest_point_picks_the_nearer_end():
    tool = ArcTool(0.0078125, 0.03125, 1.0)
    x = np.array([0.0, 0.0, 0.0625])
    d = np.linalg.norm(x - tool.closest_point(x).point)
    assert d <= min(np.linalg.norm(x - tool.point(s)) for s in np.linspace(0, tool.length, 200))


# -- geometry and controller edge cases ---------------------------------------------------

ARC = ArcTool(0.040, 0.016, math.pi / 3)
UCM = Incision(np.zeros(3), np.array([0.0, 0.0, -1.0]), "ucm", 1e-3, 1.25e-3, 1.5e-3)


def _pose_with_incision_at(x_e: np.ndarray, incision: Incision = UCM) -> Pose:
    R = look_rotation(np.array([0.2, -0.1, -1.0]))
    return Pose(R, incision.centre - R @ x_e)


def _controllers(tool, incision):
    from qpucm.scenarios.paths_spec import path_from_spec as build_path

    path = build_path({"type": "helix", "entry_mm": 13, "radius_mm": 1.5, "turns": 1})
    robot = IdealRobot()
    return robot, [
        PaperController(robot, tool, incision, path, Gains(), phase="inside"),
        QPController(robot, tool, incision, path, Gains(), phase="inside"),
    ]


def test_curvature_centre_singularity_is_a_geometry_error_and_a_clean_stop():
    pose = _pose_with_incision_at(ARC.centre)
    snap = snapshot(pose, ARC, UCM)
    assert snap.thales == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(GeometryError, match="centre of curvature"):
        closest_point_rate_matrix(snap)
    robot, ctrls = _controllers(ARC, UCM)
    for ctrl in ctrls:
        # the pose is also 16 mm past d_max: the QP's monitor would stop on that first
        ctrl.configure_safety(SafetyOptions(stop_on_breach=False))
        rec = ctrl.step(robot.configuration(pose))
        assert rec.stop and "centre of curvature" in rec.reason, (ctrl.name, rec.reason)
        assert np.all(rec.qdot == 0.0) and np.all(np.isfinite(rec.twist))
        assert [m.constraint for m in rec.breaches] == ["ucm"]  # recorded all the same


@pytest.mark.parametrize("tool", [StraightTool(0.05), ARC], ids=["straight", "arc"])
def test_incision_past_the_tools_end_is_clamped_and_finite(tool):
    L = tool.length
    x_e = tool.point(L) + 0.005 * tool.tangent(L)  # 5 mm beyond the tip
    pose = _pose_with_incision_at(x_e)
    snap = snapshot(pose, tool, UCM)
    assert snap.closest.clamped and snap.closest.s == pytest.approx(L)
    assert snap.lateral == pytest.approx(0.005)
    robot, ctrls = _controllers(tool, UCM)
    for ctrl in ctrls:
        rec = ctrl.step(robot.configuration(pose))
        assert np.all(np.isfinite(rec.qdot)) and (not rec.stop or rec.reason)


def test_a_path_beyond_the_hexapods_reach_stalls_or_stops_with_a_reason():
    sc = load_scenario("ucm-spiral-straight-7.3", ["path.r_max_mm=40", "max_time_s=20"])
    qp = run_scenario(sc, "qp").metrics()  # the QP knows the strokes: it stalls inside them
    assert not qp["completed"] and qp["path_progress"] < 0.9
    assert qp["inside"]["ucm_violations"] == 0 and qp["joint_limit_events_total"] == 0
    sc = load_scenario("ucm-spiral-straight-7.3", ["path.r_max_mm=40", "limit_policy=stop"])
    rec = run_scenario(sc, "paper")  # the paper's law does not: the drive stops it
    assert not rec.completed and "limit of joint" in rec.reason
    assert np.all(np.isfinite(rec.q)) and rec.events[-1]["kind"] == "stop"


def test_a_near_singular_hexapod_jacobian_stops_both_controllers(monkeypatch):
    import qpucm.robots.spacefab as spacefab

    sc = load_scenario("ucm-spiral-straight-7.3", ["max_time_s=1"])
    for name in ("paper", "qp"):
        ctrl, drive = prepare(sc, name)
        monkeypatch.setattr(spacefab, "COND_MAX", 1.0)  # every pose is "near-singular" now
        rec = run_prepared(sc, ctrl, drive)
        monkeypatch.undo()
        assert rec.steps == 1 and "near-singular hexapod" in rec.reason, (name, rec.reason)
        assert drive.stopped and np.all(np.isfinite(rec.qdot_cmd))


def test_forward_kinematics_failure_is_a_geometry_error():
    """Outside the assembly the hexapod's FK fails: a qpucm error, not NaN."""
    from qpucm.robots import load_robot

    robot = load_robot("spacefab")
    lim = robot.limits
    rng = np.random.default_rng(0)
    failures = 0
    for _ in range(200):  # random configurations within the strokes
        try:
            pose = robot.forward(rng.uniform(lim.q_min, lim.q_max))
        except GeometryError as err:
            assert "did not converge" in str(err)
            failures += 1
            continue
        assert np.all(np.isfinite(pose.R)) and np.all(np.isfinite(pose.p))
    assert failures > 0  # the stroke box is larger than the assembly


def _from_a_breached_start(*overrides: str):
    """A tilted start 3 mm past d_max: refused at load, so built with ``valid_start=False``
    and a monitor that records the breach without stopping, to reach the QP itself."""
    sc = load_scenario("ucm-spiral-straight-7.3", ["start.tilt_deg=[5, 0, 0]", *overrides])
    with pytest.raises(ConfigError, match=r"^start .*UCM breached: lateral 3\.\d+ mm > d_max"):
        prepare(sc, "qp")
    ctrl, drive = prepare(sc, "qp", valid_start=False)
    ctrl.configure_safety(SafetyOptions(stop_on_breach=False))
    return run_prepared(sc, ctrl, drive)


def test_an_infeasible_qp_stops_the_robot_with_the_solvers_status():
    rec = _from_a_breached_start()
    assert not rec.completed and "QP" in rec.reason and "INFEASIBLE" in rec.reason.upper()
    assert rec.steps >= 1 and np.all(rec.qdot[-1] == 0.0)
    assert rec.metrics()["breaches"]["by_constraint"]["ucm"] >= 1


def test_slack_mode_rides_through_the_same_infeasible_start():
    rec = _from_a_breached_start("qp.on_infeasible=slack", "max_time_s=3")
    assert "INFEASIBLE" not in rec.reason.upper() and rec.slack.max() > 0.0
    assert np.all(np.isfinite(rec.lateral_m))


# -- nothing lost ---------------------------------------------------------------------


def _interrupt_at(n: int):
    def cb(step: int, *rest):
        if step == n:
            raise KeyboardInterrupt
        return rest[0] if rest and isinstance(rest[0], Pose) else None

    return cb


@pytest.mark.parametrize("where", ["sensor", "progress"])
def test_ctrl_c_stops_the_robot_and_keeps_the_data(where, tmp_path):
    sc = load_scenario("ucm-word-6.3", ["controller=qp"])
    ctrl, drive = prepare(sc)
    kw = {where: _interrupt_at(25)}
    rec = simulate(ctrl, drive, sc.dt, sc.max_time, sc.name, **kw)
    assert drive.stopped and drive.reason == "interrupted"
    assert not rec.completed and rec.reason.startswith("interrupted (Ctrl-C)")
    assert rec.steps == (25 if where == "sensor" else 25)
    assert rec.events[-1]["kind"] == "stop"
    back = RunRecord.load(rec.save(tmp_path / "run.npz"))
    assert back.reason == rec.reason and back.steps == rec.steps
    np.testing.assert_array_equal(back.q, rec.q)


def test_ctrl_c_in_the_cli_saves_the_record_and_exits_130(monkeypatch, tmp_path, capsys):
    calls = {"n": 0}
    original = QPController.step

    def step(self, q, measured_pose=None):
        calls["n"] += 1
        if calls["n"] == 40:
            raise KeyboardInterrupt
        return original(self, q, measured_pose)

    monkeypatch.setattr(QPController, "step", step)
    out = tmp_path / "run.npz"
    code = main(
        [
            "run",
            "ucm-word-6.3",
            "--controller",
            "qp",
            "--quiet",
            "--save",
            str(out),
            "--json",
            str(tmp_path / "m.json"),
        ]
    )
    assert code == 130
    rec = RunRecord.load(out)
    assert rec.steps == 39 and rec.reason.startswith("interrupted")
    assert (tmp_path / "m.json").exists()


def test_saved_records_are_atomic(monkeypatch, tmp_path):
    sc = load_scenario("outside-6.1")
    rec = run_scenario(sc)
    path = tmp_path / "run.npz"
    rec.save(path)
    before = path.read_bytes()

    def failing_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", failing_replace)
    rec.reason = "changed"
    with pytest.raises(OSError, match="disk full"):
        rec.save(path)
    monkeypatch.undo()
    assert path.read_bytes() == before  # the old record is intact
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.npz"]  # no temp file left


# -- wiring (skipped until qpucm/cli.py and the runner call the new pieces) ------------------


def _has_command(name: str) -> bool:
    sub = [a for a in build_parser()._actions if a.dest == "command"]
    return bool(sub) and name in getattr(sub[0], "choices", {})


def test_sensing_section_errors_name_the_field():
    with pytest.raises(ConfigError, match="sensing.noise_position_mm: must be >= 0"):
        load_scenario("ucm-word-6.3", ["sensing.noise_position_mm=-1"])  # fails at load


@pytest.mark.skipif(not _has_command("serve"), reason="qpucm serve not wired into qpucm/cli.py")
def test_cli_serve_rejects_a_bad_port(capsys):
    assert "--port" in _cli_one_line(capsys, ["serve", "--port", "99999"])


def test_cli_run_link_to_nowhere_prints_one_line(capsys):
    err = _cli_one_line(capsys, ["run", "ucm-word-6.3", "--quiet", "--link", "tcp://127.0.0.1:1"])
    assert "cannot connect" in err


# -- issue 10's bad inputs: one line of at most 300 characters, exit 2, bounded -------------


def _word_text(**raw: str) -> str:
    """ucm-word-6.3 as YAML text with top-level or ``section__key`` values as raw text."""
    spec = load_spec("ucm-word-6.3")
    for dotted in raw:
        node = spec
        *parents, leaf = dotted.split("__")
        for part in parents:
            node = node[part]
        node[leaf] = f"__{dotted}__"
    text = yaml.safe_dump(spec, allow_unicode=True, width=10**6)
    for dotted, value in raw.items():
        text = text.replace(f"__{dotted}__", value)
    return text


def _alias_bomb(levels: int) -> str:
    items = ['&a0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    items += [f"&a{i} [" + ",".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, levels + 1)]
    return "[" + ", ".join(items) + "]"


ISSUE_10_FILES = [
    ("v_tis 1e308", {"gains__v_tis_mm_s": "1e308"}, "gains.v_tis_mm_s: must be in (0, 100] mm/s"),
    ("Te 1e308", {"Te_s": "1e308"}, "Te_s: must be in (0, 1] s"),
    ("400-digit integer", {"Te_s": "9" * 400}, "Te_s: must be finite"),
    ("400-digit entry", {"path__entry_mm": "9" * 400}, "path.entry_mm: must be finite"),
    ("400-digit seed", {"seed": "9" * 400}, "seed: must be <= 4294967295"),
    ("robot -e5", {"robot": "-e5"}, "robot: '-e5' is not allowed"),
    ("lambda -e5", {"gains__lambda": "-e5"}, "gains.lambda: must be a number, got '-e5'"),
    ("binary 0b_", {"Te_s": "0b_"}, "Te_s: must be a number, got '0b_'"),
    ("bad date", {"Te_s": "2001-13-45"}, "Te_s: must be a number"),
    ("nested 500 deep", {"seed": "[" * 500 + "]" * 500}, "nested deeper than 32 levels"),
    ("6-level alias bomb", {"name": _alias_bomb(6)}, "more than 20000 values once aliases"),
    ("9-level alias bomb", {"name": _alias_bomb(9)}, "more than 20000 values once aliases"),
    ("recursive alias", {"name": "&r [*r]"}, "refers to a value that contains it"),
    ("long string", {"name": "[" + "'x' ," * 10_000 + "]"}, "name: must be a string"),
    ("gamma above 1/Te", {"gains__gamma": "101"}, "gains.gamma: must be in (0, 100]"),
    ("huge tool", {"tool__radius_mm": "1e9"}, "tool.radius_mm: must be in [1, 2000] mm"),
    ("huge turns", {"path": "{type: helix, turns: 1e6}"}, "path.turns: must be in (0, 100]"),
]


@pytest.mark.parametrize("what,raw,message", ISSUE_10_FILES, ids=[c[0] for c in ISSUE_10_FILES])
def test_issue_10_bad_files_print_one_short_line(capsys, tmp_path, what, raw, message):
    err = _cli_one_line(capsys, ["run", _file(tmp_path, _word_text(**raw)), "--check"])
    assert message in err
    assert len(err.rstrip("\n")) <= 300


def test_a_file_over_the_size_bound_is_refused_before_it_is_parsed(capsys, tmp_path):
    big = tmp_path / "big.yaml"
    big.write_text(_word_text() + "seed: [" + "0, " * 300_000 + "0]\n", encoding="utf-8")
    err = _cli_one_line(capsys, ["run", str(big), "--check"])
    assert "is larger than 256 KiB" in err


ISSUE_10_SETS = [
    (["--set", "gains.lambda=1e308", "--controller", "paper"], "gains.lambda: must be in (0, 100]"),
    (["--set", "gains.lambda=-e5"], "gains.lambda: must be a number, got '-e5'"),
    (["--set", "gains.v_tis_mm_s=1e308"], "gains.v_tis_mm_s: must be in"),
    (["--set", "seed=" + "9" * 400], "seed: must be <="),
    (["--set", "name=" + "[" * 500 + "]" * 500], "--set name: is refused: nested deeper"),
    (["--set", "name=" + _alias_bomb(9)], "--set name: is refused: more than 20000"),
    (["--set", "qp.margin_mm=1e308", "--controller", "qp"], "qp.margin_mm: must be in [0, 10]"),
    (["--set", "sensing.rate_hz=.inf"], "sensing.rate_hz: must be finite"),
    (["--set", "a" * 500 + "=1"], "unknown key"),
    (["--set", "." * 40 + "=1"], "expected a dotted key"),
]


@pytest.mark.parametrize("argv,message", ISSUE_10_SETS, ids=[m for _, m in ISSUE_10_SETS])
def test_issue_10_bad_set_values_print_one_short_line(capsys, argv, message):
    err = _cli_one_line(capsys, ["run", "ucm-word-6.3", "--check", *argv])
    assert message in err
    assert len(err.rstrip("\n")) <= 300


def test_a_name_that_looks_like_a_number_is_a_name(capsys):
    assert main(["run", "ucm-word-6.3", "--check", "--set", "name=-e5"]) == 0
    assert load_scenario("ucm-word-6.3", ["name=-e5"]).name == "-e5"
