"""The floor of a backend solve on the compiled step: what no design of the Python around a
backend can beat, against what the step pays (``qp.engine: compiled`` with another solver
than DAQP: the kernels build the problem, Python hands it to the backend).

For each backend, two runs of the scenario (default the ideal robot's ucm-word-6.3, QP
controller, compiled step) in turns of a few steps, with DAQP's compiled step as a third:

* **paired**: at every backend solve of the step (``SolverBackend.run``, the solver's lean
  solve on the bound arrays), a "floor" solver of the same backend,
  with the same settings, solves the same problem, on the same arrays (the views the
  kernels fill), in the fewest Python calls we know: ProxQP ``update`` + ``solve`` + its
  status and ``results.x``; OSQP the copy of G into its CSC value buffer, the bounds
  clipped, ``update_data_vec`` / ``update_data_mat`` + ``solve`` (under the same stdout
  guard, and the same refinement when polishing did not happen) + status and x; Clarabel
  ``update(P=, q=, A=, b=)`` + ``solve`` + x (its finite-row masks assumed unchanged);
  ``qpsolvers:<name>`` one ``qpsolvers.solve_problem`` on a ``qpsolvers.Problem`` of the
  views. The order of the two alternates from one solve to the next. Per solve: the wall
  time of our path (``SolverBackend.run``: the adapter's attempt, no object built; the
  step's copy of x and the kernels' check of its rows come after, in the step) and of the
  floor, the solver's own time as each reports it (ours: its setup and solve seconds, what
  ``QPSolution`` reports as ``setup_time_s + solve_time_s``; the floor's: its backend
  calls), and whether both returned the same x, bit for bit (they see the same sequence of
  problems, so a warm-started backend should);
* **plain**: the step alone, whose median "step - solve" (the step less the solver's own
  time, as ``qpucm bench`` reports it) is set beside DAQP's.

    python benchmarks/backend_floor.py [--solvers osqp,proxqp,...] [--steps N] [--turn K]

Prints medians in us: per solve, our wall, the floor's wall, their difference (our
overhead above the floor), each one's wall less its solver's own time, and the ratio of
the walls; per step, "step - solve" against DAQP's. The floor's wall less its own time is
the Python a solve cannot avoid; the step's floor is DAQP's "step - solve" (the kernels)
plus that, times the solves of a step.
"""

from __future__ import annotations

import argparse
import math
from statistics import median
from time import perf_counter
from typing import Any

import numpy as np

from qpucm.report.timing import scenario_for
from qpucm.scenarios import prepare
from qpucm.solvers import QPProblem
from qpucm.solvers.problem import dense_csc, dense_triu_csc, quiet_stdout

SOLVERS = ("osqp", "proxqp", "clarabel", "qpsolvers:daqp", "qpsolvers:proxqp")


class ProxQPFloor:
    """ProxQP dense: update + solve + status + x."""

    def __init__(self, p: QPProblem, options: dict[str, Any]) -> None:
        from proxsuite import proxqp

        self.qp = qp = proxqp.dense.QP(p.n, p.n_eq, p.n_in, p.has_box)
        for key, value in options.items():
            setattr(qp.settings, key, value)
        qp.settings.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        self.solved = proxqp.QPSolverOutput.PROXQP_SOLVED
        self.l_in = np.full(p.n_in, -np.inf) if p.n_in else None
        box = p.has_box
        self.lb = (p.lb if p.lb is not None else np.full(p.n, -np.inf)) if box else None
        self.ub = (p.ub if p.ub is not None else np.full(p.n, np.inf)) if box else None
        self.p, self.fresh = p, True

    def reset(self) -> None:
        self.fresh = True

    def solve(self) -> tuple[Any, float]:
        p, qp = self.p, self.qp
        t0 = perf_counter()
        if self.fresh:
            qp.init(p.P, p.q, p.A, p.b, p.G, self.l_in, p.h, self.lb, self.ub)
            self.fresh = False
        else:
            qp.update(p.P, p.q, p.A, p.b, p.G, self.l_in, p.h, self.lb, self.ub, False)
        qp.solve()
        own = perf_counter() - t0
        r = qp.results
        return (r.x if r.info.status == self.solved else None), own


class OSQPFloor:
    """OSQP: [A; G; I] values into the F-ordered CSC buffer, bounds clipped, the two data
    updates + solve (stdout guarded) + the refinement when not polished + status + x."""

    def __init__(self, p: QPProblem, options: dict[str, Any], refine_eps: float) -> None:
        import osqp

        n, ne, ni, box = p.n, p.n_eq, p.n_in, p.has_box
        self.solver: Any = None
        self.ext: Any = None
        self.p, self.ne, self.end = p, ne, ne + ni
        m = ne + ni + (n if box else 0)
        self.M = np.zeros((m, n), order="F")
        if box:
            self.M[ne + ni :] = np.eye(n)
        self.l, self.u = np.full(m, -1e30), np.full(m, 1e30)
        _, (rows, cols) = dense_triu_csc(p.P)
        self.flat = rows * n + cols  # P's upper triangle, in CSC order, from P's flat view
        self.Px = np.empty(self.flat.shape[0])
        self.Ax = self.M.ravel(order="F")
        self.solved = osqp.SolverStatus.OSQP_SOLVED
        self.eps = (options["eps_abs"], options["eps_rel"])
        self.refine_eps = refine_eps
        self.options, self.fresh = options, True  # set up at the first solve, as ours

    def reset(self) -> None:
        self.fresh = True

    def _setup(self) -> None:
        import osqp

        p, (m, n) = self.p, self.M.shape
        solver = osqp.OSQP()
        Pc, _ = dense_triu_csc(p.P)
        solver.setup(Pc, p.q, dense_csc(self.Ax, m, n), self.l, self.u,
                     **{**self.options, "warm_starting": True})  # fmt: skip
        self.solver, self.ext, self.fresh = solver, solver._solver, False

    def _fill(self) -> None:
        p, ne, end = self.p, self.ne, self.end
        if ne:
            self.M[:ne] = p.A
            self.l[:ne] = p.b
            self.u[:ne] = p.b
        if end > ne:
            self.M[ne:end] = p.G
            self.u[ne:end] = p.h
        if p.lb is not None:
            self.l[end:] = p.lb
        if p.ub is not None:
            self.u[end:] = p.ub
        np.maximum(self.l, -1e30, out=self.l)
        np.minimum(self.u, 1e30, out=self.u)

    def _run(self) -> Any:
        with quiet_stdout():
            self.ext.solve()
        return self.ext.info

    def solve(self) -> tuple[Any, float]:
        t0 = perf_counter()
        self._fill()
        if self.fresh:
            self._setup()
        else:
            np.take(self.p.P, self.flat, out=self.Px)
            self.ext.update_data_vec(q=self.p.q, l=self.l, u=self.u)
            self.ext.update_data_mat(P_x=self.Px, P_i=None, A_x=self.Ax, A_i=None)
        ext = self.ext
        info = self._run()
        if info.status_val == self.solved and info.status_polish != 1:
            self.solver.update_settings(eps_abs=self.refine_eps, eps_rel=self.refine_eps)
            info = self._run()
            self.solver.update_settings(eps_abs=self.eps[0], eps_rel=self.eps[1])
        own = perf_counter() - t0
        return (ext.solution.x if info.status_val == self.solved else None), own


class ClarabelFloor:
    """Clarabel (inequalities only, all finite, as on ucm-word-6.3): G into the F-ordered
    value buffer, update + solve + x."""

    def __init__(self, p: QPProblem, options: dict[str, Any]) -> None:
        import clarabel

        if p.n_eq or p.has_box or p.h is None or not np.isfinite(p.h).all():
            raise SystemExit("the Clarabel floor takes finite inequalities only")
        self.p = p
        self.M = np.asfortranarray(p.G)
        Pc, (rows, cols) = dense_triu_csc(p.P)
        self.flat = rows * p.n + cols
        self.Px = np.empty(self.flat.shape[0])
        settings = clarabel.DefaultSettings()
        for key, value in options.items():
            setattr(settings, key, value)
        cones = [clarabel.NonnegativeConeT(p.n_in)]
        A = dense_csc(self.M.ravel(order="F"), p.n_in, p.n)
        self.solver = clarabel.DefaultSolver(Pc, p.q, A, p.h, cones, settings)
        self.Ax = self.M.ravel(order="F")
        self.ok = (clarabel.SolverStatus.Solved, clarabel.SolverStatus.AlmostSolved)

    def reset(self) -> None:
        pass  # interior point: every solve is cold anyway

    def solve(self) -> tuple[Any, float]:
        p = self.p
        t0 = perf_counter()
        self.M[:] = p.G
        np.take(p.P, self.flat, out=self.Px)
        self.solver.update(P=self.Px, q=p.q, A=self.Ax, b=p.h)
        result = self.solver.solve()
        own = perf_counter() - t0
        return (np.array(result.x) if result.status in self.ok else None), own


class QpsolversFloor:
    """qpsolvers: one ``solve_problem`` on a Problem of the views, its x."""

    def __init__(self, p: QPProblem, backend: str, options: dict[str, Any]) -> None:
        import qpsolvers

        self.qpsolvers, self.p, self.backend, self.options = qpsolvers, p, backend, options

    def reset(self) -> None:
        pass  # stateless

    def solve(self) -> tuple[Any, float]:
        p, qs = self.p, self.qpsolvers
        t0 = perf_counter()
        result = qs.solve_problem(
            qs.Problem(p.P, p.q, p.G, p.h, p.A, p.b, p.lb, p.ub), solver=self.backend,
            **self.options,
        )  # fmt: skip
        own = perf_counter() - t0
        return (result.x if result.found else None), own


def make_floor(name: str, backend: Any) -> Any:
    """The floor solver of the compiled step's ``backend`` (its bound problem, its options)."""
    p, solver = backend.problem, backend.solver
    if name == "proxqp":
        return ProxQPFloor(p, solver.options)
    if name == "osqp":
        return OSQPFloor(p, solver.options, solver.refine_eps)
    if name == "clarabel":
        return ClarabelFloor(p, solver.options)
    if name.startswith("qpsolvers:"):
        return QpsolversFloor(p, solver.backend, solver.options)
    raise SystemExit(f"no floor for {name!r}")


class Run:
    """One compiled-step run of ``solver``; ``paired``: each backend solve also made by the
    floor (alternating which goes first)."""

    def __init__(self, scenario: str, solver: str, paired: bool) -> None:
        self.scenario, self.solver, self.paired = scenario, solver, paired
        self.rest: list[float] = []  # per step: total - solve (s)
        self.ours: list[tuple[float, float]] = []  # per solve: (wall, own) (s)
        self.floor: list[tuple[float, float]] = []
        self.same = self.differ = 0
        self.restart()

    def restart(self) -> None:
        sc = scenario_for(self.scenario, ("qp.engine=compiled",), None)
        self.sc = sc
        self.ctrl, self.drive = prepare(sc, "qp", self.solver)
        step = getattr(self.ctrl, "compiled", None)
        if step is None:
            raise SystemExit(f"{self.solver}: the controller has no compiled step")
        if self.paired:
            self._pair(step)

    def _pair(self, step: Any) -> None:
        backend = step.backend
        real_run, real_reset = backend.run, backend.solver.reset
        flip = [False]
        floor: Any = None  # made at the first solve, on the data the kernels wrote

        def run() -> Any:
            nonlocal floor
            if floor is None:
                floor = make_floor(self.solver, backend)
            flip[0] = not flip[0]
            if flip[0]:
                t0 = perf_counter()
                got = real_run()
                t1 = perf_counter()
                fx, own = floor.solve()
                t2 = perf_counter()
                ours, theirs = t1 - t0, t2 - t1
            else:
                t0 = perf_counter()
                fx, own = floor.solve()
                t1 = perf_counter()
                got = real_run()
                t2 = perf_counter()
                ours, theirs = t2 - t1, t1 - t0
            found, _, _, setup_s, solve_s, x = got
            self.ours.append((ours, setup_s + solve_s))
            self.floor.append((theirs, own))
            equal = found and fx is not None and np.array_equal(np.asarray(x), fx)
            self.same += equal
            self.differ += not equal
            return got

        def reset() -> None:
            real_reset()
            if floor is not None:
                floor.reset()

        # the solver's own reset: a failed solve that reused its state retries from a fresh
        # one; the floor starts afresh too, so that both keep seeing the same sequence
        backend.run, backend.solver.reset = run, reset

    def turn(self, steps: int) -> bool:
        """Up to ``steps`` steps; False when the run ended."""
        ctrl, drive, dt = self.ctrl, self.drive, self.sc.dt
        for _ in range(steps):
            rec = ctrl.step(drive.q)
            if rec.stop or rec.done:
                return False
            if ctrl.phase == "inside" and not self.paired:
                self.rest.append(rec.total_s - rec.solve_s)
            drive.command(rec.qdot, dt)
        return True


def run_all(runs: list[Run], rounds: int, turn: int, steps: int | None) -> None:
    """Every run ``rounds`` times to its end (or ``steps`` steps), in turns."""
    for _ in range(rounds):
        going = {id(r): True for r in runs}
        done = 0
        while any(going.values()) and (steps is None or done < steps):
            for r in runs:
                if going[id(r)] and not r.turn(turn):
                    going[id(r)] = False
            done += turn
        for r in runs:
            r.restart()


def us(xs: list[float]) -> float:
    return 1e6 * median(xs) if xs else math.nan


def report(solvers: list[str], runs: dict[tuple[str, bool], Run]) -> list[str]:
    daqp = us(runs["daqp", False].rest)
    lines = [
        f"DAQP compiled: step - solve {daqp:.1f} us (the kernels; DAQP solves in them)",
        "",
        "per solve (us, medians)   ours wall  floor wall  ours-floor  ours-own  floor-own"
        "  ratio  same x",
    ]
    rows = []
    for s in solvers:
        r = runs[s, True]
        ow, oo = [a for a, _ in r.ours], [a - b for a, b in r.ours]
        fw, fo = [a for a, _ in r.floor], [a - b for a, b in r.floor]
        diff = [a - b for a, b in zip(ow, fw, strict=True)]
        lines.append(
            f"{s:24s} {us(ow):10.1f} {us(fw):11.1f} {us(diff):11.1f} {us(oo):9.1f} "
            f"{us(fo):10.1f} {us(ow) / us(fw):6.2f}  {r.same}/{r.same + r.differ}"
        )
        rows.append((s, us(runs[s, False].rest), len(r.ours) / max(len(runs[s, False].rest), 1)))
    lines += ["", "per step (us, medians)    step - solve   minus DAQP's"]
    for s, rest, _ in rows:
        lines.append(f"{s:24s} {rest:12.1f} {rest - daqp:14.1f}")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="ucm-word-6.3")
    ap.add_argument("--solvers", default=",".join(SOLVERS))
    ap.add_argument("--steps", type=int, default=None, help="steps of each run (default all)")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--turn", type=int, default=50)
    args = ap.parse_args(argv)
    solvers = [s for s in args.solvers.split(",") if s]
    runs: dict[tuple[str, bool], Run] = {("daqp", False): Run(args.scenario, "daqp", False)}
    for s in solvers:
        runs[s, False] = Run(args.scenario, s, False)
        runs[s, True] = Run(args.scenario, s, True)
    run_all(list(runs.values()), args.rounds, args.turn, args.steps)
    print("\n".join(report(solvers, runs)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
