"""Issue 26, "a user's first hour": what a new user of the Python API meets first.

* qpucm is typed for users (``py.typed``): mypy in a user's project checks against it;
* SI inputs are checked where they enter (a tool in mm, d_max in mm, v_tis in mm/s, an angle
  in degrees), naming the Python argument and its SI unit; YAML keys (``gains.v_tis_mm_s``)
  are named only when the value came from a scenario file;
* a constraint without ``name``/``rows``/``margin`` is refused at construction, a ``margin()``
  of the wrong type at its first evaluation, a command of the wrong shape by the drive;
* the approach of an outside start does not count against the path's progress watch.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from importlib import resources

import numpy as np
import pytest

import qpucm
from qpucm.constraints.base import Margin, Rows
from qpucm.controllers.base import Gains
from qpucm.controllers.paper import PaperController
from qpucm.controllers.progress import ProgressWatch
from qpucm.exceptions import CommandError, ConfigError, QpucmError
from qpucm.geometry.incision import Incision
from qpucm.geometry.tools import ArcTool, SplineTool, StraightTool
from qpucm.kernels import progress as kp
from qpucm.robots.base import Drive
from qpucm.robots.ideal import IdealRobot
from qpucm.scenarios import load_scenario, load_spec, prepare
from qpucm.scenarios.model import parse_scenario
from qpucm.scenarios.runner import run_scenario

DOWN = np.array([0.0, 0.0, -1.0])
ORIGIN = np.zeros(3)

# -- typed for users ------------------------------------------------------------------------

USER_SCRIPT = """\
import numpy as np

import qpucm
from qpucm.geometry.tools import ArcTool, StraightTool

sc: qpucm.Scenario = qpucm.load_scenario("ucm-word-6.3")
tool = StraightTool(0.05)
arc = ArcTool(0.04, 0.016, np.pi / 3)
gains = qpucm.Gains(lam=1.0, v_tis=2e-3, beta=-3.0)
incision = qpucm.Incision(np.zeros(3), np.array([0.0, 0.0, -1.0]), "ucm", 1e-3, 1.25e-3, 1.5e-3)
length: float = tool.length + arc.length
speed: float = gains.v_tis


def run(controller: str) -> bool:
    ctrl, drive = qpucm.prepare(sc, controller=controller)
    rec = ctrl.step(drive.q)
    step = drive.command(rec.qdot, sc.dt)
    return rec.done or step.stopped
"""


def _mypy(tmp_path, name: str, source: str) -> subprocess.CompletedProcess[str]:
    """mypy on ``source`` as a user's script: run in ``tmp_path`` (so that the installed
    qpucm is found, as in a user's project, not the checkout) with an empty configuration
    (not qpucm's, whose ``ignore_missing_imports`` would hide a missing py.typed)."""
    script = tmp_path / name
    script.write_text(source)
    (tmp_path / "mypy.ini").write_text("[mypy]\n")
    env = {k: v for k, v in os.environ.items() if k not in ("MYPYPATH", "PYTHONPATH")}
    return subprocess.run(
        [sys.executable, "-m", "mypy", "--config-file", "mypy.ini", "--cache-dir",
         str(tmp_path / ".mypy_cache"), "--no-error-summary", name],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600,
    )  # fmt: skip


def test_the_installed_package_ships_py_typed():
    assert (resources.files("qpucm") / "py.typed").is_file()


def test_a_users_script_type_checks_against_qpucm(tmp_path):
    good = _mypy(tmp_path, "user.py", USER_SCRIPT)
    assert "import-untyped" not in good.stdout, good.stdout
    assert good.returncode == 0, good.stdout + good.stderr
    # qpucm's types are really used (not Any): a wrong one is reported
    bad = _mypy(tmp_path, "wrong.py", "import qpucm\n\nn: int = qpucm.load_scenario('x')\n")
    assert bad.returncode == 1, bad.stdout + bad.stderr
    assert "Incompatible types in assignment" in bad.stdout, bad.stdout
    assert "Scenario" in bad.stdout, bad.stdout


# -- SI inputs checked where they enter -----------------------------------------------------

PYTHON_MISTAKES = [
    (lambda: StraightTool(45), "StraightTool.length", "45 m is not a plausible tool length"),
    (lambda: StraightTool(0.0005), "StraightTool.length", "1 mm to 2 m"),
    (lambda: StraightTool(0.05, 0.5), "StraightTool.diameter", "in metres|metres, not mm"),
    (lambda: StraightTool("50"), "StraightTool.length", "must be a number in m"),  # type: ignore[arg-type]
    (lambda: StraightTool(math.nan), "StraightTool.length", "finite"),
    (lambda: ArcTool(0.04, 0.016, 30), "ArcTool.arc_angle", "degrees\\?"),
    (lambda: ArcTool(0.04, 0.016, -60), "ArcTool.arc_angle", "degrees\\?"),
    (lambda: ArcTool(40, 0.016, 1.0), "ArcTool.shaft_length", "40 m"),
    (lambda: ArcTool(0.04, 16, 1.0), "ArcTool.radius", "16 m"),
    (lambda: ArcTool(0.04, 0.016, 1.0, bend=np.array([0.0, 1.0, 0.0])), "ArcTool.bend", "parallel"),
    (
        lambda: SplineTool(np.array([[0, 0, 0], [0, 15, 0], [0, 30, 2.0]])),
        "SplineTool.points",
        "30.1327 m long",
    ),
    (lambda: Incision(ORIGIN, DOWN, "ucm", d_max=0.6, d_cri=0.7), "Incision.d_max", "0.6 m"),
    (lambda: Incision(ORIGIN, DOWN, "ucm", 0.0, 5e-6, 1e-3), "Incision.d_max", "10 um to 20 mm"),
    (lambda: Incision(ORIGIN, DOWN, "ucm", 2e-3, 1e-3, 3e-3), "Incision.d_min", "below d_max"),
    (lambda: Incision(ORIGIN, DOWN, "ucm", 0.5e-3, 1e-3, 1e-3), "Incision.d_cri", "above d_max"),
    (lambda: Incision(np.array([0, 0, 35.0]), DOWN), "Incision.centre", "35 m from"),
    (lambda: Incision(ORIGIN, np.zeros(3)), "Incision.normal", "non-zero"),
    (lambda: Incision(ORIGIN, DOWN, "xyz"), "Incision.mode", "allowed"),  # type: ignore[arg-type]
    (
        lambda: Incision.from_hole(ORIGIN, DOWN, 0.4e-3, 0.5e-3),
        "Incision.from_hole.hole_radius",
        "wider than the tool",
    ),
    (
        lambda: Incision.from_hole(ORIGIN, DOWN, 1.5, 0.5e-3),
        "Incision.from_hole.hole_radius",
        "1.5 m",
    ),
    (lambda: Gains(v_tis=2.0), "Gains.v_tis", "2 m/s is not a plausible tip speed"),
    (lambda: Gains(v_tis=-2e-3), "Gains.v_tis", "not a plausible"),
    (lambda: Gains(lam=0.0), "Gains.lam", "above 0 1/s"),
    (lambda: Gains(beta=3.0), "Gains.beta", "must be < 0"),
    (lambda: Gains(beta="x"), "Gains.beta", "must be a number"),  # type: ignore[arg-type]
    (lambda: Gains(approach_tolerance=0.05), "Gains.approach_tolerance", "0.05 m"),
    (lambda: Gains(window=1.0), "Gains.window", "1 m"),
]


@pytest.mark.parametrize("make,field,message", PYTHON_MISTAKES)
def test_python_api_mistakes_name_the_argument_and_its_si_unit(make, field, message):
    with pytest.raises(ConfigError, match=message) as err:
        make()
    assert err.value.field == field
    text = str(err.value)
    assert text.startswith(f"{field}: ") and "\n" not in text
    for yaml_key in ("_mm", "_deg", "gains.", "tool.", "incision."):  # scenario keys
        assert yaml_key not in text, text


def test_plausible_si_values_are_accepted_as_given():
    tool = StraightTool(0.05, 0.5e-3)
    assert tool.length == 0.05
    arc = ArcTool(0.04, 0.016, math.pi / 3)
    assert arc.length == pytest.approx(0.04 + 0.016 * math.pi / 3)
    inc = Incision(ORIGIN, DOWN, "ucm", 1e-3, 1.25e-3, 1.5e-3)
    assert (inc.d_min, inc.d_max, inc.d_cri) == (1e-3, 1.25e-3, 1.5e-3)
    g = Gains(lam=np.float64(2.0), v_tis=np.float32(0.05), window=np.int64(0) + 0.1)
    assert isinstance(g.lam, float) and g.v_tis == pytest.approx(0.05)
    assert Gains(v_tis=0.1).v_tis == 0.1  # the upper bound itself is allowed
    assert Incision.from_hole(ORIGIN, DOWN, 1.5e-3, 0.5e-3).d_max == pytest.approx(1e-3)
    assert Incision(ORIGIN, DOWN).mode == "rcm"  # RCM needs no bounds


def _ucm_word(**changes):
    spec = load_spec("ucm-word-6.3")
    for section, values in changes.items():
        spec[section] = values
    return spec


@pytest.mark.parametrize(
    "overrides,field",
    [
        (["tool.radius_mm=-1"], "tool.radius_mm"),
        (["incision.d_min_mm=3"], "incision.d_min_mm"),
        (["incision.d_max_mm=1.6"], "incision.d_cri_mm"),
        (["incision.d_max_mm=600"], "incision.d_max_mm"),
        (["gains.v_tis_mm_s=2000"], "gains.v_tis_mm_s"),
        (["tool.arc_angle_deg=200"], "tool.arc_angle_deg"),
    ],
)
def test_yaml_mistakes_still_name_the_yaml_keys_in_mm(overrides, field):
    with pytest.raises(ConfigError) as err:
        load_scenario("ucm-word-6.3", overrides)
    assert err.value.field == field, str(err.value)


def test_a_hole_narrower_than_the_tool_names_the_yaml_key():
    spec = _ucm_word(incision={"mode": "ucm", "hole_radius_mm": 0.2})  # tool: 0.5 mm radius
    with pytest.raises(ConfigError, match="wider than the tool") as err:
        parse_scenario(spec)
    assert err.value.field == "incision.hole_radius_mm"


def test_every_builtin_scenario_still_loads():
    from qpucm.scenarios.model import builtin_names

    names = builtin_names()
    assert len(names) >= 9
    for name in names:
        sc = load_scenario(name)
        assert sc.tool.length > 0 and sc.gains.v_tis > 0


# -- errors that come early -----------------------------------------------------------------


class _NoName:
    def rows(self, state):  # pragma: no cover - never called
        raise AssertionError

    def margin(self, state):  # pragma: no cover - never called
        raise AssertionError


class _FloatMargin:
    """A constraint whose margin() returns a float, not a qpucm.Margin."""

    name = "floor"

    def rows(self, state):
        nv = state.nx
        return Rows("ineq", np.zeros((1, nv)), np.ones(1), name=self.name)

    def margin(self, state):
        return 0.3


class _Good(_FloatMargin):
    def margin(self, state):
        return Margin(self.name, "height", 1.0, 0.0, 1.0)


class _NotCallable(_FloatMargin):
    margin = 3.0  # type: ignore[assignment]


@pytest.mark.parametrize(
    "bad,message",
    [
        (lambda state: 0.0, r"constraints\[0\] \(<function .*\): has no name, rows, margin"),
        (_NoName(), r"constraints\[0\] \(.*_NoName.*\): has no name;"),
        (_NotCallable(), r"constraints\[0\] \('floor'\): margin is not callable"),
    ],
    ids=["lambda", "no-name", "margin-not-callable"],
)
@pytest.mark.parametrize("controller", ["paper", "qp"])
def test_a_constraint_without_the_protocol_is_refused_at_construction(bad, message, controller):
    sc = load_scenario("rcm-helix-6.2")
    with pytest.raises(ConfigError, match=message):
        prepare(sc, controller, constraints=[bad])


def test_a_constraint_list_that_is_not_a_list_is_refused():
    robot = IdealRobot()
    sc = load_scenario("rcm-helix-6.2")
    with pytest.raises(ConfigError, match="constraints: must be a list"):
        PaperController(robot, sc.tool, sc.incision, sc.path, sc.gains, constraints=_Good())  # type: ignore[arg-type]
    with pytest.raises(
        ConfigError, match=r"constraints\[1\] \(<built-in function len>\): has no name"
    ):
        PaperController(robot, sc.tool, sc.incision, sc.path, sc.gains, constraints=[_Good(), len])  # type: ignore[list-item]


@pytest.mark.parametrize("controller", ["paper", "qp"])
def test_a_margin_that_returns_a_float_fails_at_its_first_evaluation(controller):
    sc = load_scenario("rcm-helix-6.2")
    message = (
        r"constraints\[0\] \('floor'\)\.margin: returned float 0\.3; it must return a qpucm\.Margin"
    )
    with pytest.raises(ConfigError, match=message):
        prepare(sc, controller, constraints=[_FloatMargin()])  # its start is checked
    ctrl, drive = prepare(sc, controller, constraints=[_FloatMargin()], valid_start=False)
    with pytest.raises(ConfigError, match=message):
        ctrl.step(drive.q)
    ctrl, drive = prepare(sc, controller, constraints=[_Good()])  # the same, typed right
    rec = ctrl.step(drive.q)
    assert not rec.stop, rec.reason


def test_a_command_of_the_wrong_shape_raises_and_leaves_the_drive_running():
    robot = IdealRobot()
    drive = Drive(robot, robot.neutral())
    q0 = drive.q.copy()
    for bad in (np.zeros(5), np.zeros((6, 1)), np.zeros(7), 0.0):
        with pytest.raises(CommandError, match=r"shape \(6,\)") as err:
            drive.command(bad, 0.01)
        assert isinstance(err.value, QpucmError) and isinstance(err.value, ValueError)
        assert err.value.expected == (6,) and err.value.got == np.shape(bad)
        assert str(np.shape(bad)) in str(err.value)
    with pytest.raises(CommandError, match="6 joint velocities"):
        drive.command(["a"] * 6, 0.01)
    assert not drive.stopped and np.array_equal(drive.q, q0)
    step = drive.command(np.full(6, 1e-3), 0.01)  # the drive still runs
    assert not step.stopped and not np.array_equal(step.q, q0)


def test_a_non_finite_command_stops_the_robot_and_says_so():
    robot = IdealRobot()
    drive = Drive(robot, robot.neutral())
    qdot = np.zeros(6)
    qdot[2] = math.nan
    step = drive.command(qdot, 0.01)
    assert step.stopped and drive.stopped
    assert "not finite at joints [2]" in step.reason and np.all(step.qdot == 0.0)
    later = drive.command(np.zeros(6), 0.01)
    assert later.stopped and later.reason == step.reason  # it stays stopped, visibly
    with pytest.raises(CommandError):  # a wrong shape raises even then
        drive.command(np.zeros(3), 0.01)


def test_a_remote_drive_raises_on_a_wrong_shape_too(tmp_path):
    from qpucm.link.cli import link_drive
    from qpucm.link.server import ServerProcess

    robot = IdealRobot()
    with ServerProcess(log=tmp_path / "server.log") as proc:
        with link_drive(
            proc.url, robot, robot.neutral(), None, 0.01, watchdog_s=5.0, keys=proc.client_keys
        ) as remote:
            with pytest.raises(CommandError, match=r"shape \(6,\), got shape \(5,\)"):
                remote.command(np.zeros(5), 0.01)
            assert not remote.stopped
            assert not remote.command(np.zeros(6), 0.01).stopped  # still driving
            assert remote.command(np.full(6, math.nan), 0.01).stopped  # stops, visibly


def test_the_readme_loop_with_a_checked_status_ends_on_a_drive_stop():
    sc = load_scenario("rcm-helix-6.2")
    ctrl, drive = prepare(sc, "paper")
    steps = 0
    while not ((rec := ctrl.step(drive.q)).done or rec.stop):
        qdot = rec.qdot if steps < 3 else np.full_like(rec.qdot, math.nan)
        if drive.command(qdot, sc.dt).stopped:
            break
        steps += 1
    assert steps == 3 and drive.stopped and "not finite" in drive.reason


# -- the approach does not count against the path's progress ---------------------------------


def test_progress_watch_restart_counts_the_stall_from_its_time():
    watch = ProgressWatch(2.0, 2e-3, 0.04, joints=6)
    assert watch.update(0.0, 5.0, ()) != ""  # 5 s without progress since t = 0
    watch.restart(5.0)
    assert watch.state[kp.SINCE] == 5.0 and watch.state[kp.RUN_STEPS] == 0.0
    assert watch.update(0.0, 5.0, ()) == ""
    assert watch.update(0.0, 6.99, ()) == ""
    assert "no progress for 2.0 s" in watch.update(0.0, 7.0, ())


def _outside_helix_spec() -> dict:
    """The helix of rcm-helix-6.2 after an outside start 6 mm from the hole (the direction
    and the tilt of outside-6.1's start)."""
    spec = load_spec("rcm-helix-6.2")
    offset = 6.0 * np.array([6.0, 4.0, 8.0]) / np.linalg.norm([6.0, 4.0, 8.0])
    spec["name"] = "outside-then-helix"
    spec["start"] = {
        "phase": "outside",
        "tip_offset_mm": [round(float(x), 6) for x in offset],
        "tilt_deg": [8, -5, 0],
    }
    return spec


def test_the_watch_restarts_when_the_path_begins():
    sc = parse_scenario(_outside_helix_spec())
    ctrl, drive = prepare(sc, "paper")
    for _ in range(2000):
        rec = ctrl.step(drive.q)
        assert not rec.stop, rec.reason
        if rec.phase == "inside":
            break
        drive.command(rec.qdot, sc.dt)
    k = ctrl.steps - 1  # the step that entered the hole
    assert rec.phase == "inside" and k * sc.dt > sc.safety.no_progress_s  # a long approach
    assert ctrl.progress.state[kp.SINCE] == pytest.approx(k * sc.dt)


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["paper", "qp"])
def test_an_outside_start_then_the_helix_completes_with_default_safety(controller):
    sc = parse_scenario(_outside_helix_spec())
    assert sc.safety.no_progress_s == 2.0  # the default
    record = run_scenario(sc, controller)
    assert record.completed, record.reason
    m = record.metrics()
    assert m["path_progress"] == pytest.approx(1.0) and m["breaches"]["total"] == 0


def test_the_public_names_are_the_checked_classes():
    assert qpucm.Gains is Gains and qpucm.Incision is Incision and qpucm.Drive is Drive
