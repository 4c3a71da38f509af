"""A constraint written as two numba functions, which the compiled step calls from its
kernels (at the built-ins' speed) and every other controller calls from Python.

Write the rows and the true margin as plain functions that numba can compile::

    def organ_rows(R, p, J, q, dt, params, M, v):
        ...  # fill M (k, nv) and v (k,): the rows M @ qdot <= v (or ==)

    def organ_margin(R, p, q, params):
        return ...  # the true signed margin at the pose (R, p), SI: >= 0 holds

    organ = qpucm.KernelConstraint("organ", "ineq", 1, organ_rows, organ_margin, params)

Arguments, all float64: ``R`` (3, 3) and ``p`` (3,), the pose ``world <- R_e`` of the tool
frame (m); ``J`` (6, nv), the body Jacobian of R_e at ``q`` (twist ``(v, omega)`` in R_e
per unit of qdot); ``q`` (nq,), the joint values; ``dt``, the period Te (s); ``params``
(n,), the constraint's parameters (SI; the values given at construction, read-only to it);
``M`` (k, nv) and ``v`` (k,), written by the rows function. The rows follow qpucm's
convention: millimetres of motion over one step (``M`` in mm per unit of qdot, Te
included; ``v`` in mm), so that solver tolerances read in mm (:mod:`qpucm.constraints`).

A third function, optional, corrects the rows for the linearisation error of a step (the
QP's second-order correction rounds, :mod:`qpucm.qp.corrections`)::

    def organ_correct(R, p, J, q, dt, params, M, v, Rn, pn, x, out):
        ...  # out (k,): the bounds v corrected for the step x (nv,) that reaches (Rn, pn)

``M`` and ``v`` are the rows at (R, p) (read them, do not write them); ``Rn`` (3, 3), ``pn``
(3,) the pose ``world <- R_e`` the step leads to. A round corrects the rows of the step's
start each time (never its own last output), and the rounds end when no bound moves by
1e-5 row units (mm) or more: the same rule in every engine.

Any function they call must be a numba function too (``@numba.njit``). The functions are
compiled once per process when the first controller uses the constraint
(a few seconds; they are not cached on disk): the compiled step then calls them through a
C entry point (:mod:`qpucm.kernels.plugins`) and does not compile itself again. Their rows
are checked every step as every constraint's are (finite values; the kind and shape are
fixed here), and their margin is graded at the pose the robot reached. A built-in written
this way (:mod:`qpucm.kernels.ports`) passes ``entry``, a function that returns its
module-level ``numba.cfunc`` over :func:`qpucm.kernels.plugins.dispatch`, which numba
caches on disk with the kernels.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, Protocol, TypeVar

import numba
import numpy as np

from qpucm.constraints.base import Margin, Rows
from qpucm.exceptions import ConfigError
from qpucm.geometry.se3 import Pose
from qpucm.geometry.tools import Tool
from qpucm.kernels import plugins as kp
from qpucm.kernels.linalg import kernel_array
from qpucm.tasks.state import State

if TYPE_CHECKING:
    from qpucm.geometry.se3 import Array

_ENTRY = kp.ENTRY_SIGNATURE
KINDS = ("eq", "ineq")


class KernelConstraint:
    """A hard constraint from two numba-compilable functions (see the module).

    Args:
        name: the constraint's name (records, messages).
        kind: ``"ineq"`` (``M x <= v``) or ``"eq"`` (``M x == v``).
        n_rows: k, the rows it writes every step (>= 1).
        rows: ``rows(R, p, J, q, dt, params, M, v) -> None``.
        margin: ``margin(R, p, q, params) -> float``, SI (m, or rad for an angle).
        params: its parameters (n,), SI, finite; copied.
        quantity: what the margin measures, for messages (``"clearance"``).
        unit: the margin's unit, ``"m"`` or ``"rad"``.

    Raises:
        ConfigError: naming the argument (``KernelConstraint.kind``...) and what is allowed.
    """

    def __init__(
        self,
        name: str,
        kind: str,
        n_rows: int,
        rows: Callable[..., None],
        margin: Callable[..., float],
        params: Sequence[float] | Array = (),
        quantity: str = "margin",
        unit: str = "m",
        *,
        correct: Callable[..., None] | None = None,
        entry: Callable[[], Any] | None = None,
        instrument: int = 0,
    ) -> None:
        if not isinstance(name, str) or not name:
            raise ConfigError("KernelConstraint.name", f"must be a non-empty str, got {name!r}")
        if kind not in KINDS:
            raise ConfigError("KernelConstraint.kind", f"{kind!r}; allowed: {', '.join(KINDS)}")
        if isinstance(n_rows, bool) or not isinstance(n_rows, int) or n_rows < 1:
            raise ConfigError("KernelConstraint.n_rows", f"must be an int >= 1, got {n_rows!r}")
        if unit not in ("m", "rad"):
            raise ConfigError("KernelConstraint.unit", f"{unit!r}; allowed: m, rad")
        for label, fn in (("rows", rows), ("margin", margin), ("correct", correct or rows)):
            if not callable(fn):
                raise ConfigError(f"KernelConstraint.{label}", "must be a function")
        if isinstance(instrument, bool) or not isinstance(instrument, int) or instrument < 0:
            raise ConfigError(
                "KernelConstraint.instrument", f"must be an int >= 0, got {instrument!r}"
            )
        values = np.array(params, dtype=np.float64).ravel()
        if not np.isfinite(values).all():
            raise ConfigError("KernelConstraint.params", "must be finite numbers (SI)")
        self.name, self.kind, self.n_rows = name, kind, n_rows
        self.quantity, self.unit = quantity, unit
        # at least one slot: a C array of no entries is no array
        # the functions get a writable copy (a read-only array is another numba type, which
        # would compile every kernel they call again); the public view is read-only
        self._values = values if values.size else np.zeros(1)
        self.params = self._values.view()
        self.params.flags.writeable = False
        self.n_params = values.size
        self.instrument = instrument
        self._rows = _jitted(rows)
        self._margin = _jitted(margin)
        self._correct = _jitted(correct) if correct is not None else None
        self._entry: Any = entry
        if self._correct is not None:  # only then: a `corrected` asks for correction rounds
            self.corrected = self.correct_rows

    @property
    def corrects(self) -> bool:
        """It corrects its rows in the QP's correction rounds (it has a correct function)."""
        return self._correct is not None

    # -- the Constraint protocol (the reference step, the paper's controller) --------------

    def rows(self, state: State) -> Rows:
        """Its rows at ``state`` (on its instrument's columns of x), from its rows function."""
        inst = state.instruments[self.instrument]
        nv = inst.J.shape[1]
        M, v = np.zeros((self.n_rows, nv)), np.zeros(self.n_rows)
        q, R, p = _c(inst.q), _c(inst.pose.R), _c(inst.pose.p)
        self._rows(R, p, _c(inst.J), q, float(state.dt), self._values, M, v)
        wide = state.widen(M, self.instrument) if state.nx != nv else M
        return Rows(self.kind, wide, v, name=self.name)  # type: ignore[arg-type]

    def correct_rows(self, rows: Rows, state: State, x: Array, after: State) -> Rows:
        """``rows`` (its own at ``state``) with the bounds its correct function gives for
        the step ``x`` (nx,) that reaches ``after`` (the QP's correction rounds; it is
        ``corrected`` too, only when the constraint has a correct function)."""
        if self._correct is None:
            raise ConfigError(f"{self.name}.correct", "this constraint has no correct function")
        inst, nxt = state.instruments[self.instrument], after.instruments[self.instrument]
        M = _c(rows.M[:, inst.columns])
        out = np.empty(self.n_rows)
        q, step = _c(inst.q), _c(np.asarray(x, dtype=np.float64)[inst.columns])
        self._correct(
            _c(inst.pose.R), _c(inst.pose.p), _c(inst.J), q, float(state.dt), self._values, M,
            _c(rows.v), _c(nxt.pose.R), _c(nxt.pose.p), step, out,
        )  # fmt: skip
        return Rows(self.kind, rows.M, out, name=self.name)  # type: ignore[arg-type]

    def margin(self, state: State) -> Margin:
        """Its true margin at ``state``'s pose, from its margin function."""
        inst = state.instruments[self.instrument]
        return self.margin_at(inst.pose.R, inst.pose.p, inst.q)

    def margin_at(self, R: Array, p: Array, q: Array) -> Margin:
        """Its true margin at the pose ``world <- R_e = (R, p)`` and joint values ``q``."""
        return self.graded(float(self._margin(_c(R), _c(p), _c(q), self._values)))

    def graded(self, m: float) -> Margin:
        """The :class:`Margin` of the margin function's value ``m`` (SI; the bound is 0)."""
        return Margin(self.name, self.quantity, m, 0.0, m, self.unit, "0")

    def graded_at(self, R: Array, p: Array, q: Array, m: float) -> Margin:
        """The :class:`Margin` of ``m``, the margin at the pose (R, p) and joints ``q``, for
        a breach's message (a built-in's kernel form names its wall's own quantity)."""
        return self.graded(m)

    def why_not_graded(self, R: Array, p: Array, q: Array) -> str:
        """Why the margin at the pose (R, p) is not a number (NaN)."""
        return (
            f"constraint {self.name!r}: margin(state) returned margin nan, expected a number "
            "(SI); the constraint cannot be graded"
        )

    # -- the compiled step ----------------------------------------------------------------

    def address(self) -> int:
        """The address of its C entry point (:mod:`qpucm.kernels.plugins`), compiled at the
        first call."""
        if self._entry is None:
            self._entry = _entry_point(self._rows, self._margin, self._correct)
        elif not hasattr(self._entry, "address"):  # a built-in's factory of its cached entry
            self._entry = self._entry()
        return int(self._entry.address)


_c = kernel_array  # as the functions take their arrays


class Wall(Protocol):
    """What a built-in's kernel form reads of its constraint object: its name, its margin
    and its precondition, on a :class:`~qpucm.tasks.state.State`."""

    name: str

    def margin(self, state: State) -> Margin: ...
    def precondition(self, state: State) -> str: ...


class BuiltInForm(KernelConstraint):
    """The kernel form of a built-in constraint object (``wall``: a port, a canal, a cone)
    for one tool: a :class:`KernelConstraint` whose breaches and NaN margins are named as
    the object names them at the pose (its own margin, its precondition)."""

    def __init__(self, wall: Wall, tool: Tool, *args: Any, **kwargs: Any) -> None:
        super().__init__(wall.name, *args, **kwargs)
        self.wall, self.tool = wall, tool

    def graded_at(self, R: Array, p: Array, q: Array, m: float) -> Margin:
        """The object's own margin at the pose (R, p) (a breach's message), as the reference
        monitor grades it."""
        return self.wall.margin(self._state(R, p, q))

    def why_not_graded(self, R: Array, p: Array, q: Array) -> str:
        """Why the margin at (R, p) is not a number: the object's precondition."""
        return self.wall.precondition(self._state(R, p, q)) or f"{self.name}: margin nan"

    def _state(self, R: Array, p: Array, q: Array) -> State:
        pose = Pose(np.array(R, dtype=float), np.array(p, dtype=float))
        J = np.zeros((6, 0))  # a margin and a precondition read the pose alone
        return State.single(self.tool, np.asarray(q), pose, J, 0.0, nv=0)

    @staticmethod
    def pose_arrays(pose: Pose) -> tuple[Array, Array]:
        """``pose``'s (R, p) as the functions take them."""
        return _c(pose.R), _c(pose.p)


#: A built-in's kernel forms, one per tool it was asked for (None: no kernel parameters).
Forms = dict[int, tuple[Tool, "BuiltInForm | None"]]
T = TypeVar("T")


def per_tool(tool: Tool, cache: dict[int, tuple[Tool, T]], make: Callable[[], T]) -> T:
    """What ``make`` gives for ``tool``, made the first time and kept in ``cache`` (keyed by
    the tool's identity, the tool kept with it so that a new tool at a reused id misses)."""
    hit = cache.get(id(tool))
    if hit is not None and hit[0] is tool:
        return hit[1]
    value = make()
    cache[id(tool)] = (tool, value)
    return value


def form_for(tool: Tool, forms: Forms, make: Callable[[], BuiltInForm]) -> BuiltInForm | None:
    """The kernel form for ``tool`` from the cache ``forms``, made by ``make`` the first time
    (None when the tool has no kernel parameters: a spline tool, whose closest point is its
    own Python code, takes the built-in's snapshot form instead)."""
    has_params = getattr(tool, "kernel_params", None) is not None
    return per_tool(tool, forms, lambda: make() if has_params else None)


def _jitted(fn: Callable[..., Any]) -> Any:
    """``fn`` as a numba dispatcher (itself when it is one already)."""
    if isinstance(fn, numba.core.registry.CPUDispatcher):
        return fn
    return numba.njit(fn)


def _entry_point(rows: Any, margin: Any, correct: Any) -> Any:
    """The ``numba.cfunc`` ``int f(double *io, double *params, int64 *dims, int op)`` of a
    user's functions (:func:`qpucm.kernels.plugins.dispatch`; not cached: a closure)."""
    fix = correct if correct is not None else kp.no_correction

    @numba.cfunc(_ENTRY)  # type: ignore[misc]
    def entry(io: Any, params: Any, dims: Any, op: int) -> int:
        return kp.dispatch(io, params, dims, op, rows, margin, fix)

    return entry


def plug_table(
    plugs: Sequence[KernelConstraint], nv: int, nq: int, rows_at: Sequence[int]
) -> tuple[Array, Array]:
    """The kernels' table of ``plugs`` and its float64 buffer (:mod:`qpucm.kernels.plugins`),
    the rows of plug-in ``i`` starting at row ``rows_at[i]`` of the QP's rows ``A`` (the
    lateral rows are its first)."""
    sizes = [kp.io_offsets(nv, nq, c.n_rows)[-1] for c in plugs]
    total = sum(sizes) + sum(c.params.size for c in plugs)
    pio = np.zeros(max(total, 1))
    plug = np.zeros((len(plugs), kp.WIDTH), dtype=np.int64)
    at = 0
    for i, c in enumerate(plugs):
        io_at, par_at = at, at + sizes[i]
        pio[par_at : par_at + c.params.size] = c.params
        at = par_at + c.params.size
        plug[i, kp.PL_NV : kp.PL_NPAR + 1] = (nv, nq, c.n_rows, c.n_params)
        plug[i, kp.PL_AT], plug[i, kp.PL_ROW], plug[i, kp.PL_K] = io_at, rows_at[i], c.n_rows
        plug[i, kp.PL_EQ] = c.kind == "eq"
        plug[i, kp.PL_CORR] = c.corrects
        plug[i, kp.PL_FN] = c.address()
    base = pio.ctypes.data
    for i in range(len(plugs)):
        plug[i, kp.PL_IO] = base + 8 * plug[i, kp.PL_AT]
        plug[i, kp.PL_PAR] = base + 8 * (plug[i, kp.PL_AT] + sizes[i])
        plug[i, kp.PL_DIMS] = plug.ctypes.data + 8 * (i * kp.WIDTH + kp.PL_NV)
    return plug, pio


def not_finite_fault(c: KernelConstraint, pio: Array, plug_row: Array) -> str:
    """Why plug-in ``c``'s last rows (in ``pio``) cannot enter the QP: the first value that
    is not finite, named as :meth:`qpucm.constraints.base.Rows.fault` names it."""
    nv, nq, k = int(plug_row[kp.PL_NV]), int(plug_row[kp.PL_NQ]), int(plug_row[kp.PL_K])
    _, _, _, om, ov, end, _, _ = kp.io_offsets(nv, nq, k)
    at = int(plug_row[kp.PL_AT])
    M, v = pio[at + om : at + ov].reshape(k, nv), pio[at + ov : at + end]
    for label, a in (("M", M), ("v", v)):
        bad = np.argwhere(~np.isfinite(a))
        if bad.size:
            where = bad[0]
            cell = f"row {where[0]}" + (f", column {where[1]}" if len(where) > 1 else "")
            return f"{label} holds {a[tuple(where)]} at {cell}"
    return "a value that is not finite"  # pragma: no cover - the kernel saw one
