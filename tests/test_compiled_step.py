"""One truth (issue 12): the compiled step gives the reference step's commands.

Both controllers are built from the same scenario and stepped in lock step on the same
configurations (the reference's trajectory) over the whole scenario; their ``qdot`` must
agree to 1e-8 relative, and their stops and reasons exactly. The reference step builds its
problem on objects (tasks, constraints, ``build_qp``); the compiled one on the kernels of
:mod:`qpucm.kernels`. They round differently in the last bits, and the Panda's objective
Hessian has a condition number of ~3e8, which is why the figure is 1e-8 and not 1e-15.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from qpucm.exceptions import ConfigError
from qpucm.scenarios import load_scenario, prepare
from qpucm.sensing import make_sensor

RELATIVE = 1e-8
LEX = "qp.hierarchy=lexicographic"
DAMPER = "qp.ucm_form=damper"


def lockstep(
    name: str, overrides: tuple[str, ...] = (), max_steps: int = 10**6, dt: float = 0.0
) -> tuple[float, int]:
    """(worst relative difference of qdot, steps) over the scenario, the progress watches
    checked to agree (the joint bounds each command reached), and each step's solves and
    their iterations. With a ``sensing:`` section, both controllers see the same measured
    pose (from a third robot, so that the two robots' own caches see the same calls).
    ``dt``: a period set after construction (s)."""
    ref, drive = prepare(load_scenario(name, [*overrides, "qp.engine=reference"]), "qp")
    cmp, _ = prepare(load_scenario(name, [*overrides, "qp.engine=compiled"]), "qp")
    if dt:
        ref.dt = cmp.dt = dt
    sc = load_scenario(name, list(overrides))
    eye, _ = prepare(sc, "qp")
    sensor = make_sensor(sc.sensing, sc.dt, sc.seed)
    assert cmp.engine == "compiled" and ref.engine == "reference"
    q, worst, steps = drive.q.copy(), 0.0, 0
    for k in range(max_steps):
        seen = sensor(k, eye.robot.forward(q)) if sensor is not None else None
        a, b = ref.step(q, seen), cmp.step(q, seen)
        assert (a.stop, a.reason, a.done, a.phase) == (b.stop, b.reason, b.done, b.phase), k
        assert [m.constraint for m in a.breaches] == [m.constraint for m in b.breaches], k
        assert (a.solves, a.iterations_total) == (b.solves, b.iterations_total), k
        scale = max(float(np.abs(a.qdot).max()), 1e-12)
        worst = max(worst, float(np.abs(a.qdot - b.qdot).max()) / scale)
        steps += 1
        if a.done or a.stop:
            break
        q = drive.command(a.qdot, ref.dt, k).q
    assert ref.progress_summary() == cmp.progress_summary()
    return worst, steps


CASES = [
    ("rcm-helix-6.2", ()),  # ideal robot, straight tool, RCM
    ("ucm-word-6.3", ()),  # ideal robot, curved tool, UCM
    ("rcm-spiral-7.2", ()),  # hexapod, straight tool, RCM
    ("ucm-spiral-straight-7.3", ()),  # hexapod, straight tool, UCM
    ("ucm-spiral-curved-7.3", ()),  # hexapod, curved tool, UCM
    ("rcm-helix-6.2", ("robot=panda",)),  # Panda, straight tool, RCM
    ("ucm-word-6.3", ("robot=panda",)),  # Panda, curved tool, UCM
    ("outside-6.1", ()),  # the approach runs the reference step, then hands over
    # a noisy camera: the rows and the target on the measured pose, the monitor on the truth
    ("ucm-spiral-curved-7.3", ("sensing.noise_position_mm=0.01", "sensing.noise_angle_deg=0.01")),
    # a spiral the hexapod cannot reach: both stop on the stalled progress, at the same step
    ("ucm-spiral-straight-7.3", ("path.r_max_mm=12", "max_time_s=30")),
    # the lexicographic hierarchy: its second level on a second workspace (step_levels)
    ("ucm-word-6.3", (LEX,)),
    ("rcm-spiral-7.2", (LEX,)),
    ("ucm-spiral-curved-7.3", (LEX,)),
    ("rcm-helix-6.2", ("robot=panda", LEX)),
    # UCM's damper form: one row on ||d||, corrected by its norm's mismatch
    ("ucm-word-6.3", (DAMPER,)),
    ("ucm-spiral-curved-7.3", (DAMPER,)),
]


@pytest.mark.slow
@pytest.mark.parametrize(("name", "overrides"), CASES, ids=[f"{n}{''.join(o)}" for n, o in CASES])
def test_compiled_step_equals_the_reference_over_whole_scenarios(name, overrides):
    worst, steps = lockstep(name, overrides)
    assert steps > 100
    assert worst <= RELATIVE, f"{name}: qdot differs by {worst:.3g} relative"


def test_a_period_set_after_construction_is_followed():
    """The simulator sets the controller's period after building it: both steps use it."""
    worst, steps = lockstep("rcm-helix-6.2", ("robot=panda",), max_steps=300, dt=0.005)
    assert steps == 300 and worst <= RELATIVE


def test_a_changed_step_is_caught():
    """The comparison can fail: a compiled step with another regulariser weight differs."""
    ref, drive = prepare(load_scenario("ucm-word-6.3", ["qp.engine=reference"]), "qp")
    cmp, _ = prepare(
        load_scenario("ucm-word-6.3", ["qp.engine=compiled", "qp.eps_twist=2e-4"]), "qp"
    )
    a, b = ref.step(drive.q), cmp.step(drive.q)
    assert float(np.abs(a.qdot - b.qdot).max()) > 1e-6 * float(np.abs(a.qdot).max())


def test_compiled_refuses_what_it_does_not_cover():
    with pytest.raises(ConfigError, match="qp.engine.*ucm_form soc"):
        prepare(load_scenario("ucm-word-6.3", ["qp.engine=compiled", "qp.ucm_form=soc"]), "qp")
    auto, _ = prepare(load_scenario("ucm-word-6.3", ["qp.engine=auto", "qp.ucm_form=soc"]), "qp")
    assert auto.engine == "reference"
    with pytest.raises(ConfigError, match="qp.engine"):
        load_scenario("ucm-word-6.3", ["qp.engine=fast"])


_SCRIPT = """
import sys; sys.path.insert(0, {tests!r})
from test_compiled_step import lockstep
worst, steps = lockstep("ucm-word-6.3", max_steps=700)
print(worst, steps)
"""


def test_the_same_source_runs_as_plain_python():
    """NUMBA_DISABLE_JIT=1: the kernels run as Python and still agree with the reference."""
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    script = _SCRIPT.format(tests=os.path.dirname(__file__))
    out = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=600
    )
    assert out.returncode == 0, out.stderr[-2000:]
    worst, steps = out.stdout.split()
    assert int(steps) == 700 and float(worst) <= RELATIVE
    assert "compiling kernels" not in out.stderr


def test_the_cache_goes_where_qpucm_cache_dir_says(tmp_path):
    """A cold cache compiles with one line on stderr and fills QPUCM_CACHE_DIR (not the
    package folder, which may be read-only); a second process loads it silently."""
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "NUMBA_DISABLE_JIT")}
    env["QPUCM_CACHE_DIR"] = str(tmp_path)
    script = (  # the first call of a kernel: compiled, or loaded from the cache
        "import time; t = time.perf_counter()\n"
        "from qpucm.geometry.tools import ArcTool\n"
        "ArcTool(0.04, 0.02, 1.0).closest_point([0.0, 0.03, 0.0])\n"
        "print(time.perf_counter() - t)\n"
    )
    first = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=600
    )
    assert first.returncode == 0, first.stderr[-2000:]
    assert first.stderr.count("compiling kernels") == 1
    assert any(p.suffix == ".nbi" for p in tmp_path.rglob("*"))
    second = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=600
    )
    assert second.returncode == 0 and "compiling kernels" not in second.stderr
    assert float(second.stdout) < float(first.stdout)


def test_cache_dir_falls_back_to_the_user_cache_when_the_package_is_read_only(
    monkeypatch, tmp_path
):
    from qpucm.kernels import jit

    monkeypatch.setattr(jit.numba.config, "CACHE_DIR", "")
    monkeypatch.setattr(jit.os, "access", lambda path, mode: False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert jit.cache_dir() == os.path.join(str(tmp_path), "numba")


def test_an_approach_only_controller_builds_first_in_a_fresh_process():
    """The dry run that compiles the kernels must type with a controller that has no path
    (its arguments are placeholders), also when it is the first compiled step of a process."""
    script = (
        f"import sys; sys.path.insert(0, {os.path.dirname(__file__)!r})\n"
        "from test_compiled_step import lockstep\n"
        "print(*lockstep('outside-6.1'))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=600
    )
    assert out.returncode == 0, out.stderr[-2000:]
    worst, steps = out.stdout.split()
    assert int(steps) > 100 and float(worst) <= RELATIVE


def test_a_configuration_of_the_wrong_shape_is_a_clear_error():
    """The kernels index q without bounds checks: the step checks its shape first."""
    for name in ("ucm-spiral-curved-7.3", "ucm-word-6.3"):
        ctrl, drive = prepare(load_scenario(name, ["qp.engine=compiled"]), "qp")
        with pytest.raises(ConfigError, match="q"):
            ctrl.step(drive.q[:-1])
        with pytest.raises(ConfigError, match="q"):
            ctrl.step(np.concatenate([drive.q, [0.0]]))
        assert not ctrl.step(drive.q).stop  # and the controller still works


def _linked_functions(kernel, legs_is_none: bool) -> list[str]:
    """The names of the functions in ``kernel``'s compiled code (its own and its callees',
    which numba links in) for the specialisation whose ``legs`` argument is None or not."""
    from numba.core import types

    for sig, cres in kernel.overloads.items():
        if isinstance(sig[4], types.NoneType) == legs_is_none:
            return [f.name for f in cres.library._get_module_for_linking().functions]
    raise AssertionError(f"no specialisation with legs {'None' if legs_is_none else 'given'}")


@pytest.mark.skipif(os.environ.get("NUMBA_DISABLE_JIT") == "1", reason="no compiled code")
def test_only_the_hexapods_step_compiles_the_hexapods_kinematics():
    """The ideal robot's (and the Panda's) step is a specialisation without the hexapod's
    kinematics, which is about 30 % of a first run's compiling; the hexapod's has them."""
    from qpucm.kernels import control_step

    for name in ("ucm-word-6.3", "ucm-spiral-curved-7.3"):
        prepare(load_scenario(name, ["qp.engine=compiled"]), "qp")  # compiles (or loads)
    for kernel, kinematics in (
        (control_step.step, "fk_jacobian"),
        (control_step.correct, "step_motion"),
    ):
        ideal, hexapod = _linked_functions(kernel, True), _linked_functions(kernel, False)
        assert any("control_step" in n for n in ideal)
        assert not any("hexapod_state" in n for n in ideal)
        assert any("hexapod_state" in n and kinematics in n for n in hexapod)
