"""The compiled step's extra constraints and other solvers: the parts of a step that are
Python's (:class:`qpucm.controllers.compiled.CompiledStep` inherits them).

* A user's plain-Python constraints (:class:`~qpucm.controllers.python_rows.PythonRows`):
  graded at the reached pose and their rows written between the step's two kernel calls.
* Plug-ins (:class:`~qpucm.constraints.kernel.KernelConstraint`): the kernels call them; here
  only their margins for the record, their breaches and their faults become Python objects.
* Another solver than DAQP (:class:`~qpucm.controllers.compiled_solver.SolverBackend`): the
  kernels build the problem, the backend solves it; the refinements and the correction
  rounds are the kernels' own (``post``, ``correct``), called around each solve.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from time import perf_counter
from typing import TYPE_CHECKING, Any

import numpy as np

from qpucm.constraints.base import Margin
from qpucm.constraints.kernel import KernelConstraint, not_finite_fault
from qpucm.controllers.base import StepRecord
from qpucm.controllers.python_rows import PythonRows
from qpucm.exceptions import QpucmError, RowsError
from qpucm.geometry.se3 import Array, Pose
from qpucm.kernels import control_step as kstep
from qpucm.kernels import daqp_c
from qpucm.kernels import plugins as kplug
from qpucm.kernels.jit import Bound, entry_point
from qpucm.kernels.step_levels import fill_second_level
from qpucm.tasks.state import InstrumentState, State

if TYPE_CHECKING:
    from qpucm.controllers.compiled_solver import DAQPModel, SolverBackend
    from qpucm.controllers.qp_base import QPHost
    from qpucm.solvers.problem import Attempt

#: A step's code (beyond the kernels' bits) when the plain-Python constraints stop it.
PYTHON_STOP = 1 << 20

#: A solve's outcome: its status, its iterations and its residual (mm).
Outcome = tuple[str, int, float]


class EngineHandover(QpucmError):
    """The compiled step cannot go on with this controller's constraints: the ``auto``
    engine runs the reference step from this step on (caught by the controller)."""


#: The name of the instrument a plain-Python constraint sees (InstrumentState's default).
_INSTRUMENT: str = InstrumentState.name


def _jacobian(q: Array) -> Array:  # pragma: no cover - the states hold their J
    raise AssertionError("a compiled step's state holds its Jacobian")


class ExtraSteps:
    """The Python parts of a compiled step (see the module): methods of
    :class:`~qpucm.controllers.compiled.CompiledStep`, on its attributes."""

    ctl: QPHost
    solver: DAQPModel
    backend: SolverBackend | None
    backend2: SolverBackend | None
    python: PythonRows | None
    plugs: list[KernelConstraint]
    plug: Array
    pio: Array
    P: Array
    W: Array
    off: Array
    R: Array
    p: Array
    J: Array
    Rm: Array
    pm: Array
    c: Array
    outcome: Outcome
    out: Array
    _summary: Bound  # summary's entry point, bound at its first call
    _kernel: Callable[..., int]  # step's entry point, its arguments around q and the mode
    _head: tuple[Any, ...]
    _step_tail: tuple[Any, ...]
    _inputs: tuple[float, ...]
    _solve_s: float  # the backend's solves in this step: seconds (theirs), count, iterations
    _solves: int
    _iters: int
    _summarised: bool = False  # the step's summary made by the round that settled it
    _external: bool
    rcm: bool
    _lex: bool
    _cols: slice
    _state: State | None
    _graded_at: int
    _python_why: str
    _stop_status: str
    _first: int
    _py_rows: tuple[Array, Array, Array]
    _begin: Callable[..., int]  # begin's entry point and its arguments (_sense's)
    _sense_tail: tuple[Any, ...]
    _extra_is_plug: list[bool]
    _plug_margin_at: Array

    if TYPE_CHECKING:  # CompiledStep's and StepSetup's

        def _step_kernel(self, q: Array, mode: int = kstep.FULL) -> int: ...
        def _post(self, op: int) -> float: ...
        def _correct(self, q: Array, op: int) -> int: ...
        def view(self, name: str) -> Array: ...
        def _arrange_block(self, n_eq: int, n_in: int) -> None: ...
        def _bind_kernel_arguments(self) -> None: ...
        def _bind_backend(self, first: int) -> None: ...

    def _split_step(self, q: Array, k: int) -> int:
        """A FULL step in kernel calls around Python: the kinematics and the monitor; the
        plain-Python constraints' margins at the reached pose and their rows; the problem
        and its solves (in the kernels with DAQP, else the problem in the kernels and the
        backend's solves; without plain-Python constraints, the kinematics, the monitor and
        the problem in one call). Returns what a FULL call returns, or the monitor's codes,
        with :data:`PYTHON_STOP` when these constraints stop the robot."""
        if self.python is None:  # a backend alone (else the step is one FULL call)
            code = self._kernel(*self._head, q, *self._step_tail, kstep.SENSE_BUILD, *self._inputs)
            return code or kstep.SOLVED | self._backend_solve(q, True)
        code = self._sense(q)
        if code:  # flagged: graded on the caller's path, which may still build and solve
            self._sensed()
            return code
        stop = self._python_grade(q, k)
        if stop:
            self._sensed()
            return stop
        if self._python_rows(q, k):
            self._sensed()
            return PYTHON_STOP
        if self.backend is None:
            return self._kernel(*self._head, q, *self._step_tail, kstep.BUILD_SOLVE, *self._inputs)
        code = self._step_kernel(q, kstep.BUILD)
        return code or kstep.SOLVED | self._backend_solve(q, True)

    def _sense(self, q: Array) -> int:
        """The first half of a split step, as ``step`` makes it in SENSE mode (kinematics
        and the monitor at the reached pose: its codes), in one call of ``begin``, whose
        entry point converts half of ``step``'s arguments. The inputs the monitor reads are
        written first (the period, COND_MAX, whether a pose was measured); the others by the
        BUILD_SOLVE call that follows, or by :meth:`_sensed` when the step ends before it
        (``tests/test_python_plumbing.py`` holds the two calls to step's SENSE call: the
        same codes, ``P``, ``W`` and ``acc`` but its clock reading, exactly (==))."""
        P, inputs = self.P, self._inputs
        P[kstep.DT], P[kstep.COND_MAX], P[kstep.MEASURED] = inputs[0], inputs[1], inputs[3]
        code: int = self._begin(*self._head, q, *self._sense_tail, kstep.SENSE)
        return code

    def _sensed(self) -> None:
        """What ``step`` in SENSE mode writes beyond :meth:`_sense`, for a split step that
        ends without its BUILD_SOLVE call (a monitor code, or the plain-Python constraints
        stop it): the clock and the path's s in ``P``, the solve counts zeroed (the record
        reads them) and begin's end (``perf_counter``'s clock, the kernels' own)."""
        P, inputs = self.P, self._inputs
        P[kstep.T_NOW], P[self.off[kstep.O_LAW]] = inputs[2], inputs[4]
        acc = self.solver.ws.acc
        acc[daqp_c.ACC_SOLVES] = acc[daqp_c.ACC_ITERS] = 0.0
        acc[kstep.ACC_BEGUN] = perf_counter()

    def _backend_solve(self, q: Array, count: bool = False) -> int:
        """The step's solves with the backend (as :func:`qpucm.kernels.control_step.solve_step`
        makes them with DAQP: the refinements, the seeded corrections, each round's motion
        and mismatch in the kernels); ``outcome`` set. Returns NOT_FOUND, SETTLED, UNSETTLED
        or BAD_ROUND. ``count``: the usual step (:meth:`_split_step`, whose record
        ``_settled`` makes from ``out``), where the first round checks whether a correction
        is needed in its own kernel call (``correct``'s SETTLE_RECORD; an EXTERNAL robot's
        motion is made only for a correction: post's SETTLE first) and the round that settles
        writes ``out``'s summary and counts the step in the progress watch, as DAQP's one
        call does. The solves' seconds, count and iterations are summed in Python numbers
        and written to the kernels' ``acc`` before a round and at the end (even when a
        motion raises): three numpy item updates a solve cost more than the rest of its
        bookkeeping. One function, its calls few: a step's Python is its cost."""
        self._solve_s, self._solves, self._iters = 0.0, 0, 0
        self._summarised = False
        o, backend = self.ctl.options, self.backend
        assert backend is not None
        try:
            if not (
                self._backend_levels() if self._lex else self._backend_run(backend, o.refinements)
            ):
                self._backend_op(kstep.FORGET)
                return kstep.NOT_FOUND
            if o.corrections <= 0:
                self._backend_op(kstep.FORGET)
                kstep.step_twist(self.P, self.W, self.off)
                return kstep.SETTLED
            fused = count and not self._external
            if not fused and self._backend_op(kstep.SETTLE) == 0.0:  # forgotten, twist taken
                return kstep.SETTLED
            op = kstep.ROUND_RECORD if count else kstep.ROUND
            first, got = kstep.SETTLE_RECORD if fused else op, kstep.UNSETTLED_ROUND
            for i in range(o.corrections):
                if count:  # the round that settles writes out's summary from acc
                    self._backend_acc()
                got = self._correct(q, op if i else first)
                if got != kstep.UNSETTLED_ROUND:
                    break
                self.solver.f[:] = self.c
                if not self._backend_group(o.refinements):
                    break
            if got == kstep.BAD_CORRECTION:  # a plug-in's: the caller stops the robot
                return kstep.BAD_ROUND
            if got == kstep.SETTLED_ROUND and count:  # history, twist and summary made
                self._summarised = True
                return kstep.SETTLED
            self._backend_op(kstep.RECORD)
            kstep.step_twist(self.P, self.W, self.off)
            return kstep.SETTLED if got == kstep.SETTLED_ROUND else kstep.UNSETTLED
        finally:
            if not self._summarised:  # else written before the round that settled
                self._backend_acc()

    def _backend_acc(self) -> None:
        """The step's solve seconds, solves and iterations so far into the kernels' ``acc``."""
        acc = self.solver.ws.acc
        acc[daqp_c.ACC_SECONDS] = self._solve_s
        acc[daqp_c.ACC_SOLVES] = self._solves
        acc[daqp_c.ACC_ITERS] = self._iters

    def _backend_summary(self, q: Array) -> Outcome | None:
        """With a backend, after a step that settled: the record's figures in ``out``, the
        step counted in the progress watch (:func:`qpucm.kernels.control_step.summary`, unless
        the round that settled made it), and the last accepted solve's outcome; None with
        DAQP (its kernel call wrote them)."""
        if self.backend is None:
            return None
        if not self._summarised:
            self._summary(self.P, self.W, self.off, q, self.solver.ws.acc, self.out,
                          self.ctl.progress.state, True)  # fmt: skip
        return self.outcome

    def _backend_group(self, refinements: int) -> bool:
        """A solve and its ``refinements``, or the lexicographic levels
        (:func:`qpucm.kernels.control_step.group`): True when the first was accepted
        (``outcome`` the last solve's)."""
        if self._lex:
            return self._backend_levels()
        assert self.backend is not None
        return self._backend_run(self.backend, refinements)

    def _backend_levels(self) -> bool:
        """The lexicographic levels with the backend: the second (its data filled by
        :func:`qpucm.kernels.step_levels.fill_second_level`) on the first's accepted
        solution; a failed second keeps the first's, as the reference does."""
        assert self.backend is not None and self.backend2 is not None
        if not self._backend_run(self.backend, 0):
            return False
        sv = self.solver
        assert sv.two is not None
        fill_second_level(self.P, self.W, self.off, sv.A, sv.upper, sv.lower, sv.two)
        first = self.outcome
        if not self._backend_run(self.backend2, 0):
            self.outcome = first
        return True

    def _backend_run(self, backend: SolverBackend, refinements: int) -> bool:
        """A solve of ``backend``'s data and its ``refinements``, each kept when found within
        the residual tolerance of the rows the kernels built
        (:func:`qpucm.kernels.control_step.post`, which refuses an x that is not finite);
        True when the first was kept. The solver's own time (``backend.run``'s setup and
        solve seconds: its ``setup_time_s + solve_time_s``) and iterations go to the step's
        counts. One loop on names bound once, its counts in local numbers written once: a
        refused or failed solve goes on in :meth:`_backend_refused`."""
        run, post, args, d = backend.run, backend.post, backend.post_args, backend.data
        if post is None or args is None:
            post, args = self._backend_post(backend)
        assert run is not None and d is not None
        xd, tol = d.x, self.ctl.options.residual_tolerance
        n, i, seconds, iters, unreported = refinements + 1, 0, 0.0, 0, 0
        got: Attempt = (True, "", 0, 0.0, 0.0, None)
        res = 0.0
        while i < n:
            got = run()
            found, _, iterations, setup_s, solve_s, x = got
            if not found:
                break
            xd[...] = x  # [...]: half the cost of [:] at these sizes
            res = post(*args, kstep.ACCEPT_REFINE if i < refinements else kstep.ACCEPT)
            if res > tol:
                break
            seconds += setup_s + solve_s
            if iterations > 0:
                iters += iterations
            elif iterations < 0:
                unreported += 1
            i += 1
        self._solve_s += seconds
        self._solves += i
        self._iters += iters
        backend.solver.count(i, iters, unreported)
        if i == n:
            self.outcome = (got[1], got[2], res)
            return True
        if not self._backend_refused(backend, got, i < refinements):
            return i > 0
        if i < refinements:  # kept after all: the refinements left
            self._backend_run(backend, refinements - i - 1)
        return True

    def _backend_refused(self, backend: SolverBackend, got: Attempt, refine: bool) -> bool:
        """After ``backend.run`` returned ``got`` and it was not kept: the solve as
        :meth:`qpucm.solvers.QPSolver.solve` would have ended it (a failure, or an x that is
        not finite, retried from a fresh state: :meth:`~qpucm.solvers.QPSolver.recover`),
        counted, then kept when within the residual tolerance (True), else ``outcome`` the
        failed one's."""
        sol = backend.solver.recover(got)
        self._solve_s += sol.setup_time_s + sol.solve_time_s
        self._solves += 1
        self._iters += max(sol.iterations, 0)
        if sol.x is None:
            self.outcome = (sol.status, sol.iterations, math.inf)
            return False
        post, args = self._backend_post(backend)
        assert backend.data is not None
        backend.data.x[...] = sol.x  # a retry's
        res = post(*args, kstep.ACCEPT_REFINE if refine else kstep.ACCEPT)
        if res > self.ctl.options.residual_tolerance:
            self.outcome = (f"{sol.status} but residual {res:.3g} mm", sol.iterations, res)
            return False
        self.outcome = (sol.status, sol.iterations, res)
        return True

    def _backend_post(self, backend: SolverBackend) -> tuple[Callable[..., float], tuple[Any, ...]]:
        """:func:`qpucm.kernels.control_step.post` on the data ``backend`` solves: its compiled
        entry point (numba's dispatcher would resolve the types of its nine arguments at
        each of the step's calls) and its arguments but the op, bound at the first call on
        that data (the arrays live as long as the model)."""
        if backend.post is None or backend.post_args is None:
            d = backend.data
            assert d is not None
            args = (self.P, self.W, self.off, d.x, d.f, d.A, d.upper, d.lower)
            backend.post = entry_point(kstep.post, (*args, kstep.FORGET))
            backend.post_args = args
        return backend.post, backend.post_args

    def _backend_op(self, op: int) -> float:
        """:func:`qpucm.kernels.control_step.post` with ``op`` on the first level's data."""
        assert self.backend is not None
        post, args = self._backend_post(self.backend)
        return post(*args, op)

    def _python_state(self, q: Array, R: Array, p: Array) -> State:
        """The state the plain-Python constraints read: the pose ``world <- R_e = (R, p)``
        and the Jacobian at ``q``, copied (a constraint may keep what it is given)."""
        ctl = self.ctl
        J = self.J.copy()
        # every argument by position: a keyword costs a visible share of this call, every step
        pose = Pose(R.copy(), p.copy())
        inst = InstrumentState(ctl.tool, q, pose, _jacobian, self._cols, _INSTRUMENT, J)
        return State((inst,), ctl.dt, J.shape[1], ctl.clock_s)

    def _python_grade(self, q: Array, k: int) -> int:
        """Grade the plain-Python constraints at the reached pose (``forward(q)``, as the
        reference monitor does); :data:`PYTHON_STOP` (the reason in ``_python_why``) for a
        margin that cannot be graded, or a breach that stops the robot; else 0."""
        ctl, py = self.ctl, self.python
        assert py is not None
        self._state = state = self._python_state(q, self.R, self.p)
        if self._graded_at < 0:  # the first grading (the controller checks the types once)
            ctl.check_margins_once(py.constraints, state)
        self._graded_at = k
        fault = py.grade(state, ctl.monitor.tolerance)
        if fault:
            self._python_why = f"{fault} at step {k}"
            return PYTHON_STOP
        return PYTHON_STOP if py.breaches and ctl.stop_on_breach else 0

    def _python_rows(self, q: Array, k: int) -> bool:
        """The plain-Python constraints' rows at the pose the controller sees, checked and
        written into the solver's extra block (made again when their layout changes);
        True (the reason in ``_python_why``) when a row cannot enter the QP."""
        py = self.python
        assert py is not None
        # the pose the controller sees: the graded one unless a sensor measured another (a
        # loop without a sensor passes the reached pose itself: one state, so a constraint
        # that keeps its geometry per state, such as an obstacle's distance, computes it once)
        measured = self._inputs[3] != 0.0 and not (  # P[MEASURED], as the kernels were told
            np.array_equal(self.Rm, self.R) and np.array_equal(self.pm, self.p)
        )
        state = self._python_state(q, self.Rm, self.pm) if measured else self._state
        assert state is not None  # graded first, every step
        try:  # checked and written in one pass, when they are in the usual form
            rows = py.put(state, *self._py_rows)
        except RowsError as err:  # never dropped, never solved: the robot stops
            self._hand_over(err, k)
            self._python_why = f"{err} at step {k}; robot stopped"
            self._stop_status = "bad rows"  # as the reference step says
            return True
        if rows is not None and not py.write(rows, *self._py_rows):  # a new layout
            self._resize(py.layout_of(rows))  # (the first, or rows that changed)
            py.write(rows, *self._py_rows)
        return False

    def _hand_over(self, err: RowsError, k: int) -> None:
        """With ``qp.engine: auto``, a first inside step whose plain-Python rows the compiled
        step cannot take (a cone, a box) hands the controller over to the reference step,
        which runs this step again from its start (:class:`EngineHandover`; what ran of it
        here touched the kernels' own state alone)."""
        py, ctl = self.python, self.ctl
        first = py is not None and py.layout is None
        if first and ctl.options.engine == "auto" and err.kind in ("cone", "bounds"):
            ctl.steps = k
            raise EngineHandover(str(err)) from err

    def _resize(self, layout: Any) -> None:
        """A solver model with a Python block of ``layout`` (PythonRows.layout_of): cold."""
        py = self.python
        assert py is not None
        n_eq, n_in = py.arrange(layout)
        self._arrange_block(n_eq, n_in)
        self._bind_kernel_arguments()
        self._bind_backend(self._first)

    def _python_breaches(self) -> list[Margin]:
        """This step's breaches of the plain-Python constraints (they did not stop it): the
        list their grading made, a new one at each step (the record keeps it)."""
        return self.python.breaches if self.python is not None else []

    def _extra_values(self) -> list[float]:
        """The extra constraints' margins of this step, in the controller's order: the
        plug-ins' from the kernels' buffer, the plain-Python ones' from their grading."""
        python = self.python.values if self.python is not None else []
        if not self.plugs:  # the plain-Python ones alone: already in order
            return list(python)
        plugs = self.pio[self._plug_margin_at].tolist()
        ip = iq = 0
        out = []
        for is_plug in self._extra_is_plug:
            if is_plug:
                out.append(plugs[ip])
                ip += 1
            else:
                out.append(python[iq])
                iq += 1
        return out

    def _plug_breaches(self, q: Array, k: int) -> list[Margin]:
        """The plug-ins' margins below the tolerance at the reached pose ``R``, ``p`` and
        joints ``q`` (the kernels flagged one), as each plug-in names them; a margin that is
        not a number sets the reason to stop (a built-in's precondition, such as a port the
        tool is not through)."""
        tol = self.ctl.monitor.tolerance
        out = []
        for c, m in zip(self.plugs, self.pio[self._plug_margin_at].tolist(), strict=True):
            if math.isnan(m):
                why = c.why_not_graded(self.R, self.p, q)
                self._python_why = self._python_why or f"{why} at step {k}"
            elif m < -tol:
                out.append(c.graded_at(self.R, self.p, q, m))
        return out

    def _bad_correction(self) -> RowsError:
        """The error of the plug-in whose corrected bounds were not finite (the kernels'
        BAD_CORRECTION: its index in ``W[off[O_DIAG] + 1]``)."""
        i = int(self.W[self.off[kstep.O_DIAG] + 1])
        c = self.plugs[i]
        nv, nq = self.ctl.robot.nv, self.ctl.robot.nq
        vc = int(self.plug[i, kplug.PL_AT]) + kplug.io_offsets(nv, nq, c.n_rows)[6]
        bounds = self.pio[vc : vc + c.n_rows]
        row = int(np.argmax(~np.isfinite(bounds)))
        return RowsError(c.name, c.kind, f"its correction holds {bounds[row]} at row {row}")

    def _bad_plug_rows(self, k: int) -> StepRecord:
        """The stop for a plug-in whose rows were not finite (the kernels' BAD_PLUG)."""
        i = int(self.W[self.off[kstep.O_DIAG] + 1])
        c = self.plugs[i]
        err = RowsError(c.name, c.kind, not_finite_fault(c, self.pio, self.plug[i]))
        return self.ctl.stop_record(f"{err} at step {k}; robot stopped", "bad rows")

    def _python_ahead(self, q: Array) -> Margin | None:
        """The first plain-Python constraint whose true margin at the pose ``best`` leads to
        (``Rn``, ``pn``, after :meth:`_correct`'s MOTION) would be a breach, or None."""
        Rn, pn = self.view("Rn").reshape(3, 3), self.view("pn")
        ahead = [c.margin_at(Rn, pn, q) for c in self.plugs]
        if self.python is not None:
            ahead += self.python.margins_after(self._python_state(q, Rn, pn))
        for m in ahead:
            if isinstance(m, Margin) and self.ctl.breached(m):
                return m
        return None
