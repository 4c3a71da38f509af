"""The kernels' numba caches go stale with any kernel file, not only the function's own."""

from __future__ import annotations

import importlib
import pkgutil
import shutil
from pathlib import Path
from typing import Any

import numba
import numpy as np
import pytest
from numba.core import types
from numba.core.registry import CPUDispatcher

from qpucm.kernels import control_step, ground_truth, hexapod_state, jit
from qpucm.report.timing import scenario_for_steps
from qpucm.scenarios import load_scenario, run_scenario

pytestmark = pytest.mark.skipif(not jit.JIT_ENABLED, reason="NUMBA_DISABLE_JIT=1: no caches")


def test_every_kernel_cache_is_stamped_with_the_sources_digest():
    assert jit.SOURCES_STAMPED
    for kernel in (control_step.step, hexapod_state.fk_jacobian, ground_truth.measure):
        locator = kernel._cache._impl._locator
        assert type(locator).__name__.startswith("Qpucm")
        assert locator.get_source_stamp() == jit.SOURCES_DIGEST


def test_other_functions_keep_numbas_own_stamp():
    @numba.njit(cache=True)
    def not_ours(x: float) -> float:
        return x + 1.0

    assert not type(not_ours._cache._impl._locator).__name__.startswith("Qpucm")


def test_the_digest_follows_any_file_of_the_folder(tmp_path: Path):
    copy = tmp_path / "kernels"
    shutil.copytree(jit.KERNELS_DIR, copy, ignore=shutil.ignore_patterns("__pycache__"))
    assert jit.sources_digest(copy) == jit.SOURCES_DIGEST
    callee = copy / "linalg.py"
    callee.write_text(callee.read_text() + "\n# a callee edited\n")
    assert jit.sources_digest(copy) != jit.SOURCES_DIGEST


def test_a_kernel_compiles_once_per_argument_type_not_per_constant():
    """Called from compiled code with constants, a kernel is typed by their types: one
    specialisation (numba would compile one per literal: 3 here)."""

    @numba.njit
    def scaled(x: float, k: int) -> float:
        return x * k

    callee = jit.njit(scaled.py_func)

    @numba.njit
    def caller(x: float) -> float:
        return callee(x, 2) + callee(x, 3) + callee(x, np.int64(4))

    assert caller(1.5) == 13.5
    assert [tuple(map(str, s)) for s in callee.signatures] == [("float64", "int64")]


def _kernels() -> list[tuple[str, Any]]:
    found = []
    for info in pkgutil.iter_modules([str(jit.KERNELS_DIR)]):
        module = importlib.import_module(f"qpucm.kernels.{info.name}")
        for name, value in vars(module).items():
            if isinstance(value, CPUDispatcher) and value.__module__ == module.__name__:
                found.append((f"{info.name}.{name}", value))
    return found


def test_compiled_runs_compile_each_kernel_once():
    """A compiled run of each kernel robot (the ideal one and the hexapod with its curved
    tool) compiles at most one specialisation of each control-step kernel and of the tool's
    geometry (none when a caller came from the cache) per robot family and hierarchy (the
    step and its correction have one without the hexapod's kinematics, ``legs`` None, and the
    step and its solves one without the lexicographic levels, ``two`` None): the probe, the
    tools and the step hand them writable arrays (a read-only array is another numba type),
    and no kernel is specialised on a constant. It bites when the kernels compile in this
    process, as in CI's fresh clone; the toy kernel above bites always."""
    for name in ("ucm-word-6.3", "ucm-spiral-curved-7.3"):
        for engine in ("compiled", "reference"):  # the reference objects call kernels too
            run_scenario(scenario_for_steps(name, (f"qp.engine={engine}",), 5), "qp", "daqp")
    kernels = dict(_kernels())
    for name in ("control_step.post", "ground_truth.measure", "geometry.snapshot",
                 "geometry.closest_point", "inside_qp.path_jacobian",
                 "inside_qp.regulariser_hessian", "inside_qp.stroke_bounds"):  # fmt: skip
        assert len(kernels[name].signatures) <= 1, (name, kernels[name].signatures)
    # one per type of the optional arguments (a lexicographic run in this process before
    # adds its own): legs (None, or the hexapod's), the second level (None: weighted)
    for name, optional in (("control_step.step", (4, 22)), ("control_step.correct", (4,)),
                           ("control_step.group", (13,))):  # fmt: skip
        keys = [tuple(type(s[i]) for i in optional) for s in kernels[name].signatures]
        assert len(keys) == len(set(keys)), (name, kernels[name].signatures)
    assert len(kernels["control_step.step"].signatures) >= 2
    literal = [(n, s) for n, k in kernels.items() for s in k.signatures
               if any(isinstance(a, types.Literal) for a in s)]  # fmt: skip
    assert literal == []


def test_the_kernels_get_the_tools_parameters_writable():
    """The public parameter vector stays read-only; the kernels get its writable base."""
    tool = load_scenario("ucm-spiral-curved-7.3").tool
    public = tool.kernel_params  # type: ignore[attr-defined]
    assert not public.flags.writeable and public.base is tool._kernel_array  # type: ignore[attr-defined]
    assert tool._kernel_array.flags.writeable  # type: ignore[attr-defined]
