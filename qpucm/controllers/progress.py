"""Progress along the path: a run that cannot progress stops and says what limits it."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np

from qpucm.constraints.limits import Limiter, code_of, limiter
from qpucm.exceptions import ConfigError
from qpucm.kernels import progress as kp

#: Progress counts when ``s`` grows by this fraction of the travel expected in the window.
PROGRESS_FRACTION = 0.01


class ProgressWatch:
    """Watches the path progress ``s`` of the inside phase (from its start: an approach
    before it does not count, :meth:`restart`).

    Its counts live in one vector, ``state`` (:mod:`qpucm.kernels.progress`), which the
    compiled step updates in its kernel call; a reset empties it in place.

    Args:
        no_progress_s: how long ``s`` may stay put before the run is stopped, s.
        v_tis: the tip speed, m/s (progress counts when ``s`` grows by 1 % of
            ``v_tis * no_progress_s``).
        path_length: the path's length, m (for messages).
        joints: the robot's joints (the limiters it can count are theirs).
    """

    def __init__(
        self, no_progress_s: float, v_tis: float, path_length: float, joints: int = 16
    ) -> None:
        self.no_progress_s = no_progress_s
        self.eps = PROGRESS_FRACTION * v_tis * no_progress_s
        self.path_length = path_length
        self.joints = joints
        self.state = np.zeros(kp.state_size(4 * joints))
        self._codes = np.zeros(4 * joints, dtype=np.int64)
        self.reset()

    def reset(self) -> None:
        """Empty the counts (in place), the clock at 0 s."""
        kp.reset(self.state, self.eps, self.no_progress_s)

    def restart(self, t: float) -> None:
        """Watch afresh from time ``t`` (s, the run's clock): empty the counts and count the
        stall from ``t``, not from 0. The controllers call it when the inside phase begins,
        so that the approach of an outside start does not count against the path's progress
        (in place: the compiled step holds the vector)."""
        self.reset()
        self.state[kp.SINCE] = float(t)

    def update(
        self,
        s: float,
        t: float,
        limiters: Sequence[Limiter],
        margins: Mapping[str, float] | None = None,
        active: Callable[[Mapping[str, float]], Sequence[str]] | None = None,
    ) -> str:
        """Record the progress ``s`` (m) at time ``t`` (s) and the joint bounds that limited
        this step's command; returns ``""`` or the reason to stop. At a stall, ``active``
        (e.g. :meth:`~qpucm.controllers.margins.MarginKeys.active`) names the constraints
        that hold the tool from the step's ``margins`` (``{name: margin}``, SI)."""
        codes = self._codes
        for i, lim in enumerate(limiters):
            if not 0 <= lim.joint < self.joints:
                raise ConfigError(
                    "limiters", f"{lim} is not one of the watch's {self.joints} joints"
                )
            codes[i] = code_of(lim)
        stalled = kp.update(self.state, s, t, codes, len(limiters))
        if not stalled:
            return ""
        held = active(margins) if active is not None and margins is not None else ()
        return self.reason(s, t, held)

    def reason(self, s: float, t: float, active: Sequence[str] = ()) -> str:
        """Why a run stalled at progress ``s`` (m) and time ``t`` (s) stops; ``active``: the
        constraints that held the tool when it stopped (``organ (margin 0.0010 mm)``), named
        first: a path blocked by a constraint is not a path out of reach."""
        _, _, counts, ranks = kp.blocks(self.state)
        since = float(self.state[kp.SINCE])
        steps = int(self.state[kp.STALL_STEPS])
        limited = self._limited_by(counts, ranks, steps, blocked=bool(active))
        held = f"held by the constraint{'s' if len(active) > 1 else ''} {', '.join(active)}; "
        return f"no progress for {t - since:.1f} s at {self.where(s)}; " + (
            held + limited if active else limited
        )

    def where(self, s: float) -> str:
        """``s = 0.130 mm of 52.400 mm (0.2 %)``."""
        pct = 100.0 * s / self.path_length if self.path_length > 0 else 0.0
        return f"s = {1e3 * s:.3f} mm of {1e3 * self.path_length:.3f} mm ({pct:.1f} %)"

    def summary(self) -> str:
        """What limited the commands over the whole inside phase, for a time-limit reason."""
        counts, ranks, _, _ = kp.blocks(self.state)
        return self._limited_by(counts, ranks, int(self.state[kp.RUN_STEPS]))

    @staticmethod
    def _limited_by(
        counts: np.ndarray, ranks: np.ndarray, steps: int, blocked: bool = False
    ) -> str:
        """The two limiters that most steps reached (equal counts: the first seen first);
        ``blocked``: a constraint held the tool (then no limiter is no hint of reach)."""
        seen = sorted(np.flatnonzero(counts), key=lambda c: (-counts[c], ranks[c]))
        if not seen or steps == 0:
            if blocked:
                return "no joint limit was active"
            return "no joint limit was active (the path may be out of the tool's reach)"
        parts = [
            f"{limiter(int(c))} in {100.0 * counts[c] / steps:.0f} % of the steps" for c in seen[:2]
        ]
        return "limited by " + ", then ".join(parts)
