"""Seeded QP factories with known exact solutions, shared by tests and benchmarks.

Names encode sizes: ``qp_n6_e2_i16`` has n = 6 variables, 2 equalities, 16 inequalities
(plus a box). Every feasible factory returns ``(problem, x_star)`` where ``x_star`` is the
exact minimiser, built from the KKT conditions rather than computed by a solver:

* pick P > 0, x*, the rows, an active set and multipliers > 0 on it (strict
  complementarity, at most ``n - m_eq`` active rows so that they stay independent);
* put active rows exactly through x* and inactive ones at a positive slack;
* set ``q = -(P x* + A'y + G'z + box and cone terms)``.

Rows are normalised (unit norm) and x is O(0.1-1), like joint velocities in rad/s, so
that the problems are "well scaled" in the sense of :mod:`qpucm.solvers`.
"""

from __future__ import annotations

import math

import numpy as np

from qpucm.solvers.problem import Array, QPProblem, SecondOrderCone

Reference = tuple[QPProblem, Array]


def _unit_rows(rng: np.random.Generator, m: int, n: int) -> Array:
    """(m, n) Gaussian rows scaled to unit norm."""
    rows = rng.standard_normal((m, n))
    return rows / np.linalg.norm(rows, axis=1, keepdims=True)


def _spd(rng: np.random.Generator, n: int) -> Array:
    """A well-conditioned symmetric positive definite (n, n) matrix (eigenvalues ~0.1-5)."""
    L = rng.standard_normal((n, n))
    return L @ L.T / n + 0.1 * np.eye(n)


def feasible_qp(n: int, n_eq: int, n_in: int, seed: int = 0, box: bool = True) -> Reference:
    """A random QP with a known minimiser x*, about half its free dimensions active.

    Args:
        n, n_eq, n_in: variables, equality rows and inequality rows.
        seed: seed of ``numpy.random.default_rng``.
        box: add lb <= x <= ub, with one upper bound active when there is room.

    Returns:
        (problem, x_star), x_star of shape (n,).
    """
    rng = np.random.default_rng(seed)
    P = _spd(rng, n)
    x = rng.uniform(-0.5, 0.5, n)
    A = _unit_rows(rng, n_eq, n)
    G = _unit_rows(rng, n_in, n)
    room = max(n - n_eq, 0)
    n_act = min(n_in, room // 2 + 1 if room else 0)
    z = np.zeros(n_in)
    z[:n_act] = rng.uniform(0.5, 2.0, n_act)
    slack = np.where(z > 0, 0.0, rng.uniform(0.1, 1.0, n_in))
    y = rng.standard_normal(n_eq)
    grad = P @ x + A.T @ y + G.T @ z
    lb = ub = None
    if box:
        lb = x - rng.uniform(0.2, 1.0, n)
        ub = x + rng.uniform(0.2, 1.0, n)
        if n_act < room:
            ub[-1] = x[-1]
            grad[-1] += rng.uniform(0.5, 2.0)
    problem = QPProblem(P, -grad, G=G, h=G @ x + slack, A=A, b=A @ x, lb=lb, ub=ub)
    return problem, x


def qp_n6_e2_i16(seed: int = 0) -> Reference:
    """n = 6, 2 equalities, 16 inequalities, box: the hexapod step's size."""
    return feasible_qp(6, 2, 16, seed)


def qp_n7_e2_i32(seed: int = 0) -> Reference:
    """n = 7, 2 equalities, 32 inequalities, box: an arm with a 32-facet UCM."""
    return feasible_qp(7, 2, 32, seed)


def qp_n8_e3_i4(seed: int = 0) -> Reference:
    """n = 8 (6 joints + 2 slacks), 3 equalities, 4 inequalities, box."""
    return feasible_qp(8, 3, 4, seed)


def qp_n10_e0_i40_nobox(seed: int = 0) -> Reference:
    """n = 10, no equality, 40 inequalities, no box."""
    return feasible_qp(10, 0, 40, seed, box=False)


def qp_n12_e3_i70(seed: int = 0) -> Reference:
    """n = 12, 3 equalities, 70 inequalities, box: the largest size qpucm builds."""
    return feasible_qp(12, 3, 70, seed)


def qp_n6_e0_i0_box(seed: int = 0) -> Reference:
    """n = 6, box only."""
    return feasible_qp(6, 0, 0, seed)


FEASIBLE = {
    f.__name__: f
    for f in (qp_n6_e2_i16, qp_n7_e2_i32, qp_n8_e3_i4, qp_n10_e0_i40_nobox, qp_n12_e3_i70)
} | {qp_n6_e0_i0_box.__name__: qp_n6_e0_i0_box}


def _switch(phase: Array, threshold: float, jump: float) -> tuple[Array, Array]:
    """(multiplier, slack) of rows that are active while cos(phase) > threshold; ``jump``
    keeps the one that is zero away from zero on the other (strict complementarity)."""
    w = np.cos(phase) - threshold
    on = w > 0.0
    return 2.0 * np.maximum(w, 0.0) + jump * on, 0.5 * np.maximum(-w, 0.0) + jump * ~on


def control_sequence(
    n: int = 6,
    n_eq: int = 2,
    n_in: int = 16,
    steps: int = 2000,
    seed: int = 0,
    dt: float = 1e-3,
    n_active: int = 2,
    jump: float = 0.01,
) -> list[Reference]:
    """Slowly varying QPs, like a control loop at 1/dt Hz, each with its exact minimiser.

    P, A, G and x* drift smoothly (~1 Hz); each inequality row becomes active in turn, a
    rotating window keeping ``n_active`` of them active, and the upper bound of x[0] is
    active half the time, so the active set changes every ~60 steps.

    A row switches in one step: its multiplier jumps to ``jump`` as it becomes active, its
    slack to ``jump`` as it leaves, so every problem is strictly complementary. With
    ``jump = 0`` the switching rows pass through weak activity (zero multiplier and zero
    slack), where interior-point and ADMM solutions lose accuracy in x (not feasibility);
    with ``n_active + 2 > n - n_eq`` the switching instants are also degenerate (more
    near-active rows than free dimensions).

    Returns:
        ``steps`` pairs (problem, x_star).
    """
    rng = np.random.default_rng(seed)
    L0, L1 = rng.standard_normal((2, n, n))
    A0, A1 = _unit_rows(rng, n_eq, n), 0.1 * rng.standard_normal((n_eq, n))
    G0, G1 = _unit_rows(rng, n_in, n), 0.1 * rng.standard_normal((n_in, n))
    x0, x1 = rng.uniform(-0.3, 0.3, (2, n))
    y0 = rng.standard_normal(n_eq)
    margin = rng.uniform(0.3, 1.0, (2, n))
    offsets = 2.0 * math.pi * np.arange(n_in) / max(n_in, 1)
    threshold = math.cos(math.pi * min(n_active, n_in) / max(n_in, 1))
    sequence = []
    for k in range(steps):
        t = k * dt
        s = math.sin(2.0 * math.pi * 0.5 * t)
        L = L0 + 0.2 * s * L1
        P = L @ L.T / n + 0.1 * np.eye(n)
        A, G = A0 + s * A1, G0 + s * G1
        x = x0 + x1 * math.sin(2.0 * math.pi * 0.8 * t)
        z, slack = _switch(2.0 * math.pi * t + offsets, threshold, jump)
        mu, bound_slack = _switch(np.array([2.0 * math.pi * 0.7 * t]), 0.0, jump)
        ub = x + margin[1]
        ub[0] = x[0] + bound_slack[0]
        grad = P @ x + A.T @ y0 + G.T @ z
        grad[0] += mu[0]
        problem = QPProblem(P, -grad, G=G, h=G @ x + slack, A=A, b=A @ x, lb=x - margin[0], ub=ub)
        sequence.append((problem, x))
    return sequence


def control_sequence_n6_e2_i16(steps: int = 2000, seed: int = 0) -> list[Reference]:
    """:func:`control_sequence` at the hexapod's size: n = 6, 2 equalities, 16 inequalities,
    2 of them active at a time, plus the bound of x[0]."""
    return control_sequence(6, 2, 16, steps, seed)


def degenerate_sequence_n6_e2_i16(steps: int = 2000, seed: int = 0) -> list[Reference]:
    """As :func:`control_sequence_n6_e2_i16` with 3 rows active at a time and continuous
    switching (``jump = 0``): at each switch two rows are weakly active and 5 rows are
    near-active in the 4 free dimensions (a degenerate vertex)."""
    return control_sequence(6, 2, 16, steps, seed, n_active=3, jump=0.0)


def infeasible_qp_n6_e2_i8(seed: int = 0) -> QPProblem:
    """n = 6, 2 equalities, 8 inequalities of which two contradict (g'x <= -1, -g'x <= -1)."""
    base, _ = feasible_qp(6, 2, 8, seed)
    G, h = np.array(base.G), np.array(base.h)
    G[1] = -G[0]
    h[:2] = -1.0
    return QPProblem(base.P, base.q, G=G, h=h, A=base.A, b=base.b, lb=base.lb, ub=base.ub)


def infeasible_box_qp_n6_e1(seed: int = 0) -> QPProblem:
    """n = 6, the equality sum(x) = 10 against the box |x| <= 1."""
    rng = np.random.default_rng(seed)
    n = 6
    return QPProblem(
        _spd(rng, n),
        rng.standard_normal(n),
        A=np.ones((1, n)),
        b=np.array([10.0]),
        lb=-np.ones(n),
        ub=np.ones(n),
    )


def soc_qp_n6_e1_i4_k3(seed: int = 0) -> Reference:
    """n = 6, 1 equality, 4 inactive inequalities, one active cone ||F x + g|| <= 0.5 (k = 3).

    The cone is active at x*: ``F x* + g = 0.5 u`` with ||u|| = 1, and its multiplier is
    mu > 0, so the stationarity condition is ``P x* + q + A'y + mu F'u = 0``.
    """
    rng = np.random.default_rng(seed)
    n, k, radius = 6, 3, 0.5
    P = _spd(rng, n)
    x = rng.uniform(-0.5, 0.5, n)
    A = _unit_rows(rng, 1, n)
    G = _unit_rows(rng, 4, n)
    F = rng.standard_normal((k, n))
    u = rng.standard_normal(k)
    u /= np.linalg.norm(u)
    g = radius * u - F @ x
    y = rng.standard_normal(1)
    mu = rng.uniform(0.5, 2.0)
    q = -(P @ x + A.T @ y + mu * F.T @ u)
    cone = SecondOrderCone(F, g, radius)
    h = G @ x + rng.uniform(0.1, 1.0, 4)
    return QPProblem(P, q, G=G, h=h, A=A, b=A @ x, cones=[cone]), x
