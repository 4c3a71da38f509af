"""The paper's UCM virtual spring stiffness alpha_obs (eq. 43, corrected)."""

from __future__ import annotations

import math


def spring_stiffness(lateral: float, d_min: float, d_max: float, steepness: float = 10.0) -> float:
    """Stiffness alpha_obs in [0, 1] of the virtual spring at lateral distance ``lateral`` (m).

    As printed, eq. 43 *decreases* with ||d_rcm|| and is centred on sigma_min (notes item 3).
    qpucm uses the rising, continuous logistic the text and Fig. 10(b) describe:
    0 up to d_min, then ``(sig(x) - sig(0)) / (sig(1) - sig(0))`` with
    ``x = (lateral - d_min) / (d_max - d_min)`` and ``sig(x) = 1 / (1 + exp(-k (x - 1/2)))``,
    ``k = steepness`` (the paper's sigma_step, per unit of the band), and 1 from d_max on.
    It is continuous at d_min (0) and at d_max (1).
    """
    if lateral <= d_min:
        return 0.0
    if lateral >= d_max:
        return 1.0
    x = (lateral - d_min) / (d_max - d_min)
    lo = 1.0 / (1.0 + math.exp(0.5 * steepness))
    hi = 1.0 / (1.0 + math.exp(-0.5 * steepness))
    return (1.0 / (1.0 + math.exp(-steepness * (x - 0.5))) - lo) / (hi - lo)
