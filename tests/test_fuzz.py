"""Attacks: hypothesis on scenario files and on random tools, incisions and paths (the
10,000 fuzzed messages at the robot server are in ``tests/test_link_fuzz.py``)."""

from __future__ import annotations

import copy
import math

import numpy as np
import yaml
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from qpucm.controllers.base import Gains
from qpucm.controllers.paper import PaperController
from qpucm.controllers.qp import QPController
from qpucm.exceptions import GeometryError, QpucmError
from qpucm.geometry.incision import Incision
from qpucm.geometry.se3 import Pose, so3_exp
from qpucm.geometry.tools import ArcTool, StraightTool
from qpucm.robots import IdealRobot
from qpucm.scenarios import load_scenario, load_spec, parse_scenario
from qpucm.scenarios.model import TOP_KEYS
from qpucm.scenarios.runner import run_scenario
from qpucm.tasks.alignment import AlignmentTask
from qpucm.tasks.geometry import snapshot
from qpucm.tasks.lateral import LateralTask

# -- random scenario files: accepted, or exactly one qpucm error --------------------------

BASE = [load_spec(n) for n in ("ucm-word-6.3", "rcm-helix-6.2", "outside-6.1")]
KEYS = [*TOP_KEYS, "bogus"]  # every top-level key, and one that is not
SUB = [
    "type",
    "length_mm",
    "radius_mm",
    "shaft_length_mm",
    "arc_angle_deg",
    "d_min_mm",
    "d_max_mm",
    "d_cri_mm",
    "mode",
    "normal",
    "centre_mm",
    "entry_mm",
    "turns",
    "pitch_mm",
    "phase",
    "lambda",
    "beta",
    "margin_mm",
    "ucm_form",
    "points_mm",
    "x",
]
values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(10**6), 10**6)
    | st.text(max_size=10)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.sampled_from(["line", "helix", "arc", "straight", "ucm", "rcm", "inside", "qp"]),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.sampled_from(SUB), inner, max_size=4)
    ),
    max_leaves=12,
)


@st.composite
def scenario_texts(draw) -> str:
    if draw(st.integers(0, 9)) == 0:  # raw text: bad YAML, not a mapping, ...
        return draw(st.text(max_size=60))
    spec = copy.deepcopy(draw(st.sampled_from(BASE)))
    for _ in range(draw(st.integers(1, 3))):
        key = draw(st.sampled_from(KEYS))
        if isinstance(spec.get(key), dict) and draw(st.booleans()):
            spec[key][draw(st.sampled_from(SUB))] = draw(values)  # one field of a section
        elif draw(st.booleans()):
            spec[key] = draw(values)
        else:
            spec.pop(key, None)
    return yaml.safe_dump(spec, allow_unicode=True)


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(text=scenario_texts())
def test_random_scenario_files_load_or_raise_one_qpucm_error(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("sc") / "random.yaml"
    path.write_text(text, encoding="utf-8")
    try:
        load_scenario(str(path))
    except QpucmError as err:
        assert str(err).strip()  # a message, on one line once the CLI joins it


# -- random tools, incisions, paths: no NaN, hard constraints where feasible ---------------

tools = st.one_of(
    st.builds(StraightTool, st.floats(0.02, 0.1)),
    st.builds(ArcTool, st.floats(0.0, 0.06), st.floats(0.005, 0.05), st.floats(0.1, 1.5)),
)


rotvecs = st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3).map(np.array)
points = st.lists(st.floats(-0.1, 0.1), min_size=3, max_size=3).map(np.array)


@settings(max_examples=300, deadline=None)
@given(tool=tools, x=points)
def test_closest_point_is_finite_and_no_farther_than_the_ends(tool, x):
    cp = tool.closest_point(x)
    assert np.all(np.isfinite(cp.point)) and np.all(np.isfinite(cp.tangent))
    dist = np.linalg.norm(x - cp.point)
    for s in np.linspace(0.0, tool.length, 41):
        assert dist <= np.linalg.norm(x - tool.point(s)) + 1e-9


@settings(max_examples=300, deadline=None)
@given(tool=tools, w=rotvecs, p=points, s=st.floats(0.0, 1.0), off=points)
def test_jacobians_are_finite_or_a_geometry_error(tool, w, p, s, off):
    pose = Pose(so3_exp(w), p)
    centre = pose.act(tool.point(s * tool.length) + 0.02 * off)  # within 2 mm of the tool
    snap = snapshot(pose, tool, Incision(centre, np.array([0.0, 0.0, -1.0]), "rcm"))
    assert math.isfinite(snap.lateral)
    for jac in (LateralTask().jacobian, AlignmentTask().jacobian):
        try:
            L = jac(snap)
        except GeometryError:
            continue
        assert np.all(np.isfinite(L))


def _controller_case(tool, s: float, offset, tilt, mode: str):
    """A pose with the incision near the tool point at ``s`` (fraction of the length; past
    1, beyond the tip along its tangent), and an incision."""
    inc = Incision(np.zeros(3), np.array([0.0, 0.0, -1.0]), mode, 1e-3, 1.25e-3, 1.5e-3)
    R = so3_exp(tilt)
    L = tool.length
    x_e = tool.point(min(s, 1.0) * L) + max(0.0, s - 1.0) * L * tool.tangent(L) + offset
    return Pose(R, inc.centre - R @ x_e), inc


@settings(max_examples=200, deadline=None)
@given(
    tool=tools,
    s=st.floats(0.05, 1.2),
    off=st.lists(st.floats(-2e-3, 2e-3), min_size=3, max_size=3).map(np.array),
    tilt=rotvecs,
    mode=st.sampled_from(["rcm", "ucm"]),
    which=st.sampled_from(["paper", "qp"]),
)
def test_controllers_never_return_nan(tool, s, off, tilt, mode, which):
    from qpucm.scenarios.paths_spec import path_from_spec as build_path

    pose, inc = _controller_case(tool, s, off, tilt, mode)
    path = build_path({"type": "helix", "entry_mm": 5, "radius_mm": 1, "turns": 1})
    robot = IdealRobot()
    cls = PaperController if which == "paper" else QPController
    ctrl = cls(robot, tool, inc, path, Gains(), phase="inside")
    rec = ctrl.step(robot.configuration(pose))
    assert np.all(np.isfinite(rec.qdot)) and np.all(np.isfinite(rec.twist))
    assert not rec.stop or rec.reason  # a stop always says why


@st.composite
def random_ucm_scenarios(draw) -> dict:
    straight = draw(st.booleans())
    tool = (
        {"type": "straight", "length_mm": draw(st.floats(40, 80))}
        if straight
        else {
            "type": "arc",
            "shaft_length_mm": draw(st.floats(30, 50)),
            "radius_mm": draw(st.floats(12, 30)),
            "arc_angle_deg": draw(st.floats(10, 60)),
        }
    )
    d_max = draw(st.floats(0.5, 2.0))
    path = draw(
        st.sampled_from(
            [
                {
                    "type": "helix",
                    "entry_mm": draw(st.floats(8, 20)),
                    "radius_mm": draw(st.floats(0.5, 2)),
                    "pitch_mm": 1,
                    "turns": 1,
                },
                {
                    "type": "spiral",
                    "start_mm": [0, 0, -draw(st.floats(8, 20))],
                    "r_max_mm": draw(st.floats(0.5, 2.5)),
                    "turns": 1,
                },
                {
                    "type": "line",
                    "entry_mm": 5,
                    "length_mm": draw(st.floats(1, 5)),
                    "direction": [draw(st.floats(-1, 1)), draw(st.floats(-1, 1)), -1],
                },
            ]
        )
    )
    return {
        "name": "random",
        "robot": "ideal",
        "controller": "qp",
        "Te_s": 0.01,
        "max_time_s": 1.5,
        "tool": tool,
        "path": path,
        "start": {"phase": "inside"},
        "incision": {
            "mode": "ucm",
            "d_min_mm": 0.8 * d_max,
            "d_max_mm": d_max,
            "d_cri_mm": 1.2 * d_max,
        },
        "gains": {"lambda": draw(st.floats(0.1, 10)), "v_tis_mm_s": draw(st.floats(1, 4))},
        "qp": {"ucm_form": draw(st.sampled_from(["polyhedral", "damper", "soc"]))},
    }


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(spec=random_ucm_scenarios())
def test_qp_keeps_ucm_on_short_random_runs(spec):
    try:
        sc = parse_scenario(spec)
    except QpucmError:
        assume(False)  # e.g. a tool too short for that path: not a feasible problem
        return
    rec = run_scenario(sc)
    m = rec.metrics()
    feasible = rec.completed or rec.reason.startswith("time limit")
    assert np.all(np.isfinite(rec.q)) and np.all(np.isfinite(rec.lateral_m))
    if feasible:
        assert m["inside"]["ucm_violations"] == 0, (spec, m)
    else:  # the QP stopped the robot: it must say why
        assert rec.reason.startswith("robot stopped: ") and len(rec.reason) > 16, rec.reason
