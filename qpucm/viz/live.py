"""Live view of a user's own control loop in meshcat.

::

    from qpucm.viz.live import LiveViewer

    viewer = LiveViewer(scenario, open=True)     # starts a meshcat server, prints its URL
    for k in range(steps):
        rec = ctrl.step(q)
        q = drive.command(rec.qdot, dt).q
        viewer.update(q, rec)                    # or viewer.update(pose)
    viewer.close()                               # stops the server it started

With ``open=False`` (the default) nothing is started and :meth:`LiveViewer.update` only keeps
a reference to its arguments: it costs a fraction of a microsecond, so the call can stay in a
loop that is timed or run in CI. An open viewer redraws at most ``max_rate_hz`` times a second
and skips the other calls just as cheaply. :meth:`LiveViewer.html` writes the latest state as a
self-contained page in either case.

The server a viewer starts (:mod:`qpucm.viz.meshcat_server`) listens on 127.0.0.1 only, both
its ZeroMQ port and its web port. :class:`LivePlayer` plays a simulated run in a viewer while
it is computed, at real time or a multiple of it: ``qpucm run SCENARIO --live [--speed X]``.
"""

from __future__ import annotations

import contextlib
import io
import math
import subprocess
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from qpucm.exceptions import ConfigError
from qpucm.geometry.se3 import Array, Pose
from qpucm.viz.meshcat_server import ViewerServerError, start_server, stop_process
from qpucm.viz.scene import REGIONS, ROOT, Scene, SceneParts, SceneRecorder, Style, region_name

if TYPE_CHECKING:
    from qpucm.robots.base import Robot
    from qpucm.scenarios.model import Scenario

#: Trace points gathered before they are drawn as one more chunk.
TRACE_CHUNK = 24
#: Seconds a drawing command waits for the meshcat server's reply before the view is lost.
REPLY_TIMEOUT_S = 5.0


class MeshcatView:
    """What a live meshcat view does whatever it draws: its server (started on 127.0.0.1, or
    joined at ``zmq_url``), at most ``max_rate_hz`` redraws a second, and a server that stops
    answering closing the view rather than hanging the loop.

    A subclass draws: :meth:`_draw_scene` the whole scene when a visualizer is attached,
    :meth:`_draw` the moving state of the latest :meth:`_offer` (its arguments).

    Raises:
        ConfigError: ``max_rate_hz`` not > 0.
    """

    def __init__(self, zmq_url: str | None, max_rate_hz: float) -> None:
        if not max_rate_hz > 0.0:
            raise ConfigError("max_rate_hz", f"must be > 0, got {max_rate_hz!r}")
        self.period_s = 1.0 / max_rate_hz
        self.zmq_url = zmq_url
        self._vis: Any = None
        self._server: subprocess.Popen | None = None  # the meshcat server we started
        self._last_draw = -float("inf")
        self._latest: tuple[Any, ...] | None = None  # the last update's arguments
        self.updates = 0  # calls of update() since construction
        self.draws = 0  # of which redrew the scene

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
        interface) and follow the loop there; the latest state is shown at once."""
        self._vis = vis
        self._draw_or_lose(self._draw_scene)
        if self._latest is not None and self._vis is not None:
            self._draw_or_lose(self._draw, *self._latest)

    def _draw_or_lose(self, draw: Callable[..., None], *args: Any) -> None:
        """``draw(*args)``; a server that stopped answering closes the viewer and raises
        :class:`~qpucm.viz.meshcat_server.ViewerServerError` (meshcat's request would wait
        for its reply forever)."""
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

    def __enter__(self) -> Any:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):  # interpreter shutdown
            self.close()

    # ---- the loop ------------------------------------------------------------------------
    def _offer(self, *latest: Any) -> None:
        """Keep ``latest`` (the arguments of :meth:`_draw`) and draw it unless no viewer is
        open or the last redraw is more recent than the rate allows: cheap either way."""
        self.updates += 1
        self._latest = latest
        if self._vis is None:
            return
        now = time.perf_counter()
        if now - self._last_draw < self.period_s:
            return
        self._last_draw = now
        self._draw_or_lose(self._draw, *latest)

    def flush(self) -> None:
        """Draw the latest update now, whatever the rate (the end of a run, which the rate
        limit may have skipped)."""
        if self._vis is None or self._latest is None:
            return
        self._last_draw = time.perf_counter()
        self._draw_or_lose(self._draw, *self._latest)

    def _draw_scene(self) -> None:
        raise NotImplementedError

    def _draw(self, *latest: Any) -> None:
        raise NotImplementedError


class LiveViewer(MeshcatView):
    """A meshcat view that follows a loop the user owns.

    Args:
        source: a :class:`~qpucm.scenarios.model.Scenario` or :class:`SceneParts`.
        open: start a meshcat server now (else call :meth:`start` later, or never).
        zmq_url: connect to a running meshcat server (``tcp://127.0.0.1:6000``) instead of
            starting one (:mod:`qpucm.viz.meshcat_server`, listening on 127.0.0.1 only);
            such a server is left running on :meth:`close`.
        robot: the placed robot whose configurations :meth:`update` receives (default: the
            scenario's, placed as :func:`qpucm.scenarios.runner.prepare` places it). It is used
            for ``robot.forward(q)`` and for drawing its bodies.
        max_rate_hz: at most this many redraws a second.
        style: colours and sizes.
        trace: draw the tip's trace.
    """

    def __init__(
        self,
        source: Scenario | SceneParts,
        open: bool = False,
        *,
        zmq_url: str | None = None,
        robot: Robot | None = None,
        max_rate_hz: float = 30.0,
        style: Style | None = None,
        trace: bool = True,
    ) -> None:
        super().__init__(zmq_url, max_rate_hz)
        if isinstance(source, SceneParts):
            parts = (
                source
                if robot is None
                else SceneParts(source.tool, source.incision, source.path, robot)
            )
        else:
            parts = SceneParts.from_scenario(source, robot)
        self.parts = parts
        self.robot = parts.robot
        self.style = style or Style()
        self.trace_enabled = trace
        self._scene: Scene | None = None
        self._region = ""
        self._trace: list[Array] = []
        self._chunks = 0
        if open:
            self.start()

    @property
    def scene(self) -> Scene:
        """The scene (built on first use)."""
        if self._scene is None:
            self._scene = Scene(self.parts, self.style)
        return self._scene

    def _draw_scene(self) -> None:
        self._region = ""
        self.scene.draw(self._vis)

    # ---- the loop ------------------------------------------------------------------------
    def update(self, q_or_pose: Array | Pose, record_step: Any = None) -> None:
        """Show the robot at configuration ``q`` (nq,) or end-effector pose (world <- R_e, a
        :class:`Pose` or (4, 4) matrix).

        ``record_step`` (a controller's :class:`~qpucm.controllers.base.StepRecord`) gives the
        region for the colour cue; without it the region is computed from the geometry.
        Cheap when no viewer is open, and between redraws of an open one. Raises
        :class:`~qpucm.viz.meshcat_server.ViewerServerError` (and closes the viewer) when
        the server has not answered within :data:`REPLY_TIMEOUT_S`.
        """
        self._offer(q_or_pose, record_step)

    def flush(self) -> None:
        """Draw the latest :meth:`update` now, whatever the rate, with the whole trace so far
        (the end of a run, which the rate limit may have skipped)."""
        if self._vis is None or self._latest is None:
            return
        super().flush()
        if self.trace_enabled and self._vis is not None:
            self._draw_or_lose(self._flush_trace)

    def _pose_and_q(self, q_or_pose: Any) -> tuple[Pose, Array | None]:
        if isinstance(q_or_pose, Pose):
            return q_or_pose, None
        arr = np.asarray(q_or_pose, float)
        if arr.shape == (4, 4):
            return Pose(arr[:3, :3], arr[:3, 3]), None
        if self.robot is None:
            raise ConfigError("update", "a configuration needs a robot; pass a pose instead")
        if arr.shape != (self.robot.nq,):
            raise ConfigError("update", f"expected q ({self.robot.nq},) or a pose, got {arr.shape}")
        return self.robot.forward(arr), arr

    def region_of(self, pose: Pose) -> str:
        """The UCM region of the tool at ``pose`` (``"rcm"`` for an RCM incision)."""
        inc = self.parts.incision
        if inc.mode != "ucm":
            return "rcm"
        lateral = float(np.linalg.norm(self.scene.cue_point(pose) - inc.centre))
        if lateral <= inc.d_min:
            return "free"
        if lateral <= inc.d_max:
            return "safe"
        return "critical" if lateral <= inc.d_cri else "dangerous"

    def _draw(self, q_or_pose: Any, record_step: Any) -> None:
        pose, q = self._pose_and_q(q_or_pose)
        scene = self.scene
        root = self._vis[ROOT]
        for node, M in scene.transforms(q, pose).items():
            root[node].set_transform(M)
        given = getattr(record_step, "region", "") if record_step is not None else ""
        region = region_name(given) if given else self.region_of(pose)
        if region != self._region:
            for name in REGIONS:
                root["cue"][name].set_property("visible", name == region)
            self._region = region
        if self.trace_enabled:
            self._trace.append(pose.act(self.parts.tool.tip))
            if len(self._trace) > TRACE_CHUNK:
                self._flush_trace()
        self.draws += 1

    def _flush_trace(self) -> None:
        pts = np.array(self._trace)
        if len(pts) >= 2 and np.ptp(pts, axis=0).max() > 1e-9:
            self.scene.trace_chunk(self._vis, self._chunks, pts)
            self._chunks += 1
        self._trace = self._trace[-1:]

    def clear_trace(self) -> None:
        """Remove the tip's trace drawn so far."""
        if self._vis is not None:
            self._vis[ROOT]["trace"].delete()
        self._trace, self._chunks = [], 0

    # ---- snapshots -----------------------------------------------------------------------
    def html(self) -> str:
        """The scene at the latest :meth:`update` as a self-contained HTML page (no server)."""
        import meshcat

        rec = SceneRecorder()
        vis = meshcat.Visualizer(window=rec)
        self.scene.draw(vis)
        if self._latest is not None:
            q_or_pose, step = self._latest
            pose, q = self._pose_and_q(q_or_pose)
            for node, M in self.scene.transforms(q, pose).items():
                vis[ROOT][node].set_transform(M)
            given = getattr(step, "region", "") if step is not None else ""
            region = region_name(given) if given else self.region_of(pose)
            vis[ROOT]["cue"][region].set_property("visible", True)
        return rec.static_html(title="qpucm live")


def _bound_replies(socket: Any) -> None:
    """Make meshcat's request socket give up after :data:`REPLY_TIMEOUT_S` instead of
    waiting forever for a server that has gone."""
    import zmq

    ms = int(REPLY_TIMEOUT_S * 1000)
    socket.setsockopt(zmq.RCVTIMEO, ms)
    socket.setsockopt(zmq.SNDTIMEO, ms)


# ---- a run played as it is computed ------------------------------------------------------
#: Ahead of the clock by less than this, a step does not sleep (s): a sleep that short
#: costs more than it paces.
MIN_SLEEP_S = 0.002
#: Behind the clock by more than this (s: a slow step, a compile), the clock is restarted
#: at the step reached instead of racing to catch up.
MAX_LAG_S = 0.25


def check_speed(speed: float, field: str = "speed") -> float:
    """``speed`` as a float: a finite number >= 0 (1 real time, 4 four times faster, 0 as
    fast as the run computes); else ConfigError naming ``field``."""
    try:
        value = float(speed)
    except (TypeError, ValueError):
        value = math.nan
    if not (math.isfinite(value) and value >= 0.0):
        raise ConfigError(
            field,
            f"must be a finite number >= 0 (1: real time, 4: four times faster, 0: as fast "
            f"as it computes), got {speed!r}",
        )
    return value


class LivePlayer:
    """Plays a run in a :class:`LiveViewer` while the simulator computes it.

    An instance is the simulator's ``progress(step, path_fraction)`` callback
    (:data:`qpucm.simulation.simulator.Progress`), called after each step: it shows the
    drive's configuration ``drive.q`` (nq,) and, at ``speed`` > 0, sleeps until the wall
    clock has run ``step * dt / speed`` seconds since the first step, so that the run plays
    at ``speed`` times real time. A run that computes slower than that plays as fast as it
    computes. ``progress`` (another callback, e.g. a progress bar) is called first.

    Args:
        viewer: an open (or closed: nothing is drawn) :class:`LiveViewer` of the drive's robot.
        drive: the drive the simulator commands (anything with ``q``).
        dt: the control period Te, s.
        speed: a multiple of real time; 0 does not wait.
        progress: a callback to chain, or None.
        warn: called once with the reason if the view is lost (the run goes on without it).
        clock, sleep: the time source and the sleep (for tests).
    """

    def __init__(
        self,
        viewer: LiveViewer,
        drive: Any,
        dt: float,
        speed: float = 1.0,
        progress: Callable[[int, float], None] | None = None,
        *,
        warn: Callable[[str], None] | None = None,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not (math.isfinite(dt) and dt > 0.0):
            raise ConfigError("dt", f"must be a finite number > 0, got {dt!r}")
        self.viewer, self.drive, self.dt = viewer, drive, dt
        self.speed = check_speed(speed)
        self.progress = progress
        self.warn = warn
        self.lost = ""  # why the view was lost, if it was
        self._clock, self._sleep = clock, sleep
        self._t0: float | None = None  # the wall time of sim time 0, s
        self.slept_s = 0.0  # total time slept, s

    def __call__(self, step: int, fraction: float) -> None:
        if self.progress is not None:
            self.progress(step, fraction)
        self._show(self.viewer.update, self.drive.q)
        if self.speed > 0.0:
            self._pace(step * self.dt / self.speed)

    def _show(self, draw: Callable[..., None], *args: Any) -> None:
        """A lost view is said once (``warn``) and the run goes on: it is the run that
        matters, and its record is complete either way."""
        try:
            draw(*args)
        except ViewerServerError as err:
            if not self.lost:
                self.lost = str(err)
                if self.warn is not None:
                    self.warn(self.lost)

    def _pace(self, wall_s: float) -> None:
        """Wait until ``wall_s`` seconds of wall clock have passed since sim time 0."""
        now = self._clock()
        if self._t0 is None or now - (self._t0 + wall_s) > MAX_LAG_S:
            self._t0 = now - wall_s  # the first step, or far behind: play on from here
            return
        ahead = self._t0 + wall_s - now
        if ahead >= MIN_SLEEP_S:
            self._sleep(ahead)
            self.slept_s += ahead

    def finish(self) -> None:
        """Show the last pose reached and the whole trace (the run has ended)."""
        self._show(self.viewer.update, self.drive.q)
        self._show(self.viewer.flush)
