"""The compiled step's dry run: each of its kernels called once, on copies of its data, so
that they are compiled (or loaded from the cache) before the first step, not during it
(:func:`qpucm.kernels.warmup.warm_up` runs it once per process)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from qpucm.controllers.compiled_solver import DAQPModel
from qpucm.controllers.qp_base import QPHost
from qpucm.kernels import control_step as kstep
from qpucm.kernels import daqp_c, precompile, step_levels
from qpucm.kernels.jit import entry_point


class Warmable(Protocol):
    """What the dry run reads of a compiled step (:class:`~qpucm.controllers.compiled.
    CompiledStep`): its controller, its kernels' arrays and its solver's model."""

    ctl: QPHost
    P: np.ndarray
    W: np.ndarray
    off: np.ndarray
    solver: DAQPModel
    path_args: tuple[Any, ...]
    st: np.ndarray
    plug: np.ndarray
    pio: np.ndarray
    legs: Any
    kind: int


def dry_run(cs: Warmable) -> None:
    """Call every kernel that ``cs``'s steps call, with the same argument types, on copies
    (``cs`` itself is left as it was)."""
    robot = cs.ctl.robot
    P, W, off, sv = cs.P.copy(), cs.W.copy(), cs.off, cs.solver
    P[kstep.LEX] = 0.0
    H, f, A, up, lo = (a.copy() for a in (sv.H, sv.f, sv.A, sv.upper, sv.lower))
    table, data, state, comp = cs.path_args
    st, q = cs.st.copy(), np.ascontiguousarray(robot.neutral(), dtype=np.float64)
    x = np.zeros(robot.nv)
    ws = daqp_c.Workspace(H, f, A, up, lo, sv.sense.copy(), x, sv.n_box, {})
    out = np.zeros(kstep.out_size(x.size))
    # the second level's stand-ins, of its types (P[LEX] is cleared: typed, never read)
    two: Any = None if sv.two is None else np.zeros(1)
    args = (ws.fn, ws.mem, ws.settings, ws.acc, two, np.zeros_like(ws.mem), out)
    plug = np.zeros((0, cs.plug.shape[1]), dtype=np.int64)  # the user's: never called here
    path = (table, data, state.copy(), comp, plug, cs.pio.copy())
    watch = cs.ctl.progress.state.copy()
    solver = (H, f, A, up, lo, x, *args, watch)
    inputs = (float(P[kstep.DT]), float(P[kstep.COND_MAX]), 0.0, 0.0, 0.0)
    step = (P, W, off, q, cs.legs, st, *path, *solver, 0, 0, kstep.MONITOR, *inputs)
    post = (P, W, off, x, f, A, up, lo, kstep.FORGET)
    correct = (P, W, off, q, cs.legs, st, plug, path[-1], up, lo, ws.acc, out, watch, kstep.MOTION)
    group = (P, W, off, H, f, A, up, lo, x, *args, daqp_c.ALL, 0)
    # the kernels step's compile reaches last, compiled meanwhile by a second process:
    # solve_step and summary take step's own arguments (tests/test_kernels_precompile.py);
    # correct, group and post, which Python calls too, are then found in the cache
    solve = (P, W, off, q, cs.legs, st, plug, path[-1], *solver, 0, 0)
    summary = (P, W, off, q, ws.acc, out, watch, False)
    late: list[precompile.Call] = [(kstep.solve_step, solve), (kstep.summary, summary)]
    again: list[precompile.Call] = [
        (kstep.correct, correct),
        (kstep.group, group),
        (kstep.post, post),
    ]
    helper = precompile.start([*late, *again], unless=(kstep.step, step))
    try:
        kstep.step(*step)
        kstep.post(*post)
        P[kstep.KIND] = kstep.EXTERNAL
        kstep.correct(*correct)
        kstep.group(*group)
        kstep.step(P, W, off, q, cs.legs, st, *path, *solver, 0, 0, kstep.SOLVE, *inputs)
        kstep.step_twist(P, W, off)
        if sv.two is not None and cs.ctl.options.solver != "daqp":
            step_levels.fill_second_level(P, W, off, A, up, lo, sv.two.copy())
    finally:
        if helper is not None:
            helper.finish()
    ws.drop()
    if cs.kind == kstep.EXTERNAL:  # a robot's own kernels (a Pinocchio arm's products)
        R, p, J = np.empty((3, 3)), np.empty(3), np.empty((6, x.size))
        robot.fk_jacobian_into(q, R, p, J)
        robot.step_motion_into(q, x, cs.ctl.dt, R, p)


def sense_entry(cs: Warmable) -> Callable[..., int]:
    """``control_step.begin``'s compiled entry point for the types of ``cs``'s arguments
    (``ExtraSteps._sense``, the first half of a step split around plain-Python constraints,
    calls it without numba's dispatcher), after one call on copies of ``cs``'s data (in
    MONITOR mode, on an empty plug-in table: nothing is built, no user's code runs) that
    loads it from the cache, or finds it compiled (``step``'s compile compiles it, its
    callee, for the same types)."""
    sv, robot = cs.solver, cs.ctl.robot
    plug = np.zeros((0, cs.plug.shape[1]), dtype=np.int64)
    q = np.ascontiguousarray(robot.neutral(), dtype=np.float64)
    problem = (a.copy() for a in (sv.H, sv.f, sv.A, sv.upper, sv.lower))
    args = (cs.P.copy(), cs.W.copy(), cs.off, q, cs.legs, cs.st.copy(), *cs.path_args, plug,
            cs.pio.copy(), *problem, kstep.MONITOR)  # fmt: skip
    begin: Callable[..., int] = kstep.begin  # mypy cannot count the tuple's entries
    begin(*args)
    return entry_point(begin, args)
