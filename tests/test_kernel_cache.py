"""The kernels' numba caches go stale with any kernel file, not only the function's own."""

from __future__ import annotations

import shutil
from pathlib import Path

import numba
import pytest

from qpucm.kernels import fused, hexapod_state, jit, probe

pytestmark = pytest.mark.skipif(not jit.JIT_ENABLED, reason="NUMBA_DISABLE_JIT=1: no caches")


def test_every_kernel_cache_is_stamped_with_the_sources_digest():
    assert jit.SOURCES_STAMPED
    for kernel in (fused.step, hexapod_state.fk_jacobian, probe.measure):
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
