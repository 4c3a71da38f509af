"""Progress along the path: a run that cannot progress stops and says what limits it."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence

from qpucm.constraints.limits import Limiter

#: Progress counts when ``s`` grows by this fraction of the travel expected in the window.
PROGRESS_FRACTION = 0.01


class ProgressWatch:
    """Watches the path progress ``s`` of the inside phase.

    Args:
        no_progress_s: how long ``s`` may stay put before the run is stopped, s.
        v_tis: the tip speed, m/s (progress counts when ``s`` grows by 1 % of
            ``v_tis * no_progress_s``).
        path_length: the path's length, m (for messages).
    """

    def __init__(self, no_progress_s: float, v_tis: float, path_length: float) -> None:
        self.no_progress_s = no_progress_s
        self.eps = PROGRESS_FRACTION * v_tis * no_progress_s
        self.path_length = path_length
        self.reset()

    def reset(self) -> None:
        self._best = 0.0
        self._since = 0.0  # time of the last progress, s
        # Steps counted by the tuple of limiters they reached (one dict update a step, where
        # counting each limiter cost 1.2 us a step more); _limited_by counts the limiters.
        self._stall: Counter[tuple[Limiter, ...]] = Counter()  # since the last progress
        self._stall_steps = 0
        self._run: Counter[tuple[Limiter, ...]] = Counter()  # the whole inside phase
        self._run_steps = 0

    def update(self, s: float, t: float, limiters: Sequence[Limiter]) -> str:
        """Record the progress ``s`` (m) at time ``t`` (s) and the joint bounds that limited
        this step's command; returns ``""`` or the reason to stop."""
        self._run_steps += 1
        seen = limiters if isinstance(limiters, tuple) else tuple(limiters)
        if seen:
            self._run[seen] += 1
        if s > self._best + self.eps:
            self._best, self._since = s, t
            if self._stall_steps:
                self._stall.clear()
                self._stall_steps = 0
            return ""
        if seen:
            self._stall[seen] += 1
        self._stall_steps += 1
        if t - self._since < self.no_progress_s:
            return ""
        return (
            f"no progress for {t - self._since:.1f} s at {self.where(s)}; "
            f"{self._limited_by(self._stall, self._stall_steps)}"
        )

    def where(self, s: float) -> str:
        """``s = 0.130 mm of 52.400 mm (0.2 %)``."""
        pct = 100.0 * s / self.path_length if self.path_length > 0 else 0.0
        return f"s = {1e3 * s:.3f} mm of {1e3 * self.path_length:.3f} mm ({pct:.1f} %)"

    def summary(self) -> str:
        """What limited the commands over the whole inside phase, for a time-limit reason."""
        return self._limited_by(self._run, self._run_steps)

    @staticmethod
    def _limited_by(sets: Counter[tuple[Limiter, ...]], steps: int) -> str:
        seen: Counter[Limiter] = Counter()
        for limiters, n in sets.items():  # in the order first seen, as the steps came
            for lim in limiters:
                seen[lim] += n
        if not seen or steps == 0:
            return "no joint limit was active (the path may be out of the tool's reach)"
        top = seen.most_common(2)
        parts = [f"{lim} in {100.0 * n / steps:.0f} % of the steps" for lim, n in top]
        return "limited by " + ", then ".join(parts)
