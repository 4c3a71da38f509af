"""The small products both engines share (:mod:`qpucm.kernels.linalg`): numpy's values to
rounding, and each entry one sum in index order, so that the kernels' loops and the
objects' calls give the same floats."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from qpucm.kernels import linalg

SHAPES = [(2, 3, 6), (3, 6, 7), (6, 6, 6), (8, 2, 6), (1, 1, 1)]


def in_order(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A @ B`` in plain Python: each entry summed over k in order, from 0.0."""
    out = np.empty((A.shape[0], B.shape[1]))
    for i in range(A.shape[0]):
        for j in range(B.shape[1]):
            s = 0.0
            for k in range(A.shape[1]):
                s += float(A[i, k]) * float(B[k, j])
            out[i, j] = s
    return out


@numba.njit
def _kernel_products(A, B, x):  # the inline helpers, as a kernel calls them
    prod, vec = np.empty((A.shape[0], B.shape[1])), np.empty(A.shape[0])
    gram = np.empty((B.shape[1], B.shape[1]))
    linalg.mat_mul(A, B, prod)
    linalg.mat_vec(A, x, vec)
    linalg.gram_into(B, gram)
    return prod, vec, gram


@pytest.mark.parametrize(("m", "k", "n"), SHAPES)
def test_products_are_numpys_to_rounding(m: int, k: int, n: int) -> None:
    rng = np.random.default_rng(m * 100 + k * 10 + n)
    A, B, x = rng.standard_normal((m, k)), rng.standard_normal((k, n)), rng.standard_normal(k)
    np.testing.assert_allclose(linalg.dot(A, B), A @ B, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(linalg.dot(A, x), A @ x, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(linalg.gram(B), B.T @ B, rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize(("m", "k", "n"), SHAPES)
def test_kernels_objects_and_python_sum_alike(m: int, k: int, n: int) -> None:
    """The property the lock-step test rests on: one sum in order, bit for bit."""
    rng = np.random.default_rng(7 + m + k + n)
    A, B, x = rng.standard_normal((m, k)), rng.standard_normal((k, n)), rng.standard_normal(k)
    prod, vec, gram = _kernel_products(A, B, x)
    expected = in_order(A, B)
    np.testing.assert_array_equal(prod, expected)
    np.testing.assert_array_equal(linalg.dot(A, B), expected)
    np.testing.assert_array_equal(vec, in_order(A, x[:, None])[:, 0])
    np.testing.assert_array_equal(linalg.dot(A, x), vec)
    np.testing.assert_array_equal(gram, in_order(B.T, B))
    np.testing.assert_array_equal(linalg.gram(B), gram)
    np.testing.assert_array_equal(gram, gram.T)


def test_any_layout_and_dtype_is_taken_as_float64() -> None:
    A = np.arange(12).reshape(4, 3)  # integers, then a transposed view (Fortran order)
    got = linalg.dot(A.T, A)
    assert got.dtype == np.float64
    np.testing.assert_array_equal(got, (A.T @ A).astype(float))
    np.testing.assert_array_equal(linalg.gram(A), got)


def test_shapes_that_do_not_multiply_are_refused() -> None:
    with pytest.raises(ValueError, match=r"shapes \(2, 3\) and \(2,\)"):
        linalg.dot(np.ones((2, 3)), np.ones(2))
    with pytest.raises(ValueError, match="2-D"):
        linalg.gram(np.ones(3))
