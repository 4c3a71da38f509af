"""The compiled step's persistent solver model: DAQP's workspace, set up once and updated in
place (a refinement updates the linear term only, a correction the bounds only).

It keeps the semantics of :class:`qpucm.solvers.daqp_.DAQPSolver` behind
:class:`qpucm.solvers.QPSolver`: settings from :data:`qpucm.solvers.tolerances.TOLERANCES`,
a failed solve that reused the workspace is retried once from a fresh one, and a failure
drops the workspace (the next solve starts cold).
"""

from __future__ import annotations

import numpy as np

from qpucm.kernels.daqp_c import SETUP_FAILED, Workspace
from qpucm.solvers import make_solver
from qpucm.solvers.daqp_ import exit_status

_EQUALITY = 5  # DAQP sense flags: ACTIVE (1) | IMMUTABLE (4)


class DAQPModel:
    """DAQP on the stacked data ``lower <= [I; A] x <= upper`` (box rows first), through
    the C bridge of :mod:`qpucm.kernels.daqp_c` (the calls ``daqp.Model`` makes).

    Args:
        nv: size of x.
        n_rows: rows of ``A`` (the lateral rows).
        equality: the rows of ``A`` are equalities (RCM) rather than upper bounds (UCM).
        box: the first ``nv`` rows of ``upper``/``lower`` bound x itself.

    Attributes:
        H (nv, nv), f (nv,), A (n_rows, nv), upper, lower (n_box + n_rows,): the data, which
            the kernels fill and solve (:func:`qpucm.kernels.fused.step`).
        x (nv,): the last solution. ws: the C workspace (its ``acc[0]``: seconds spent in
            DAQP in the current step).
    """

    name = "daqp"

    def __init__(self, nv: int, n_rows: int, equality: bool, box: bool) -> None:
        self.n_box = nv if box else 0
        m = self.n_box + n_rows
        self.H = np.zeros((nv, nv))
        self.f = np.zeros(nv)
        self.A = np.zeros((n_rows, nv))
        self.upper = np.full(m, np.inf)
        self.lower = np.full(m, -np.inf)
        self.sense = np.zeros(m, dtype=np.intc)
        if equality:
            self.sense[self.n_box :] = _EQUALITY
        self.x = np.zeros(nv)
        options = dict(make_solver("daqp").options)
        self.ws = Workspace(
            self.H, self.f, self.A, self.upper, self.lower, self.sense, self.x, self.n_box,
            options,
        )  # fmt: skip

    @property
    def solve_s(self) -> float:
        """Seconds spent in DAQP since the kernels last zeroed the count (a step's start)."""
        return float(self.ws.acc[0])

    def reset(self) -> None:
        """Drop the workspace: the next solve sets it up again and starts cold."""
        self.ws.drop()


def flag_status(flag: int) -> str:
    """The status of :func:`qpucm.kernels.daqp_c.solve`'s return value."""
    return "SETUP_FAILED" if flag == SETUP_FAILED else exit_status(flag)
