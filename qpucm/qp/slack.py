"""Slack variables for the hard rows (``on_infeasible: slack``): each equality row ``a x = b``
becomes ``a x - s = b`` and each inequality ``g x <= h`` becomes ``g x - s <= h`` with
``s >= 0``, every slack priced at ``w s^2``."""

from __future__ import annotations

import numpy as np

from qpucm.geometry.se3 import Array


def with_slack(
    P: Array,
    c: Array,
    A: Array | None,
    G: Array | None,
    lb: Array | None,
    ub: Array | None,
    nx: int,
    n_eq: int,
    n_in: int,
    w: float,
) -> tuple[Array, Array, Array | None, Array | None, Array | None, Array | None]:
    ns = n_eq + n_in
    P = np.block([[P, np.zeros((nx, ns))], [np.zeros((ns, nx)), w * np.eye(ns)]])
    c = np.concatenate([c, np.zeros(ns)])
    if A is not None:
        S = np.zeros((A.shape[0], ns))
        S[:n_eq, :n_eq] = -np.eye(n_eq)
        A = np.hstack([A, S])
    if G is not None:
        S = np.zeros((G.shape[0], ns))
        S[:, n_eq:] = -np.eye(n_in)
        G = np.hstack([G, S])
    lo = np.concatenate([np.full(n_eq, -np.inf), np.zeros(n_in)])
    lb = np.concatenate([np.full(nx, -np.inf) if lb is None else lb, lo])
    ub = np.concatenate([np.full(nx, np.inf) if ub is None else ub, np.full(ns, np.inf)])
    return P, c, A, G, lb, ub
