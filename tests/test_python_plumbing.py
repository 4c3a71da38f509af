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


class Returns:
    """A constraint whose rows are whatever ``rows_now`` holds (set by the test)."""

    def __init__(self, name: str, rows: object) -> None:
        self.name = name
        self.rows_now = rows

    def rows(self, state: State) -> object:
        return self.rows_now


def test_put_writes_what_write_writes_and_refuses_what_the_full_check_refuses():
    rng = np.random.default_rng(RNG_SEED)
    state = State.single(None, np.zeros(NX), None, np.eye(NX), 0.01)  # type: ignore[arg-type]
    for _ in range(40):
        # kinds as literals (the block's own objects) and as strings made at run time
        kinds = [("eq", "ineq", "".join("eq"), "".join("ineq"))[int(rng.integers(4))]
                 for _ in range(int(rng.integers(1, 4)))]  # fmt: skip
        counts = [int(rng.integers(0, 4)) for _ in kinds]
        cs = [Returns(f"c{i}", _rows(rng, n, kind))
              for i, (n, kind) in enumerate(zip(counts, kinds, strict=True))]  # fmt: skip
        py = PythonRows(cs, equality_first=bool(rng.random() < 0.5))
        n_eq, n_in = py.arrange(py.layout_of(py.rows(state)))
        put_block, write_block = _block(n_eq + n_in), _block(n_eq + n_in)
        assert py.put(state, *put_block) is None  # the usual form: written in one pass
        assert py.write(py.rows(state), *write_block)
        for a, b in zip(put_block, write_block, strict=True):
            np.testing.assert_array_equal(a, b)  # the same floats, exactly (==)
        # a value that is not finite: refused as the full check refuses it, never written
        i = int(rng.integers(len(cs)))
        if counts[i] == 0:
            continue
        label = str(rng.choice(["M", "v"]))
        value = float(rng.choice([np.nan, np.inf, -np.inf]))
        good = cs[i].rows_now
        cs[i].rows_now = _planted(rng, good, label, value)  # type: ignore[arg-type]
        before = [a.copy() for a in put_block]
        with pytest.raises(RowsError, match=f"'{cs[i].name}'.*{label} holds {value}"):
            py.put(state, *put_block)
        view = py._views[i]  # the constraint's own rows of the block
        np.testing.assert_array_equal(view[2], good.M)  # its rows: the last good ones
        np.testing.assert_array_equal(view[3], good.v)
        np.testing.assert_array_equal(put_block[2][np.isfinite(before[2])],
                                      before[2][np.isfinite(before[2])])  # fmt: skip
        cs[i].rows_now = good


def test_put_leaves_every_unusual_form_to_the_full_check_and_write():
    r = _rows(np.random.default_rng(RNG_SEED), 3)
    state = State.single(None, np.zeros(NX), None, np.eye(NX), 0.01)  # type: ignore[arg-type]
    c = Returns("organ", r)
    py = PythonRows([Keeps(), c], equality_first=False)
    py.arrange(py.layout_of(py.rows(state)))
    for what, bad in {**_faults(r), "shift": _with(r, shift=np.zeros((3, 2))),
                      "M Fortran": _with(r, M=np.asfortranarray(r.M)),
                      "v strided": _with(r, v=np.repeat(r.v, 2)[::2])}.items():  # fmt: skip
        c.rows_now = bad
        fault = bad.fault(NX)
        if fault or bad.kind == "cone":
            with pytest.raises(RowsError, match="organ"):
                py.put(state, *_block(4))
            continue
        block, again = _block(4), _block(4)
        got = py.put(state, *block)
        if what in ("M Fortran", "v strided"):  # the usual form in another memory layout
            assert got is None, what
        else:
            assert got is not None and got[1] is bad, what  # the checked rows, to write
            assert py.write(got, *block), what
        assert py.write(py.rows(state), *again), what
        for a, b in zip(block, again, strict=True):
            np.testing.assert_array_equal(a, b)  # the same floats, exactly (==)


def _zero_cost_controller(extra: list | None = None):
    sc = qpucm.load_scenario("ucm-spiral-curved-7.3", ["controller=qp", "qp.engine=compiled"])
    ctrl, drive = qpucm.prepare(sc, constraints=extra or [Keeps()])
    for _ in range(40):
        rec = ctrl.step(drive.q)
        assert not rec.stop, rec.reason
        drive.command(rec.qdot, sc.dt)
    assert ctrl.phase == "inside"  # type: ignore[attr-defined]
    return ctrl.compiled, drive  # type: ignore[attr-defined]


def test_a_split_steps_first_half_is_step_in_sense_mode():
    """ExtraSteps._sense (begin's entry point) then _sensed write what step(SENSE) writes:
    P, W, the hexapod's state, the plug-ins' buffer and acc but begin's end stamp, and the
    codes, exactly (==), from the same arrays, for a pose that flags nothing and one that
    does (its inputs first set to values the step does not use: each write is seen)."""
    from qpucm.kernels import control_step as kstep

    cs, drive = _zero_cost_controller()
    acc = cs.solver.ws.acc
    mutable = (cs.P, cs.W, cs.st, cs.pio, acc)
    q_far = drive.q.copy()
    q_far[2] += 0.02  # 20 mm along z: the tool leaves the incision's bound
    flagged = []
    for q in (np.ascontiguousarray(drive.q), q_far):
        cs._inputs = (cs.ctl.dt, 1e9, 0.5, 0.0, 1e-3)
        cs.P[[kstep.DT, kstep.COND_MAX, kstep.T_NOW, kstep.MEASURED]] = -7.0
        cs.P[cs.off[kstep.O_LAW]] = -7.0
        acc[:] = -7.0
        start = [a.copy() for a in mutable]
        code = cs._sense(q)
        cs._sensed()
        split = [a.copy() for a in mutable]
        for a, a0 in zip(mutable, start, strict=True):
            a[...] = a0
        whole = cs._step_kernel(q, kstep.SENSE)
        assert code == whole
        flagged.append(code != 0)
        for i, (a, b) in enumerate(zip(split, mutable, strict=True)):
            if a is split[-1]:  # acc: all but begin's end, a clock reading
                a, b = np.delete(a, kstep.ACC_BEGUN), np.delete(b, kstep.ACC_BEGUN)
            np.testing.assert_array_equal(a, b, err_msg=f"array {i}")
    assert flagged == [False, True]  # both paths were seen


class RefusesAt(Keeps):
    """Valid rows and margin; its precondition refuses the state from the ``at``-th call."""

    def __init__(self, at: int) -> None:
        super().__init__()
        self.at, self.calls = at, 0

    def precondition(self, state: State) -> str:
        self.calls += 1
        return "refused" if self.calls >= self.at else ""


@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_a_step_the_python_constraints_stop_records_no_solve(engine):
    sc = qpucm.load_scenario("ucm-spiral-curved-7.3", ["controller=qp", f"qp.engine={engine}"])
    ctrl, drive = qpucm.prepare(sc, constraints=[RefusesAt(30)])
    for _ in range(60):
        rec = ctrl.step(drive.q)
        if rec.stop:
            break
        assert rec.solves > 0
        drive.command(rec.qdot, sc.dt)
    assert rec.stop and "refused" in rec.reason, rec.reason
    assert (rec.solves, rec.iterations_total) == (0, 0)  # not the step before's counts
