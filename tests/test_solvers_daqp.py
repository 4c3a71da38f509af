"""DAQPSolver drives DAQP through :mod:`qpucm.kernels.daqp_c`, and gives what ``daqp.Model``
(warm) and ``daqp.solve`` (cold) give, the independent oracles here: the same x, exit
status and iterations, exactly (==), over warm sequences that change f alone, the bounds
alone, everything or nothing, with equalities, boxes and infeasible problems."""

from __future__ import annotations

import copy
import pickle

import daqp
import numpy as np
import pytest

from qpucm.exceptions import ConfigError, SolverUnavailable
from qpucm.kernels import daqp_c
from qpucm.solvers import QPProblem, available_solvers, make_solver
from qpucm.solvers.daqp_ import DAQPSolver, exit_status

OPTIONS = {"primal_tol": 1e-9}
# (n, equalities, inequalities, box): with both kinds of rows, one, or none (the box alone)
SHAPES = [(6, 2, 5, True), (5, 0, 4, True), (5, 2, 0, True), (6, 0, 0, True), (4, 1, 3, False),
          (4, 0, 3, False), (3, 2, 0, False), (3, 0, 0, False)]  # fmt: skip
#: what a step changes: f alone, the bounds alone, both, everything (H and A too), nothing
CHANGES = ("f", "bounds", "all", "none", "f+bounds", "f", "bounds")


def stacked(p: QPProblem) -> tuple[np.ndarray, ...]:
    """The oracle's own stacking: box rows first, then A (equalities), then G."""
    n_box = p.n if p.has_box else 0
    A = np.vstack([m for m in (p.A, p.G) if m is not None] or [np.zeros((0, p.n))])
    box_up = np.inf * np.ones(n_box) if p.ub is None else p.ub
    box_lo = -np.inf * np.ones(n_box) if p.lb is None else p.lb
    b, h = (np.zeros(0) if v is None else v for v in (p.b, p.h))
    upper = np.r_[box_up[:n_box], b, h]
    lower = np.r_[box_lo[:n_box], b, np.full(p.n_in, -np.inf)]
    sense = np.zeros(upper.shape[0], dtype=np.intc)
    sense[n_box : n_box + p.n_eq] = 5
    return p.P.copy(), p.q.copy(), A, upper, lower, sense


class Model:
    """``daqp.Model`` set up once and updated with what the test says changed; a failed
    solve that reused it retried once from a fresh one, a failure dropping it (as
    :class:`qpucm.solvers.problem.QPSolver` does)."""

    def __init__(self) -> None:
        self.model: daqp.Model | None = None

    def _setup(self, data: tuple[np.ndarray, ...]) -> int:
        self.model = daqp.Model()
        self.model.settings = OPTIONS
        return int(self.model.setup(*data)[0])

    def _update(self, data: tuple[np.ndarray, ...], changed: str) -> int:
        H, f, A, upper, lower, _ = data
        bounds = {"bupper": upper, "blower": lower} if upper.shape[0] else {}
        assert self.model is not None
        if changed == "all":
            return int(self.model.update(H=H, f=f, A=A if A.shape[0] else None, **bounds))
        if changed in ("bounds", "f+bounds"):
            return int(self.model.update(f=f, **bounds))
        return int(self.model.update(f=f)) if changed == "f" else 0

    def _attempt(self, data: tuple[np.ndarray, ...], changed: str) -> tuple[str, int, object]:
        flag = self._setup(data) if self.model is None else self._update(data, changed)
        if flag < 0:
            return "SETUP_FAILED", 0, None
        assert self.model is not None
        x, _, flag, info = self.model.solve()
        return exit_status(flag), info["iterations"], np.array(x) if flag > 0 else None

    def solve(self, p: QPProblem, changed: str) -> tuple[str, int, object]:
        data = stacked(p)
        reused = self.model is not None
        status, iterations, x = self._attempt(data, changed)
        if x is None:
            self.model = None
            if reused:
                status, more, x = self._attempt(data, changed)
                iterations += more
                if x is None:
                    self.model = None
        return status, iterations, x


def problem(rng: np.random.Generator, shape: tuple[int, int, int, bool]) -> QPProblem:
    n, n_eq, n_in, box = shape
    M = rng.standard_normal((n, n))
    return QPProblem(
        M @ M.T + 0.1 * np.eye(n), 3.0 * rng.standard_normal(n),
        G=rng.standard_normal((n_in, n)) if n_in else None,
        h=0.2 * rng.random(n_in) - 0.05 if n_in else None,
        A=rng.standard_normal((n_eq, n)) if n_eq else None,
        b=0.05 * rng.standard_normal(n_eq) if n_eq else None,
        lb=np.full(n, -0.3) if box else None, ub=np.full(n, 0.3) if box else None,
    )  # fmt: skip


def changed(rng: np.random.Generator, p: QPProblem, what: str, infeasible: bool) -> QPProblem:
    """A new problem (new arrays) with ``what`` changed: the solver sees only the values."""
    P, q, G, h, A, b = (None if v is None else v.copy() for v in (p.P, p.q, p.G, p.h, p.A, p.b))
    lb, ub = (None if v is None else v.copy() for v in (p.lb, p.ub))
    assert q is not None and P is not None
    if what in ("f", "f+bounds", "all"):
        q = q + rng.standard_normal(q.shape[0])
    if what in ("bounds", "f+bounds", "all"):
        if ub is not None and lb is not None:
            ub, lb = 0.05 + 0.3 * rng.random(ub.shape[0]), -0.05 - 0.3 * rng.random(lb.shape[0])
        if h is not None:
            h = 0.2 * rng.random(h.shape[0]) - 0.05
        if b is not None:  # out of the box's reach now and then
            b = (50.0 if infeasible else 0.05) * rng.standard_normal(b.shape[0])
    if what == "all":
        P = P + 0.05 * np.eye(P.shape[0])
        G = None if G is None else G + 0.05 * rng.standard_normal(G.shape)
        A = None if A is None else A + 0.05 * rng.standard_normal(A.shape)
    return QPProblem(P, q, G=G, h=h, A=A, b=b, lb=lb, ub=ub)


def same(sol, expected) -> bool:
    status, iterations, x = expected
    if sol.status != status or sol.iterations != iterations or (sol.x is None) != (x is None):
        return False
    return x is None or bool(np.array_equal(sol.x, x))


@pytest.mark.parametrize("shape", SHAPES)
def test_warm_sequences_equal_daqp_model_exactly(shape):
    rng = np.random.default_rng(sum(shape) + 10 * shape[0])
    solver, oracle = DAQPSolver(**OPTIONS), Model()
    p, statuses = problem(rng, shape), set()
    first = solver.solve(p)
    assert same(first, oracle.solve(p, "setup")) and first.found
    for step in range(80):
        what = CHANGES[step % len(CHANGES)]
        p = changed(rng, p, what, infeasible=step % 11 == 1)
        sol, expected = solver.solve(p), oracle.solve(p, what)
        assert same(sol, expected), (step, what, sol, expected)
        statuses.add(sol.status)
    assert "OPTIMAL" in statuses
    if shape[1] and shape[3]:  # equalities out of the box's reach: DAQP's failures too
        assert statuses - {"OPTIMAL"}, statuses


@pytest.mark.parametrize("shape", SHAPES)
def test_cold_solves_equal_daqp_solve_exactly(shape):
    rng = np.random.default_rng(100 + sum(shape))
    solver = make_solver("daqp", warm_start=False)
    p, statuses = problem(rng, shape), set()
    for step in range(60):
        p = changed(rng, p, CHANGES[step % len(CHANGES)], infeasible=step % 9 == 2)
        x, _, flag, info = daqp.solve(*stacked(p), **OPTIONS)
        sol = solver.solve(p)
        expected = (exit_status(flag), info["iterations"], np.array(x) if flag > 0 else None)
        assert same(sol, expected), (step, sol, expected)
        assert solver._ws is not None and not solver._ws.set_up  # nothing kept: stateless
        statuses.add(sol.status)
    assert "OPTIMAL" in statuses


def test_the_workspace_is_freed_on_reset_and_on_a_new_shape():
    rng = np.random.default_rng(4)
    solver = DAQPSolver()
    assert solver.solve(problem(rng, SHAPES[0])).found
    ws = solver._ws
    assert ws is not None and ws.set_up
    solver.reset()
    assert not ws.set_up and ws.work[daqp_c.W_SETTINGS // 8] == 0  # no C memory held
    assert solver.solve(problem(rng, SHAPES[0])).found and ws.set_up
    assert solver.solve(problem(rng, SHAPES[1])).found
    assert solver._ws is not ws and not ws.set_up and solver._ws.set_up


def test_a_solver_holding_a_workspace_is_not_copied():
    """As daqp.Model: a copy would share (and free) the original's C memory."""
    solver, p = DAQPSolver(), problem(np.random.default_rng(6), SHAPES[0])
    copy.deepcopy(solver)  # nothing set up yet
    assert solver.solve(p).found
    for copier in (copy.deepcopy, pickle.dumps):
        with pytest.raises(TypeError, match="C memory"):
            copier(solver)
    assert solver.solve(p).found


@pytest.mark.parametrize(
    "settings, field, says",
    [
        ({"rho_soft": 1e-3}, "solver.rho_soft", "does not set rho_soft"),
        ({"w_soft": 1.0}, "solver.w_soft", "does not set w_soft"),
        ({"primal_toll": 1e-9}, "solver.primal_toll", "unknown option"),
        ({"iter_limit": "many"}, "solver.iter_limit", "must be a number"),
    ],
)
def test_a_setting_the_bridge_does_not_set_is_a_config_error(settings, field, says):
    with pytest.raises(ConfigError, match=says) as info:
        make_solver("daqp", **settings)
    assert info.value.field == field
    if "number" not in says:
        assert "primal_tol" in str(info.value) and "iter_limit" in str(info.value)


def test_settings_reach_daqp():
    p = problem(np.random.default_rng(5), SHAPES[0])
    x, _, flag, info = daqp.solve(*stacked(p), iter_limit=1)
    assert flag == -4  # ITERLIMIT
    for warm in (True, False):
        sol = make_solver("daqp", warm_start=warm, iter_limit=1).solve(p)
        assert sol.status == "ITERLIMIT" and not sol.found


def test_without_the_bridge_daqp_says_why_it_cannot_run(monkeypatch):
    monkeypatch.setattr(daqp_c, "_WHY", "daqp 0.12.0: its C structs are known for daqp 0.11.x")
    assert "daqp" not in available_solvers() and "qpsolvers:daqp" in available_solvers()
    with pytest.raises(SolverUnavailable, match="'daqp' cannot run here: daqp 0.12.0") as info:
        make_solver("daqp")
    assert "pip install 'daqp>=0.11,<0.12'" in str(info.value)
    assert isinstance(info.value, LookupError) and info.value.valid == available_solvers()
