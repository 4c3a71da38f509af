"""Small dense linear algebra in loops, for the kernels: LAPACK's calls cost more than the
work on a 6 x 6 or 6 x 7 matrix (an SVD through numba's LAPACK binding, say).

The products of the QP's rows and objective (:func:`mat_mul`, :func:`mat_vec`,
:func:`gram_into`) are loops too, and the reference objects take the same products through
:func:`dot` and :func:`gram`, so that both engines compute the same floats (exactly (==),
``tests/test_linalg_products.py``). numba's ``@`` calls BLAS, whose sums (fused
multiply-adds, in its own order) differ from a loop's in the last bits, and costs more in
the step (the hexapod's compiled step was slower with these products in BLAS, in alternating
runs: CHANGELOG.md). Each output is one sum in index order, without fused multiply-adds
(numba does not contract ``a * b + c`` without ``fastmath``), so the compiled loops, the
same loops as plain Python (``NUMBA_DISABLE_JIT=1``) and :func:`dot` give the same
floats."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from qpucm.kernels.jit import inline, njit

#: One-sided Jacobi stops when every pair of columns is orthogonal to this (cosine).
JACOBI_TOL = 1e-15
JACOBI_SWEEPS = 30


@njit
def singular_range(A) -> tuple[float, float]:
    """``(sigma_max, sigma_min)`` of A (m, n) over its min(m, n) singular values, by
    one-sided Jacobi (Hestenes): the columns of a copy of A (of A^T when n > m) are rotated
    until orthogonal; the singular values are their norms, to high relative accuracy."""
    U = A.copy() if A.shape[1] <= A.shape[0] else A.T.copy()
    rows, cols = U.shape
    for _ in range(JACOBI_SWEEPS):
        worst = 0.0
        for p in range(cols - 1):
            for q in range(p + 1, cols):
                alpha = beta = gamma = 0.0
                for i in range(rows):
                    alpha += U[i, p] * U[i, p]
                    beta += U[i, q] * U[i, q]
                    gamma += U[i, p] * U[i, q]
                if alpha == 0.0 or beta == 0.0 or gamma == 0.0:
                    continue
                cosine = abs(gamma) / math.sqrt(alpha * beta)
                if cosine <= JACOBI_TOL:
                    continue
                worst = max(worst, cosine)
                zeta = (beta - alpha) / (2.0 * gamma)
                t = (1.0 if zeta >= 0.0 else -1.0) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                c = 1.0 / math.sqrt(1.0 + t * t)
                s = c * t
                for i in range(rows):
                    up, uq = U[i, p], U[i, q]
                    U[i, p] = c * up - s * uq
                    U[i, q] = s * up + c * uq
        if worst <= JACOBI_TOL:
            break
    big, small = 0.0, np.inf
    for j in range(cols):
        n2 = 0.0
        for i in range(rows):
            n2 += U[i, j] * U[i, j]
        sigma = math.sqrt(n2)
        big, small = max(big, sigma), min(small, sigma)
    return big, small


@inline
def mat_mul(A, B, out) -> None:
    """``out = A @ B`` (A (m, k), B (k, n), out (m, n)), each entry summed over k in order;
    ``out`` aliases neither."""
    for i in range(A.shape[0]):
        for j in range(B.shape[1]):
            s = 0.0
            for k in range(A.shape[1]):
                s += A[i, k] * B[k, j]
            out[i, j] = s


@inline
def mat_vec(A, x, out) -> None:
    """``out = A @ x`` (A (m, n), x (n,), out (m,)), each entry summed over n in order;
    ``out`` does not alias ``x``."""
    for i in range(A.shape[0]):
        s = 0.0
        for j in range(A.shape[1]):
            s += A[i, j] * x[j]
        out[i] = s


@inline
def gram_into(A, out) -> None:
    """``out = A' A`` (A (m, n), out (n, n)), each entry summed over m in order; the
    product of two floats does not depend on their order, so ``out`` is exactly
    symmetric."""
    n = A.shape[1]
    for i in range(n):
        for j in range(i, n):
            s = 0.0
            for r in range(A.shape[0]):
                s += A[r, i] * A[r, j]
            out[i, j] = s
            out[j, i] = s


@njit
def _mat_mul(A, B):
    out = np.empty((A.shape[0], B.shape[1]))
    mat_mul(A, B, out)
    return out


@njit
def _mat_vec(A, x):
    out = np.empty(A.shape[0])
    mat_vec(A, x, out)
    return out


@njit
def _gram(A):
    out = np.empty((A.shape[1], A.shape[1]))
    gram_into(A, out)
    return out


def kernel_array(a: Any) -> Any:
    """``a`` as the kernels take it from Python: float64, C order, writable (copied only when
    it is not): a read-only array is another numba type, which compiles the kernel again."""
    if type(a) is np.ndarray and a.dtype == _F64:
        flags = a.flags
        if flags.c_contiguous and flags.writeable:  # the common case, without np.require's cost
            return a
    return np.require(a, dtype=np.float64, requirements=["C", "W"])


_F64 = np.dtype(np.float64)


def dot(A: Any, B: Any) -> Any:
    """``A @ B`` for the reference objects, with the kernels' loops (:func:`mat_mul` when
    B is 2-D, :func:`mat_vec` when 1-D): A (m, k), B (k, n) or (k,); a new float64 array."""
    a, b = kernel_array(A), kernel_array(B)
    if a.ndim != 2 or b.ndim not in (1, 2) or a.shape[1] != b.shape[0]:
        raise ValueError(f"dot: shapes {a.shape} and {b.shape} do not multiply")
    return _mat_mul(a, b) if b.ndim == 2 else _mat_vec(a, b)


def gram(A: Any) -> Any:
    """``A' A`` (n, n) of A (m, n), with the kernels' loops (:func:`gram_into`)."""
    a = kernel_array(A)
    if a.ndim != 2:
        raise ValueError(f"gram: expected a 2-D array, got shape {a.shape}")
    return _gram(a)
