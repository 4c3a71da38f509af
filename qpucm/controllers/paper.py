"""The paper's controller: tasks stacked by null-space projection, UCM by a virtual spring.

Eqs. 46-49 with the errata of the reading notes fixed:

* the projector is ``I_6 - L1^+ L1`` in the twist space, not ``I_3`` (item 2);
* ``priority="exact"`` (default) is the exact task-priority form
  ``v = v1 + (L2 P1)^+ (x2 - L2 v1)``; ``priority="printed"`` keeps eqs. 46-49 as printed,
  ``v = v1 + P1 L2^+ x2``, to show what it does (item 10);
* the signs of eqs. 8/17 follow the finite differences (items 5, 11; see qpucm.tasks);
* L_ercm has rank 2, so its pseudo-inverse is truncated (item 12).

UCM regions (Sec. 5.2, item 8): below d_cri eq. 48 (path following first, the spring
second); from d_cri on eq. 49 (the spring first, with alpha_obs = 1). Above d_max the
stiffness is 1, so eq. 49 *is* eq. 47: the printed "switch to RCM (47) beyond the dangerous
region" is the same law and needs no bound of its own. Where alpha_obs = 0 (the free
region) the spring exerts nothing and the secondary task is dropped, as a zero-stiffness
spring would be; with the exact form, keeping it would instead freeze e_rcm there.

Lateral distance for the spring (item 4): ``lateral="chord"`` (default, faithful) uses
eq. 10, the component of O_e -> O_r orthogonal to the chord O_e -> p_t';
``lateral="closest"`` uses the true distance to the tool's closest point. The two agree for a
straight tool. The run's metrics always report the true distance.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from time import perf_counter
from typing import TYPE_CHECKING, Literal

import numpy as np

from qpucm.constraints.base import Constraint
from qpucm.constraints.monitor import SafetyOptions
from qpucm.exceptions import ConfigError, GeometryError, RowsError
from qpucm.geometry.incision import Incision
from qpucm.geometry.se3 import Array
from qpucm.geometry.tools import Tool
from qpucm.qp.builder import ConstraintRows
from qpucm.robots.base import Robot
from qpucm.tasks.geometry import Snapshot
from qpucm.tasks.path_following import PathFollowingTask
from qpucm.tasks.spring import spring_stiffness

from .base import Controller, Gains, Phase, StepRecord

if TYPE_CHECKING:
    from qpucm.geometry.paths import Path

Priority = Literal["exact", "printed"]
LateralForm = Literal["chord", "closest"]


def pinv_truncated(L: Array, rcond: float = 1e-3) -> Array:
    """Pseudo-inverse of ``L`` (m, n) dropping singular values below ``rcond * sigma_max``.

    Truncation, not a tiny ``rcond``: L_ercm's third singular value is 0 for a straight
    tool and small but non-zero for a curved one (notes item 12); inverting it would make
    the twist explode.
    """
    return np.linalg.pinv(L, rcond=rcond)


def prioritise(
    L1: Array, x1: Array, L2: Array | None, x2: Array | None, form: Priority, rcond: float
) -> Array:
    """Twist (6,) that realises ``L1 v = x1`` and, in its null space, ``L2 v = x2``."""
    L1p = pinv_truncated(L1, rcond)
    v1 = L1p @ x1
    if L2 is None or x2 is None:
        return v1
    P1 = np.eye(6) - L1p @ L1
    if form == "printed":
        return v1 + P1 @ (pinv_truncated(L2, rcond) @ x2)
    return v1 + pinv_truncated(L2 @ P1, rcond) @ (x2 - L2 @ v1)


class PaperController(Controller):
    """The paper's hierarchical controller (Secs. 3-5), the baseline of qpucm.

    Args:
        robot, tool, incision, path, gains, phase: see :class:`Controller`.
        priority: ``"exact"`` (default) or ``"printed"`` hierarchy.
        lateral: ``"chord"`` (eq. 10, default) or ``"closest"``: the distance the spring sees.
        steepness: logistic steepness of the spring over the band [d_min, d_max].
        rcond: relative truncation of the pseudo-inverses.
        safety: the monitor's options; by default breaches are recorded, not stopped.
        constraints: extra hard constraints: the paper's scheme has no way to hold them,
            but the monitor grades (and records) them, for a fair comparison. What it reads
            of them is checked every inside step, as the QP checks it: their margins (a NaN
            one stops the run, naming the constraint) and their rows (a kind outside the
            closed set, a wrong shape, a value not finite: the run stops), although it does
            not use the rows.
    """

    name = "paper"
    stops_on_breach = False  # the baseline records its breaches and goes on (comparison)

    def __init__(
        self,
        robot: Robot,
        tool: Tool,
        incision: Incision,
        path: Path | None,
        gains: Gains,
        phase: Phase = "outside",
        priority: Priority = "exact",
        lateral: LateralForm = "chord",
        steepness: float = 10.0,
        rcond: float = 1e-3,
        safety: SafetyOptions | None = None,
        constraints: Sequence[Constraint] = (),
    ) -> None:
        super().__init__(robot, tool, incision, path, gains, phase, safety, constraints)
        if priority not in ("exact", "printed"):
            raise ConfigError("paper.priority", f"{priority!r}; allowed: exact, printed")
        if lateral not in ("chord", "closest"):
            raise ConfigError("paper.lateral", f"{lateral!r}; allowed: chord, closest")
        self.priority: Priority = priority
        self.lateral_form: LateralForm = lateral
        self.steepness = float(steepness)
        self.rcond = float(rcond)

    def _step(self, q: Array, snap: Snapshot, t0: float, J: Array) -> StepRecord:
        try:
            done = self._advance_phase(snap)
            bad = self._rows_fault(q, snap, J) if self.phase == "inside" else ""
            if bad:
                zero = np.zeros(self.robot.nv)
                return StepRecord(zero, np.zeros(6), self.phase, stop=True, reason=bad)
            e = self.alignment.error(snap)
            L_e = self.alignment.jacobian(snap)
            t_geo = perf_counter()
            if self.phase == "outside":
                twist, region, alpha = self._outside(snap, e, L_e), "outside", math.nan
            else:
                twist, region, alpha, done = self._inside(snap, e, L_e)
            qdot = self.robot.joint_velocity(q, twist, J)
        except (GeometryError, np.linalg.LinAlgError) as err:
            zero = np.zeros(self.robot.nv)
            return StepRecord(zero, np.zeros(6), self.phase, stop=True, reason=str(err))
        t_end = perf_counter()
        return StepRecord(
            qdot,
            twist,
            self.phase,
            done=done,
            lateral=snap.lateral,
            region=region,
            alpha_obs=alpha,
            geometry_s=t_geo - t0,
            solve_s=t_end - t_geo,
        )

    def _rows_fault(self, q: Array, snap: Snapshot, J: Array) -> str:
        """Why an extra constraint's rows at this step could not enter a QP, or ``""``.

        The paper's law cannot hold them, yet they are checked as the QP checks them (kind,
        shape, finite values), so that a constraint is valid or not whichever controller
        runs it. A GeometryError is not a fault: the rows are undefined at this pose, which
        matters only to a controller that uses them (the monitor grades the margins)."""
        if not self.extra_constraints:
            return ""
        state = self.state(q, snap.pose, snap)
        state.main._J = J
        try:
            ConstraintRows.of(state, self.extra_constraints)
        except RowsError as err:
            return f"{err} at step {self.steps - 1}; robot stopped"
        except GeometryError:
            pass
        return ""

    def _outside(self, snap: Snapshot, e: Array, L_e: Array) -> Array:
        """Eq. 46: alignment first, approach second."""
        x2 = -self.gains.gamma * self.approach.error(snap)
        L2 = self.approach.jacobian(snap)
        return prioritise(L_e, -self.gains.lam * e, L2, x2, self.priority, self.rcond)

    def _inside(self, snap: Snapshot, e: Array, L_e: Array) -> tuple[Array, str, float, bool]:
        target = self._path_target(snap)
        L_pf = PathFollowingTask.jacobian(snap)
        lam = self.gains.lam
        if self.incision.mode == "rcm":
            twist = prioritise(L_e, -lam * e, L_pf, target.v_t, self.priority, self.rcond)
            return twist, "rcm", math.nan, target.projection.at_end
        lateral = self.spring_distance(snap)
        alpha = spring_stiffness(lateral, self.incision.d_min, self.incision.d_max, self.steepness)
        region = self.ucm_region(lateral)
        if lateral < self.incision.d_cri:  # eq. 48
            x2 = -alpha * lam * e if alpha > 0.0 else None
            L2 = L_e if alpha > 0.0 else None
            twist = prioritise(L_pf, target.v_t, L2, x2, self.priority, self.rcond)
        else:  # eq. 49 (= eq. 47, alpha_obs = 1 here)
            twist = prioritise(L_e, -alpha * lam * e, L_pf, target.v_t, self.priority, self.rcond)
        return twist, region, alpha, target.projection.at_end

    def spring_distance(self, snap: Snapshot) -> float:
        """Lateral distance the spring sees, m (eq. 10 chord form, or the true distance)."""
        if self.lateral_form == "closest":
            return snap.lateral
        c = snap.closest.point
        u = c / math.sqrt(float(c @ c))
        d = snap.r - (u @ snap.r) * u
        return math.sqrt(float(d @ d))
