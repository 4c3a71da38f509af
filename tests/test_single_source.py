"""Issue 25 item 1: each formula of the step is written once. The objects users see (the
constraints, the snapshot, the path law, the strokes and the monitor) get their numbers from
the compiled step's own kernels, so a fault planted in a kernel reaches them too.

Each case swaps one kernel for a wrapper that calls it and then moves its output by a known
amount, and checks that the object's answer moves by exactly that amount. The objects'
finite-difference tests (``tests/test_constraints.py``, ``tests/test_tasks.py``) and the
compiled runs' independent oracles (``tests/test_oracles.py``) then check that one source.
"""

from __future__ import annotations

import numpy as np
import pytest

from qpucm.constraints import JointStrokes, RCMEquality, UCMDamper, UCMPolyhedral
from qpucm.constraints.monitor import jacobian_problem
from qpucm.geometry.incision import Incision
from qpucm.geometry.paths import LinePath
from qpucm.geometry.tools import ArcTool, SplineTool, StraightTool
from qpucm.kernels import inside_qp as kq
from qpucm.kernels import path_law as kpl
from qpucm.robots.base import JointLimits
from qpucm.scenes import pose_through_hole
from qpucm.tasks.path_following import PathFollowingTask
from qpucm.tasks.state import State

DT = 0.01
SHIFT = 0.125  # what a planted fault adds, in the output's own unit (exact in doubles)
TOOLS = {
    "straight": (lambda: StraightTool(0.06), 0.030),
    "arc": (lambda: ArcTool(0.03, 0.03, 1.0), 0.047),
    "spline": (lambda: SplineTool(np.array([[0, 0, 0], [0, 0.03, 0], [0.004, 0.05, 0.002]])), 0.04),
}


@pytest.fixture(params=sorted(TOOLS))
def state_and_incision(request):
    make, s = TOOLS[request.param]
    tool = make()
    incision = Incision(
        np.array([0.0, 0.0, 0.1]), np.array([0.0, 0.0, 1.0]), "ucm", 1e-3, 2e-3, 3e-3
    )
    off = np.cross(tool.tangent(s), [0.3, 0.1, 0.7])
    pose = pose_through_hole(tool, s, off * 0.6e-3 / np.linalg.norm(off), incision)
    J = np.random.default_rng(3).normal(size=(6, 6))
    return State.single(tool, np.zeros(6), pose, J, DT), incision


def _planted(monkeypatch, module, name: str, out_arg: int):
    """Swap ``module.name`` for the kernel plus :data:`SHIFT` on its argument ``out_arg``
    (the array it writes)."""
    real = getattr(module, name)

    def faulty(*args):
        got = real(*args)
        args[out_arg][...] += SHIFT
        return got

    monkeypatch.setattr(module, name, faulty)


@pytest.mark.parametrize(
    "make",
    [
        lambda inc: UCMPolyhedral(inc, 8, 0.1e-3),
        lambda inc: RCMEquality(inc, 2.0),
    ],
    ids=["ucm-polyhedral", "rcm"],
)
def test_the_lateral_rows_are_the_kernels(monkeypatch, state_and_incision, make):
    state, incision = state_and_incision
    c = make(incision)
    before = c.rows(state).v.copy()
    _planted(monkeypatch, kq, "lateral_rows", 11)  # v
    assert np.array_equal(c.rows(state).v, before + SHIFT)


def test_the_damper_row_is_the_kernels(monkeypatch, state_and_incision):
    state, incision = state_and_incision
    c = UCMDamper(incision, influence=0.1e-3, xi=0.5)
    before = c.rows(state)
    assert before.norm_shift  # active: 0.6 mm off the centre, past the 0.1 mm influence
    _planted(monkeypatch, kq, "damper_row", 11)
    assert np.array_equal(c.rows(state).v, before.v + SHIFT)


def test_the_mismatch_and_the_snapshots_geometry_are_the_kernels(monkeypatch, state_and_incision):
    state, incision = state_and_incision
    c = UCMPolyhedral(incision, 8)
    x = np.full(6, 0.01)
    before = c.mismatch(state, x, state)
    _planted(monkeypatch, kq, "mismatch", 8)
    assert np.array_equal(c.mismatch(state, x, state), before + SHIFT)
    fresh = State.single(state.main.tool, state.main.q, state.main.pose, state.main.J, DT)
    L = fresh.snapshot(incision).lateral_jacobian.copy()
    _planted(monkeypatch, kq, "plane_geometry", 1)  # L
    again = State.single(state.main.tool, state.main.q, state.main.pose, state.main.J, DT)
    assert np.array_equal(again.snapshot(incision).lateral_jacobian, L + SHIFT)


def test_the_path_law_is_the_kernels(monkeypatch, state_and_incision):
    state, incision = state_and_incision
    snap = state.snapshot(incision)
    path = LinePath(snap.tip_world + [0.0, 0.001, 0.0], np.array([1.0, 0.0, 0.0]), 0.02)
    before = PathFollowingTask(path, 5e-3, -2.0).target(snap)
    _planted(monkeypatch, kpl, "tip_law", 7)  # v_t
    after = PathFollowingTask(path, 5e-3, -2.0).target(snap)
    assert np.array_equal(after.v_t, before.v_t + SHIFT)


def test_the_strokes_margin_and_the_monitors_tests_are_the_kernels(monkeypatch):
    limits = JointLimits(np.full(3, -0.01), np.full(3, 0.02), np.ones(3))
    strokes = JointStrokes(limits)
    q = np.array([0.001, -0.008, 0.015])
    assert strokes.margin_at(q).quantity == "q[1]"  # 2 mm from q_min
    monkeypatch.setattr(kq, "worst_stroke", lambda *a: 2 * 2 + 1)  # joint 2's upper side
    assert strokes.margin_at(q).quantity == "q[2]"
    assert jacobian_problem(np.eye(6)) == ""
    monkeypatch.setattr(kq, "jacobian_ok", lambda *a: 2)
    assert jacobian_problem(np.eye(6)).startswith("robot Jacobian singular")
