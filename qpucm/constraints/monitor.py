"""The monitor of the true constraint state: margins and preconditions at the reached pose.

The solver's residual only grades the linearised rows it was given. The monitor grades the
constraints themselves, every step, at the pose the robot actually reached (``forward(q)``,
not the solver's prediction and not a noisy measurement):

* each hard constraint's true signed :class:`~qpucm.constraints.base.Margin` (the lateral
  distance from O_r to the tool's exact closest point against 0 for RCM or d_max for UCM;
  the strokes), breached when below ``-tolerance``;
* the geometric preconditions of the lateral rows: the tool is through the hole (the closest
  point lies inside the tool's body, not clamped at an end), and that point moves
  continuously (it is unique);
* the robot's Jacobian is usable (finite, not singular).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from qpucm.constraints.base import Constraint, Margin, margin_fault
from qpucm.constraints.lateral import through_precondition
from qpucm.exceptions import ConfigError
from qpucm.geometry.incision import Incision
from qpucm.geometry.se3 import Array
from qpucm.kernels import inside_qp as kq
from qpucm.kernels.inside_qp import CONTINUITY_FACTOR, CONTINUITY_SLACK
from qpucm.kernels.linalg import kernel_array
from qpucm.tasks.state import State

#: Default breach tolerance: 1 um (or 1 urad for a revolute stroke).
BREACH_TOLERANCE = 1e-6
#: A Jacobian whose smallest singular value is below this fraction of its largest is singular.
SINGULAR_RCOND = 1e-9
#: A breach tolerance above this (0.01 mm) lowers safety: it is said aloud, m.
LOWERED_TOLERANCE = 1e-5


@dataclass(frozen=True)
class SafetyOptions:
    """What the monitor checks and what a controller does about it (SI units).

    Attributes:
        breach_tolerance: a margin below ``-breach_tolerance`` is a breach, m (rad for a
            revolute stroke); default 1 um.
        stop_on_breach: stop the robot at the first breach. None: the controller's own
            default (the QP stops; the paper's controller records and goes on, so that the
            comparison shows what it does).
        no_progress_s: stop a run whose path progress has not grown for this long, s.
        check_jacobian: test the Jacobian for finiteness and singularity every step.
    """

    breach_tolerance: float = BREACH_TOLERANCE
    stop_on_breach: bool | None = None
    no_progress_s: float = 2.0
    check_jacobian: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.breach_tolerance) and 0.0 <= self.breach_tolerance <= 1e-2):
            raise ConfigError(
                "safety.breach_tolerance_mm",
                f"must be in [0, 10] mm, got {1e3 * self.breach_tolerance!r} mm",
            )
        if not (math.isfinite(self.no_progress_s) and 0.0 < self.no_progress_s <= 3600.0):
            raise ConfigError(
                "safety.no_progress_s", f"must be in (0, 3600] s, got {self.no_progress_s!r}"
            )

    def lowered(self) -> list[str]:
        """How these options lower safety, one phrase each (empty: they do not).

        Said aloud: an explicit ``stop_on_breach`` false (None, a controller's own default,
        is not a lowering: the paper's controller records its breaches by design), a
        ``breach_tolerance`` above :data:`LOWERED_TOLERANCE` (0.01 mm), and
        ``check_jacobian`` false."""
        out = []
        if self.stop_on_breach is False:
            out.append("stop_on_breach is false (breaches are recorded, the run goes on)")
        if self.breach_tolerance > LOWERED_TOLERANCE:
            out.append(
                f"breach_tolerance_mm is {1e3 * self.breach_tolerance:g} (above "
                f"{1e3 * LOWERED_TOLERANCE:g} mm: a constraint passed by less is not a breach)"
            )
        if not self.check_jacobian:
            out.append("check_jacobian is false (a singular Jacobian does not stop the robot)")
        return out

    def warning(self) -> str:
        """``"safety lowered: ..."`` (the phrases of :meth:`lowered`, one line), or ``""``."""
        lowered = self.lowered()
        return f"safety lowered: {'; '.join(lowered)}" if lowered else ""

    def summary(self, stops: bool) -> dict[str, Any]:
        """What a run's record keeps of these options (JSON-ready; tolerance in mm):
        ``stops`` is whether a breach stops the robot (the controller's default applied)."""
        return {
            "lowered": self.lowered(),
            "breach_tolerance_mm": 1e3 * self.breach_tolerance,
            "stop_on_breach": bool(stops),
            "check_jacobian": bool(self.check_jacobian),
        }


@dataclass
class Verdict:
    """What the monitor found at one step.

    Attributes:
        margins: every evaluated margin (lateral first when inside, then the strokes).
        breaches: the margins below ``-tolerance``.
        precondition: ``""``, or why the lateral rows are not valid (e.g. the tool is not
            through the incision); a precondition failure always stops the robot.
    """

    margins: list[Margin] = field(default_factory=list)
    breaches: list[Margin] = field(default_factory=list)
    precondition: str = ""

    @property
    def lateral_margin(self) -> float:
        """The lateral constraint's margin, m (NaN when not evaluated)."""
        for m in self.margins:
            if m.quantity == "lateral":
                return m.margin
        return math.nan


class ConstraintMonitor:
    """Grades the hard constraints at the reached pose, every step.

    Args:
        incision: the main incision (whose tool-through-the-hole and unique-closest-point
            preconditions are checked in the inside phase).
        inside: the constraints graded in the inside phase (the lateral one first).
        always: the constraints graded in both phases (the strokes).
        tolerance: breach tolerance, m (rad).
        through_tolerance: a clamped closest point still counts as through the hole when
            O_r is within this distance of it, m (the tip entering the hole).
    """

    def __init__(
        self,
        incision: Incision,
        inside: Sequence[Constraint],
        always: Sequence[Constraint] = (),
        tolerance: float = BREACH_TOLERANCE,
        through_tolerance: float = 5e-5,
    ) -> None:
        self.incision = incision
        self.inside = list(inside)
        self.always = list(always)
        self.tolerance = tolerance
        self.through_tolerance = max(through_tolerance, tolerance)
        self._prev: Array | None = (
            None  # (s, r (3), thales) of the last step, as the kernel reads it
        )

    @property
    def lateral(self) -> Constraint | None:
        """The main incision's lateral constraint (the first inside one), if any."""
        return self.inside[0] if self.inside else None

    def reset(self) -> None:
        self._prev = None

    def check(self, state: State, inside: bool) -> Verdict:
        """The verdict at ``state`` (built from the reached pose ``forward(q)``)."""
        v = Verdict()
        fault = ""  # a margin that cannot be graded (NaN, not a Margin) stops the robot
        for c in (*self.inside, *self.always) if inside else self.always:
            m = c.margin(state)
            fault = fault or margin_fault(c.name, m)
            if not isinstance(m, Margin):  # one margin a constraint, still: NaN, ungraded
                m = Margin(c.name, "margin", math.nan, math.nan, math.nan)
            v.margins.append(m)
            if m.margin < -self.tolerance:
                v.breaches.append(m)
        if inside:
            v.precondition = self._preconditions(state)
        else:
            self._prev = None
        v.precondition = fault or v.precondition
        return v

    def _preconditions(self, state: State) -> str:
        snap = state.snapshot(self.incision)
        cp = snap.closest
        prev, self._prev = self._prev, np.array([cp.s, *snap.r, snap.thales])
        why = through_precondition(snap, "the incision", "O_r", self.through_tolerance)
        if why:
            return why
        if prev is not None and not cp.clamped:
            if not kq.continuity_ok(snap.array, prev, CONTINUITY_FACTOR, CONTINUITY_SLACK):
                return jump_message(float(prev[0]), cp.s)
        return first_precondition(self.inside, state)


def first_precondition(constraints: Sequence[Constraint], state: State) -> str:
    """Why the first of ``constraints`` that has a ``precondition(state)`` refuses ``state``,
    or ``""``."""
    for c in constraints:
        check = getattr(c, "precondition", None)
        why = check(state) if check is not None else ""
        if why:
            return str(why)
    return ""


def jump_message(s0: float, s1: float) -> str:
    """Why the closest point is not unique: its arc length jumped from ``s0`` to ``s1`` (m)."""
    return (
        f"closest point not unique: it jumped from s = {1e3 * s0:.3f} mm to "
        f"{1e3 * s1:.3f} mm along the tool"
    )


def jacobian_problem(J: Array) -> str:
    """``""`` when the body Jacobian ``J`` (6, nv) is usable; otherwise why not."""
    got = kq.jacobian_ok(kernel_array(J), SINGULAR_RCOND)  # the compiled step's test
    if got == 1:
        return "robot Jacobian not finite"
    if got == 2:
        small = np.linalg.svd(J, compute_uv=False)[-1]
        return f"robot Jacobian singular (smallest singular value {small:.3g})"
    return ""
