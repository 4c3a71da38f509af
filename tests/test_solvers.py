"""Tests of the QP solver adapters (qpucm.solvers), generated per solver.

Every solver qpucm knows is a parameter; one that is not installed here shows as a skip
with the command that installs it. Reference solutions come from the KKT construction of
:mod:`qpucm.solvers.problems`, not from another solver.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qpucm.exceptions import ConfigError, SolverNotFound
from qpucm.solvers import (
    NATIVE,
    QPProblem,
    QPSolution,
    SecondOrderCone,
    available_solvers,
    install_hint,
    known_solvers,
    make_solver,
)
from qpucm.solvers import problems as factories

X_TOL = 1e-6  # |x - x*| for every solver at its default settings
RESIDUAL_TOL = 1e-6  # worst constraint violation
AVAILABLE = available_solvers()
CONE_SOLVERS = ["clarabel"]
# Known weaknesses of the stateless qpsolvers paths, which lack the native adapters' fixes:
# proxqp.dense.solve takes no eps_primal_inf (false PRIMAL_INFEASIBLE at degenerate
# switches); OSQP is not refined when polishing fails or is skipped (no active row), and
# qpsolvers hands unconstrained problems to LSQR instead of Clarabel.
KNOWN_DEGENERATE_FAILURES = {
    "qpsolvers:proxqp": "proxqp.dense.solve: false PRIMAL_INFEASIBLE",
    "qpsolvers:osqp": "no refinement when polishing fails: residual ~1e-5",
}
KNOWN_UNCONSTRAINED_FAILURES = {
    "qpsolvers:osqp": "polishing skipped without active rows: x at eps_abs accuracy",
    "qpsolvers:clarabel": "qpsolvers solves unconstrained problems with LSQR",
}


def _param(name: str) -> object:
    """``name`` as a pytest parameter, skipped with the install hint if not available."""
    marks = []
    if name not in AVAILABLE:
        marks.append(pytest.mark.skip(reason=f"{name} not installed: {install_hint(name)}"))
    return pytest.param(name, marks=marks, id=name)


# Native solvers always appear (skipped if missing); qpsolvers backends when available.
SOLVERS = [_param(n) for n in dict.fromkeys(list(NATIVE) + AVAILABLE)]
ALL_KNOWN = [_param(n) for n in known_solvers()]
NO_CONES = [_param(n) for n in dict.fromkeys(list(NATIVE) + AVAILABLE) if n not in CONE_SOLVERS]
WARM = [_param(n) for n in ("proxqp", "osqp", "daqp")]


@pytest.fixture(autouse=True)
def _quiet_backends():
    """qpsolvers warns on every failed solve; the tests check the status instead."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


def assert_matches(solution: QPSolution, x_star: np.ndarray) -> None:
    """The solution is found, finite, close to x* and feasible."""
    assert solution.found, solution.status
    assert solution.x is not None and np.all(np.isfinite(solution.x))
    assert np.max(np.abs(solution.x - x_star)) < X_TOL
    assert 0.0 <= solution.residual < RESIDUAL_TOL
    assert solution.setup_time_s >= 0.0 and solution.solve_time_s >= 0.0
    assert isinstance(solution.status, str) and solution.status


# --- solving -----------------------------------------------------------------------------


@pytest.mark.parametrize("name", ALL_KNOWN)
def test_every_known_solver_solves_the_hexapod_size(name):
    problem, x_star = factories.qp_n6_e2_i16(0)
    assert_matches(make_solver(name).solve(problem), x_star)


@pytest.mark.parametrize("factory", list(factories.FEASIBLE))
@pytest.mark.parametrize("name", SOLVERS)
def test_feasible_problems_match_the_kkt_reference(name, factory):
    solver = make_solver(name)  # one instance: same-size seeds exercise the update path
    for seed in range(3):
        problem, x_star = factories.FEASIBLE[factory](seed)
        assert_matches(solver.solve(problem), x_star)


@pytest.mark.parametrize("name", SOLVERS)
def test_warm_started_control_sequence_stays_correct(name):
    solver = make_solver(name)
    for problem, x_star in factories.control_sequence_n6_e2_i16(steps=400, seed=1):
        assert_matches(solver.solve(problem), x_star)


@pytest.mark.parametrize("name", SOLVERS)
def test_degenerate_switching_keeps_constraints(name, request):
    """At degenerate, weakly active switches x may lose accuracy, never feasibility."""
    if name in KNOWN_DEGENERATE_FAILURES:
        request.applymarker(pytest.mark.xfail(reason=KNOWN_DEGENERATE_FAILURES[name]))
    solver = make_solver(name)
    for problem, _ in factories.degenerate_sequence_n6_e2_i16(steps=2000, seed=1):
        solution = solver.solve(problem)
        assert solution.found, solution.status
        assert solution.residual < RESIDUAL_TOL


@pytest.mark.parametrize("name", WARM)
def test_warm_start_saves_iterations(name):
    sequence = factories.control_sequence_n6_e2_i16(steps=150, seed=2)
    warm, cold = make_solver(name), make_solver(name, warm_start=False)
    assert warm.warm_start and not cold.warm_start
    its_warm = [warm.solve(p).iterations for p, _ in sequence]
    its_cold = [cold.solve(p).iterations for p, _ in sequence]
    assert np.median(its_warm) < np.median(its_cold)


@pytest.mark.parametrize("name", SOLVERS)
def test_one_instance_follows_dimension_changes(name):
    solver = make_solver(name)
    for factory in ("qp_n6_e2_i16", "qp_n12_e3_i70", "qp_n6_e2_i16", "qp_n10_e0_i40_nobox"):
        problem, x_star = factories.FEASIBLE[factory](5)
        assert_matches(solver.solve(problem), x_star)


@pytest.mark.parametrize("name", SOLVERS)
def test_unconstrained_problem(name, request):
    if name in KNOWN_UNCONSTRAINED_FAILURES:
        request.applymarker(pytest.mark.xfail(reason=KNOWN_UNCONSTRAINED_FAILURES[name]))
    problem, _ = factories.qp_n6_e2_i16(3)
    x_star = np.linalg.solve(problem.P, -problem.q)
    assert_matches(make_solver(name).solve(QPProblem(problem.P, problem.q)), x_star)


@pytest.mark.parametrize("name", SOLVERS)
def test_reset_gives_a_cold_solve(name):
    (p0, _), (p1, x1) = factories.qp_n7_e2_i32(0), factories.qp_n7_e2_i32(1)
    solver = make_solver(name)
    solver.solve(p0)
    solver.reset()
    after_reset = solver.solve(p1)
    assert_matches(after_reset, x1)
    assert after_reset.iterations == make_solver(name).solve(p1).iterations


# --- failures ----------------------------------------------------------------------------

INFEASIBLE = [factories.infeasible_qp_n6_e2_i8, factories.infeasible_box_qp_n6_e1]


@pytest.mark.parametrize("factory", INFEASIBLE, ids=lambda f: f.__name__)
@pytest.mark.parametrize("name", SOLVERS)
def test_infeasible_problem_is_reported_not_raised(name, factory):
    solver = make_solver(name)
    problem, x_star = factories.qp_n6_e2_i16(0)
    solver.solve(problem)  # warm state from a feasible problem first
    failed = solver.solve(factory(0))
    assert not failed.found
    assert failed.x is None and math.isinf(failed.residual)
    assert isinstance(failed.status, str) and failed.status
    assert_matches(solver.solve(problem), x_star)  # and the solver recovers


@pytest.mark.parametrize("name", SOLVERS)
def test_nan_data_never_gives_found(name):
    problem, _ = factories.qp_n6_e2_i16(0)
    q = problem.q.copy()
    q[0] = np.nan
    bad = QPProblem(problem.P, q, G=problem.G, h=problem.h, A=problem.A, b=problem.b)
    solution = make_solver(name, **({"max_iter": 50} if "proxqp" in name else {})).solve(bad)
    assert not solution.found and solution.x is None


# --- cones -------------------------------------------------------------------------------


@pytest.mark.parametrize("name", [_param(n) for n in CONE_SOLVERS])
def test_soc_problem_satisfies_the_cone(name):
    problem, x_star = factories.soc_qp_n6_e1_i4_k3(0)
    solver = make_solver(name)
    assert solver.supports_cones
    solution = solver.solve(problem)
    assert_matches(solution, x_star)
    cone = problem.cones[0]
    norm = np.linalg.norm(cone.F @ solution.x + cone.g)
    assert norm <= cone.radius + 1e-8
    assert norm == pytest.approx(cone.radius, abs=1e-6)  # the cone is active at x*


@pytest.mark.parametrize("name", [_param(n) for n in CONE_SOLVERS])
def test_soc_updates_and_infinite_bounds(name):
    solver = make_solver(name)
    for seed in range(3):
        problem, x_star = factories.soc_qp_n6_e1_i4_k3(seed)
        assert_matches(solver.solve(problem), x_star)
    problem, x_star = factories.qp_n6_e2_i16(0)
    assert problem.h is not None and problem.ub is not None
    h, ub = problem.h.copy(), problem.ub.copy()
    inactive = np.flatnonzero(h - problem.G @ x_star > 1e-3)[:3]
    h[inactive], ub[:2] = np.inf, np.inf
    relaxed = QPProblem(problem.P, problem.q, problem.G, h, problem.A, problem.b, problem.lb, ub)
    assert_matches(solver.solve(relaxed), x_star)


@pytest.mark.parametrize("name", NO_CONES)
def test_cone_given_to_a_solver_without_cones_raises(name):
    problem, _ = factories.soc_qp_n6_e1_i4_k3(0)
    solver = make_solver(name)
    assert not solver.supports_cones
    with pytest.raises(ConfigError, match=rf"'{name}'.*clarabel") as info:
        solver.solve(problem)
    assert info.value.field == "solver"


# --- registry and options ----------------------------------------------------------------


@pytest.mark.parametrize(
    "name, hint",
    [
        ("nosuch", "known_solvers"),
        ("qpsolvers:nosuch", "pip install 'qpsolvers[nosuch]'"),
        ("qpsolvers:", "name a qpsolvers backend"),
        ("PROXQP", "known_solvers"),
        ("quadprog", "did you mean 'qpsolvers:quadprog'?"),
    ],
)
def test_unknown_solver_lists_valid_names(name, hint):
    with pytest.raises(SolverNotFound, match="proxqp") as info:
        make_solver(name)
    assert info.value.valid == available_solvers()
    assert hint in str(info.value)
    assert isinstance(info.value, LookupError)


def test_available_solvers_are_known_and_natives_first():
    assert set(AVAILABLE) <= set(known_solvers())
    natives = [n for n in AVAILABLE if n in NATIVE]
    assert AVAILABLE[: len(natives)] == natives


@pytest.mark.parametrize("name", [n for n in NATIVE])
def test_unknown_option_is_a_config_error(name):
    if name not in AVAILABLE:
        pytest.skip(f"{name} not installed: {install_hint(name)}")
    with pytest.raises(ConfigError, match="eps_abz") as info:
        make_solver(name, eps_abz=1.0)
    assert info.value.field == "solver.eps_abz"


@pytest.mark.parametrize(
    "name, key, default, override",
    [
        ("proxqp", "eps_abs", 1e-9, 1e-6),
        ("osqp", "polishing", True, False),
        ("daqp", "primal_tol", 1e-9, 1e-7),
        ("clarabel", "tol_feas", 1e-10, 1e-8),
        ("qpsolvers:proxqp", "eps_abs", 1e-9, 1e-6),
    ],
)
def test_default_tolerances_and_overrides(name, key, default, override):
    if name not in AVAILABLE:
        pytest.skip(f"{name} not installed: {install_hint(name)}")
    assert make_solver(name).options[key] == default
    solver = make_solver(name, **{key: override})
    assert solver.options[key] == override
    problem, x_star = factories.qp_n6_e2_i16(0)
    solution = solver.solve(problem)
    assert solution.found and np.max(np.abs(solution.x - x_star)) < 1e-3


@pytest.mark.parametrize("name", SOLVERS)
def test_timings_and_repr(name):
    solver = make_solver(name)
    problem, _ = factories.qp_n6_e2_i16(0)
    first, second = solver.solve(problem), solver.solve(problem)
    for solution in (first, second):
        assert 0.0 <= solution.solve_time_s < 1.0 and 0.0 <= solution.setup_time_s < 1.0
    assert name in repr(solver)


# --- the problem -------------------------------------------------------------------------


def test_residual_takes_the_worst_row():
    P, q = np.eye(2), np.zeros(2)
    cone = SecondOrderCone(np.eye(2), np.zeros(2), 1.0)
    problem = QPProblem(
        P,
        q,
        G=np.array([[1.0, 0.0]]),
        h=np.array([0.5]),
        A=np.array([[0.0, 1.0]]),
        b=np.array([0.0]),
        lb=np.array([-1.0, -np.inf]),
        ub=np.array([2.0, np.inf]),
        cones=[cone],
    )
    assert problem.residual(np.array([0.0, 0.0])) == 0.0
    assert problem.residual(np.array([0.7, 0.0])) == pytest.approx(0.2)  # G x <= h
    assert problem.residual(np.array([0.0, -0.3])) == pytest.approx(0.3)  # |A x - b|
    assert problem.residual(np.array([-1.5, 0.0])) == pytest.approx(0.5)  # lb, cone 0.5
    assert problem.residual(np.array([0.4, 0.0])) == 0.0
    assert problem.residual(np.array([0.0, np.nan])) == math.inf
    assert (problem.n, problem.n_eq, problem.n_in, problem.has_box) == (2, 1, 1, True)


def test_problem_converts_lists_without_copying_arrays():
    P = np.eye(3)
    problem = QPProblem(P, [1, 2, 3], G=[[1.0, 0.0, 0.0]], h=[1.0])
    assert problem.P is P
    assert problem.q.dtype == np.float64 and problem.G is not None and problem.G.shape == (1, 3)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"P": np.eye(3)}, "P"),
        ({"q": np.zeros((2, 1))}, "q"),
        ({"G": np.ones((2, 2))}, "G,h"),
        ({"G": np.ones((2, 2)), "h": np.ones(3)}, "G,h"),
        ({"G": np.ones((2, 3)), "h": np.ones(2)}, "G,h"),
        ({"A": np.ones((1, 2)), "b": None}, "A,b"),
        ({"lb": np.zeros(3)}, "lb"),
        ({"ub": np.zeros(1)}, "ub"),
        ({"cones": [SecondOrderCone(np.ones((2, 3)), np.ones(2), 1.0)]}, "cones"),
        ({"q": ["a", "b"]}, "q"),
    ],
)
def test_problem_shape_errors_name_the_field(kwargs, field):
    base = {"P": np.eye(2), "q": np.zeros(2)}
    with pytest.raises(ConfigError) as info:
        QPProblem(**(base | kwargs))
    assert info.value.field == field


@pytest.mark.parametrize(
    "F, g, radius, field",
    [
        (np.ones((2, 3)), np.ones(3), 1.0, "cone"),
        (np.ones((2, 3)), np.ones(2), -1.0, "cone.radius"),
    ],
)
def test_cone_errors(F, g, radius, field):
    with pytest.raises(ConfigError) as info:
        SecondOrderCone(F, g, radius)
    assert info.value.field == field


# --- property test -----------------------------------------------------------------------

FAST = [n for n in ("daqp", "proxqp", "osqp") if n in AVAILABLE]


@pytest.mark.skipif(not FAST, reason="none of daqp, proxqp, osqp is installed")
@settings(max_examples=30, deadline=None)
@given(
    n=st.integers(6, 12),
    n_eq=st.integers(0, 3),
    n_in=st.integers(0, 70),
    box=st.booleans(),
    seed=st.integers(0, 2**31 - 1),
)
def test_random_sizes_match_the_reference(n, n_eq, n_in, box, seed):
    problem, x_star = factories.feasible_qp(n, n_eq, n_in, seed, box=box)
    for name in FAST:
        assert_matches(make_solver(name).solve(problem), x_star)


@pytest.mark.parametrize("name", SOLVERS)
def test_a_solver_counts_its_solves_and_their_iterations(name):
    """Every ``solve`` counts once, a failure and its retry included; the iterations add
    up those the backend reported (a backend that reports none is counted apart)."""
    solver = make_solver(name)
    problem, _ = factories.qp_n6_e2_i16(0)
    got = [solver.solve(problem) for _ in range(3)]
    got.append(solver.solve(INFEASIBLE[0](0)))
    assert solver.solves == 4
    reported = [s.iterations for s in got if s.iterations >= 0]
    assert solver.iterations_total == sum(reported)
    assert solver.unreported == len(got) - len(reported)


BOUND = [_param(n) for n in dict.fromkeys(list(NATIVE) + AVAILABLE) if n != "daqp"]
_FIELDS = ("P", "q", "G", "h", "A", "b", "lb", "ub")


def _in_place_sequence() -> list[QPProblem]:
    """Problems of one shape (the hexapod step's): feasible ones, one whose rows contradict
    (g'x <= -1, -g'x <= -1), one with a NaN in q, then feasible again."""
    good = [factories.qp_n6_e2_i16(seed)[0] for seed in range(3)]
    G, h = good[0].G.copy(), good[0].h.copy()
    G[1], h[:2] = -G[0], -1.0
    contradict = QPProblem(good[0].P, good[0].q, G, h, good[0].A, good[0].b, good[0].lb,
                           good[0].ub)  # fmt: skip
    q = good[1].q.copy()
    q[0] = np.nan
    nan = QPProblem(good[1].P, q, good[1].G, good[1].h, good[1].A, good[1].b, good[1].lb,
                    good[1].ub)  # fmt: skip
    return [good[0], good[1], contradict, good[2], nan, good[0], good[1]]


@pytest.mark.parametrize("name", BOUND)
def test_a_bound_solve_is_solve_without_objects(name):
    """``bind``'s solve on arrays refilled in place (the compiled step's use; x kept when
    found and finite, else ``recover``) gives what ``solve`` gives on the same sequence, bit
    for bit: x, status, iterations, and the solver's counts; the contradicting problem
    (a failure after a reused state: retried from a fresh one) and the NaN one are not
    found, and the solver recovers."""
    options = {"max_iter": 50} if "proxqp" in name else {}
    ref, lean = make_solver(name, **options), make_solver(name, **options)
    seq = _in_place_sequence()
    buf = QPProblem(*(getattr(seq[0], f).copy() for f in _FIELDS))
    run = lean.bind(buf)
    for i, p in enumerate(seq):
        for f in _FIELDS:
            getattr(buf, f)[...] = getattr(p, f)
        want = ref.solve(p)
        got = run()
        found, status, iterations, _, _, x = got
        if found and np.isfinite(x).all():
            lean.count(1, max(iterations, 0), int(iterations < 0))
            x = np.array(x)
        else:
            sol = lean.recover(got)
            x, status, iterations = sol.x, sol.status, sol.iterations
        assert want.found == (i not in (2, 4)), (i, want.status)
        assert (x is None) == (want.x is None)
        assert x is None or np.array_equal(x, want.x)
        assert (status, iterations) == (want.status, want.iterations)
    assert (lean.solves, lean.iterations_total, lean.unreported) == (
        ref.solves, ref.iterations_total, ref.unreported,
    )  # fmt: skip


def _conic_stacking(p: QPProblem) -> tuple[np.ndarray, np.ndarray]:
    """Clarabel's ``b - M x in K`` written from its definition (clarabel_'s docstring), row
    by row, for the test: A x == b; G x <= h (finite h); x <= ub, -x <= -lb (finite);
    per cone ``[r; F x + g]``, i.e. rows ``[0; -F]`` and right-hand side ``[r; g]``."""
    rows, rhs = [], []
    rows += list(p.A)
    rhs += list(p.b)
    for g, h in zip(p.G, p.h, strict=True):
        if np.isfinite(h):
            rows.append(g)
            rhs.append(h)
    for i in range(p.n):
        if np.isfinite(p.ub[i]):
            rows.append(np.eye(p.n)[i])
            rhs.append(p.ub[i])
    for i in range(p.n):
        if np.isfinite(p.lb[i]):
            rows.append(-np.eye(p.n)[i])
            rhs.append(-p.lb[i])
    for cone in p.cones:
        rows += [np.zeros(p.n), *(-cone.F)]
        rhs += [cone.radius, *cone.g]
    return np.array(rows), np.array(rhs)


@pytest.mark.parametrize("drop_a_row", [False, True])
def test_clarabel_stacks_and_updates_its_rows_as_its_conic_form_says(drop_a_row):
    """Clarabel's stacked rows, set up (``clarabel_._blocks``) and then written in place by
    an update (``clarabel_._refill``), equal (==) the conic form written out row by row,
    with or without an infinite row of h to drop, with a box and a cone; the box's zeros
    keep their sign (a stacking of ``-eye``'s rows holds -0.0)."""
    from qpucm.solvers import clarabel_

    rng = np.random.default_rng(7)
    n = 4

    def problem() -> QPProblem:
        h = rng.normal(size=5)
        if drop_a_row:
            h[1] = np.inf
        lb, ub = rng.normal(size=n) - 2.0, rng.normal(size=n) + 2.0
        lb[0], ub[2] = -np.inf, np.inf
        cone = SecondOrderCone(rng.normal(size=(2, n)), rng.normal(size=2), 3.0)
        G, A, b = rng.normal(size=(5, n)), rng.normal(size=(2, n)), rng.normal(size=2)
        return QPProblem(np.eye(n), rng.normal(size=n), G, h, A, b, lb, ub, [cone])

    first = problem()
    masks = clarabel_._masks(first)
    M, b = clarabel_._blocks(first, masks)
    want_M, want_b = _conic_stacking(first)
    assert np.array_equal(M, want_M) and np.array_equal(b, want_b)
    assert np.array_equal(np.signbit(M), np.signbit(want_M)) and M.flags.f_contiguous
    second = problem()  # the same infinite entries: the same signature
    assert clarabel_._signature(second, clarabel_._masks(second)) == clarabel_._signature(
        first, masks
    )
    clarabel_._refill(second, masks, M, b)
    want_M, want_b = _conic_stacking(second)
    assert np.array_equal(M, want_M) and np.array_equal(b, want_b)
    assert np.array_equal(np.signbit(M), np.signbit(want_M))
