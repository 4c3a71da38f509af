"""Small dense linear algebra in loops, for the kernels: LAPACK's calls cost more than the
work on a 6 x 6 or 6 x 7 matrix (an SVD through numba's LAPACK binding: about 15 us)."""

from __future__ import annotations

import math

import numpy as np

from qpucm.kernels.jit import njit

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
