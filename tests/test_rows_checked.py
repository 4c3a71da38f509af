"""Rows are checked (issue 25 item 5) and ``print(build)`` names each block's unit (issue 26).

A constraint of the user's that turns bad after a few steps (a kind outside the closed set,
NaN in M or v, a wrong shape, a box with NaN, a NaN margin...) stops the run with a reason
naming the constraint, the kind and the fault: in the QP controller (its reference engine,
and its compiled one, which ``auto`` picks for a user's plain constraint: the rows are
Python's, the rest of the step the kernels'), and in the paper's controller, which checks
what it reads of a constraint (its rows and its margin) as the QP does. Never dropped, never
solved.
"""

from __future__ import annotations

import numpy as np
import pytest

import qpucm
from qpucm.constraints import RCMEquality, UCMPolyhedral
from qpucm.constraints.base import ROW_KINDS, Bounds, Margin, Rows, checked
from qpucm.controllers.base import StepRecord
from qpucm.exceptions import ConfigError, RowsError
from qpucm.geometry.incision import Incision
from qpucm.qp import BuildOptions, ConstraintRows, build_qp, solve
from qpucm.scenes import pose_through_hole
from qpucm.tasks.objectives import Regularisation
from qpucm.tasks.state import State

SCENARIO = "ucm-word-6.3"  # the ideal robot: a quick reference step
GOOD_FROM = 3  # the constraint's rows are valid for its first calls, then turn bad
NAME = "organ"


def _valid_rows(state: State) -> Rows:
    """One inequality row that never binds: x0 <= 1e3 (row units)."""
    M = np.zeros((3, state.nx))
    M[0, 0] = 1.0
    return Rows("ineq", M, np.full(3, 1e3), name=NAME)


def _hand_built_kind(state: State, kind: str) -> Rows:
    """Valid rows whose kind is changed past the constructor (as a user might)."""
    r = _valid_rows(state)
    object.__setattr__(r, "kind", kind)
    return r


def _nan_in_M(state: State) -> Rows:
    r = _valid_rows(state)
    M = r.M.copy()
    M[2, 1] = np.nan
    return Rows("ineq", M, r.v, name=NAME)


def _nan_in_v(state: State) -> Rows:
    r = _valid_rows(state)
    v = r.v.copy()
    v[2] = np.nan
    return Rows("eq", r.M, v, name=NAME)


def _wrong_M_shape(state: State) -> Rows:
    return Rows("ineq", np.zeros((3, state.nx - 1)), np.ones(3), name=NAME)


def _wrong_v_length(state: State) -> Rows:
    return Rows("ineq", np.zeros((3, state.nx)), np.ones(2), name=NAME)


def _nan_box(state: State) -> Bounds:
    lb = np.full(state.nx, -1.0)
    lb[2] = np.nan
    return Bounds(lb, np.ones(state.nx), NAME)


def _short_box(state: State) -> Bounds:
    return Bounds(-np.ones(state.nx - 2), np.ones(state.nx - 2), NAME)


def _not_rows(state: State) -> object:
    return (np.zeros((1, state.nx)), np.ones(1))


#: fault -> (the bad rows, the kind and the fault the reason must name)
FAULTS = {
    "Eq": (lambda s: Rows("Eq", np.zeros((1, s.nx)), np.ones(1)), "'Eq'", "not a kind of row"),
    "geq": (lambda s: _hand_built_kind(s, "geq"), "'geq'", "not a kind of row"),
    "nan-in-M": (_nan_in_M, "'ineq'", "M holds nan at row 2, column 1"),
    "nan-in-v": (_nan_in_v, "'eq'", "v holds nan at row 2"),
    "wrong-M-shape": (_wrong_M_shape, "'ineq'", "M has shape (3, 5) float64, expected a (k, 6)"),
    "wrong-v-length": (_wrong_v_length, "'ineq'", "v has shape (2,) float64, expected (3,)"),
    "nan-in-box": (_nan_box, "bounds", "lb holds nan at entry 2"),
    "short-box": (_short_box, "bounds", "lb has shape (4,) float64, expected (6,)"),
    "not-rows": (_not_rows, "rows(state)", "returned tuple"),
}


class TurnsBad:
    """A user's constraint, valid for its first ``GOOD_FROM`` calls of ``rows``, then
    returning ``bad(state)``; its margin is always valid (far from its bound)."""

    name = NAME

    def __init__(self, bad) -> None:
        self.bad = bad
        self.calls = 0

    def rows(self, state: State):
        self.calls += 1
        return _valid_rows(state) if self.calls <= GOOD_FROM else self.bad(state)

    def margin(self, state: State) -> Margin:
        return Margin(self.name, "height", 1.0, 0.0, 1.0)


class MarginTurnsBad(TurnsBad):
    """Valid rows; a margin that turns bad (``bad_margin``) after ``GOOD_FROM`` calls."""

    def __init__(self, bad_margin) -> None:
        super().__init__(_valid_rows)
        self.bad_margin = bad_margin
        self.margins = 0

    def margin(self, state: State):
        self.margins += 1
        return super().margin(state) if self.margins <= GOOD_FROM else self.bad_margin


def _run(constraint, controller: str, engine: str = "reference", steps: int = 40) -> StepRecord:
    """The README's loop, ``steps`` at most: the last record."""
    over = [f"controller={controller}", "max_time_s=1"]
    if controller == "qp":
        over.append(f"qp.engine={engine}")
    sc = qpucm.load_scenario(SCENARIO, over)
    ctrl, drive = qpucm.prepare(sc, constraints=[constraint])
    if controller == "qp":  # auto: the compiled step, with the user's rows from Python
        want = "reference" if engine == "reference" else "compiled"
        assert ctrl.engine == want  # type: ignore[attr-defined]
    rec = None
    for _ in range(steps):
        rec = ctrl.step(drive.q)
        if rec.done or rec.stop:
            break
        assert not drive.command(rec.qdot, sc.dt).stopped
    assert rec is not None
    return rec


CONTROLLERS = [("qp", "reference"), ("qp", "auto"), ("qp", "compiled"), ("paper", "")]


@pytest.mark.parametrize(("controller", "engine"), CONTROLLERS)
@pytest.mark.parametrize("fault", list(FAULTS))
def test_a_bad_row_stops_the_run_naming_the_constraint_kind_and_fault(controller, engine, fault):
    bad, kind, what = FAULTS[fault]
    c = TurnsBad(bad)
    rec = _run(c, controller, engine)
    assert rec.stop, rec
    assert f"constraint '{NAME}'" in rec.reason, rec.reason
    assert kind in rec.reason and what in rec.reason, rec.reason
    assert c.calls == GOOD_FROM + 1  # the first bad step stops it: checked every step
    assert not rec.qdot.any()


@pytest.mark.parametrize(("controller", "engine"), CONTROLLERS)
def test_a_valid_users_constraint_still_runs(controller, engine):
    c = TurnsBad(_valid_rows)
    rec = _run(c, controller, engine, steps=15)
    assert not rec.stop, rec.reason
    assert c.calls >= 15


@pytest.mark.parametrize(("controller", "engine"), CONTROLLERS)
@pytest.mark.parametrize(
    ("bad_margin", "what"),
    [
        (Margin(NAME, "height", 1.0, 0.0, float("nan")), "margin(state) returned margin nan"),
        (Margin(NAME, "height", float("nan"), 0.0, 1.0), "margin(state) returned value nan"),
        (0.3, "margin(state) returned float"),
    ],
)
def test_a_margin_that_cannot_be_graded_stops_the_run(controller, engine, bad_margin, what):
    rec = _run(MarginTurnsBad(bad_margin), controller, engine)
    assert rec.stop and f"constraint '{NAME}'" in rec.reason and what in rec.reason, rec.reason


class Corrected(TurnsBad):
    """A user's constraint with a second-order correction of its own."""

    def corrected(self, rows: Rows, state: State, x: np.ndarray, after: State) -> Rows:
        return rows


def test_the_compiled_engine_refuses_a_constraint_with_a_correction_naming_it():
    """Corrections run in the reference step's rounds: ``compiled`` refuses such a
    constraint at construction (``auto`` runs the reference step)."""
    sc = qpucm.load_scenario(SCENARIO, ["controller=qp", "qp.engine=compiled"])
    with pytest.raises(ConfigError, match="constraint 'organ' .*corrected"):
        qpucm.prepare(sc, constraints=[Corrected(_valid_rows)])
    sc = qpucm.load_scenario(SCENARIO, ["controller=qp"])
    auto, _ = qpucm.prepare(sc, constraints=[Corrected(_valid_rows)])
    assert auto.engine == "reference"  # type: ignore[attr-defined]


def _box(state: State) -> Bounds:
    return Bounds(-np.full(state.nx, 1e3), np.full(state.nx, 1e3), NAME)


def test_auto_hands_a_box_constraint_over_to_the_reference_step():
    """A box has no place in the compiled step's problem: at the first inside step ``auto``
    hands over to the reference step, which runs; ``compiled`` stops, saying why."""
    c = BoxFromStart()
    sc = qpucm.load_scenario(SCENARIO, ["controller=qp", "max_time_s=1"])
    ctrl, drive = qpucm.prepare(sc, constraints=[c])
    assert ctrl.engine == "compiled"  # type: ignore[attr-defined]
    for _ in range(10):
        rec = ctrl.step(drive.q)
        assert not rec.stop, rec.reason
        drive.command(rec.qdot, sc.dt)
    assert ctrl.engine == "reference" and "bounds" in ctrl.handover  # type: ignore[attr-defined]
    assert ctrl.steps == 10
    rec = _run(BoxFromStart(), "qp", "compiled")
    assert rec.stop and "need qp.engine: reference" in rec.reason, rec.reason
    assert f"constraint '{NAME}'" in rec.reason


class BoxFromStart(TurnsBad):
    """Valid box rows from the first call."""

    def __init__(self) -> None:
        super().__init__(_box)

    def rows(self, state: State):
        self.calls += 1
        return _box(state)


# -- the pieces -----------------------------------------------------------------------------


@pytest.fixture()
def state(tools) -> State:
    incision = Incision(np.zeros(3), np.array([0.0, 0.0, -1.0]), "ucm", 1e-3, 1.25e-3, 1.5e-3)
    tool = tools["straight"]
    pose = pose_through_hole(tool, 0.03, np.zeros(3), incision)
    st = State.single(tool, np.zeros(6), pose, np.eye(6), 0.01)
    st.incision = incision  # type: ignore[attr-defined]
    return st


def test_the_kinds_are_a_closed_set_and_the_constructor_lists_them():
    assert ROW_KINDS == ("eq", "ineq", "cone")
    with pytest.raises(RowsError, match=r"'geq': not a kind of row \(allowed: eq, ineq, cone\)"):
        Rows("geq", np.zeros((1, 6)), np.zeros(1))  # type: ignore[arg-type]
    with pytest.raises(ConfigError):  # a RowsError is a ConfigError (and a ValueError)
        Rows("EQ", np.zeros((1, 6)), np.zeros(1))  # type: ignore[arg-type]


def test_build_qp_and_solve_raise_naming_the_constraint(state):
    tasks = [Regularisation(0.05, 1e-4, 1e-9)]
    bad = TurnsBad(_wrong_M_shape)
    bad.calls = GOOD_FROM
    with pytest.raises(RowsError) as err:
        build_qp(state, tasks, [RCMEquality(state.incision, 1.0), bad])
    assert (err.value.constraint, err.value.kind) == (NAME, "ineq")
    bad.calls = GOOD_FROM
    with pytest.raises(RowsError, match="constraint 'organ': rows of kind 'ineq': M has shape"):
        solve(state, tasks, [bad])


def test_a_row_of_no_kind_is_never_dropped_by_the_assembly(state):
    """Past every check (rows stacked by hand), the assembly still refuses it."""
    r = _hand_built_kind(state, "Eq")
    rows = ConstraintRows([r])  # nx None: not checked
    P, c = np.eye(6), np.zeros(6)
    from qpucm.qp.builder import assemble_build

    with pytest.raises(RowsError, match="not a kind of row"):
        assemble_build(P, c, rows, BuildOptions())


def test_a_correction_that_turns_bad_stops_too(state):
    """A constraint's ``corrected`` rows are checked where they enter the QP."""

    class BadCorrection(TurnsBad):
        def corrected(self, rows, state, x, after):
            return _nan_in_v(state)

    from qpucm.qp.corrections import Corrector

    c = BadCorrection(_valid_rows)
    base = ConstraintRows.of(state, [c])
    with pytest.raises(RowsError, match="constraint 'organ': rows of kind 'eq': v holds nan"):
        Corrector(base).round(state, np.zeros(6), state)


def test_a_correction_of_v_alone_is_checked_on_v(state):
    """A correction that keeps M (as qpucm's own do) is checked on v: NaN there stops."""

    class NanShift(TurnsBad):
        def corrected(self, rows, state, x, after):
            return Rows(rows.kind, rows.M, rows.v * np.nan, name=rows.name)

    from qpucm.qp.corrections import Corrector

    base = ConstraintRows.of(state, [NanShift(_valid_rows)])
    with pytest.raises(RowsError, match="'ineq': v holds nan at row 0"):
        Corrector(base).round(state, np.zeros(6), state)


@pytest.mark.parametrize("option", ["qp.hierarchy=lexicographic", "qp.on_infeasible=slack"])
def test_every_hierarchy_and_slack_stop_on_a_bad_row(option):
    sc = qpucm.load_scenario(SCENARIO, ["controller=qp", "max_time_s=1", option])
    ctrl, drive = qpucm.prepare(sc, constraints=[TurnsBad(_nan_in_M)])
    for _ in range(GOOD_FROM + 1):
        rec = ctrl.step(drive.q)
        if rec.stop:
            break
        drive.command(rec.qdot, sc.dt)
    assert rec.stop and "constraint 'organ': rows of kind 'ineq': M holds nan" in rec.reason
    assert rec.solver_status == "bad rows"


def test_checked_passes_valid_rows_through_unchanged(state):
    r = _valid_rows(state)
    assert checked(r, 6, NAME) is r
    b = Bounds(np.full(6, -np.inf), np.full(6, np.inf))  # an infinite bound is no bound
    assert checked(b, 6, NAME) is b
    with pytest.raises(RowsError, match="M holds inf"):
        checked(Rows("ineq", np.full((1, 6), np.inf), np.ones(1)), 6, NAME)
    cone = Rows("cone", np.zeros((2, 6)), np.zeros(2), radius=-1.0)
    with pytest.raises(RowsError, match="radius is -1.0"):
        checked(cone, 6, NAME)


def test_print_build_names_each_blocks_units(state):
    inc = state.incision
    tasks = [Regularisation(0.05, 1e-4, 1e-9)]
    strokes = Bounds(-np.ones(6), np.ones(6), "stroke")

    class Box:
        name = "stroke"

        def rows(self, state):
            return strokes

        def margin(self, state):  # pragma: no cover - not graded here
            return Margin(self.name, "q", 0.0, 1.0, 1.0)

    cons = [UCMPolyhedral(inc, 16), RCMEquality(inc, 1.0), Box()]
    text = str(build_qp(state, tasks, cons, BuildOptions(slack_weight=1e6)))
    lines = text.splitlines()
    assert lines[1].startswith("  objective:") and "regularisation" in lines[1]
    assert "(mm/s)^2" in lines[1]
    assert "ucm-polyhedral: 16 ineq rows, mm of motion over one step" in text
    assert "rcm: 2 eq rows, mm of motion over one step" in text
    assert "stroke: bounds on 6 variables, x's units" in text and "rad/s" in text
    assert "slack: 18 variables, their rows' units, priced at 1e+06 per unit^2" in text

    from qpucm.constraints import AlignmentEquality

    text = str(build_qp(state, tasks, [AlignmentEquality(inc, 1.0)]))
    assert "alignment: 2 eq rows, mrad over one step" in text and "  slack:" not in text
