"""The QP controller as its engines see it, below both: its options (:class:`QPOptions`) and
:class:`QPHost`, the controller's state and the QP's own parts, which the compiled step
(:mod:`qpucm.controllers.compiled`) reads and calls. :class:`~qpucm.controllers.qp.
QPController` is the one implementation; the engines import this module, not it, so the
controller imports its engines and no import runs in a circle."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qpucm.constraints import UCM_FORMS
from qpucm.constraints.base import Constraint
from qpucm.controllers.base import Controller, StepRecord
from qpucm.exceptions import ConfigError
from qpucm.qp.stepper import StepSolver
from qpucm.solvers import QPSolution
from qpucm.tasks.objectives import PivotPenalty, Regularisation

HIERARCHIES = ("weighted", "lexicographic")
#: ``reference``: the step on objects (tasks, constraints, ``build_qp``); ``compiled``: the
#: same step on kernels (:mod:`qpucm.controllers.compiled`; the reference step's commands
#: to 1e-8 relative, ``tests/test_compiled_step.py``); ``auto``: compiled where it covers
#: the configuration, reference elsewhere.
ENGINES = ("auto", "reference", "compiled")
#: Solvers whose warm re-solve of a problem with a new linear term costs about an iteration.
ACTIVE_SET_SOLVERS = frozenset({"daqp", "quadprog", "qpoases"})


@dataclass(frozen=True)
class QPOptions:
    """Options of the QP controller (SI units; the scenario's ``qp:`` section is in mm).

    Attributes:
        solver: backend name (see ``qpucm.solvers.available_solvers``); default ``daqp``,
            ``clarabel`` for the cone form.
        ucm_form: ``polyhedral``, ``damper`` or ``soc``.
        facets: number of facets m of the polyhedral form.
        damper_xi: the damper's gain xi in (0, 1] (fraction of the remaining margin per step).
        margin: safety margin under d_max, m (for sensing noise).
        hierarchy: ``weighted`` or ``lexicographic``.
        feedforward: add the path's curvature to the tip target (aim along the secant).
        eps_twist, eps_joint: regularisation weights (dimensionless, relative to the
            path-following cost in (mm/s)^2).
        refinements: weighted mode only, proximal re-solves per solve: the regulariser is
            centred on the last solution, so it keeps choosing the free directions but stops
            pulling the path target (0 gives the plain weighted QP). -1 (default): 2 with an
            active-set solver (DAQP, quadprog, qpOASES: a warm re-solve is one iteration),
            0 with the others (ProxQP's warm and cold re-solves of these problems were seen
            to take 10^5-10^6 iterations, seconds a step, on ucm-spiral-curved-7.3).
        pivot_weight: UCM only, price of the tool's lateral velocity at the incision,
            relative to the path-following cost (both in (mm/s)^2); 0 lets the regulariser
            alone choose, which slides the tool to the wall.
        joint_limits: enforce strokes and speeds as bounds.
        stroke_margin: keep this far inside the strokes, m (or rad).
        on_infeasible: ``stop`` or ``slack``.
        slack_weight: price of slack, per mm^2.
        residual_tolerance: a solution violating a hard row by more than this (mm) is
            treated as a failure.
        corrections: at most this many second-order corrections of the lateral rows per
            step: after a solve, the true lateral vector at the predicted pose replaces the
            linear prediction and the QP is solved again (warm), until the mismatch settles
            to 1e-5 mm. 0 keeps the first-order rows (the linearisation error is then about
            ``omega^2 Te^2 l / 2`` a step: 10 um on rcm-spiral-7.2). Six, not three: with
            path following first, the damper form on ucm-spiral-straight-7.3 needs more
            rounds on its first approach to the wall (1.02 um past d_max after three, 0.56 um
            after six).
        seed_corrections: start each step's corrections from the last two steps' settled
            linearisation errors, extrapolated (fewer solves a step at the same accuracy).
        engine: ``auto`` (default: the compiled step where it covers the options, the
            reference step elsewhere), ``reference`` or ``compiled`` (see :data:`ENGINES`);
            the two steps give the same commands to 1e-8 relative (the lock-step test,
            ``tests/test_compiled_step.py``).
    """

    solver: str = ""
    ucm_form: str = "polyhedral"
    facets: int = 16
    damper_xi: float = 0.5
    margin: float = 0.0
    hierarchy: str = "weighted"
    feedforward: bool = False
    eps_twist: float = 1e-4
    eps_joint: float = 1e-9
    refinements: int = -1
    pivot_weight: float = 0.0
    joint_limits: bool = True
    stroke_margin: float = 0.0
    on_infeasible: str = "stop"
    slack_weight: float = 1e6
    residual_tolerance: float = 1e-6
    corrections: int = 6
    seed_corrections: bool = True
    engine: str = "auto"

    def __post_init__(self) -> None:
        if self.engine not in ENGINES:
            raise ConfigError("qp.engine", f"{self.engine!r}; allowed: {', '.join(ENGINES)}")
        if self.ucm_form not in UCM_FORMS:
            raise ConfigError("qp.ucm_form", f"{self.ucm_form!r}; allowed: {', '.join(UCM_FORMS)}")
        if self.hierarchy not in HIERARCHIES:
            raise ConfigError(
                "qp.hierarchy", f"{self.hierarchy!r}; allowed: weighted, lexicographic"
            )
        if self.on_infeasible not in ("stop", "slack"):
            raise ConfigError("qp.on_infeasible", f"{self.on_infeasible!r}; allowed: stop, slack")
        if self.on_infeasible == "slack" and self.ucm_form == "soc":
            raise ConfigError("qp.on_infeasible", "slack is not available with ucm_form soc")
        if not self.solver:
            object.__setattr__(self, "solver", "clarabel" if self.ucm_form == "soc" else "daqp")
        if self.refinements < 0:
            active_set = self.solver.removeprefix("qpsolvers:") in ACTIVE_SET_SOLVERS
            object.__setattr__(self, "refinements", 2 if active_set else 0)


class QPHost(Controller):
    """The QP controller's parts that its engines read (set by :class:`~qpucm.controllers.
    qp.QPController`), and the records they build through it."""

    options: QPOptions
    lateral: Constraint  # RCM's equality or the chosen UCM form, on the main incision
    regularisation: Regularisation
    pivot: PivotPenalty | None
    stepper: StepSolver  # the solvers, their warm starts, the corrections' seeds

    def solve_counts(self) -> tuple[int, int, int]:
        """(solves, iterations, solves that reported none) of this controller's solvers."""
        return self.stepper.counts()

    def count_solves(self, rec: StepRecord, before: tuple[int, int, int]) -> None:
        """``rec.solves`` and ``rec.iterations_total``: the solves since ``before``."""
        rec.solves, rec.iterations_total = self.stepper.since(before)

    def stop_record(
        self, reason: str, status: str, sol: QPSolution | None = None, geo: float = 0.0
    ) -> StepRecord:
        """A stop command (zero velocity) with its reason and the solver's ``status``
        (``sol``'s iterations and residual when a solve ran; ``geo``: the geometry's time,
        s)."""
        zero = np.zeros(self.robot.nv)
        return StepRecord(
            zero,
            np.zeros(6),
            self.phase,
            stop=True,
            reason=reason,
            solver_status=status,
            iterations=sol.iterations if sol else 0,
            residual=sol.residual if sol else math.inf,
            geometry_s=geo,
        )
