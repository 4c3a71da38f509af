"""The kernels' stack scratch arrays (qpucm.kernels.stack_arrays): np.empty's shapes and types,
and only for sizes that are constants of the source."""

from __future__ import annotations

import os

import numba
import numpy as np
import pytest

from qpucm.kernels.stack_arrays import CAPACITY, scratch, scratch2, scratch_int

pytestmark = pytest.mark.skipif(
    os.environ.get("NUMBA_DISABLE_JIT") == "1", reason="plain Python: they are np.empty"
)


@numba.njit
def _fill(a, out):  # a callee that writes into its caller's scratch
    for i in range(a.shape[0]):
        out[i] = 2.0 * a[i]


@numba.njit
def _use(a, n):
    x, M, k = scratch(6), scratch2(3, 4), scratch_int(5)
    _fill(a, x)
    for i in range(3):
        for j in range(4):
            M[i, j] = 10.0 * i + j
    for i in range(5):
        k[i] = i * i
    part = scratch(CAPACITY)[:n]
    for i in range(n):
        part[i] = x[i] + 1.0
    return x.copy(), M.copy(), k.copy(), part.copy(), M.strides, part.shape[0]


def test_scratch_arrays_are_np_empty_of_their_shape():
    x, M, k, part, strides, n = _use(np.arange(6.0), 4)
    assert x.tolist() == [0.0, 2.0, 4.0, 6.0, 8.0, 10.0]
    assert M.shape == (3, 4) and strides == (32, 8) and M[2, 3] == 23.0
    assert k.dtype == np.int64 and k.tolist() == [0, 1, 4, 9, 16]
    assert n == 4 and part.tolist() == [1.0, 3.0, 5.0, 7.0]


def test_a_size_known_only_at_run_time_is_a_typing_error():
    @numba.njit
    def bad(n):
        return scratch(n)[0]

    with pytest.raises(numba.core.errors.TypingError):
        bad(3)
