"""The joint problem of the compiled coupled QP (:mod:`qpucm.instruments.compiled_coupled`):
every moving instrument's block of its compiled step's model on the diagonal, the pair rows
after them, one DAQP workspace, and the arguments of the kernels of
:mod:`qpucm.kernels.joint_qp` that solve it (the instruments' data in numba typed lists)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from qpucm.controllers.compiled import CompiledStep
from qpucm.controllers.compiled_solver import DAQPModel, solve_outcome
from qpucm.geometry.se3 import Array
from qpucm.kernels import control_step as kstep
from qpucm.kernels import daqp_c, precompile
from qpucm.kernels import joint_qp as kjoint
from qpucm.kernels.jit import Bound, typed_list

_EQUALITY = 5  # DAQP's sense of an equality row (ACTIVE | IMMUTABLE), as DAQPModel sets it


class JointKernels:
    """The kernels of :mod:`qpucm.kernels.joint_qp` bound to one joint problem's argument
    types (:class:`~qpucm.kernels.jit.Bound`): the instruments' robots enter them (a typed
    list's type is its tuples'), so a process that runs coupled scenarios of other robots
    binds each on its own."""

    __slots__ = ("first", "again", "each", "begin_all", "step")

    def __init__(self) -> None:
        self.first, self.again = Bound(kjoint.first), Bound(kjoint.again)
        self.each = Bound(kjoint.each)
        self.begin_all, self.step = Bound(kjoint.begin_all), Bound(kjoint.step)


@dataclass
class JointProblem:
    """The problem of the moving instruments ``steps`` and ``n_pairs`` pair rows:
    ``lower <= [I; A] x <= upper`` with x (nx,) every moving instrument's joint velocities in
    order, H (nx, nx) and A block-diagonal (each instrument's own), then the pair rows (full
    width, inequalities), on one DAQP workspace (:class:`DAQPModel`), solved by the kernels
    of :mod:`qpucm.kernels.joint_qp` with each instrument's data in their lists."""

    steps: list[CompiledStep]
    n_pairs: int
    tolerance: float
    model: DAQPModel = field(init=False)
    pair_rows: slice = field(init=False)
    outcome: tuple[str, int, float] = ("", 0, 0.0)
    bad_block: int = 0  # the block whose correction was not finite (BAD_ROUND)

    def __post_init__(self) -> None:
        self.kernels = JointKernels()
        senses: list[bool] = []
        cols, rows, boxes, col, row = [], [], [], 0, 0
        for s in self.steps:
            sv = s.solver
            cols.append(col)
            rows.append(row)
            boxes.append(sv.n_box)
            senses += (sv.sense[sv.n_box :] == _EQUALITY).tolist()
            col, row = col + sv.x.shape[0], row + sv.A.shape[0]
        self.pair_rows = slice(row, row + self.n_pairs)
        box = any(boxes)
        self.model = sv = DAQPModel(col, 0, False, box, [*senses, *([False] * self.n_pairs)])
        #: the last accepted solve's outcome, the failed one's, then the split's fields
        self.out = np.zeros(kjoint.OUT_SIZE)
        self.out[kjoint.SPLIT] = 1.0
        ints = [np.array(v, dtype=np.int64) for v in (cols, rows, boxes)]
        blocks = typed_list(
            (s.P, s.W, s.off, s.solver.x, s.solver.f, s.solver.H, s.solver.A, s.solver.upper,
             s.solver.lower, s.c, s.solver.ws.mem, s.solver.ws.settings)
            for s in self.steps
        )  # fmt: skip
        ws, tol = sv.ws, self.tolerance
        joint = (sv.f, sv.A, sv.upper, sv.lower, sv.x, sv.n_box, ws.fn, ws.mem, ws.settings,
                 ws.acc, tol, self.pair_rows.start)  # fmt: skip
        self._first = (blocks, *ints, sv.H, *joint)
        #: each instrument's configuration, as its kernels read it (a buffer of their own)
        self.q = [np.zeros(s.q_shape) for s in self.steps]
        self.modes = np.zeros(len(self.steps), dtype=np.int64)
        self.codes = np.zeros(len(self.steps), dtype=np.int64)
        self.begins = _begins(self.steps, self.q)
        self.bad = np.zeros(1, dtype=np.int64)  # the block a fused step's fault was in
        #: the whole step's kernel arguments when it runs in one call (set by the engine)
        self.fused: tuple[Any, ...] | None = None
        self._again = (blocks, *ints, sv.H, *joint)
        self._each = (blocks,)

    @property
    def split(self) -> bool:
        """Whether a step may solve block by block (:func:`qpucm.kernels.joint_qp.group`;
        True by default): each instrument's own problem and its refinements alone, kept when
        the pair rows hold at their union, which is then the joint optimum; the joint problem
        otherwise."""
        return bool(self.out[kjoint.SPLIT] != 0.0)

    @split.setter
    def split(self, on: bool) -> None:
        self.out[kjoint.SPLIT] = 1.0 if on else 0.0

    def split_counts(self) -> tuple[int, int]:
        """(groups of solves kept block by block, steps whose split fell back to the joint problem)
        since the problem was made or reset."""
        return int(self.out[kjoint.SPLIT_SOLVES]), int(self.out[kjoint.FALLBACKS])

    def reset(self) -> None:
        """A new run: the workspace's memory and the split's history dropped."""
        self.model.reset()
        self.out[kjoint.SPLITTING :] = 0.0

    @property
    def nx(self) -> int:
        return int(self.model.x.shape[0])

    def set_pairs(self, pair_M: Array, pair_v: Array) -> None:
        """The pair rows ``pair_M @ x <= pair_v`` (n_pairs, nx), (n_pairs,), mm."""
        sv, pr = self.model, self.pair_rows
        sv.A[pr] = pair_M
        sv.upper[sv.n_box + pr.start : sv.n_box + pr.stop] = pair_v

    def solve_step(self, qs: list[Array], refinements: int, corrections: int) -> int:
        """The step's solves and correction rounds, as
        :func:`qpucm.kernels.control_step.solve_step` makes them for one instrument (every
        block loaded first): returns NOT_FOUND, SETTLED, UNSETTLED or BAD_ROUND
        (``outcome``: the last accepted solve, or the failed one); each instrument's
        ``best`` and twist are set."""
        got = int(self.kernels.first(*self._first, refinements, corrections, self.out))
        if got != kjoint.NEEDS_ROUNDS:
            self._outcome(got != kstep.NOT_FOUND)
            return got
        settled = False
        for _ in range(corrections):
            done = [s._correct(q, kstep.ROUND_ALL) for s, q in zip(self.steps, qs, strict=True)]
            if kstep.BAD_CORRECTION in done:
                self.bad_block = done.index(kstep.BAD_CORRECTION)
                self._outcome(True)
                return kstep.BAD_ROUND
            settled = all(g == kstep.SETTLED_ROUND for g in done)
            if settled or not self.kernels.again(*self._again, refinements, self.out):
                break
        self.kernels.each(*self._each, kstep.RECORD, True)
        self._outcome(True)
        return kstep.SETTLED if settled else kstep.UNSETTLED

    def _outcome(self, found: bool) -> None:
        """``outcome`` from the kernels' ``out``: the last accepted solve, or the failed one."""
        self.outcome = solve_outcome(self.out, found)

    def counts(self) -> tuple[float, int, int]:
        """This step's solve seconds, solves and their iterations."""
        acc = self.model.ws.acc
        return (float(acc[daqp_c.ACC_SECONDS]), int(acc[daqp_c.ACC_SOLVES]),
                int(acc[daqp_c.ACC_ITERS]))  # fmt: skip


def _begins(steps: list[CompiledStep], qs: list[Array]) -> Any:
    """The instruments' data for :func:`qpucm.kernels.joint_qp.begin_all` (a typed list of
    one tuple each), or None when their types differ (a hexapod beside another robot: one
    call each then)."""
    items = []
    for s, q in zip(steps, qs, strict=True):
        sv, ws = s.solver, s.solver.ws
        items.append((s.P, s.W, s.off, q, s.legs, s.st, *s.path_args, s.plug, s.pio, sv.H,
                      sv.f, sv.A, sv.upper, sv.lower, ws.fn, ws.mem, ws.acc, s.out,
                      s.ctl.progress.state))  # fmt: skip
    try:
        return typed_list(items)
    except Exception:  # noqa: BLE001 - numba's typing error: the tuples' types differ
        return None


def helper_jobs(fused: tuple[Any, ...]) -> list[precompile.Call]:
    """The kernels the one-call step's compile (:func:`qpucm.kernels.joint_qp.step`, on its
    arguments ``fused``) reaches last, with the arguments it passes them, for the compile
    helper (:mod:`qpucm.kernels.precompile`): ``rounds`` (and with it ``again``, ``group``
    and ``each``) and ``summaries``."""
    (begins, _, _, _, blocks, cols, rows, n_box, H, f, A, upper, lower, x, box, fn, mem,
     settings, acc, tol, at, _, refinements, corrections, out, bad) = fused  # fmt: skip
    rounds = (blocks, begins, cols, rows, n_box, H, f, A, upper, lower, x, box, fn, mem,
              settings, acc, tol, at, refinements, corrections, out, bad)  # fmt: skip
    return [(kjoint.rounds, rounds), (kjoint.summaries, (begins, acc, out))]
