"""Live view of a run of several instruments in meshcat, while it is computed.

::

    from qpucm.instruments.run import MultiRun
    from qpucm.viz.live_instruments import MultiLivePlayer, MultiLiveViewer

    run = MultiRun(ms, "coupled")
    with MultiLiveViewer(ms, run, open=True) as viewer:    # its own server, on 127.0.0.1
        record = run.run(MultiLivePlayer(viewer, ms.dt, speed=1.0))

The scene is :func:`qpucm.viz.instruments.draw_multi_scene`'s: every instrument, the
obstacles and each pair's closest-point segment, all in the world frame, in metres.
:meth:`MultiLiveViewer.update` moves it to the run's current state: each instrument at its
drive's configuration, each obstacle at the step's time, each pair's segment at its last
grading (:attr:`MultiRun.series`; red within twice its clearance). ``qpucm run
<several-instrument scenario> --live [--speed X]`` uses both.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from qpucm.exceptions import ConfigError
from qpucm.viz.instruments import NEAR_FACTOR, MultiScene, SceneFrame, Segment, draw_multi_scene
from qpucm.viz.live import LivePlayer, MeshcatView
from qpucm.viz.scene import SceneParts, Style

if TYPE_CHECKING:
    from qpucm.instruments.run import MultiRun
    from qpucm.scenarios.instruments import MultiScenario


class MultiLiveViewer(MeshcatView):
    """A meshcat view that follows a :class:`~qpucm.instruments.run.MultiRun`.

    Args:
        ms: the scenario (its obstacles and control period ``dt``, s).
        run: the run being computed (its drives' ``q``, its pairs and :attr:`series` are
            read at each update; nothing of it is changed).
        open: start a meshcat server now (else call :meth:`start` later, or never).
        zmq_url: connect to a running meshcat server (``tcp://127.0.0.1:6000``) instead of
            starting one (:mod:`qpucm.viz.meshcat_server`, on 127.0.0.1 only); such a
            server is left running on :meth:`close`.
        max_rate_hz: at most this many redraws a second.
        style: colours and sizes.

    Raises:
        ConfigError: ``max_rate_hz`` not > 0.
    """

    def __init__(
        self,
        ms: MultiScenario,
        run: MultiRun,
        open: bool = False,
        *,
        zmq_url: str | None = None,
        max_rate_hz: float = 30.0,
        style: Style | None = None,
    ) -> None:
        super().__init__(zmq_url, max_rate_hz)
        self.ms, self.run = ms, run
        self.style = style
        # each instrument drawn with the very robot its drive moves (placed as prepared)
        self.parts = [
            SceneParts.from_scenario(inst.scenario, drive.robot)
            for inst, drive in zip(ms.instruments, run.drives, strict=True)
        ]
        self.scene: MultiScene | None = None  # built when drawn
        if open:
            self.start()

    def _draw_scene(self) -> None:
        n_max = max(loop.n_max for loop in self.run.loops)
        times_s = np.arange(n_max + 1) * self.ms.dt  # every time shown: sizes mesh shells
        pairs = [p.trace.name for p in self.run.pairs]
        self.scene = draw_multi_scene(
            self._vis, self.parts, self.ms.obstacles, self.run.names, pairs, self.style, times_s
        )

    # ---- the loop ------------------------------------------------------------------------
    def update(self, k: int) -> None:
        """Show the run after ``k`` steps: obstacles at time ``k * dt`` (s).

        Cheap when no viewer is open, and between redraws of an open one. Raises
        :class:`~qpucm.viz.meshcat_server.ViewerServerError` (and closes the viewer) when
        the server has stopped answering.
        """
        self._offer(k)

    def frame(self, k: int) -> SceneFrame:
        """The scene's moving state after ``k`` steps (the scene must have been drawn)."""
        if self.scene is None:
            raise ConfigError("viewer", "is not open: start() or attach() it first")
        poses, qs = [], []
        for drive in self.run.drives:
            q = np.array(drive.q, float)  # (nq,), a copy: the drive moves on
            poses.append(drive.robot.forward(q))  # world <- R_e
            qs.append(q)
        segments = [self.segment(j) for j in range(len(self.run.pairs))]
        return self.scene.state(poses, qs, k * self.ms.dt, segments)

    def segment(self, j: int) -> Segment | None:
        """Pair ``j``'s closest points at its last grading (None: not graded yet)."""
        graded = self.run.series[j]
        if not graded:
            return None
        distance_m, first_w, second_w = graded[-1]
        near = float(distance_m) < NEAR_FACTOR * float(self.run.pairs[j].trace.clearance_m)
        return Segment(np.asarray(first_w, float), np.asarray(second_w, float), near)

    def _draw(self, k: int) -> None:
        assert self.scene is not None  # drawn by attach(), before any update reaches here
        self.scene.update(self._vis, self.frame(k))
        self.draws += 1


class MultiLivePlayer(LivePlayer):
    """Plays a :class:`~qpucm.instruments.run.MultiRun` in a :class:`MultiLiveViewer`
    while it is computed: an instance is ``MultiRun.run``'s ``progress(step, fraction)``
    callback, paced as :class:`~qpucm.viz.live.LivePlayer` paces one instrument (``speed``
    times real time; 0 does not wait). ``progress`` (e.g. a progress bar) is called first;
    a lost view is said once through ``warn`` and the run goes on.

    Args:
        viewer: an open (or closed: nothing is drawn) :class:`MultiLiveViewer`.
        dt: the control period Te, s. speed: a multiple of real time.
        progress, warn, clock, sleep: as :class:`~qpucm.viz.live.LivePlayer`'s.
    """

    def __init__(
        self,
        viewer: MultiLiveViewer,
        dt: float,
        speed: float = 1.0,
        progress: Callable[[int, float], None] | None = None,
        *,
        warn: Callable[[str], None] | None = None,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        # no drive: the viewer reads every instrument's from the run
        super().__init__(
            cast(Any, viewer), None, dt, speed, progress, warn=warn, clock=clock, sleep=sleep
        )
        self.multi = viewer

    def __call__(self, step: int, fraction: float) -> None:
        if self.progress is not None:
            self.progress(step, fraction)
        self._show(self.multi.update, step)
        if self.speed > 0.0:
            self._pace(step * self.dt / self.speed)

    def finish(self) -> None:
        """Show the last state reached (the rate limit may have skipped it)."""
        self._show(self.multi.flush)
