"""The user constraints of ``qpucm bench``'s open-engine rows: one half-space under the tool
tip, as a plain-Python constraint (which times its own calls) and as a
:class:`~qpucm.constraints.kernel.KernelConstraint` of the same formula.

The plane is far below the incision (:data:`DEPTH_M`): its row is in every QP and never
binds, so the rows with and without it solve the same problems and their difference is the
constraint's cost alone (``tests/test_bench_constraints.py`` checks the two forms' rows and
margins against each other and against a finite difference).
"""

from __future__ import annotations

from time import perf_counter
from typing import TYPE_CHECKING

import numba
import numpy as np

from qpucm.constraints.base import Margin, Rows
from qpucm.constraints.kernel import KernelConstraint

if TYPE_CHECKING:
    from qpucm.geometry.se3 import Array
    from qpucm.scenarios.model import Scenario
    from qpucm.tasks.state import State

#: How far below the incision centre the plane lies, m.
DEPTH_M = 0.2
#: The constraints a bench row may carry (``RowSpec.constraint``).
KINDS = ("python half-space", "kernel half-space")


class TimedHalfSpace:
    """The tip stays above the plane ``z = z0`` (world, m); ``own_s`` sums the time of its
    own ``rows`` and ``margin`` calls, s."""

    name = "half-space"

    def __init__(self, z0: float, tip: Array) -> None:
        self.z0, self.tip = z0, np.asarray(tip, dtype=float)
        self.own_s = 0.0
        self.calls = 0

    def _height(self, state: State) -> tuple[float, Array]:
        inst = state.main
        R, tip = inst.pose.R, self.tip
        a = R[2]  # R' e_z: the world z axis in R_e
        g = np.concatenate([a, np.cross(tip, a)])  # dh/dxi, (6,)
        return float(a @ tip + inst.pose.p[2] - self.z0), g @ inst.J

    def rows(self, state: State) -> Rows:
        t0 = perf_counter()
        h, rate = self._height(state)
        rows = Rows("ineq", -1e3 * state.dt * rate[None, :], np.array([1e3 * h]), name=self.name)
        self.own_s += perf_counter() - t0
        self.calls += 1
        return rows

    def margin(self, state: State) -> Margin:
        t0 = perf_counter()
        h, _ = self._height(state)
        m = Margin(self.name, "tip height", h, 0.0, h, "m", "plane")
        self.own_s += perf_counter() - t0
        return m


@numba.njit
def _height(R: Array, p: Array, params: Array) -> float:
    return R[2, 0] * params[1] + R[2, 1] * params[2] + R[2, 2] * params[3] + p[2] - params[0]


def _rows(R: Array, p: Array, J: Array, q: Array, dt: float, params: Array, M: Array,
          v: Array) -> None:  # fmt: skip
    t0, t1, t2 = params[1], params[2], params[3]
    a0, a1, a2 = R[2, 0], R[2, 1], R[2, 2]
    g = (a0, a1, a2, t1 * a2 - t2 * a1, t2 * a0 - t0 * a2, t0 * a1 - t1 * a0)
    for j in range(J.shape[1]):
        s = 0.0
        for i in range(6):
            s += g[i] * J[i, j]
        M[0, j] = -1e3 * dt * s
    v[0] = 1e3 * _height(R, p, params)


def _margin(R: Array, p: Array, q: Array, params: Array) -> float:
    return _height(R, p, params)


def kernel_half_space(z0: float, tip: Array) -> KernelConstraint:
    """The same half-space as :class:`TimedHalfSpace`, as two numba functions."""
    params = [z0, *np.asarray(tip, dtype=float)]
    return KernelConstraint("half-space", "ineq", 1, _rows, _margin, params, "tip height")


def bench_constraint(kind: str, sc: Scenario) -> TimedHalfSpace | KernelConstraint:
    """The constraint ``kind`` (:data:`KINDS`) for scenario ``sc``."""
    z0 = float(sc.incision.centre[2]) - DEPTH_M
    if kind == KINDS[0]:
        return TimedHalfSpace(z0, sc.tool.tip)
    return kernel_half_space(z0, sc.tool.tip)
