"""Joint limits: bounds on the joint velocity, the strokes' true margin, and what limits a
command."""

from __future__ import annotations

from functools import cache
from typing import NamedTuple

import numpy as np

from qpucm.constraints.base import Bounds, Margin
from qpucm.geometry.se3 import Array
from qpucm.kernels import inside_qp as kq
from qpucm.kernels.inside_qp import ACTIVE_FRACTION, limiter_codes, stroke_bounds
from qpucm.kernels.linalg import kernel_array
from qpucm.robots.base import JointLimits
from qpucm.tasks.state import State


def joint_velocity_bounds(
    q: Array, limits: JointLimits, dt: float, margin: float = 0.0
) -> tuple[Array, Array]:
    """(lb, ub) (nv,) on qdot such that ``q_min + margin <= q + dt qdot <= q_max - margin``
    and ``|qdot| <= v_max``. Where ``q`` is already past a stroke (it never should be), the
    bound lets the joint come back but not go further."""
    q = kernel_array(q)
    if q.shape != limits.q_min.shape:  # the kernel's loops would read past the limits
        raise ValueError(f"q has shape {q.shape}, the joint limits {limits.q_min.shape}")
    lb, ub = np.empty(q.shape[0]), np.empty(q.shape[0])
    lo, hi, v = (kernel_array(a) for a in (limits.q_min, limits.q_max, limits.v_max))
    stroke_bounds(q, lo, hi, v, float(dt), float(margin), lb, ub)  # the compiled step's formula
    return lb, ub


class JointStrokes:
    """The joint strokes and speeds: bounds on ``qdot`` for one step, and the strokes
    ``q_min <= q <= q_max`` as a hard constraint with a true margin.

    Args:
        limits: the robot's joint limits ((nv,) arrays, m or rad).
        unit: ``"m"`` (prismatic joints) or ``"rad"`` (revolute joints), for messages.
        stroke_margin: the bounds keep this far inside the strokes, m (or rad).
    """

    name = "stroke"

    def __init__(self, limits: JointLimits, unit: str = "m", stroke_margin: float = 0.0) -> None:
        self.limits = limits
        self.unit = unit
        self.stroke_margin = stroke_margin

    def rows(self, state: State) -> Bounds:
        """``joint_velocity_bounds`` at the state's configuration, over ``state.dt``."""
        lb, ub = joint_velocity_bounds(state.main.q, self.limits, state.dt, self.stroke_margin)
        return Bounds(lb, ub, self.name)

    def margin(self, state: State) -> Margin:
        """The worst joint's ``min(q - q_min, q_max - q)`` at the state's ``q`` (nq,)."""
        return self.margin_at(state.main.q)

    def margin_at(self, q: Array) -> Margin:
        """The nearest stroke's margin at ``q`` (nq,) (:func:`qpucm.kernels.inside_qp.
        worst_stroke`, the joint the compiled step's monitor grades)."""
        lim = self.limits
        code = kq.worst_stroke(kernel_array(q), kernel_array(lim.q_min), kernel_array(lim.q_max))
        j = code // 2
        if code % 2 == 0:
            lo = float(q[j] - lim.q_min[j])
            return Margin(
                self.name, f"q[{j}]", float(q[j]), float(lim.q_min[j]), lo, self.unit, "q_min"
            )
        hi = float(lim.q_max[j] - q[j])
        return Margin(
            self.name, f"q[{j}]", float(q[j]), float(lim.q_max[j]), hi, self.unit, "q_max"
        )


class Limiter(NamedTuple):
    """A joint bound that limits a command: ``kind`` is ``"speed"`` or ``"stroke"``,
    ``side`` ``"upper"`` or ``"lower"``.

    A named tuple, not a dataclass: the progress watch counts the sets of limiters of
    every step, and a tuple of these hashes and compares in C (a dataclass's ``__hash__``
    is a Python call per limiter, several a step: a visible share of the compiled hexapod
    step)."""

    joint: int
    kind: str
    side: str

    def __str__(self) -> str:
        return f"the {self.kind} of joint {self.joint} ({self.side})"


def limiting_joints(q: Array, qdot: Array, limits: JointLimits, dt: float) -> list[Limiter]:
    """The bounds that a joint velocity ``qdot`` (nv,) reaches or passes at ``q``: a speed
    ``|qdot_j| >= v_max_j``, or a stroke ``q_j + dt qdot_j`` at or past ``q_min/q_max``
    (within :data:`ACTIVE_FRACTION`); speeds first, then upper and lower strokes.

    For the QP's solution these are its active bounds; for a controller without limits,
    the bounds the drive will saturate."""
    return list(LimiterWatch()(q, qdot, limits, dt))


class LimiterWatch:
    """:func:`limiting_joints` for a controller's every step, the bounds' arrays of its
    robot's :class:`JointLimits` prepared once (not every step; :func:`limiting_joints`
    is a fresh watch's call, so there is one code path)."""

    def __init__(self) -> None:
        self._limits: JointLimits | None = None
        self._bounds: tuple[Array, Array, Array] = (np.zeros(0), np.zeros(0), np.zeros(0))
        self._codes = np.zeros(0, dtype=np.int64)

    def __call__(
        self, q: Array, qdot: Array, limits: JointLimits, dt: float
    ) -> tuple[Limiter, ...]:
        if limits is not self._limits:
            self._limits = limits
            q_min, q_max, v_max = (
                np.ascontiguousarray(a, dtype=np.float64)
                for a in (limits.q_min, limits.q_max, limits.v_max)
            )
            self._bounds = (q_min, q_max, v_max)
            self._codes = np.empty(3 * len(q_min), dtype=np.int64)
        codes = self._codes
        n = limiter_codes(
            np.ascontiguousarray(q, dtype=np.float64),
            np.ascontiguousarray(qdot, dtype=np.float64),
            *self._bounds, float(dt), ACTIVE_FRACTION, codes,
        )  # fmt: skip
        return limiters_of(tuple(codes[:n].tolist())) if n else ()


_KINDS = (("speed", "upper"), ("speed", "lower"), ("stroke", "upper"), ("stroke", "lower"))


@cache
def limiter(code: int) -> Limiter:
    """The :class:`Limiter` of a code ``4 j + c`` of :func:`qpucm.kernels.inside_qp.limiter_codes`
    (built once: a step reports the same few every time)."""
    kind, side = _KINDS[code % 4]
    return Limiter(code // 4, kind, side)


def code_of(lim: Limiter) -> int:
    """The code ``4 j + c`` of a :class:`Limiter` (the inverse of :func:`limiter`)."""
    return 4 * lim.joint + _KINDS.index((lim.kind, lim.side))


@cache
def limiters_of(codes: tuple[int, ...]) -> tuple[Limiter, ...]:
    """The :class:`Limiter` of each code (built once a set: a step reaches the same few)."""
    return tuple(limiter(int(c)) for c in codes)
