"""DAQP's C bridge (:mod:`qpucm.kernels.daqp_c`) makes the calls ``daqp.Model`` makes: the
same solutions bit for bit, the same flags and iterations, the same failures."""

from __future__ import annotations

import daqp
import numpy as np
import pytest

from qpucm.exceptions import ConfigError, SolverUnavailable
from qpucm.kernels import daqp_c
from qpucm.scenarios import load_scenario, prepare
from qpucm.solvers import available_solvers


def problem(rng, n=6, k=3, equality=False, box=True):
    M = rng.standard_normal((n, n))
    H, f, A = M @ M.T + np.eye(n), rng.standard_normal(n), rng.standard_normal((k, n))
    n_box = n if box else 0
    rows = 0.01 * rng.random(k) if equality else rng.random(k)
    upper = np.r_[np.full(n_box, 0.3), rows]
    lower = np.r_[np.full(n_box, -0.3), rows if equality else np.full(k, -np.inf)]
    sense = np.zeros(n_box + k, dtype=np.intc)
    sense[n_box:] = 5 if equality else 0
    return H, f, A, upper, lower, sense, n_box


def pair(data, options):
    """The bridge's workspace on the arrays, and a daqp.Model on copies of them."""
    H, f, A, upper, lower, sense, n_box = data
    x = np.zeros(H.shape[0])
    ws = daqp_c.Workspace(H, f, A, upper, lower, sense, x, n_box, options)
    model = daqp.Model()
    model.settings = options
    model.setup(H.copy(), f.copy(), A.copy(), upper.copy(), lower.copy(), sense.copy())
    return ws, x, model


def test_the_bridge_is_available_with_this_daqp():
    assert daqp_c.availability() == ""


@pytest.mark.parametrize("equality", [False, True])
@pytest.mark.parametrize("box", [True, False])
def test_solutions_equal_daqp_model_bit_for_bit(equality, box):
    rng = np.random.default_rng(7 + 2 * equality + box)
    data = problem(rng, equality=equality, box=box)
    H, f, A, upper, lower, _, n_box = data
    ws, x, model = pair(data, {"primal_tol": 1e-9})
    x_ref, _, flag_ref, info = model.solve()
    flag = ws.solve(daqp_c.ALL)
    touched = 0
    for trial in range(60):
        assert flag == flag_ref == 1, trial
        assert ws.mem[daqp_c.M_ITER] == info["iterations"], trial
        assert np.array_equal(x, x_ref), (trial, np.abs(x - x_ref).max())
        rows = np.r_[x[:n_box], A @ x]
        touched += bool(np.any(np.abs(rows - upper) < 1e-9) or np.any(np.abs(rows - lower) < 1e-9))
        changed = (daqp_c.ALL, daqp_c.F_ONLY, daqp_c.BOUNDS)[trial % 3]
        f[:] = rng.standard_normal(f.shape[0])
        if changed == daqp_c.BOUNDS:
            upper[:n_box] = 0.05 + 0.3 * rng.random(n_box)
            model.update(f=f.copy(), bupper=upper.copy(), blower=lower.copy())
        elif changed == daqp_c.ALL:
            H += 0.01 * np.eye(H.shape[0])
            A += 0.01 * rng.standard_normal(A.shape)
            model.update(H=H.copy(), f=f.copy(), A=A.copy(), bupper=upper.copy(),
                         blower=lower.copy())  # fmt: skip
        else:
            model.update(f=f.copy())
        x_ref, _, flag_ref, info = model.solve()
        flag = ws.solve(changed)
    assert touched > 0  # solutions on a bound or a row: the active set was exercised
    assert ws.acc[0] > 0.0  # the solves were timed


def test_an_infeasible_problem_drops_the_workspace_and_the_next_solve_starts_fresh():
    rng = np.random.default_rng(3)
    data = problem(rng, equality=True)
    H, f, A, upper, lower, sense, n_box = data
    ws, x, _ = pair(data, {"primal_tol": 1e-9})
    assert ws.solve(daqp_c.ALL) == 1 and ws.mem[daqp_c.M_HAS_MODEL] == 1
    upper[n_box:] = lower[n_box:] = 50.0  # equalities out of the box's reach
    assert ws.solve(daqp_c.BOUNDS) == -1  # INFEASIBLE, after the retry from a fresh setup
    assert ws.mem[daqp_c.M_HAS_MODEL] == 0
    upper[n_box:] = lower[n_box:] = 0.001
    flag = ws.solve(daqp_c.F_ONLY)
    fresh = daqp.Model()
    fresh.settings = {"primal_tol": 1e-9}
    fresh.setup(H.copy(), f.copy(), A.copy(), upper.copy(), lower.copy(), sense.copy())
    x_ref, _, flag_ref, _ = fresh.solve()
    assert flag == flag_ref == 1 and np.array_equal(x, x_ref)


def test_settings_reach_the_solver():
    rng = np.random.default_rng(5)
    data = problem(rng)
    ws, _, model = pair(data, {"iter_limit": 1})
    _, _, flag_ref, _ = model.solve()
    assert ws.solve(daqp_c.ALL) == flag_ref == -4  # ITERLIMIT


def test_a_setting_the_bridge_cannot_set_is_refused():
    with pytest.raises(KeyError, match="rho_soft"):
        daqp_c.settings_vector({"rho_soft": 1e-3})
    with pytest.raises(KeyError, match="no_such"):
        daqp_c.settings_vector({"no_such": 1})


def test_another_daqp_series_falls_back_to_the_reference_step(monkeypatch):
    monkeypatch.setattr(daqp_c, "_WHY", None)
    monkeypatch.setattr(daqp_c.importlib.metadata, "version", lambda name: "0.12.0")
    why = daqp_c.availability()
    assert "daqp 0.12.0" in why and "0.11." in why
    # the compiled step's model is the bridge's whatever its backend: another one falls back
    ctrl, _ = prepare(load_scenario("ucm-word-6.3", ["qp.engine=auto"]), "qp", "osqp")
    assert ctrl.engine == "reference"
    with pytest.raises(ConfigError, match="qp.engine.*daqp 0.12.0"):
        prepare(load_scenario("ucm-word-6.3", ["qp.engine=compiled"]), "qp", "osqp")
    # DAQP itself, which the bridge drives on both engines, says why it cannot run
    assert "daqp" not in available_solvers()
    with pytest.raises(SolverUnavailable, match="daqp 0.12.0.*0.11.*daqp>=0.11,<0.12"):
        prepare(load_scenario("ucm-word-6.3", ["qp.engine=auto"]), "qp")
    monkeypatch.setattr(daqp_c, "_WHY", None)
