"""The compiled step, open (issue 25 items 2 and 3): a user's plain-Python constraint and
every solver run on it, with the rest of the step in the kernels.

* A user's half-space (``test_margins.Floor``) that blocks the word: the compiled step's
  commands are the reference step's (to 1e-12 relative: the same numbers in the same order,
  seen equal bit for bit here), and the floor's true margin, recomputed from the recorded
  poses, never goes below -1e-9 m while it does reach its bound.
* Every native solver and a ``qpsolvers:`` name on the compiled step: the kernels build the
  problem, the solver solves it on the step's own arrays; the commands are the reference
  step's to 1e-9 relative (the solvers see the same problem; their warm starts follow the
  same sequence), and their solves and times are counted.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_margins import FLOOR_BLOCKING_M, Floor

import qpucm
from qpucm.controllers.base import StepRecord
from qpucm.scenarios.runner import run_prepared
from qpucm.simulation.record import RunRecord
from qpucm.solvers import available_solvers


def _run(
    name: str, overrides: list[str], solver: str | None = None, constraints: tuple = ()
) -> tuple[qpucm.Controller, list[StepRecord], RunRecord]:
    sc = qpucm.load_scenario(name, overrides)
    ctrl, drive = qpucm.prepare(sc, "qp", solver, constraints=list(constraints))
    steps: list[StepRecord] = []
    step = ctrl.step

    def recorded(q: np.ndarray, pose: object = None) -> StepRecord:
        rec = step(q, pose)
        steps.append(rec)
        return rec

    ctrl.step = recorded  # type: ignore[method-assign]
    return ctrl, steps, run_prepared(sc, ctrl, drive)


def _commands(steps: list[StepRecord]) -> np.ndarray:
    return np.array([s.qdot for s in steps])


@pytest.fixture(scope="module")
def floor_runs() -> dict[str, tuple]:
    out = {}
    for engine in ("reference", "compiled"):
        floor = Floor([0.0, 0.0, FLOOR_BLOCKING_M], [0.0, 0.0, 1.0])
        over = ["max_time_s=8", f"qp.engine={engine}"]
        out[engine] = (*_run("ucm-word-6.3", over, constraints=(floor,)), floor)
    return out


def test_a_users_plain_constraint_runs_on_the_compiled_step(floor_runs):
    ctrl, steps, record, _ = floor_runs["compiled"]
    assert ctrl.engine == "compiled"  # type: ignore[attr-defined]
    ref = _commands(floor_runs["reference"][1])
    got = _commands(steps)
    assert got.shape == ref.shape
    scale = np.abs(ref).max()
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 * scale)


def test_the_floor_holds_at_every_recorded_pose_and_binds(floor_runs):
    ctrl, steps, record, floor = floor_runs["compiled"]
    tip = ctrl.tool.tip
    R, p = record.pose[:, :3, :3], record.pose[:, :3, 3]
    height = (R @ tip + p)[:, 2] - FLOOR_BLOCKING_M  # from the poses, afresh
    assert height.min() >= -1e-9
    assert height.min() <= 1e-5  # it held the tool: the rows were in the QP
    inside = [s for s in steps if s.phase == "inside"]
    assert all("floor" in s.margins for s in inside)
    np.testing.assert_allclose(record.margin_series("floor"), height, rtol=0, atol=1e-12)


SOLVERS = [s for s in ("osqp", "proxqp", "clarabel", "qpsolvers:daqp") if s in available_solvers()]


_LEVELS = [("osqp", "rcm-helix-6.2"), ("qpsolvers:daqp", "rcm-helix-6.2"), ("osqp", "ucm-word-6.3")]


@pytest.mark.parametrize(
    ("solver", "hierarchy", "scenario"),
    [(s, "weighted", "rcm-helix-6.2") for s in SOLVERS]
    + [(s, "lexicographic", sc) for s, sc in _LEVELS if s in SOLVERS],
)
def test_every_solver_runs_on_the_compiled_step(solver, hierarchy, scenario):
    """The weighted QP and the lexicographic levels (a second backend on the second level;
    its kept rows after the RCM rows, or last under UCM)."""
    over = ["max_time_s=1.5", f"qp.hierarchy={hierarchy}"]
    ctrl, steps, _ = _run(scenario, [*over, "qp.engine=compiled"], solver)
    assert ctrl.engine == "compiled"  # type: ignore[attr-defined]
    _, ref_steps, _ = _run(scenario, [*over, "qp.engine=reference"], solver)
    assert len(steps) == len(ref_steps)
    assert not any(s.stop for s in steps), steps[-1].reason
    ref, got = _commands(ref_steps), _commands(steps)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9 * np.abs(ref).max())
    inside = [s for s in steps if s.phase == "inside"]
    assert all(s.solves >= 1 and s.solve_s > 0.0 for s in inside)
    assert [s.solves for s in inside] == [s.solves for s in ref_steps if s.phase == "inside"]


def _planted(monkeypatch: pytest.MonkeyPatch, fault: str, start: int) -> dict[str, int]:
    """OSQP's attempts (the one code both engines' solves run) from the ``start``-th on: x
    not finite (``nan``; ``nan_once``: that attempt alone, its retry from a fresh state
    finds it) or the backend's failure (``fails``). Returns the attempts' count."""
    from qpucm.solvers.osqp_ import OSQPSolver

    real, calls = OSQPSolver._attempt, {"n": 0}

    def attempt(self: OSQPSolver, problem: object) -> tuple:
        got = real(self, problem)  # type: ignore[arg-type]
        calls["n"] += 1
        if calls["n"] < start or (fault == "nan_once" and calls["n"] > start):
            return got
        if fault == "fails":
            return (False, "planted failure", *got[2:5], None)
        return (True, *got[1:5], np.full(len(got[5]), np.nan))

    monkeypatch.setattr(OSQPSolver, "_attempt", attempt)
    return calls


@pytest.mark.parametrize("fault", ["nan_once", "nan", "fails"])
def test_a_backend_failure_on_the_compiled_step_is_the_reference_steps(monkeypatch, fault):
    """A backend's solve that fails on the compiled step (the bound solve, its refusal in
    the kernels' residual check, its retry) ends as on the reference step: an x that is not
    finite once is retried from a fresh state and the run goes on (commands to 1e-9
    relative, as above); from then on, the robot stops at the same step with the same
    reason, status and residual, every step with the same solves and iterations. (A step
    that goes on after a failed refinement records, on the compiled step with a backend,
    the failed solve's status and residual, the reference the last kept one's: those steps'
    status is not compared here.)"""
    over = ["max_time_s=1.5"]
    runs = {}
    for engine in ("compiled", "reference"):
        calls = _planted(monkeypatch, fault, 200)
        ctrl, steps, _ = _run("rcm-helix-6.2", [*over, f"qp.engine={engine}"], "osqp")
        assert calls["n"] > 200
        runs[engine] = steps
        monkeypatch.undo()  # the next engine's attempts counted from the first
    got, ref = runs["compiled"], runs["reference"]
    assert len(got) == len(ref)
    assert [(s.stop, s.reason, s.solves, s.iterations_total) for s in got] == [
        (s.stop, s.reason, s.solves, s.iterations_total) for s in ref
    ]
    assert (got[-1].solver_status, got[-1].residual) == (ref[-1].solver_status, ref[-1].residual)
    assert got[-1].stop == (fault != "nan_once")
    if fault != "nan_once":
        assert ("x not finite" if fault == "nan" else "planted failure") in got[-1].reason
    np.testing.assert_allclose(
        _commands(got), _commands(ref), rtol=0, atol=1e-9 * np.abs(_commands(ref)).max()
    )
