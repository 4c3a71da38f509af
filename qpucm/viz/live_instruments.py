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

import contextlib
import io
import subprocess
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from qpucm.exceptions import ConfigError
from qpucm.viz.instruments import NEAR_FACTOR, MultiScene, SceneFrame, Segment, draw_multi_scene
from qpucm.viz.live import LivePlayer, _bound_replies
from qpucm.viz.meshcat_server import ViewerServerError, start_server, stop_process
from qpucm.viz.scene import SceneParts, Style

if TYPE_CHECKING:
    from qpucm.instruments.run import MultiRun
    from qpucm.scenarios.instruments import MultiScenario


class MultiLiveViewer:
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
        if not max_rate_hz > 0.0:
            raise ConfigError("max_rate_hz", f"must be > 0, got {max_rate_hz!r}")
        self.ms, self.run = ms, run
        self.style = style
        self.period_s = 1.0 / max_rate_hz
        self.zmq_url = zmq_url
        # each instrument drawn with the very robot its drive moves (placed as prepared)
        self.parts = [
            SceneParts.from_scenario(inst.scenario, drive.robot)
            for inst, drive in zip(ms.instruments, run.drives, strict=True)
        ]
        self.scene: MultiScene | None = None  # built when drawn
        self._vis: Any = None
        self._server: subprocess.Popen | None = None  # the meshcat server we started
        self._last_draw = -float("inf")
        self._latest: int | None = None
        self.updates = 0  # calls of update() since construction
        self.draws = 0  # of which redrew the scene
        if open:
            self.start()

    # ---- lifecycle -----------------------------------------------------------------------
    @property
    def is_open(self) -> bool:
        """True when a meshcat visualizer is connected."""
        return self._vis is not None

    @property
    def url(self) -> str | None:
        """The viewer's web address, or None when not open."""
        return None if self._vis is None else str(self._vis.url())

    @property
    def server_process(self) -> Any:
        """The ``subprocess.Popen`` of the meshcat server this viewer started, or None."""
        return self._server if self._vis is not None else None

    def start(self) -> str:
        """Start (or connect to) a meshcat server, draw the scene, and return its URL."""
        if self._vis is None:
            import meshcat

            zmq_url = self.zmq_url
            if zmq_url is None:  # our own server, on the loopback interface only
                self._server, zmq_url, _ = start_server()
            try:
                with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints the URL;
                    vis = meshcat.Visualizer(zmq_url=zmq_url)  # the caller says it
            except BaseException:
                server, self._server = self._server, None
                stop_process(server)
                raise
            _bound_replies(vis.window.zmq_socket)
            self.attach(vis)
        return str(self._vis.url())

    def attach(self, vis: Any) -> None:
        """Draw the scene into ``vis`` (a ``meshcat.Visualizer``, or anything with its node
        interface) and follow the run there; the run's latest state is shown at once."""
        self._vis = vis
        self._draw_or_lose(self._draw_scene)
        if self._latest is not None and self._vis is not None:
            self._draw_or_lose(self._draw, self._latest)

    def _draw_scene(self) -> None:
        n_max = max(loop.n_max for loop in self.run.loops)
        times_s = np.arange(n_max + 1) * self.ms.dt  # every time shown: sizes mesh shells
        pairs = [p.trace.name for p in self.run.pairs]
        self.scene = draw_multi_scene(
            self._vis, self.parts, self.ms.obstacles, self.run.names, pairs, self.style, times_s
        )

    def _draw_or_lose(self, draw: Callable[..., None], *args: Any) -> None:
        """``draw(*args)``; a server that stopped answering closes the viewer and raises
        :class:`~qpucm.viz.meshcat_server.ViewerServerError`."""
        import zmq

        try:
            draw(*args)
        except zmq.ZMQError as err:
            self.close()
            raise ViewerServerError(
                f"the meshcat server stopped answering ({err}); the live view is closed"
            ) from None

    def close(self) -> None:
        """Stop the meshcat server this viewer started (by its own process handle)."""
        vis, self._vis = self._vis, None
        if vis is None:
            return
        proc, self._server = self._server, None
        socket = getattr(getattr(vis, "window", None), "zmq_socket", None)
        if socket is not None:
            with contextlib.suppress(Exception):  # closing must not hide the shutdown
                socket.close(linger=0)
        stop_process(proc)

    def __enter__(self) -> MultiLiveViewer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):  # interpreter shutdown
            self.close()

    # ---- the loop ------------------------------------------------------------------------
    def update(self, k: int) -> None:
        """Show the run after ``k`` steps: obstacles at time ``k * dt`` (s).

        Cheap when no viewer is open, and between redraws of an open one. Raises
        :class:`~qpucm.viz.meshcat_server.ViewerServerError` (and closes the viewer) when
        the server has stopped answering.
        """
        self.updates += 1
        self._latest = k
        if self._vis is None:
            return
        now = time.perf_counter()
        if now - self._last_draw < self.period_s:
            return
        self._last_draw = now
        self._draw_or_lose(self._draw, k)

    def flush(self) -> None:
        """Draw the latest :meth:`update` now, whatever the rate (the end of a run)."""
        if self._vis is None or self._latest is None:
            return
        self._last_draw = time.perf_counter()
        self._draw_or_lose(self._draw, self._latest)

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
