"""The joint problem's residual (:func:`qpucm.kernels.joint_qp.residual`), which takes each
block's rows over that block's columns alone: exactly (==) the dense residual
(:func:`qpucm.kernels.inside_qp.residual`) of the same problem, whose other columns hold
zeros, over random block-diagonal problems with pair rows, boxes and open lower bounds."""

from __future__ import annotations

import numpy as np
import pytest

from qpucm.kernels import inside_qp as kq
from qpucm.kernels import joint_qp as kjoint


def _joint_problem(rng: np.random.Generator, widths: list[int], heights: list[int], pairs: int,
                   box: bool) -> tuple:  # fmt: skip
    """A problem of blocks on the diagonal (``widths`` columns, ``heights`` rows each), then
    ``pairs`` full rows: A, upper, lower (the box first when ``box``), x, cols, rows, at."""
    n, m = sum(widths), sum(heights)
    A = np.zeros((m + pairs, n))
    cols = np.cumsum([0, *widths[:-1]]).astype(np.int64)
    rows = np.cumsum([0, *heights[:-1]]).astype(np.int64)
    for c0, r0, w, h in zip(cols, rows, widths, heights, strict=True):
        A[r0 : r0 + h, c0 : c0 + w] = rng.normal(size=(h, w))
    A[m:] = rng.normal(size=(pairs, n))
    nb = n if box else 0
    x = rng.normal(size=n) * 10.0 ** rng.uniform(-3, 1)
    value = np.concatenate([x[:nb], A @ x])
    over = np.where(rng.random((2, value.shape[0])) < 0.03, -1.0, 1.0)  # a few rows violated
    upper = value + over[0] * rng.uniform(0.0, 0.1, size=value.shape)
    lower = value - over[1] * rng.uniform(0.0, 0.1, size=value.shape)
    lower[rng.random(lower.shape) < 0.4] = -np.inf  # open rows, skipped on that side
    return A, upper, lower, nb, x, cols, rows, m


def _random(seed: int) -> tuple:
    rng = np.random.default_rng(seed)
    k = int(rng.integers(1, 4))
    widths = [int(w) for w in rng.integers(1, 8, size=k)]
    heights = [int(h) for h in rng.integers(0, 30, size=k)]
    return _joint_problem(rng, widths, heights, int(rng.integers(0, 4)), bool(rng.integers(0, 2)))


def test_the_joint_residual_is_the_dense_residual_exactly() -> None:
    dense = []
    for seed in range(200):
        A, upper, lower, nb, x, cols, rows, at = _random(seed)
        want = kq.residual(A, upper, lower, nb, x)
        assert kjoint.residual(A, upper, lower, nb, x, cols, rows, at) == want, seed
        dense.append(want)
    assert 20 < sum(d > 0.0 for d in dense) < 180  # violated problems and satisfied ones


def test_a_violated_row_of_each_kind_is_seen() -> None:
    """A block row, a pair row and a box row, each violated alone, give that violation."""
    rng = np.random.default_rng(7)
    A, upper, lower, nb, x, cols, rows, at = _joint_problem(rng, [3, 4], [5, 6], 2, True)
    upper[:], lower[:] = np.inf, -np.inf
    for row, by in ((nb + 7, 0.25), (nb + at + 1, 0.5), (2, 0.125)):
        up = upper.copy()
        up[row] = (x[row] if row < nb else (A @ x)[row - nb]) - by
        got = kjoint.residual(A, up, lower, nb, x, cols, rows, at)
        assert got == pytest.approx(by, rel=1e-12)


def test_a_non_finite_x_gives_inf_as_the_dense_residual() -> None:
    rng = np.random.default_rng(3)
    A, upper, lower, nb, x, cols, rows, at = _joint_problem(rng, [2, 5], [4, 3], 1, False)
    for bad in (np.nan, np.inf):
        x[3] = bad
        assert kjoint.residual(A, upper, lower, nb, x, cols, rows, at) == np.inf
        assert kq.residual(A, upper, lower, nb, x) == np.inf
