"""The compiled step's persistent solver model: DAQP's workspace, set up once and updated in
place (a refinement updates the linear term only, a correction the bounds only).

It keeps the semantics of :class:`qpucm.solvers.daqp_.DAQPSolver` behind
:class:`qpucm.solvers.QPSolver`: settings from :data:`qpucm.solvers.tolerances.TOLERANCES`,
a failed solve that reused the workspace is retried once from a fresh one, and a failure
drops the workspace (the next solve starts cold).
"""

from __future__ import annotations

from time import perf_counter
from typing import Any

import daqp
import numpy as np

from qpucm.geometry.se3 import Array
from qpucm.solvers import make_solver
from qpucm.solvers.daqp_ import exit_status

_EQUALITY = 5  # DAQP sense flags: ACTIVE (1) | IMMUTABLE (4)


class DAQPModel:
    """DAQP on the stacked data ``lower <= [I; A] x <= upper`` (box rows first).

    Args:
        nv: size of x.
        n_rows: rows of ``A`` (the lateral rows).
        equality: the rows of ``A`` are equalities (RCM) rather than upper bounds (UCM).
        box: the first ``nv`` rows of ``upper``/``lower`` bound x itself.

    Attributes:
        H (nv, nv), f (nv,), A (n_rows, nv), upper, lower (n_box + n_rows,): the data, which
            the caller fills before :meth:`solve`.
        x (nv,): the last solution. solve_s: time spent in DAQP since the last reset of it.
    """

    name = "daqp"

    def __init__(self, nv: int, n_rows: int, equality: bool, box: bool) -> None:
        self.settings = dict(make_solver("daqp").options)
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
        self.status = ""
        self.iterations = 0
        self.solve_s = 0.0
        self._model: Any = None

    def reset(self) -> None:
        """Drop the workspace: the next solve sets it up again and starts cold."""
        self._model = None

    def solve(self, changed: str) -> bool:
        """Solve after ``changed`` data: ``"all"``, ``"f"`` or ``"bounds"`` (the bounds and
        f). True when DAQP found the optimum, then in :attr:`x` (the caller checks the
        residual)."""
        t = perf_counter()
        model = self._model
        if model is not None:
            if changed == "f":
                flag = model.update(f=self.f)
            elif changed == "bounds":  # and the linear term, back to the unrefined one
                flag = model.update(f=self.f, bupper=self.upper, blower=self.lower)
            else:
                flag = model.update(
                    H=self.H, f=self.f, A=self.A, bupper=self.upper, blower=self.lower
                )
            if flag >= 0:
                x, _, flag, info = model.solve()
                if flag == 1:  # the common case, without the lookups below
                    self.x, self.status, self.iterations = x, "OPTIMAL", info["iterations"]
                    self.solve_s += perf_counter() - t
                    return True
            ok = self._finish(flag, x if flag >= 0 else None, info if flag >= 0 else None)
            if not ok:  # a failure that reused the workspace: once more from a fresh one
                first = self.iterations
                ok = self._fresh()
                self.iterations += max(first, 0)
        else:
            ok = self._fresh()
        self.solve_s += perf_counter() - t
        return ok

    def _fresh(self) -> bool:
        model = self._model = daqp.Model()
        model.settings = self.settings
        flag, _ = model.setup(self.H, self.f, self.A, self.upper, self.lower, self.sense)
        if flag < 0:
            return self._finish(flag, None, None)
        x, _, flag, info = model.solve()
        return self._finish(flag, x, info)

    def _finish(self, flag: int, x: Array | None, info: dict[str, Any] | None) -> bool:
        if info is None:
            self.status, self.iterations = "SETUP_FAILED", 0
        else:
            self.status = exit_status(int(flag))
            self.iterations = int(info.get("iterations", -1))
        if flag <= 0 or x is None:
            self._model = None
            return False
        self.x = x
        return True
