"""What a solve returns, and which solutions are accepted."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qpucm.geometry.se3 import Array
from qpucm.solvers import QPSolution


@dataclass
class Solved:
    """The outcome of one solve.

    Attributes:
        x: the decision vector (nx,), or None when no acceptable solution was found.
        solution: the solver's last solution (status, iterations, residual, timings).
        slack: the size of the slack variables (0 without slack), in row units.
        build_s: time spent stacking the problem(s), s.
    """

    x: Array | None
    solution: QPSolution
    slack: float = 0.0
    build_s: float = 0.0


def accept(sol: QPSolution, nx: int, n_slack: int, residual_tolerance: float) -> Solved:
    """A solution is used only when found and within ``residual_tolerance`` of its rows."""
    if not sol.found or sol.x is None:
        return Solved(None, sol)
    if sol.residual > residual_tolerance:
        sol.status = f"{sol.status} but residual {sol.residual:.3g} mm"
        return Solved(None, sol)
    slack = float(np.linalg.norm(sol.x[nx:])) if n_slack else 0.0
    return Solved(sol.x[:nx].copy(), sol, slack)
