"""Several instruments on the compiled step (issue 27, "Speed"): the compiled coupled QP
(:mod:`qpucm.instruments.compiled_coupled`) gives the reference coupled QP's commands.

Both engines are built from the same scenario and stepped in lock step on the same
configurations (the reference run's) over the whole scenario: their commands must agree to
1e-8 relative (the figure of the single instrument's lock step, ``test_compiled_step.py``),
and their stops, reasons and solves exactly; their iterations too when the compiled joint
problem solves every step jointly (a split step's are its blocks', summed)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from qpucm.exceptions import ConfigError
from qpucm.instruments.compiled_coupled import CompiledCoupledQP
from qpucm.instruments.coupled import CoupledQP
from qpucm.instruments.run import MultiRun
from qpucm.scenarios.instruments import load_multi_scenario, parse_multi_scenario

RELATIVE = 1e-8
#: the figure when the compiled joint problems split their solves (production): DAQP then
#: solves each block on its own factorisation, whose rounding is not the joint one's, and
#: the compiled run's own history (its mismatch history, its last solutions) carries that on
#: to the joint steps; measured worst, 2.4e-8 (the Panda beside the ideal robot)
SPLIT_RELATIVE = 1e-7
COMPILED = "qp.engine=compiled"


def _runs(ms_of) -> tuple[MultiRun, MultiRun]:
    ref, cmp = (
        MultiRun(ms_of("qp.engine=reference"), "coupled"),
        MultiRun(ms_of(COMPILED), "coupled"),
    )
    assert type(ref.coupled) is CoupledQP and isinstance(cmp.coupled, CompiledCoupledQP)
    return ref, cmp


def lockstep(
    ms_of, max_steps: int = 10**6, split: bool = True, counts: list | None = None
) -> tuple[float, int, str]:
    """(worst relative difference of any instrument's command, steps, the last reason) of the
    two engines on the reference run's configurations; ``ms_of(override)``: the scenario.
    ``split``: the compiled joint problems may solve block by block, as in production (then
    their iterations, the blocks' summed, are not the joint solve's); ``counts`` gets the
    compiled joint problems' split solves and fallbacks, summed."""
    ref, cmp = _runs(ms_of)
    assert isinstance(cmp.coupled, CompiledCoupledQP)
    cmp.coupled.split = split
    worst, steps, reason = 0.0, 0, ""
    for k in range(min(max_steps, max(loop.n_max for loop in ref.loops))):
        if ref.ended:
            break
        breach = ref.grade()
        held = [ref._measured(ref._held(i), i) for i in range(len(ref.loops))]
        assert ref.coupled is not None and cmp.coupled is not None
        ref.coupled.step_all(held, breach, k)
        cmp.coupled.step_all(held, breach, k)
        for i, h in enumerate(held):
            if not h.moving:
                continue
            a, b = ref.coupled._records[i], cmp.coupled.record_of(i, h.q)
            assert (a.stop, a.reason, a.done, a.phase) == (b.stop, b.reason, b.done, b.phase), k
            assert [m.constraint for m in a.breaches] == [m.constraint for m in b.breaches], k
            assert a.solves == b.solves, k
            assert split or a.iterations_total == b.iterations_total, k
            scale = max(float(np.abs(a.qdot).max()), 1e-12)
            worst = max(worst, float(np.abs(a.qdot - b.qdot).max()) / scale)
            reason = a.reason or reason
        for loop in ref.loops:
            if not loop.ended:
                loop.advance(1)
        steps += 1
    for a, b in zip(ref.controllers, cmp.controllers, strict=True):
        assert a.progress_summary() == b.progress_summary()
    if counts is not None:
        got = [j.split_counts() for j in cmp.coupled._joints.values()]
        counts += [sum(g[0] for g in got), sum(g[1] for g in got)]
    return worst, steps, reason


@pytest.mark.parametrize("name", ["endonasal-2", "bimanual-curved"])
def test_the_compiled_coupled_step_equals_the_reference(name):
    """Every solve on the joint problem, as the reference solves it: its iterations too."""
    worst, steps, _ = lockstep(lambda over: load_multi_scenario(name, [over]), split=False)
    assert steps > 300
    assert worst <= RELATIVE, f"{name}: a command differs by {worst:.3g} relative"


@pytest.mark.parametrize("name", ["endonasal-2", "bimanual-curved"])
def test_a_step_split_block_by_block_commands_what_the_joint_solve_does(name):
    """The compiled joint problem solves each instrument's block on its own while no pair
    row is near its bound (the union then the joint optimum), the joint problem otherwise:
    the reference's commands (to SPLIT_RELATIVE), the same solves, and both kinds of step
    met (splits, and a split whose union broke a pair row: a fallback)."""
    counts: list[int] = []
    worst, steps, _ = lockstep(lambda over: load_multi_scenario(name, [over]), split=True,
                               counts=counts)  # fmt: skip
    assert steps > 300
    assert worst <= SPLIT_RELATIVE, f"{name}: a command differs by {worst:.3g} relative"
    split_solves, fallbacks = counts
    assert split_solves > 100 and fallbacks >= 1, counts


def _spec_with_engine(spec: dict, over: str) -> dict:
    spec = json.loads(json.dumps(spec))
    spec["qp"] = {**spec.get("qp", {}), "engine": over.split("=", 1)[1]}
    return spec


def test_two_robots_of_different_joint_counts_one_of_them_external():
    """The Panda (its kinematics Python's, each round's motion from Python) beside the ideal
    robot, 7 + 6 columns."""
    from test_instruments import TWO_ROBOTS

    worst, steps, _ = lockstep(
        lambda over: parse_multi_scenario(_spec_with_engine(TWO_ROBOTS, over))
    )
    assert steps > 300 and worst <= SPLIT_RELATIVE


def test_a_held_instrument_is_an_obstacle_of_the_compiled_step():
    from test_instruments import _with_a_held_endoscope

    spec = _with_a_held_endoscope()
    worst, steps, _ = lockstep(lambda over: parse_multi_scenario(_spec_with_engine(spec, over)))
    assert steps > 300 and worst <= SPLIT_RELATIVE


def test_the_cameras_poses_are_what_both_engines_see():
    """Each instrument's camera: the rows on the pose it measured, the monitor on the truth,
    which the camera's latency breaches at the same step on both engines (their reasons
    are compared at every step)."""
    camera = "sensing={rate_hz: 50, latency_ms: 20, noise_position_mm: 0.005}"
    worst, steps, reason = lockstep(lambda o: load_multi_scenario("endonasal-2", [camera, o]))
    assert steps > 50 and worst <= SPLIT_RELATIVE
    assert "RCM breached" in reason


def test_a_settled_instrument_takes_its_corrected_rows_when_another_has_not_settled(monkeypatch):
    """The fault the lock step caught while the compiled coupled step was built: an instrument
    whose rows settled kept its last round's rows while another's were corrected again (the
    single step's ``correct`` ROUND), 1e-5 relative on bimanual-curved."""
    from qpucm.kernels import control_step as kstep

    monkeypatch.setattr(kstep, "ROUND_ALL", kstep.ROUND)
    worst, _, _ = lockstep(lambda over: load_multi_scenario("bimanual-curved", [over]), 200)
    assert worst > 10 * SPLIT_RELATIVE


@pytest.mark.parametrize(
    ("name", "over", "said"),
    [
        ("endonasal-2", "qp.solver=osqp", "the solver osqp"),
        ("endonasal-2", "qp.hierarchy=lexicographic", "the lexicographic hierarchy"),
        ("anatomy-vessel", "max_time_s=1", "plain-Python constraints"),
    ],
)
def test_what_the_compiled_coupled_step_does_not_run_is_refused_by_name(name, over, said):
    with pytest.raises(ConfigError, match=f"qp.engine.*{said}"):
        MultiRun(load_multi_scenario(name, [COMPILED, over]), "coupled")


def test_instruments_whose_data_differ_in_type_begin_one_call_each(monkeypatch):
    """A hexapod beside another robot (their kernels' data of other types) makes each
    instrument's first call on its own: the same commands."""
    import qpucm.instruments.joint_problem as jp

    monkeypatch.setattr(jp, "_begins", lambda steps, qs: None)
    worst, steps, _ = lockstep(lambda over: load_multi_scenario("endonasal-2", [over]), 150)
    assert steps == 150 and worst <= SPLIT_RELATIVE


@pytest.mark.parametrize(
    ("name", "fused"),
    [("endonasal-2", True), ("bimanual-curved", False)],  # arcs: the pairs' rows are Python's
)
def test_a_step_of_straight_tools_on_the_kernels_kinematics_is_one_kernel_call(name, fused):
    run = MultiRun(load_multi_scenario(name, [COMPILED]), "coupled")
    assert isinstance(run.coupled, CompiledCoupledQP)
    assert (run.coupled._joint([0, 1]).fused is not None) is fused


def test_a_step_whose_pair_touches_goes_on_with_the_pairs_rows_from_python(monkeypatch):
    """joint_qp.step hands a step back after the begins when a pair's centre lines touch
    (its normal is Python's): the engine writes the pairs' rows and solves, with the same
    commands. The hand-back is forced at every step here."""
    from qpucm.kernels import joint_qp as kjoint

    begin_all = kjoint.begin_all

    def begins_then_touch(begins, modes, codes, *rest):
        flagged = begin_all(begins, modes, codes)
        return kjoint.FLAGGED if flagged else kjoint.TOUCH

    monkeypatch.setattr(kjoint, "step", begins_then_touch)  # bound by each joint problem
    worst, steps, _ = lockstep(lambda over: load_multi_scenario("endonasal-2", [over]))
    assert steps > 300 and worst <= SPLIT_RELATIVE  # the pair's row binds in the tools' crossing


def test_the_coupled_kernels_compile_while_the_run_is_built(monkeypatch):
    """A compiled coupled run compiles (or loads) the joint kernels while it is built, in a
    few coupled steps of a copy of it, not in its first step: the fused kernel is there for
    its joint problem's argument types before any step. The dry run touches nothing of the
    real run (the same commands as a run built without it); the reference coupled QP has
    none."""
    from qpucm.instruments import run as run_mod
    from qpucm.kernels import joint_qp as kjoint
    from qpucm.kernels.precompile import signature

    kinds, steps = [], []

    def spy(dry, kind):
        kinds.append(kind)
        dry()
        return 0.0

    real_step = MultiRun.step

    def counted(self, k):
        steps.append(k)
        real_step(self, k)

    monkeypatch.setattr(run_mod, "warm_up", spy)
    monkeypatch.setattr(MultiRun, "step", counted)
    MultiRun(load_multi_scenario("endonasal-2", ["qp.engine=reference"]), "coupled")
    assert kinds == [] and steps == []
    run = MultiRun(load_multi_scenario("endonasal-2"), "coupled")
    assert [k[0] for k in kinds] == ["coupled"] and steps == [0, 1, 2]
    joint = run.coupled._joint([0, 1])
    assert signature(kjoint.step, joint.fused) in kjoint.step.overloads
    warmed = run.run()
    monkeypatch.setattr(run_mod, "warm_up", lambda dry, kind: 0.0)
    cold = MultiRun(load_multi_scenario("endonasal-2"), "coupled").run()
    for name in warmed.runs:
        assert np.array_equal(warmed.runs[name].qdot_cmd, cold.runs[name].qdot_cmd), name


def test_the_joint_helpers_kernels_take_the_one_call_steps_own_argument_types():
    """rounds and summaries, which the compile helper compiles while this process compiles
    the one-call step's first part, are sent with the types the step passes them: each
    argument has the type of the step's argument of its name (else the helper would compile
    a specialisation no run calls, and this process would compile the real one itself)."""
    import inspect

    from qpucm.instruments.joint_problem import helper_jobs
    from qpucm.kernels import joint_qp as kjoint
    from qpucm.kernels.precompile import signature

    run = MultiRun(load_multi_scenario("endonasal-2"), "coupled")
    fused = run.coupled._joint([0, 1]).fused
    assert fused is not None
    of_step = dict(
        zip(inspect.signature(kjoint.step.py_func).parameters, signature(kjoint.step, fused),
            strict=True)
    )  # fmt: skip
    jobs = helper_jobs(fused)
    assert [k for k, _ in jobs] == [kjoint.rounds, kjoint.summaries]
    for kernel, args in jobs:
        names = inspect.signature(kernel.py_func).parameters
        types = dict(zip(names, signature(kernel, args), strict=True))
        wrong = {n: (t, of_step.get(n)) for n, t in types.items() if t != of_step.get(n)}
        assert not wrong, (kernel.__name__, wrong)
