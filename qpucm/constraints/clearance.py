"""Clearance constraints (issue 27, items 2 and 3): tool to tool and tool to obstacle, as hard
inequalities on the QP's decision vector ``x`` (nx,).

Both follow the vector-field law of dynamic vector-field inequalities (Marinho et al., IEEE
T-RO 2019): with ``d`` the body-to-body distance (m) and ``c`` the required clearance (m),
the distance may shrink at most at ``eta (d - c)`` (m/s), and must grow at that rate while
it is below ``c``:

    d(d)/dt >= -eta (d - c),     0 < eta dt <= 1,

so that one step of length ``dt`` removes at most the whole margin. ``d(d)/dt`` is linear
in ``x`` (plus, for a moving obstacle, its own motion along the normal), so the law is one
``ineq`` row ``M @ x <= v``, written like qpucm's lateral rows in mm of motion over one step:

    M = -1e3 dt (dd/dx)   (1, nx), mm per unit of x (m/s or rad/s a joint)
    v = 1e3 dt (eta (d - c) + motion_term)   (1,), mm

* :class:`ToolClearance`: two instruments' tool bodies (their centre curves' exact distance
  less both radii, :func:`qpucm.geometry.distance.closest_pair`), with each instrument's body
  Jacobian ``J`` (6, nv) in its own columns of ``x``.
* :class:`ObstacleClearance`: one instrument's tool body (its capsule chain, within 1 um)
  against one :class:`~qpucm.anatomy.Obstacle` at the state's time ``state.t`` (s), the
  obstacle's motion along the normal over the coming step entering ``v``
  (:func:`qpucm.anatomy.tool_obstacle_distance`).

Every vector here is in the world frame unless its name ends in ``_e`` (R_e, the tool's
end-effector frame). Neither constraint has a second-order correction, so both join the
compiled step as plain-Python constraints (:mod:`qpucm.controllers.python_rows`).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from typing import Any, Generic, TypeVar

import numpy as np

from qpucm.anatomy.distance import ObstacleDistance, tool_obstacle_distance
from qpucm.anatomy.obstacles import CLEARANCE_M, Obstacle
from qpucm.constraints.base import Margin, Rows
from qpucm.exceptions import ConfigError, quote
from qpucm.geometry.distance import ClosestPair, closest_pair, distance_rows
from qpucm.geometry.se3 import Array, Pose
from qpucm.geometry.tools import StraightTool, Tool, si_number
from qpucm.kernels import tool_pairs as _kpairs
from qpucm.tasks.state import InstrumentState, State
from qpucm.units import MM_PER_M

#: The unit of both constraints' rows (``print(build)``).
ROW_UNIT = "mm of motion over one step"
#: Default vector-field gain eta, 1/s: a margin decays at most like exp(-5 t).
DEFAULT_ETA = 5.0
#: The name an instrument has when none was given (not a name worth a row's label).
_UNNAMED = "instrument"
_T = TypeVar("_T")


def _index(field: str, value: Any) -> int:
    """``value`` as an instrument index (an integer >= 0), or a ConfigError naming ``field``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 0:
        raise ConfigError(
            field, f"must be an instrument index (an integer >= 0), got {quote(value)}"
        )
    return int(value)


def _gain(field: str, eta: Any) -> float:
    """``eta`` (1/s) as a finite float above 0, or a ConfigError naming ``field``."""
    return si_number(field, eta, 0.0, math.inf, "vector-field gain", "1/s", lo_open=True)


def _checked_step(field: str, eta: float, dt: float) -> None:
    """A ConfigError naming ``field`` when ``eta dt > 1``: the law would ask one step to
    remove more than the whole margin (the linear prediction would overshoot the bound)."""
    if eta * dt > 1.0:
        raise ConfigError(
            field, f"eta dt = {eta:g} * {dt:g} s = {eta * dt:g} must be at most 1 (eta <= 1/dt)"
        )


def _instrument(state: State, index: int, field: str) -> InstrumentState:
    """Instrument ``index`` of ``state``, or a ConfigError naming ``field``."""
    n = len(state.instruments)
    if index >= n:
        raise ConfigError(field, f"is {index}, but the state has {n} instrument(s) (0 to {n - 1})")
    return state.instruments[index]


class _OncePerState(Generic[_T]):
    """The last value computed and what it was computed from: a state's id (and time) and
    the objects it read (its poses, tools), by identity. The objects are kept, so they cannot
    be freed and their ids reused while the entry lives."""

    __slots__ = ("_key", "_value")

    def __init__(self) -> None:
        self._key: tuple[Any, ...] = ()
        self._value: _T | None = None

    def get(self, key: tuple[Any, ...]) -> _T | None:
        """The value stored under ``key`` (equal numbers, the same objects), else None."""
        old = self._key
        if len(old) != len(key):
            return None
        for was, now in zip(old, key, strict=True):
            same = was is now or (type(was) in (int, float) and was == now)
            if not same:  # a pose is compared by identity: its == is element-wise
                return None
        return self._value

    def put(self, key: tuple[Any, ...], value: _T) -> _T:
        self._key, self._value = key, value
        return value


class ToolClearance:
    """The tool-to-tool hard inequality between instruments ``a`` and ``b`` of a
    :class:`~qpucm.tasks.state.State`: their bodies' distance ``d`` (m) may shrink at most at
    ``eta (d - clearance)`` (see the module docstring).

    ``d(d)/dt = Ga xi_a + Gb xi_b`` with each R_e's body twist ``xi = J qdot`` (6,) in R_e
    (:func:`qpucm.geometry.distance.distance_jacobians`: ``Ga``, ``Gb`` (1, 6)), so the row is
    ``M = -1e3 dt (Ga J_a | Gb J_b)`` (1, nx), each block in its instrument's columns of ``x``.

    Args:
        a, b: the two instruments' indices in ``state.instruments`` (distinct, >= 0).
        clearance_m: the required distance between the bodies, m, 0 to 0.1 m.
        eta: the vector-field gain, 1/s, above 0; ``eta * state.dt`` must be at most 1.
        name: in rows, margins and messages; default ``"tools{a}~{b}"`` (see :meth:`named`
            for the instruments' own names, ``"left~right"``).

    Raises:
        ConfigError: naming ``ToolClearance.<argument>`` and what is allowed.
    """

    kind = "ineq"
    row_unit = ROW_UNIT

    def __init__(
        self, a: int, b: int, clearance_m: float, eta: float = DEFAULT_ETA, name: str = ""
    ) -> None:
        self.a = _index("ToolClearance.a", a)
        self.b = _index("ToolClearance.b", b)
        if self.a == self.b:
            raise ConfigError("ToolClearance.b", f"must differ from a (both are {self.a})")
        self.clearance_m = si_number(
            "ToolClearance.clearance_m", clearance_m, 0.0, 0.1, "tool clearance"
        )
        self.eta = _gain("ToolClearance.eta", eta)
        if not isinstance(name, str):
            raise ConfigError("ToolClearance.name", f"must be a string, got {quote(name)}")
        self.name = name or f"tools{self.a}~{self.b}"
        self._pairs: _OncePerState[ClosestPair] = _OncePerState()

    @classmethod
    def named(
        cls,
        names: Sequence[str],
        a: int,
        b: int,
        clearance_m: float,
        eta: float = DEFAULT_ETA,
    ) -> ToolClearance:
        """The constraint named ``"{names[a]}~{names[b]}"`` after the instruments' names
        (``names``: one per instrument, as in ``state.instruments[i].name``); when either is
        missing, empty or the default ``"instrument"``, the name is ``"tools{a}~{b}"``."""
        clearance = cls(a, b, clearance_m, eta)
        label = [names[i] if 0 <= i < len(names) else "" for i in (clearance.a, clearance.b)]
        if all(isinstance(x, str) and x and x != _UNNAMED for x in label) and label[0] != label[1]:
            clearance.name = f"{label[0]}~{label[1]}"
        return clearance

    def pair(self, state: State) -> ClosestPair:
        """The bodies' closest pair at ``state`` (world, m), computed once per state and pair
        of poses (``rows``, ``margin`` and ``witness`` all ask for it at one state)."""
        inst_a = _instrument(state, self.a, "ToolClearance.a")
        inst_b = _instrument(state, self.b, "ToolClearance.b")
        key = (id(state), inst_a.pose, inst_b.pose, inst_a.tool, inst_b.tool)
        hit = self._pairs.get(key)
        if hit is not None:
            return hit
        found = closest_pair(inst_a.tool, inst_a.pose, inst_b.tool, inst_b.pose)
        return self._pairs.put(key, found)

    def rows(self, state: State) -> Rows:
        """One ``ineq`` row ``M @ x <= v`` on ``x`` (nx,): ``M`` (1, nx) in mm per unit of x
        (``state.dt`` included), ``v`` (1,) = ``1e3 dt eta (d - clearance)``, mm.

        Raises:
            ConfigError: ``ToolClearance.eta`` when ``eta * state.dt > 1``;
                ``ToolClearance.a``/``.b`` for an index beyond the state's instruments.
        """
        _checked_step("ToolClearance.eta", self.eta, state.dt)
        pair = self.pair(state)
        inst_a, inst_b = state.instruments[self.a], state.instruments[self.b]
        law = distance_rows(pair, self.eta, self.clearance_m, state.dt)
        M = law.joint_row(inst_a.J, inst_a.columns, inst_b.J, inst_b.columns, state.nx)
        return Rows("ineq", M, law.b, name=self.name)

    def margin(self, state: State) -> Margin:
        """``d - clearance``, m, at ``state``'s poses (the exact body distance)."""
        d = float(self.pair(state).distance_m)
        return Margin(
            self.name, "distance", d, self.clearance_m, d - self.clearance_m, "m", "clearance"
        )

    def witness(self, state: State) -> tuple[Array, Array]:
        """The closest points of the two bodies' surfaces, ``(point_a_w, point_b_w)``, each
        (3,), world, m: the centre curves' witnesses moved by each tool's radius along the
        normal, so that ``point_b_w - point_a_w`` is ``d`` times the unit normal from a to b
        (reversed when the bodies overlap)."""
        return _surface_points(self.pair(state))

    def graded(
        self, tool_a: Tool, pose_a: Pose, tool_b: Tool, pose_b: Pose
    ) -> tuple[float, Array, Array]:
        """The monitor's figures of instruments a's and b's tools at poses (world <- R_e):
        the bodies' distance (m) and the two witnesses (3,) each, world, m, as :meth:`margin`
        (its ``value``) and :meth:`witness` give them at a state of those tools and poses
        (exactly (==), ``tests/test_tool_pair_kernel.py``), without the state: two straight
        tools take one kernel call (:func:`qpucm.kernels.tool_pairs.straight_grade`)."""
        if type(tool_a) is StraightTool and type(tool_b) is StraightTool:
            out = np.empty(7)
            if _kpairs.straight_grade(pose_a.R, pose_a.p, tool_a.length, tool_a.diameter,
                                      pose_b.R, pose_b.p, tool_b.length, tool_b.diameter,
                                      out):  # fmt: skip
                return float(out[0]), out[1:4], out[4:7]
        pair = closest_pair(tool_a, pose_a, tool_b, pose_b)
        return float(pair.distance_m), *_surface_points(pair)


def _surface_points(pair: ClosestPair) -> tuple[Array, Array]:
    """The witnesses on the bodies' surfaces (3,) each, world, m: the centre curves' moved
    by each radius along the normal (:func:`qpucm.kernels.tool_pairs.surface_points`, which
    :func:`~qpucm.kernels.tool_pairs.straight_grade` takes too)."""
    out = np.empty(6)
    _kpairs.surface_points(pair.point_a_w, pair.point_b_w, pair.normal_w, pair.radius_a_m,
                           pair.radius_b_m, out)  # fmt: skip
    return out[:3], out[3:]


class ObstacleClearance:
    """One instrument's tool body against one obstacle, a hard inequality at the state's time
    ``state.t`` (s): the distance ``d`` (m) may shrink at most at ``eta (d - clearance)``,
    the obstacle's own motion included (see the module docstring).

    ``d(d)/dt = G J qdot + motion_term`` (:class:`~qpucm.anatomy.ObstacleDistance`: ``G``
    (1, 6) per unit body twist in R_e, ``motion_term`` m/s, ``-n . v_obstacle``), so the row
    is ``M = -1e3 dt G J`` (1, nv) in the instrument's columns of ``x`` (nx,) and
    ``v = 1e3 dt (eta (d - clearance) + motion_term)`` (1,), mm, the motion term taken
    over the coming step (:meth:`motion_over_step`: the motion is prescribed).

    Works on a single-instrument state (``State.single``): it is also an ordinary extra
    constraint of a controller (``constraints=[...]``), on either engine.

    Args:
        obstacle: the obstacle (:mod:`qpucm.anatomy.obstacles`).
        clearance_m: the required distance, m, 0 to 0.1 m; default ``obstacle.clearance_m``.
        eta: the vector-field gain, 1/s, above 0; ``eta * state.dt`` must be at most 1.
        instrument: the index of the instrument in ``state.instruments``.
        name: in rows, margins and messages; default ``obstacle.name``.

    Raises:
        ConfigError: naming ``ObstacleClearance.<argument>`` and what is allowed.
    """

    kind = "ineq"
    row_unit = ROW_UNIT

    def __init__(
        self,
        obstacle: Obstacle,
        clearance_m: float | None = None,
        eta: float = DEFAULT_ETA,
        instrument: int = 0,
        name: str = "",
    ) -> None:
        if not isinstance(obstacle, Obstacle):
            raise ConfigError(
                "ObstacleClearance.obstacle",
                f"must be a qpucm.anatomy Obstacle (sphere, plane, box, mesh...), "
                f"got {type(obstacle).__name__}",
            )
        self.obstacle = obstacle
        given = obstacle.clearance_m if clearance_m is None else clearance_m
        self.clearance_m = si_number(
            "ObstacleClearance.clearance_m", given, *CLEARANCE_M, "obstacle clearance"
        )
        self.eta = _gain("ObstacleClearance.eta", eta)
        self.instrument = _index("ObstacleClearance.instrument", instrument)
        if not isinstance(name, str):
            raise ConfigError("ObstacleClearance.name", f"must be a string, got {quote(name)}")
        self.name = name or obstacle.name
        self._distances: _OncePerState[ObstacleDistance] = _OncePerState()

    def distance(self, state: State) -> ObstacleDistance:
        """The tool's distance to the obstacle at ``state``'s pose and time ``state.t``,
        with its witnesses (world), ``G`` and motion term, computed once per state."""
        inst = _instrument(state, self.instrument, "ObstacleClearance.instrument")
        t = float(state.t)
        key = (id(state), inst.pose, inst.tool, t)
        hit = self._distances.get(key)
        if hit is not None:
            return hit
        found = tool_obstacle_distance(inst.tool, inst.pose, self.obstacle, t)
        return self._distances.put(key, found)

    def rows(self, state: State) -> Rows:
        """One ``ineq`` row ``M @ x <= v`` on ``x`` (nx,): ``M`` (1, nx) in mm per unit of x
        (``state.dt`` included), ``v`` (1,) in mm, the obstacle's motion over the step
        ``[state.t, state.t + state.dt]`` included.

        Raises:
            ConfigError: ``ObstacleClearance.eta`` when ``eta * state.dt > 1``;
                ``ObstacleClearance.instrument`` for an index beyond the state's instruments.
            GeometryError: the tool's centre curve touches the obstacle (no normal).
        """
        _checked_step("ObstacleClearance.eta", self.eta, state.dt)
        found = self.distance(state)
        inst = state.instruments[self.instrument]
        scale = MM_PER_M * state.dt
        M = -scale * (found.G @ inst.J)  # (1, nv)
        motion = self.motion_over_step(found, state.t, state.dt)
        allowed = self.eta * (found.distance_m - self.clearance_m) + motion
        v = np.array([scale * allowed])
        return Rows("ineq", state.widen(M, self.instrument), v, name=self.name)

    def motion_over_step(self, found: ObstacleDistance, t: float, dt: float) -> float:
        """The distance's rate due to the obstacle's own motion, averaged over the coming
        step ``[t, t + dt]`` (s), m/s: ``-(n . (T(t + dt) - T(t)) + o(t + dt) - o(t)) / dt``
        with ``n`` the unit normal from the obstacle to the tool (world), ``T`` its
        translation (3,), m, world, and ``o`` its normal offset, m.

        The motion is prescribed, so the step's displacement is known: the instantaneous
        rate ``found.motion_term_mps`` (its limit as ``dt -> 0``) misses the obstacle's
        acceleration over the step, and a pulsing vessel then pushes the margin several um
        below 0 (tests/test_clearance_constraints.py measures it)."""
        motion = self.obstacle.motion
        shift = motion.translation(t + dt) - motion.translation(t)  # (3,), m, world
        swell = motion.offset(t + dt) - motion.offset(t)  # m
        return -(float(found.normal_w @ shift) + swell) / dt

    def margin(self, state: State) -> Margin:
        """``d - clearance``, m, at ``state``'s pose and time (the chain's distance: at most
        1 um below the true body's, never above it)."""
        d = float(self.distance(state).distance_m)
        return Margin(
            self.name, "distance", d, self.clearance_m, d - self.clearance_m, "m", "clearance"
        )

    def witness(self, state: State) -> tuple[Array, Array]:
        """``(point_tool_w, point_obstacle_w)``, each (3,), world, m: the closest points of
        the tool's body and of the obstacle's (moved, swollen) surface."""
        found = self.distance(state)
        return found.point_tool_w, found.point_obstacle_w
