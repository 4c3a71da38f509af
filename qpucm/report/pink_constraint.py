"""The one extra constraint of the pink comparison (issue 25): a half-space on the tool tip.

The tip ``O_t`` must stay where ``n . O_t <= h`` (world frame, ``n`` a unit vector, ``h`` in
m). The same inequality is given to both libraries, linearised over one period the same way
(``h - n . O_t - dt n . tip_rate @ qdot >= 0``), in qpucm's row units, mm of motion over one
step:

* qpucm, plain Python: :class:`TipHalfSpace` (the Rows/Margin protocol);
* qpucm, compiled: :func:`kernel_tip_half_space` (a :class:`~qpucm.KernelConstraint` of the
  same formula);
* pink: :func:`pink_tip_limit`, a :class:`pink.limits.Limit`, which pink's QP holds as hard
  rows ``G dq <= h`` (``dq = dt qdot``) beside its configuration and velocity limits.

:func:`helix_cut` places the plane so that it cuts :data:`CUT_M` into the path on the side
of ``n``: the tip rides on it during part of every turn of the helix. :class:`HoldLog`
grades the true margin at every pose the robot reached (the same check for both libraries).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from time import perf_counter
from typing import TYPE_CHECKING, Any

import numba
import numpy as np

from qpucm.constraints.base import Margin, Rows
from qpucm.constraints.kernel import KernelConstraint
from qpucm.exceptions import ConfigError

if TYPE_CHECKING:
    from qpucm.geometry.se3 import Array, Pose
    from qpucm.scenarios.model import Scenario
    from qpucm.tasks.state import State

#: The plane's outward normal (world): the tip may not go further along -x than the plane.
NORMAL = (-1.0, 0.0, 0.0)
#: How far the plane cuts into the path along the normal, m (the helix's radius is 1.5 mm).
CUT_M = 0.5e-3
#: A reached pose more than this beyond the plane breaks the constraint, m (1 um: qpucm's
#: default ``safety.breach_tolerance_mm``).
HOLD_TOLERANCE_M = 1e-6
#: A reached pose within this of the plane is on it: the constraint was active, m.
ACTIVE_M = 1e-6
NAME = "tip half-space"


class TipHalfSpace:
    """The tool tip stays where ``n . O_t <= h`` (world frame), in plain Python.

    Args:
        normal: ``n`` (3,), world frame, normalised here (not zero).
        offset_m: ``h``, m.
        tip: the tip ``O_t`` in R_e (3,), m (``scenario.tool.tip``).

    Raises:
        ConfigError: naming ``TipHalfSpace.normal`` (not 3 finite numbers, not all 0),
            ``TipHalfSpace.offset_m`` (not finite) or ``TipHalfSpace.tip`` (not 3 finite).
    """

    name = NAME

    def __init__(self, normal: Array | Sequence[float], offset_m: float, tip: Array) -> None:
        n = np.asarray(normal, dtype=float).ravel()
        size = float(np.linalg.norm(n)) if n.shape == (3,) else math.nan
        if not math.isfinite(size) or size == 0.0:
            raise ConfigError("TipHalfSpace.normal", f"3 finite numbers, not all 0; got {normal}")
        if not math.isfinite(offset_m):
            raise ConfigError("TipHalfSpace.offset_m", f"a finite number (m); got {offset_m}")
        self.normal, self.offset = n / size, float(offset_m)
        self.tip = np.asarray(tip, dtype=float)
        if self.tip.shape != (3,) or not np.isfinite(self.tip).all():
            raise ConfigError("TipHalfSpace.tip", f"3 finite numbers (R_e, m); got {tip}")
        self._tip = tuple(self.tip.tolist())
        self._n = tuple(self.normal.tolist())
        self.own_s = 0.0  # s spent in its own rows and margin (and in pink's Limit of it)

    def margin_at(self, pose: Pose) -> float:
        """``h - n . O_t`` at the pose ``world <- R_e``, m: >= 0 holds."""
        return self._margin(self._axis(pose), pose)

    def rate(self, pose: Pose, J: Array) -> Array:
        """d(n . O_t)/dqdot (nv,), m/s per unit of qdot: ``J`` (6, nv) the body Jacobian of
        R_e, ``pose.R`` R_e -> world. The tip's velocity in R_e is ``v + w x t`` under the
        body twist ``(v, w)``, so ``n . R (v + w x t) = a . v + (t x a) . w``, ``a = R' n``."""
        return self._rate(self._axis(pose), J)

    def row_at(self, pose: Pose, J: Array) -> tuple[Array, float]:
        """(:meth:`rate` (nv,), :meth:`margin_at`) at one pose, from one ``R' n``."""
        a = self._axis(pose)
        return self._rate(a, J), self._margin(a, pose)

    # floats, not 3-vectors: numpy's calls on (3,) arrays cost more than the arithmetic

    def _axis(self, pose: Pose) -> tuple[float, float, float]:
        """``a = R' n``: the normal in R_e."""
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = pose.R.tolist()
        n0, n1, n2 = self._n
        return (n0 * r00 + n1 * r10 + n2 * r20, n0 * r01 + n1 * r11 + n2 * r21,
                n0 * r02 + n1 * r12 + n2 * r22)  # fmt: skip

    def _margin(self, a: tuple[float, float, float], pose: Pose) -> float:
        # n . (R t + p) = (R' n) . t + n . p
        (t0, t1, t2), (n0, n1, n2) = self._tip, self._n
        p0, p1, p2 = pose.p.tolist()
        return self.offset - (a[0] * t0 + a[1] * t1 + a[2] * t2 + n0 * p0 + n1 * p1 + n2 * p2)

    def _rate(self, a: tuple[float, float, float], J: Array) -> Array:
        (a0, a1, a2), (t0, t1, t2) = a, self._tip
        g = np.array((a0, a1, a2, t1 * a2 - t2 * a1, t2 * a0 - t0 * a2, t0 * a1 - t1 * a0))
        return g @ J

    def rows(self, state: State) -> Rows:
        """One ``ineq`` row ``M x <= v``: ``M`` (1, nx) = 1e3 dt rate (mm per unit of x),
        ``v`` (1,) = 1e3 margin (mm)."""
        t0 = perf_counter()
        rate, margin = self.row_at(state.main.pose, state.main.J)
        M = 1e3 * state.dt * state.widen(rate[None, :])
        rows = Rows("ineq", M, np.array([1e3 * margin]), name=self.name)
        self.own_s += perf_counter() - t0
        return rows

    def margin(self, state: State) -> Margin:
        t0 = perf_counter()
        m = self.margin_at(state.main.pose)
        graded = Margin(self.name, "tip's distance to the plane", m, 0.0, m, "m", "plane")
        self.own_s += perf_counter() - t0
        return graded

    def params(self) -> list[float]:
        """The kernel form's parameters: n (3), h, the tip in R_e (3)."""
        return [*self.normal, self.offset, *self.tip]


@numba.njit
def _kernel_margin(R: Array, p: Array, q: Array, params: Array) -> float:
    s = 0.0
    for i in range(3):
        tip_i = R[i, 0] * params[4] + R[i, 1] * params[5] + R[i, 2] * params[6] + p[i]
        s += params[i] * tip_i
    return params[3] - s


def _kernel_rows(R: Array, p: Array, J: Array, q: Array, dt: float, params: Array, M: Array,
                 v: Array) -> None:  # fmt: skip
    # d(n . O_t)/dxi for the body twist xi = (v, w) of R_e: (a, t x a), a = R' n (R_e)
    a0 = R[0, 0] * params[0] + R[1, 0] * params[1] + R[2, 0] * params[2]
    a1 = R[0, 1] * params[0] + R[1, 1] * params[1] + R[2, 1] * params[2]
    a2 = R[0, 2] * params[0] + R[1, 2] * params[1] + R[2, 2] * params[2]
    t0, t1, t2 = params[4], params[5], params[6]
    g = (a0, a1, a2, t1 * a2 - t2 * a1, t2 * a0 - t0 * a2, t0 * a1 - t1 * a0)
    for j in range(J.shape[1]):
        s = 0.0
        for i in range(6):
            s += g[i] * J[i, j]
        M[0, j] = 1e3 * dt * s
    v[0] = 1e3 * _kernel_margin(R, p, q, params)


def kernel_tip_half_space(hs: TipHalfSpace) -> KernelConstraint:
    """``hs`` as a :class:`~qpucm.KernelConstraint` (two numba functions, the same rows)."""
    return KernelConstraint(
        NAME, "ineq", 1, _kernel_rows, _kernel_margin, hs.params(), "tip's distance to the plane"
    )


def pink_tip_limit(hs: TipHalfSpace, step: Callable[[], tuple[Pose, Array]]) -> Any:
    """``hs`` as a pink :class:`~pink.limits.Limit`: ``G dq <= h`` with ``dq = dt qdot``,
    ``G`` (1, nv) = 1e3 rate (mm per rad), ``h`` (1,) = 1e3 margin (mm): qpucm's row divided
    by dt. ``step()`` gives this step's pose ``world <- R_e`` and body Jacobian (6, nv), the
    figures pink's loop computed for its tasks (pink is imported here: it is optional)."""
    from pink.limits import Limit

    class TipHalfSpaceLimit(Limit):  # type: ignore[misc]
        def compute_qp_inequalities(self, configuration: Any, dt: float) -> tuple[Array, Array]:
            t0 = perf_counter()
            rate, margin = hs.row_at(*step())
            G, h = 1e3 * rate[None, :], np.array([1e3 * margin])
            hs.own_s += perf_counter() - t0
            return G, h

        def __repr__(self) -> str:
            return "TipHalfSpaceLimit"

    return TipHalfSpaceLimit()


def helix_cut(sc: Scenario, normal: Sequence[float] = NORMAL, cut_m: float = CUT_M) -> TipHalfSpace:
    """The half-space of ``normal`` (world) whose plane lies ``cut_m`` (m) inside the path's
    furthest point along ``normal``: the path leaves it on each of its turns.

    Raises:
        ConfigError: naming ``path`` when the scenario has none.
    """
    if sc.path is None:
        raise ConfigError("path", f"scenario {sc.name} has no path to place the plane on")
    n = np.asarray(normal, dtype=float)
    reach = float(np.max(sc.path.sample(4000) @ (n / np.linalg.norm(n))))
    return TipHalfSpace(n, reach - cut_m, sc.tool.tip)


@dataclass
class HoldLog:
    """The true margin (m) at every pose reached, and its verdict."""

    tolerance_m: float = HOLD_TOLERANCE_M
    active_m: float = ACTIVE_M
    margins: list[float] = field(default_factory=list)

    def add(self, margin_m: float) -> None:
        self.margins.append(margin_m)

    @property
    def worst_m(self) -> float:
        return min(self.margins, default=math.nan)

    @property
    def active_steps(self) -> int:
        """Steps whose reached pose is within ``active_m`` of the plane (or beyond it)."""
        return sum(1 for m in self.margins if m <= self.active_m)

    @property
    def held(self) -> bool:
        """No reached pose beyond the plane by more than ``tolerance_m`` (and one at least)."""
        return bool(self.margins) and self.worst_m >= -self.tolerance_m

    def summary(self) -> dict[str, Any]:
        return {
            "poses": len(self.margins),
            "active_steps": self.active_steps,
            "worst_margin_mm": 1e3 * self.worst_m,
            "held": self.held,
            "tolerance_mm": 1e3 * self.tolerance_m,
            "active_within_mm": 1e3 * self.active_m,
        }
