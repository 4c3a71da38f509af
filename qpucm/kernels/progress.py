"""The progress watch's counts in one float64 vector, and its update: the same kernel for
the Python watch (:class:`qpucm.controllers.progress.ProgressWatch`) and for the compiled
step, which updates it in its kernel call (a Python update was a visible share of the
hexapod's compiled step).

``state`` (:func:`state_size`) holds, at the offsets below::

    RUN_STEPS    steps counted over the whole inside phase
    BEST, SINCE  the best progress s (m) and when it was reached (s)
    STALL_STEPS  steps since then
    RUN_NEXT, STALL_NEXT   the next first-seen rank of each count
    EPS, NO_PROGRESS_S     progress counts past BEST + EPS (m); the stall allowed (s)
    then, for each joint-bound code ``4 j + c`` (:func:`qpucm.kernels.inside_qp.limiter_codes`),
    four blocks of ``n_codes``: the steps that reached it over the phase, its rank there
    (-1: not seen), the same two since the last progress.

A rank orders the codes as they were first seen (step by step, and in a step's order), so
that equal counts are reported in that order, as a ``Counter`` of the steps' sets did.
"""

from __future__ import annotations

import numpy as np

from qpucm.kernels.jit import inline, njit

RUN_STEPS, BEST, SINCE, STALL_STEPS, RUN_NEXT, STALL_NEXT, EPS, NO_PROGRESS_S = range(8)
HEAD = 8


def state_size(n_codes: int) -> int:
    """The length of ``state`` for codes ``0 .. n_codes - 1``."""
    return HEAD + 4 * n_codes


def n_codes(state: np.ndarray) -> int:
    """The number of codes that ``state`` counts."""
    return (state.shape[0] - HEAD) // 4


_n_codes = inline(n_codes)  # the same, inside the kernels


def blocks(state: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Views of (phase counts, phase ranks, stall counts, stall ranks), each (n_codes,)."""
    n = n_codes(state)
    at = [HEAD + i * n for i in range(5)]
    return tuple(state[at[i] : at[i + 1]] for i in range(4))  # type: ignore[return-value]


@inline
def _clear(state: np.ndarray, block: int) -> None:
    """Empty the counts at ``block`` (0: the phase's, 2: the stall's) and their ranks."""
    n = _n_codes(state)
    for i in range(n):
        state[HEAD + block * n + i] = 0.0
        state[HEAD + (block + 1) * n + i] = -1.0


@njit
def reset(state: np.ndarray, eps: float, no_progress_s: float) -> None:
    """Empty counts (in place: the compiled step holds the vector)."""
    state[:] = 0.0
    state[EPS], state[NO_PROGRESS_S] = eps, no_progress_s
    _clear(state, 0)
    _clear(state, 2)


@njit
def _count(state: np.ndarray, block: int, next_at: int, code: int) -> None:
    n = _n_codes(state)
    counts, ranks = HEAD + block * n, HEAD + (block + 1) * n
    if state[ranks + code] < 0.0:
        state[ranks + code] = state[next_at]
        state[next_at] += 1.0
    state[counts + code] += 1.0


@njit
def update(state: np.ndarray, s: float, t: float, codes: np.ndarray, n: int) -> bool:
    """Count a step at progress ``s`` (m) and time ``t`` (s) whose command reached the
    bounds ``codes[:n]`` (int64); True when ``s`` has not progressed for the allowed stall
    (:meth:`qpucm.controllers.progress.ProgressWatch.update` says why)."""
    state[RUN_STEPS] += 1.0
    for i in range(n):
        _count(state, 0, RUN_NEXT, codes[i])
    if s > state[BEST] + state[EPS]:
        state[BEST], state[SINCE] = s, t
        if state[STALL_STEPS] != 0.0:
            _clear(state, 2)
            state[STALL_NEXT] = 0.0
            state[STALL_STEPS] = 0.0
        return False
    for i in range(n):
        _count(state, 2, STALL_NEXT, codes[i])
    state[STALL_STEPS] += 1.0
    return not (t - state[SINCE] < state[NO_PROGRESS_S])
