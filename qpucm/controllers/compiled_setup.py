"""The compiled step's set-up: which controllers it runs, the kernels' kind of robot, the
parameter vector, the extra block's rows and the arguments bound once
(:class:`qpucm.controllers.compiled.CompiledStep` inherits :class:`StepSetup`)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from qpucm.constraints.kernel import KernelConstraint
from qpucm.constraints.monitor import SINGULAR_RCOND
from qpucm.constraints.ucm import UCMDamper
from qpucm.controllers.compiled_solver import DAQPModel, SolverBackend
from qpucm.controllers.python_rows import needs_reference
from qpucm.geometry.se3 import Array
from qpucm.kernels import control_step as kstep
from qpucm.kernels import daqp_c
from qpucm.kernels import plugins as kplug
from qpucm.kernels.jit import Bound
from qpucm.kernels.step_layout import KEEP_AT, Layout
from qpucm.kernels.step_levels import KEEP_ROWS
from qpucm.robots import Robot, spacefab
from qpucm.robots.ideal import IdealRobot
from qpucm.tasks.path_following import MIN_ADVANCE, TRAVEL_FACTOR

if TYPE_CHECKING:
    from qpucm.controllers.python_rows import PythonRows
    from qpucm.controllers.qp_base import QPHost


def plugin_of(constraint: object, tool: object) -> KernelConstraint | None:
    """The plug-in that runs ``constraint`` in the kernels: itself (a
    :class:`~qpucm.constraints.kernel.KernelConstraint`), a built-in's kernel form for
    ``tool`` (a port, a canal: ``kernel_form``), or None (a plain-Python constraint)."""
    if isinstance(constraint, KernelConstraint):
        return constraint
    form = getattr(constraint, "kernel_form", None)
    return form(tool) if callable(form) else None


def unsupported(ctl: QPHost) -> str:
    """Why the compiled step cannot run this controller (``""`` when it can)."""
    o = ctl.options
    path = ctl.path_task.path if ctl.path_task is not None else None
    plain = [c for c in ctl.extra_constraints if plugin_of(c, ctl.tool) is None]
    extra = needs_reference(plain)
    checks = (
        (ctl.incision.mode == "ucm" and o.ucm_form == "soc", f"ucm_form {o.ucm_form}"),
        (o.on_infeasible != "stop", f"on_infeasible {o.on_infeasible}"),
        (ctl.pivot is not None, "pivot_weight > 0"),
        (o.feedforward, "feedforward"),
        (bool(extra), extra),
        (getattr(ctl.tool, "kernel_params", None) is None, f"tool {type(ctl.tool).__name__}"),
        (path is not None and path.kernel_table() is None, f"path {type(path).__name__}"),
    )
    for bad, what in checks:
        if bad:
            return what
    return daqp_c.availability()


def robot_kind(robot: Robot) -> int:
    """The kernels' kind of ``robot``, by its class (never its name): the ideal robot and
    the SpaceFAB run their kinematics in the kernels; any other robot (a
    :class:`~qpucm.robots.pinocchio_robot.PinocchioRobot`, the Panda, your own) is
    ``EXTERNAL``: called from Python through ``fk_jacobian_into`` and ``step_motion_into``."""
    if isinstance(robot, IdealRobot):
        return kstep.IDEAL
    if isinstance(robot, spacefab.SpaceFab):
        return kstep.HEXAPOD
    return kstep.EXTERNAL


class StepSetup:
    """The set-up methods of :class:`~qpucm.controllers.compiled.CompiledStep`."""

    ctl: QPHost
    solver: DAQPModel
    backend: SolverBackend | None
    backend2: SolverBackend | None = None  # the lexicographic second level's
    python: PythonRows | None
    plugs: list[KernelConstraint]
    plug: Array
    pio: Array
    P: Array
    W: Array
    off: Array
    lay: Layout
    legs: Any
    st: Array
    out: Array
    path_args: tuple[Array, Array, Array, int]
    kind: int
    rcm: bool
    _k: int
    _box: bool
    _lex: bool
    _first: int
    _py_rows: tuple[Array, Array, Array]
    _head: tuple[Any, ...]
    _step_tail: tuple[Any, ...]
    _correct_tail: tuple[Any, ...]
    _group_args: tuple[Any, ...]
    _sense_tail: tuple[Any, ...]
    _correct_kernel: Bound
    _summary: Bound

    def _bind_kernel_arguments(self) -> None:
        """The kernels' arguments around q and the mode, once: their arrays live as long as
        the step (the solver's are updated in place), and the Python of a step then makes
        no attribute lookup for them."""
        sv, ws, o = self.solver, self.solver.ws, self.ctl.options
        self._head: tuple[Any, ...] = (self.P, self.W, self.off)
        A, upper, lower = sv.A, sv.upper, sv.lower
        solver = (
            sv.H, sv.f, A, upper, lower, sv.x, ws.fn, ws.mem, ws.settings, ws.acc, sv.two, sv.mem2
        )  # fmt: skip
        self._step_tail: tuple[Any, ...] = (
            self.legs, self.st, *self.path_args, self.plug, self.pio, *solver, self.out,
            self.ctl.progress.state,
            o.refinements, o.corrections,
        )  # fmt: skip
        self._correct_tail: tuple[Any, ...] = (
            self.legs, self.st, self.plug, self.pio, upper, lower, ws.acc, self.out,
            self.ctl.progress.state,
        )  # fmt: skip
        self._group_args: tuple[Any, ...] = (*self._head, *solver, self.out)
        # begin's arguments after q (but its mode): a step's first half, when it is split
        # around plain-Python constraints (ExtraSteps._sense)
        self._sense_tail: tuple[Any, ...] = (
            self.legs, self.st, *self.path_args, self.plug, self.pio, sv.H, sv.f, A, upper, lower
        )  # fmt: skip
        # correct's and summary's entry points, bound at their first call (this step's types)
        self._correct_kernel = Bound(kstep.correct)
        self._summary = Bound(kstep.summary)

    def view(self, name: str) -> Array:
        """The numpy view of ``name`` in P or W (see :class:`qpucm.kernels.step_layout.Layout`)."""
        lay = self.lay
        i = lay.index[name]
        vec = self.P if i < len(lay.P_FIELDS) else self.W
        return vec[lay.off[i] : lay.off[i] + lay.sizes[name]]

    def _fill_parameters(self, normals: Array, box: bool) -> None:
        ctl, P = self.ctl, self.P
        o, inc = ctl.options, ctl.incision
        lateral = ctl.lateral
        P[kstep.EPS_T], P[kstep.EPS_J], P[kstep.DT], P[kstep.LAM] = (
            o.eps_twist,
            o.eps_joint,
            ctl.dt,
            ctl.gains.lam,
        )
        P[kstep.RHO] = getattr(lateral, "rho", 0.0)  # the polyhedral UCM's
        P[kstep.DAMPER] = isinstance(lateral, UCMDamper)
        if isinstance(lateral, UCMDamper):
            P[kstep.XI], P[kstep.INFLUENCE] = lateral.xi, lateral.influence
        P[kstep.BOUND] = lateral.bound  # type: ignore[attr-defined]
        P[kstep.BOUND_MON] = 0.0 if self.rcm else inc.d_max
        P[kstep.D_MIN], P[kstep.D_CRI] = inc.d_min, inc.d_cri  # the UCM regions' other bounds
        P[kstep.THROUGH], P[kstep.TOL] = ctl.monitor.through_tolerance, ctl.monitor.tolerance
        P[kstep.STROKE_M], P[kstep.COND_MAX], P[kstep.RES_TOL] = (
            o.stroke_margin,
            spacefab.COND_MAX,
            o.residual_tolerance,
        )
        P[kstep.KIND], P[kstep.RCM], P[kstep.BOX] = self.kind, self.rcm, box
        P[kstep.NV], P[kstep.K], P[kstep.RCOND] = (
            ctl.robot.nv,
            self.lay.sizes["v_base"],
            SINGULAR_RCOND,
        )
        P[kstep.CHECK_J] = ctl.safety.check_jacobian and not ctl.robot.jacobian_conditioned
        P[kstep.SEED] = o.corrections > 0 and o.seed_corrections
        P[kstep.PLUG_CORR] = any(c.corrects for c in self.plugs)
        P[kstep.LEX] = self._lex
        limits = ctl.robot.limits
        P[kstep.LIMITS] = limits is not None
        v = self.view
        v("tool")[:] = ctl.tool.kernel_params  # type: ignore[attr-defined]
        v("tip")[:], v("centre")[:] = ctl.tool.tip, inc.centre
        v("D")[:], v("normals")[:] = ctl.regularisation.D, normals.ravel()
        if limits is not None:
            v("q_min")[:], v("q_max")[:], v("v_max")[:] = limits.q_min, limits.q_max, limits.v_max
        task = ctl.path_task
        if task is not None:
            end = task.path.end_tolerance
            v("law")[1:] = (task.window, end, task.beta, task.v_tis, TRAVEL_FACTOR, MIN_ADVANCE)

    def _arrange_block(self, n_eq: int, n_in: int) -> None:
        """The extra block after the lateral rows, its rows of the lateral rows' kind first:
        the plug-ins of that kind, the Python block (``n_eq`` equalities and ``n_in``
        inequalities, that kind first), the other plug-ins. Sets the plug-ins' first rows,
        the solver model and the Python block's views of it."""
        lateral_eq = self.rcm
        same = [i for i, c in enumerate(self.plugs) if (c.kind == "eq") == lateral_eq]
        other = [i for i, c in enumerate(self.plugs) if (c.kind == "eq") != lateral_eq]
        senses: list[bool] = []
        at = self._k
        for i in same:
            self.plug[i, kplug.PL_ROW] = at
            at += self.plugs[i].n_rows
            senses += [lateral_eq] * self.plugs[i].n_rows
        py_at = at
        py_same, py_other = (n_eq, n_in) if lateral_eq else (n_in, n_eq)
        senses += [lateral_eq] * py_same + [not lateral_eq] * py_other
        at += py_same + py_other
        for i in other:
            self.plug[i, kplug.PL_ROW] = at
            at += self.plugs[i].n_rows
            senses += [not lateral_eq] * self.plugs[i].n_rows
        self._first = py_at - self._k + py_same  # block rows of the lateral rows' kind
        nv = self.ctl.robot.nv
        # the lexicographic second level's kept rows: after the first level's equalities
        keep_at = None
        if self._lex:  # a backend's UCM puts them last: its views take each kind in one piece
            backend = self.ctl.options.solver != "daqp"
            keep_at = self._k + self._first if lateral_eq else (at if backend else 0)
        self.P[KEEP_AT] = keep_at or 0
        self.solver = sv = DAQPModel(nv, self._k, lateral_eq, self._box, senses, keep_at)
        nb, end = sv.n_box, at
        self._py_rows = (sv.A[py_at : py_at + py_same + py_other],
                         sv.upper[nb + py_at : nb + py_at + py_same + py_other],
                         sv.lower[nb + py_at : nb + py_at + py_same + py_other])  # fmt: skip
        assert end == sv.A.shape[0]

    def _bind_backend(self, first: int) -> None:
        """The backend's views of the solver model (``first`` extra rows of the built-ins'
        kind); a new model starts it cold."""
        if self.backend is not None:
            self.backend.reset()
            self.backend.bind(self.solver, self.rcm, first)
        two = self.solver.level_two
        if self.backend is not None and two is not None:  # the lexicographic second level
            if self.backend2 is None:
                self.backend2 = SolverBackend(self.ctl.stepper.solvers[1])
            self.backend2.reset()
            self.backend2.bind(two, self.rcm, first + (KEEP_ROWS if self.rcm else 0))
