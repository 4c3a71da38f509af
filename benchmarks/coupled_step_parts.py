"""Where a coupled step of several instruments goes on the compiled step (issue 27,
"Speed"): one step of endonasal-2 (two straight tools, ideal robots, one kernel call a step:
:func:`qpucm.kernels.joint_qp.step`), timed again and again at the same state, against one
instrument's whole kernel call.

    python benchmarks/coupled_step_parts.py [--at STEP] [--calls N]

The run is taken to step ``--at`` (default 150), then each part is timed ``--calls`` times
(default 3000), five times over; each line is the least of the five means (us). The same
state is solved again and again, so caches are warm and the step's figures sit below a
whole run's (``qpucm bench --instruments`` times whole runs). The parts:

* the coupled step (``CompiledCoupledQP.step_all``) and, inside it, its one kernel call;
* that call's pieces on their own: every instrument's begin in one call (``begin_all``), the
  joint solves with every instrument's ``post`` (``first``);
* DAQP's solves of the joint problem in one step (the kernels' own count);
* one instrument's whole step kernel call (FULL) and its first call alone (SENSE_BUILD).
"""

from __future__ import annotations

import argparse
import timeit
from collections.abc import Callable
from time import perf_counter

from qpucm.instruments import compiled_coupled as cc
from qpucm.instruments.run import MultiRun
from qpucm.kernels import control_step as kstep
from qpucm.report.markdown import machine_line
from qpucm.scenarios.instruments import load_multi_scenario


def _us(f: Callable[[], object], calls: int) -> float:
    return min(timeit.repeat(f, number=calls, repeat=5)) / calls * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--at", type=int, default=150, help="the step timed (default 150)")
    ap.add_argument("--calls", type=int, default=3000, help="calls a timing (default 3000)")
    a = ap.parse_args()
    run = MultiRun(load_multi_scenario("endonasal-2", ["qp.engine=compiled"]), "coupled")
    for k in range(a.at):
        run.step(k)
    coupled = run.coupled
    assert isinstance(coupled, cc.CompiledCoupledQP)
    held = [run._held(i) for i in range(len(run.loops))]
    moving = list(range(len(held)))
    joint = coupled._joint(moving)
    assert joint.fused is not None, "endonasal-2's step is one kernel call"
    o = coupled.options

    def again() -> None:  # the same step number every time
        for s in coupled.steps:
            assert s is not None
            s.ctl.steps -= 1

    def step() -> None:
        again()
        coupled.step_all(held, None, a.at)

    def kernel() -> None:
        joint.kernels.step(*joint.fused)

    step()
    solve_s, solves, _ = joint.counts()
    one = coupled.steps[0]
    assert one is not None
    q = joint.q[0]
    print(machine_line())
    print(f"endonasal-2, step {a.at}, {a.calls} calls a timing, least of 5 means (us):")
    print(f"  the coupled step (step_all)            {_us(step, a.calls):7.1f}")
    print(f"  its one kernel call (joint_qp.step)    {_us(kernel, a.calls):7.1f}")
    begins = (joint.begins, joint.modes, joint.codes)
    begin_us = _us(lambda: joint.kernels.begin_all(*begins), a.calls)
    first = (*joint._first, o.refinements, o.corrections, joint.out)
    first_us = _us(lambda: joint.kernels.first(*first), a.calls)
    print(f"  every begin in one call (begin_all)    {begin_us:7.1f}")
    print(f"  the joint solves and posts (first)     {first_us:7.1f}")
    print(f"  DAQP in one step: {solves} solves, {1e6 * solve_s:.1f} us")
    args = (*one._head, q, *one._step_tail)
    full = _us(lambda: one._kernel(*args, kstep.FULL, *one._inputs), a.calls)
    sense = _us(lambda: one._kernel(*args, kstep.SENSE_BUILD, *one._inputs), a.calls)
    print(f"  one instrument's FULL kernel call      {full:7.1f}")
    print(f"  one instrument's SENSE_BUILD call      {sense:7.1f}")
    t0 = perf_counter()
    step()
    print(f"  (one more step, timed once: {1e6 * (perf_counter() - t0):.1f} us)")


if __name__ == "__main__":
    main()
