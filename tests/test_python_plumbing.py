"""The compiled step's plain-Python constraint path, made cheap (issue 25) without a check
less: the usual rows' shortcut (:func:`qpucm.constraints.base.usual_rows`) accepts only what
the full check accepts, and sends every planted fault to it (whose message names it); the
Python block is written in place and refuses rows of another layout; what a constraint is
given is still its own copy at each step."""

from __future__ import annotations

import numpy as np
import pytest

import qpucm
from qpucm.constraints.base import Margin, Rows, checked, usual_rows
from qpucm.controllers.compiled_extras import _jacobian as compiled_jacobian
from qpucm.controllers.python_rows import PythonRows
from qpucm.exceptions import RowsError
from qpucm.tasks.state import State

NX = 6
RNG_SEED = 25


def _rows(rng: np.random.Generator, k: int, kind: str = "ineq", shift: bool = False) -> Rows:
    M = rng.standard_normal((k, NX))
    v = rng.standard_normal(k)
    return Rows(kind, M, v, name="c", shift=rng.standard_normal((k, 2)) if shift else None)  # type: ignore[arg-type]


def _with(r: Rows, **fields: object) -> Rows:
    """``r`` with ``fields`` changed past the constructor (as a user's code might)."""
    out = Rows(r.kind, r.M, r.v, r.radius, r.name, r.shift)
    for name, value in fields.items():
        object.__setattr__(out, name, value)
    return out


def _planted(rng: np.random.Generator, r: Rows, label: str, value: float) -> Rows:
    """``r`` with ``value`` at a seeded place of its array ``label`` (M, v or shift)."""
    a = getattr(r, label).copy()
    a.flat[rng.integers(a.size)] = value
    return _with(r, **{label: a})


def test_the_shortcut_accepts_only_what_the_full_check_accepts():
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(200):
        r = _rows(rng, int(rng.integers(0, 6)), str(rng.choice(["eq", "ineq"])), rng.random() < 0.5)
        assert usual_rows(r, NX) and r.fault(NX) == ""
        assert checked(r, NX, "c") is r
        huge = _with(r, M=np.full(r.M.shape, 1e308))  # a sum would overflow; no entry does
        assert usual_rows(huge, NX) and huge.fault(NX) == ""


@pytest.mark.parametrize("label", ["M", "v", "shift"])
@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_a_value_that_is_not_finite_goes_to_the_full_check_and_is_named(label, value):
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(50):
        bad = _planted(rng, _rows(rng, int(rng.integers(1, 5)), shift=True), label, value)
        assert not usual_rows(bad, NX)
        with pytest.raises(RowsError, match=f"{label} holds {value}"):
            checked(bad, NX, "c")


def _faults(r: Rows) -> dict[str, Rows]:
    """Rows the shortcut must leave to the full check: faults and unusual forms."""
    k = r.M.shape[0]
    return {
        "M columns": _with(r, M=np.zeros((k, NX + 1))),
        "M 1-D": _with(r, M=np.zeros(NX)),
        "v rows": _with(r, v=np.zeros(k + 1)),
        "v 2-D": _with(r, v=np.zeros((k, 1))),
        "shift shape": _with(r, shift=np.zeros((k, 3))),
        "shift list": _with(r, shift=[[0.0, 0.0]] * k),
        "M list": _with(r, M=r.M.tolist()),
        "M ints": _with(r, M=np.zeros((k, NX), dtype=np.int64)),
        "M big-endian": _with(r, M=r.M.astype(">f8")),
        "M float32": _with(r, M=r.M.astype(np.float32)),
        "kind outside the set": _with(r, kind="le"),
        "kind not a str": _with(r, kind=None),
        "cone": Rows("cone", r.M, r.v, radius=-1.0),
    }


def test_every_unusual_form_goes_to_the_full_check_whose_verdict_stands():
    r = _rows(np.random.default_rng(RNG_SEED), 3)
    for what, bad in _faults(r).items():
        assert not usual_rows(bad, NX), what
        fault = bad.fault(NX)
        if fault:  # refused: the full check's own message, naming the constraint
            with pytest.raises(RowsError, match="organ") as err:
                checked(bad, NX, "organ")
            assert fault in str(err.value), what
        else:  # an unusual form the full check takes (ints, float32, big-endian)
            assert checked(bad, NX, "c") is bad, what


def test_python_rows_refuses_each_fault_naming_the_constraint():
    r = _rows(np.random.default_rng(RNG_SEED), 3)
    state = State.single(None, np.zeros(NX), None, np.eye(NX), 0.01)  # type: ignore[arg-type]
    for what, bad in _faults(r).items():
        if bad.fault(NX) == "" and bad.kind != "cone":
            continue

        class Returns:
            name = "organ"

            def rows(self, state: State, bad: Rows = bad) -> Rows:
                return bad

        with pytest.raises(RowsError, match="organ") as err:
            PythonRows([Returns()], equality_first=False).rows(state)
        assert err.value.fault, what


def _block(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return np.zeros((n, NX)), np.full(n, np.inf), np.full(n, -np.inf)


def test_the_block_is_written_in_order_and_refuses_another_layout():
    rng = np.random.default_rng(RNG_SEED)
    rows = [_rows(rng, 2, "ineq"), _rows(rng, 1, "eq"), _rows(rng, 3, "ineq")]
    py = PythonRows([Keeps(), Keeps(), Keeps()], equality_first=True)
    assert not py.write(rows, *_block(6))  # no layout yet
    layout = py.layout_of(rows)
    assert py.arrange(layout) == (1, 5)
    A, upper, lower = _block(6)
    assert py.write(rows, A, upper, lower)
    order = [rows[1], rows[0], rows[2]]  # the equality first
    np.testing.assert_array_equal(A, np.vstack([r.M for r in order]))
    np.testing.assert_array_equal(upper, np.concatenate([r.v for r in order]))
    assert lower[0] == rows[1].v[0] and np.all(lower[1:] == -np.inf)
    again = [_rows(rng, 2, "ineq"), _rows(rng, 1, "eq"), _rows(rng, 3, "ineq")]
    A2, upper2, lower2 = _block(6)  # a new block: views of it, not of the old one
    assert py.write(again, A2, upper2, lower2)
    np.testing.assert_array_equal(A2[1:3], again[0].M)
    np.testing.assert_array_equal(A[1:3], rows[0].M)
    assert not py.write([rows[0], _rows(rng, 2, "eq"), rows[2]], A2, upper2, lower2)
    assert not py.write([rows[0], rows[1], _rows(rng, 3, "eq")], A2, upper2, lower2)


class Keeps:
    """A constraint that keeps every state it is given (as one may)."""

    name = "keeper"

    def __init__(self) -> None:
        self.states: list[State] = []
        self.seen: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def rows(self, state: State) -> Rows:
        return Rows("ineq", np.zeros((1, state.nx)), np.array([1e3]), name=self.name)

    def margin(self, state: State) -> Margin:
        inst = state.main
        self.states.append(state)
        self.seen.append((inst.pose.R.copy(), inst.pose.p.copy(), inst.J.copy()))
        return Margin(self.name, "nothing", 0.0, 1.0, 1.0)


def test_a_kept_state_is_the_constraints_own_on_the_compiled_step():
    sc = qpucm.load_scenario("ucm-spiral-curved-7.3", ["controller=qp", "qp.engine=compiled"])
    keeper = Keeps()
    ctrl, drive = qpucm.prepare(sc, constraints=[keeper])
    assert ctrl.engine == "compiled"  # type: ignore[attr-defined]
    for _ in range(60):
        rec = ctrl.step(drive.q)
        assert not rec.stop, rec.reason
        drive.command(rec.qdot, sc.dt)
    inside = [i for i, s in enumerate(keeper.states) if s.main.jacobian is compiled_jacobian]
    assert len(inside) > 10  # graded by the compiled step's Python path
    for i in inside:
        inst = keeper.states[i].main
        R, p, J = keeper.seen[i]
        np.testing.assert_array_equal(inst.pose.R, R)  # later steps did not write into it
        np.testing.assert_array_equal(inst.pose.p, p)
        np.testing.assert_array_equal(inst.J, J)
        fresh = State.single(inst.tool, inst.q, inst.pose, inst.J, sc.dt)  # what a user builds
        assert inst.name == fresh.main.name and inst.columns == fresh.main.columns
        assert keeper.states[i].nx == fresh.nx and keeper.states[i].dt == sc.dt
    moved = [not np.array_equal(keeper.seen[i][1], keeper.seen[j][1])
             for i, j in zip(inside, inside[1:], strict=False)]  # fmt: skip
    assert any(moved)  # the test can tell one step's pose from the next
