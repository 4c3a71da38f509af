"""The dry run of :func:`qpucm.scenarios.runner.prepare`: a few closed-loop steps on copies,
so that every kernel a run calls (the controller's step, the drive's command, the
simulator's ground-truth probe) is compiled, or loaded from numba's cache, before the
caller's first step instead of during it.

The compiled QP step compiles its own kernels in its constructor
(:mod:`qpucm.controllers.compiled_warmup`); the rest (the reference objects' products, the
path projection, the progress watch, the drive's limit test and integrator, the probe)
are first called by the loop. Rather than list those kernels and their argument types
here (a list that would fall behind the code), the dry run *runs* the loop: a new
controller and drive, built like the real ones from deep copies of the scenario, the placed
robot and the caller's constraints, for :data:`DRY_STEPS` periods, through
:class:`qpucm.simulation.simulator.Loop`. Nothing of the real controller, drive, robot,
path or constraints is touched (a path keeps the warm start of its projection: a shared
one would change the real run).

An outside start also runs a dry loop from an inside start: its approach does not reach
the inside phase's kernels (the path projection) in a few steps.

It runs once per process and :func:`run_kind` (:func:`qpucm.kernels.warmup.warm_up`):
later ``prepare`` calls of the same kind find the kernels compiled. A dry run that cannot
be made (a robot or a constraint of the caller's that cannot be deep-copied, a start the
inside variant cannot reach) is skipped: the kernels then compile on first use, as before,
and the real run is the same either way.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable, Hashable, Sequence
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

from qpucm.exceptions import QpucmError
from qpucm.geometry.se3 import Array, Pose
from qpucm.kernels.warmup import warm_up
from qpucm.robots.base import Drive, Robot

if TYPE_CHECKING:
    from qpucm.constraints.base import Constraint
    from qpucm.controllers.base import Controller
    from qpucm.scenarios.model import Scenario

T = TypeVar("T")

#: Periods of each dry loop: the first step and the steps after it (a warm-started solve,
#: a second command of the drive) take the same kernels with the same argument types.
DRY_STEPS = 3


@dataclasses.dataclass(frozen=True)
class Builders:
    """How :func:`qpucm.scenarios.runner.prepare` builds a run's parts, handed in by the
    runner (which imports this module: this module does not import it back).

    Attributes:
        make_controller: ``(sc, robot, controller, solver, constraints) -> Controller``.
        start_poses: ``sc -> (home, start)``, the placement pose and the start pose of R_e
            in the world frame.
    """

    make_controller: Callable[..., Controller]
    start_poses: Callable[[Scenario], tuple[Pose, Pose]]


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """What :func:`prepare` built a run from: the scenario, its placed robot, the start
    configuration q0 (nq,), the controller's name, solver and extra constraints, and how
    the runner builds them (:class:`Builders`)."""

    sc: Scenario
    robot: Robot
    q0: Array
    controller: str | None
    solver: str | None
    constraints: Sequence[Constraint]
    builders: Builders


def run_kind(run: RunSpec, ctrl: Controller) -> Hashable:
    """The kernels' argument types of a run depend on these (an over-fine key only costs a
    second dry run): the robot, the controller and its options, the start phase, the tool,
    the path and the extra constraints."""
    options: dict[str, Any] = getattr(ctrl, "options_summary", dict)()
    sc = run.sc
    return (
        "run",
        type(run.robot).__qualname__,
        run.robot.name,
        type(ctrl).__qualname__,
        repr(sorted(options.items())),
        sc.start.phase,
        sc.limit_policy,
        type(sc.tool).__qualname__,
        type(sc.path).__qualname__,
        tuple(type(c).__qualname__ for c in ctrl.extra_constraints),
    )


def warm_up_run(run: RunSpec, ctrl: Controller) -> float:
    """Compile (or load) every kernel of a run like ``run`` before its first step, once per
    process and :func:`run_kind`; the seconds it took (0 when already done)."""
    return warm_up(lambda: dry_run(run), run_kind(run, ctrl))


def dry_run(run: RunSpec) -> None:
    """:data:`DRY_STEPS` periods of the loop on copies of ``run`` (see the module)."""
    try:
        copies = (faithful_copy(run.sc), faithful_copy(run.robot), faithful_copy(run.constraints))
    except Exception:  # a caller's object that cannot be copied: no dry run, no harm
        return
    sc, robot, constraints = copies
    _loop(dataclasses.replace(run, sc=sc, robot=robot, constraints=constraints))
    if sc.start.phase == "outside" and sc.path is not None:
        _loop_inside(run)


def faithful_copy(obj: T) -> T:
    """A deep copy of ``obj`` whose arrays keep their originals' read-only flag: numba types
    a read-only array apart from a writable one (another compile of each kernel it goes
    to), and ``copy.deepcopy`` makes every copy writable."""
    memo: dict[int, Any] = {}
    dup = copy.deepcopy(obj, memo)
    for original in memo.get(id(memo), []):  # deepcopy keeps each copied original there
        if isinstance(original, np.ndarray) and not original.flags.writeable:
            memo[id(original)].flags.writeable = False
    return dup


def _loop_inside(run: RunSpec) -> None:
    """The dry loop from an inside start at the path's start, the tool through the incision
    (the outside start's offset and tilt would put it elsewhere); fresh copies. A QP whose
    inside phase runs the compiled step runs the reference step in the one step that
    enters the hole (the approach's step engine): a second dry loop on the reference
    engine covers that step's kernels."""
    sc = faithful_copy(run.sc)
    zero = np.zeros_like(sc.start.tip_offset)
    spec = dataclasses.replace(sc.start, phase="inside", tip_offset=zero, tilt=zero.copy())
    inside = dataclasses.replace(sc, start=spec)
    robot = faithful_copy(run.robot)
    try:
        home, start = run.builders.start_poses(inside)
        robot.place(home)
        q0 = robot.inverse(start, robot.home())
    except QpucmError:  # the inside start is out of reach: skip it
        return
    placed = dataclasses.replace(run, sc=inside, robot=robot, q0=q0)
    ctrl = _loop(faithful_copy(placed))
    if getattr(ctrl, "compiled", None) is not None:
        reference = dataclasses.replace(inside, qp={**inside.qp, "engine": "reference"})
        _loop(faithful_copy(dataclasses.replace(placed, sc=reference)))


def _loop(run: RunSpec) -> Controller | None:
    """A new controller and drive of ``run`` (its own copies), for :data:`DRY_STEPS`; the
    controller (None when it cannot be built)."""
    from qpucm.simulation.simulator import Loop

    sc = run.sc
    try:
        ctrl = run.builders.make_controller(
            sc, run.robot, run.controller, run.solver, run.constraints
        )
    except QpucmError:
        return None
    drive = Drive(run.robot, run.q0, policy=sc.limit_policy)  # type: ignore[arg-type]
    loop = Loop(ctrl, drive, sc.dt, DRY_STEPS * sc.dt, sc.name)
    loop.advance(DRY_STEPS)  # a QpucmError stops the dry robot, as it would the real one
    loop.finish()
    return ctrl
