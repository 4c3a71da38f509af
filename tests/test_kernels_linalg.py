"""The loop linear algebra of :mod:`qpucm.kernels.linalg` against numpy's LAPACK."""

from __future__ import annotations

import numpy as np
import pytest

from qpucm.constraints.monitor import SINGULAR_RCOND, jacobian_problem
from qpucm.kernels.inside_qp import jacobian_ok
from qpucm.kernels.linalg import singular_range


@pytest.mark.parametrize("shape", [(6, 6), (6, 7), (7, 6), (3, 9)])
def test_singular_range_matches_lapack(shape: tuple[int, int]) -> None:
    rng = np.random.default_rng(5)
    m, n = shape
    r = min(m, n)
    for k in range(200):
        U, _ = np.linalg.qr(rng.standard_normal((m, r)))
        V, _ = np.linalg.qr(rng.standard_normal((n, r)))
        sigma = np.logspace(0, -(k % 9), r) * rng.uniform(0.1, 10.0)
        A = (U * sigma) @ V.T
        sv = np.linalg.svd(A, compute_uv=False)
        big, small = singular_range(A)
        cond = sv[0] / sv[-1]  # both lose ~cond * eps of sigma_min to rounding
        assert big == pytest.approx(sv[0], rel=1e-13)
        assert small == pytest.approx(sv[-1], rel=max(1e-12, 1e-14 * cond))


def test_jacobian_ok_agrees_with_the_monitor() -> None:
    """The kernel's verdicts are the reference monitor's: usable, not finite, singular."""
    rng = np.random.default_rng(8)
    for _ in range(100):
        J = rng.standard_normal((6, 7))
        assert jacobian_ok(J, SINGULAR_RCOND) == 0 and jacobian_problem(J) == ""
    J[:, :] = rng.standard_normal((6, 1)) @ rng.standard_normal((1, 7))  # rank 1
    assert jacobian_ok(J, SINGULAR_RCOND) == 2 and "singular" in jacobian_problem(J)
    J[2, 3] = np.nan
    assert jacobian_ok(J, SINGULAR_RCOND) == 1 and "not finite" in jacobian_problem(J)
    assert jacobian_ok(np.zeros((6, 7)), SINGULAR_RCOND) == 2
