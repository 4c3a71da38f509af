"""Tasks of the QP's objective: each gives rows ``A x ~ b`` on the decision vector.

The objective is ``sum_i w_i ||A_i x - b_i||^2`` over the tasks of one priority level
(:mod:`qpucm.qp.objective`). A task implements the :class:`Task` protocol:

* ``jacobian(state)``: ``A`` (k, nx), in the task's units per unit of x;
* ``target(state)``: ``b`` (k,), the desired value of ``A x``;
* ``error(state)``: the task's error (k,), for records and tests;
* ``weight`` (cost per task unit squared) and ``priority`` (the lexicographic level: 1
  right after the hard constraints, 2 after that).

A task may also provide ``hessian(state) -> (P, c)`` (nx, nx), (nx,) of its weighted cost
``w ||A x - b||^2`` (up to a constant, ``1/2`` dropped), where it has a cheaper form.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from qpucm.geometry.incision import Incision
from qpucm.geometry.se3 import Array
from qpucm.kernels import inside_qp as kq
from qpucm.kernels.linalg import kernel_array
from qpucm.tasks.path_following import ApproachTask, PathFollowingTask, PathTarget
from qpucm.tasks.state import State
from qpucm.units import MM_PER_M

TO_MM = MM_PER_M  # objective rows in mm/s


class Task(Protocol):
    """A term of the QP's objective (see the module docstring): rows ``A x ~ b`` on the
    decision vector x (nx,), priced ``weight * ||A x - b||^2``.

    qpucm's own tasks are velocities in mm/s (the tip's, in R_e, for path following), so
    the objective is in (mm/s)^2 and ``weight`` is dimensionless; a task of your own should
    be priced in the same currency.

    Attributes:
        name: for records. weight: cost per task unit squared. priority: the lexicographic
            level (1 right after the hard constraints, 2 after that).
    """

    name: str
    weight: float
    priority: int

    def jacobian(self, state: State) -> Array: ...

    def target(self, state: State) -> Array: ...

    def error(self, state: State) -> Array: ...


class PathFollowingObjective:
    """The paper's path-following target as the objective ``||L_pf J x - v_t||^2`` in
    (mm/s)^2 (eqs. 1-5): the tip velocity in R_e towards the law's ``v_t``.

    Args:
        path_task: the stateful law (it holds the path progress ``s``).
        incision: the incision, whose snapshot gives the tip (any of the state's incisions
            would do: the tip does not depend on it).
        feedforward: add the path's curvature to the target (aim along the secant).
    """

    name = "path-following"
    priority = 1

    def __init__(
        self, path_task: PathFollowingTask, incision: Incision, feedforward: bool = False
    ) -> None:
        self.path_task = path_task
        self.incision = incision
        self.feedforward = feedforward
        self.weight = 1.0
        # (state, target, b): the state itself, not its id, which a later state may reuse
        self._last: tuple[State, PathTarget, Array] | None = None

    def path_target(self, state: State) -> PathTarget:
        """The law's target at ``state`` (the projection advances once per state)."""
        return self._compute(state)[0]

    def _compute(self, state: State) -> tuple[PathTarget, Array]:
        last = self._last
        if last is not None and last[0] is state:
            return last[1], last[2]
        snap = state.snapshot(self.incision)
        target = self.path_task.target(snap)
        v_t = target.v_t
        if self.feedforward:
            kap = snap.pose.R.T @ target.projection.curvature
            v_t = v_t + 0.5 * target.alpha**2 * state.dt * kap
        b = TO_MM * v_t
        self._last = (state, target, b)
        return target, b

    def jacobian(self, state: State) -> Array:
        """(3, nx) ``1e3 L_pf J``: tip velocity in R_e, mm/s
        (:func:`qpucm.kernels.inside_qp.path_jacobian`, the compiled step's own)."""
        snap = state.snapshot(self.incision)
        J = kernel_array(state.main.J)
        A = np.empty((3, J.shape[1]))
        kq.path_jacobian(J, kernel_array(snap.tip), A)
        return state.widen(A)

    def target(self, state: State) -> Array:
        """(3,) ``1e3 v_t``, mm/s, R_e."""
        return self._compute(state)[1]

    def error(self, state: State) -> Array:
        """``d_pf`` in the world (3,), m."""
        return self.path_target(state).d_pf_world


class ApproachObjective:
    """Outside phase: the tip towards O_r at the rate gamma (eq. 45), in mm/s."""

    name = "approach"
    priority = 1

    def __init__(self, incision: Incision, gamma: float) -> None:
        self.incision = incision
        self.gamma = gamma
        self.weight = 1.0
        self.task = ApproachTask()

    def jacobian(self, state: State) -> Array:
        snap = state.snapshot(self.incision)
        return state.widen(TO_MM * (self.task.jacobian(snap) @ state.main.J))

    def target(self, state: State) -> Array:
        return -TO_MM * self.gamma * self.error(state)

    def error(self, state: State) -> Array:
        """``R^T (O_r - O_t)`` (3,), m, R_e."""
        return self.task.error(state.snapshot(self.incision))


class Regularisation:
    """``eps_twist ||D J x||^2 + eps_joint ||1e3 x||^2`` with ``D = diag(1e3 I, l I)``: a
    rotation rate is priced as the speed (mm/s) it gives a point at the tool's length ``l``,
    so the free roll about a straight shaft stays bounded.

    Args:
        tool_length: ``l``, m.
        eps_twist, eps_joint: weights relative to the path-following cost in (mm/s)^2.
    """

    name = "regularisation"
    priority = 2
    weight = 1.0  # the weights are folded into the rows

    def __init__(self, tool_length: float, eps_twist: float, eps_joint: float) -> None:
        lever = tool_length * TO_MM
        self.D = np.array([TO_MM, TO_MM, TO_MM, lever, lever, lever])
        self.eps_twist = eps_twist
        self.eps_joint = eps_joint
        self._cached: tuple[bytes, Array] | None = None  # (J bytes, its Hessian)

    def jacobian(self, state: State) -> Array:
        J = state.main.J
        rows = np.vstack(
            [
                np.sqrt(self.eps_twist) * (self.D[:, None] * J),
                np.sqrt(self.eps_joint) * TO_MM * np.eye(J.shape[1]),
            ]
        )
        return state.widen(rows)

    def target(self, state: State) -> Array:
        return np.zeros(6 + state.main.J.shape[1])

    def error(self, state: State) -> Array:
        return np.zeros(0)

    def hessian(self, state: State) -> tuple[Array, Array]:
        """``(eps_twist (DJ)'(DJ) + 1e6 eps_joint I, 0)``, cached while J does not change
        (the ideal robot: J = I). Nothing writes into a QP's arrays, so it is shared."""
        J = state.main.J
        key = J.tobytes()
        if self._cached is None or self._cached[0] != key:
            P = np.empty((J.shape[1], J.shape[1]))  # the compiled step's formula
            kq.regulariser_hessian(kernel_array(J), self.D, self.eps_twist, self.eps_joint, P)
            self._cached = (key, P)
        return self._cached[1], np.zeros(J.shape[1])


class PivotPenalty:
    """UCM only: ``w ||1e3 B L J x||^2``, the price of the tool's lateral velocity at the
    incision in (mm/s)^2. It makes the QP pivot about the hole unless the path or the
    limits need the hole's width, instead of sliding to the wall because translation is
    cheaper than rotation in the regulariser."""

    name = "pivot"
    priority = 2

    def __init__(self, incision: Incision, weight: float) -> None:
        self.incision = incision
        self.weight = weight

    def jacobian(self, state: State) -> Array:
        snap = state.snapshot(self.incision)
        return state.widen(TO_MM * (snap.plane_basis @ (snap.lateral_jacobian @ state.main.J)))

    def target(self, state: State) -> Array:
        return np.zeros(2)

    def error(self, state: State) -> Array:
        return np.zeros(2)
