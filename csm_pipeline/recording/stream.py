"""Open a recording: the ``.rrd`` file (always), optionally a spawned viewer and/or a running one.

The file is written by Rerun's file sink under a temporary name beside the target
(``.recording.rrd.<random>.tmp``); :meth:`Recording.close` sends the default blueprint, flushes, closes the
sinks (which makes Rerun write the file's footer and join its writer thread), checks the file reads back
with its footer, fsyncs it and renames it over the target. A crash or an exception inside the ``with``
block leaves no ``recording.rrd`` (the temporary file is removed on an exception; a killed process leaves
only the hidden ``.tmp``).

A viewer is only attached if its port answers a TCP connect within a second: an unreachable
``connect_url`` or a viewer that cannot be spawned gives one warning (through ``warn``) and the recording
goes to the file only; Rerun's own retry loop and log spam are never started.

The file and the viewers have separate streams (the same recording id; everything logged goes to both), and
the file's is finished first, so a viewer can never hold the file back. A viewer that takes the connection
but does not take the data (a stalled or foreign server) never blocks the recording: the viewers' stream is fed
by its own thread, which is given ``VIEWER_CLOSE_TIMEOUT_S`` at the end to finish; then one warning, the stream
is abandoned, and Rerun's exit handler (which would wait for it again) is removed.
"""

from __future__ import annotations

import os
import queue
import socket
import sys
import threading
import uuid
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from urllib.parse import urlsplit

import rerun as rr

from csm_pipeline.errors import ConfigError, CsmPipelineError, OutputPathError
from csm_pipeline.io.run_store import RECORDING_FILE
from csm_pipeline.execution.simulate import SimulationLog
from csm_pipeline.recording.blueprint import default_blueprint
from csm_pipeline.recording.run import RunLayout, log_run_entities, log_summary, speed_prefix
from csm_pipeline.recording.scene import RobotScene
from csm_pipeline.reports.world import world_text
from csm_pipeline.robots import Robot, load_robot
from csm_pipeline.tasks import Task, load_task

APPLICATION_ID = "csm-pipeline"
DEFAULT_VIEWER_PORT = 9876
DEFAULT_VIEWER_URL = f"rerun+http://127.0.0.1:{DEFAULT_VIEWER_PORT}/proxy"
URL_SCHEMES = ("rerun", "rerun+http", "rerun+https")
CONNECT_TIMEOUT_S = 1.0
FLUSH_TIMEOUT_S = 60.0
VIEWER_CLOSE_TIMEOUT_S = 30.0

Warn = Callable[[str], None]


class RecordingError(CsmPipelineError):
    """A recording that cannot be written or read back (not an .rrd file, truncated, no recording in it)."""

    def __init__(self, path: Path | str, reason: str):
        self.path = Path(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")


def print_warning(message: str) -> None:
    print(f"warning: {message}", file=sys.stderr)


def check_viewer_url(url: str) -> str:
    """``url`` if it is a Rerun gRPC URL (``rerun+http://HOST:PORT/proxy``, ``rerun://``, ``rerun+https://``)."""
    parts = urlsplit(url)
    try:
        port_ok = parts.port is None or 0 < parts.port < 65536
    except ValueError:
        port_ok = False
    if parts.scheme not in URL_SCHEMES or not parts.hostname or parts.path != "/proxy" or not port_ok:
        raise ConfigError("recording", "connect_url", url,
                          f"allowed: {'|'.join(URL_SCHEMES)}://HOST[:PORT]/proxy, e.g. {DEFAULT_VIEWER_URL}")
    return url


def _unreachable(url: str) -> str | None:
    """None if the URL's host and port accept a TCP connection, else why not."""
    parts = urlsplit(url)
    port = parts.port or (80 if parts.scheme == "rerun+http" else 443)
    try:
        socket.create_connection((parts.hostname, port), timeout=CONNECT_TIMEOUT_S).close()
        return None
    except OSError as exc:
        return exc.strerror or str(exc) or type(exc).__name__


class Recording:
    """One ``.rrd`` file being written (see :func:`open_recording`). Use as a context manager."""

    def __init__(self, path: Path, *, application_id: str, name: str | None, spawn: bool, connect_url: str | None,
                 warn: Warn, scene_stride: int, enabled: bool):
        self.path = Path(path)
        self.result: Path | None = None
        self.viewer_urls: list[str] = []
        self._warn = warn
        self._scene_stride = max(1, int(scene_stride))
        self._runs: list[RunLayout] = []
        self._scenes: dict[tuple[str, str], RobotScene] = {}
        self._robots: dict[str, Robot] = {}
        self._tasks: dict[str, Task] = {}
        self._closed = not enabled
        self._stream: rr.RecordingStream | _Tee | None = None  # what is logged to: the file's stream and the viewers'
        self._file: rr.RecordingStream | None = None
        self._viewer: _ViewerFeed | None = None
        self._temp = self.path.parent / f".{self.path.name}.{uuid.uuid4().hex[:8]}.tmp"
        if not enabled:
            return
        if connect_url is not None:
            check_viewer_url(connect_url)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputPathError(self.path.parent, f"cannot create the directory: {exc.strerror}") from None
        recording_id = uuid.uuid4()
        stream = rr.RecordingStream(application_id, recording_id=recording_id)
        if not stream.is_enabled():
            warn("Rerun logging is disabled (environment variable RERUN): no recording written")
            self._closed = True
            return
        try:
            stream.set_sinks(rr.FileSink(self._temp))
        except Exception as exc:  # Rerun raises a plain exception when it cannot create the file
            raise OutputPathError(self.path, f"cannot write the recording: {exc}") from None
        self._file = stream
        viewer = rr.RecordingStream(application_id, recording_id=recording_id) if spawn or connect_url else None
        urls = ([self._spawn(viewer)] if spawn else []) + ([connect_url] if connect_url else [])
        for url in dict.fromkeys(u for u in urls if u):
            reason = _unreachable(url)
            if reason is not None:
                warn(f"no Rerun viewer reachable at {url} ({reason}); recording to {self.path} only")
                continue
            self.viewer_urls.append(url)
        if self.viewer_urls:
            viewer.set_sinks(*(rr.GrpcSink(url) for url in self.viewer_urls))
            self._viewer = _ViewerFeed(viewer)
        self._stream = _Tee(stream, self._viewer) if self._viewer is not None else stream
        if name:
            self._stream.send_recording_name(name)

    def _spawn(self, stream: rr.RecordingStream) -> str | None:
        """Start a viewer listening on the default port (reuses one already there); its URL, or None."""
        if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            self._warn(f"cannot spawn a Rerun viewer: no display (DISPLAY/WAYLAND_DISPLAY unset); "
                       f"recording to {self.path} only")
            return None
        executable = Path(sys.executable).with_name("rerun")
        try:
            rr.spawn(port=DEFAULT_VIEWER_PORT, connect=False, recording=stream,
                     executable_path=str(executable) if executable.is_file() else None)
        except Exception as exc:  # no executable, no display, ...: the file is still written
            self._warn(f"could not spawn a Rerun viewer ({exc}); recording to {self.path} only")
            return None
        return DEFAULT_VIEWER_URL

    @property
    def enabled(self) -> bool:
        return self._stream is not None

    # --- logging ----------------------------------------------------------------------------------------------

    def log_run(self, results: Mapping, logs: Mapping[str, SimulationLog], *, sweep: bool = False) -> None:
        """Log one run: ``results`` is its ``results.json`` structure (``request.task``, ``speed``,
        ``controllers`` → metrics are read), ``logs`` its controllers' logs by name.

        ``sweep=False`` (``run``): entities at ``/world/...`` and ``/controllers/...``; ``sweep=True``: under
        ``/speed_<s>/`` (``s`` = the run's speed factor, ``%g``), so that several speeds share one recording.
        """
        task = self._task(results["request"]["task"])
        speed = float(results["speed"])
        prefix = speed_prefix(speed) if sweep else ""
        if results.get("world") and self._stream is not None:
            self._stream.log(f"{prefix}/about_world", rr.TextDocument(world_text(results), media_type="text/markdown"),
                             static=True)
        self.log_logs(logs, robot=self._robot(task.robot), task=task, speed=speed,
                      metrics=results.get("controllers"), prefix=speed_prefix(speed) if sweep else "")

    def log_outcome(self, outcome, *, sweep: bool = False) -> None:
        """:meth:`log_run` of a :class:`~csm_pipeline.experiment.RunOutcome`."""
        self.log_run(outcome.results, outcome.logs, sweep=sweep)

    def log_logs(self, logs: Mapping[str, SimulationLog], *, robot: Robot, task: Task, speed: float,
                 metrics: Mapping[str, Mapping] | None = None, prefix: str = "") -> None:
        """The lower-level form of :meth:`log_run`: logs by controller name, the robot and task they ran."""
        if self._stream is None:
            return
        if self._closed:
            raise RuntimeError("recording already closed")
        if any(run.prefix == prefix for run in self._runs):
            raise ValueError(f"a run is already recorded under {prefix or '/'!r}")
        key = (robot.spec.name, robot.spec.content_sha256)
        if key not in self._scenes:
            self._scenes[key] = RobotScene(robot, self._warn)
        self._runs.append(log_run_entities(self._stream, prefix, speed, logs, robot, task, self._scenes[key], metrics,
                                  self._scene_stride))

    def _robot(self, name: str) -> Robot:
        if name not in self._robots:
            self._robots[name] = load_robot(name)
        return self._robots[name]

    def _task(self, name: str) -> Task:
        if name not in self._tasks:
            self._tasks[name] = load_task(name)
        return self._tasks[name]

    # --- closing ------------------------------------------------------------------------------------------

    def close(self) -> Path | None:
        """Write the summary and the default blueprint, finish the file and move it into place.
        Returns the file's path (None if recording was off). Idempotent."""
        if self._closed:
            return self.result
        self._closed = True
        try:
            if self._runs:
                log_summary(self._stream, self._runs)
            self._stream.send_blueprint(default_blueprint(self._runs), make_active=True, make_default=True)
            self._file.flush(timeout_sec=FLUSH_TIMEOUT_S)
            self._file.disconnect()  # drops the sink: it writes the file's footer and joins its writer thread
            _check_complete(self._temp)
            with open(self._temp, "rb") as handle:
                os.fsync(handle.fileno())
            os.replace(self._temp, self.path)
        except BaseException:
            self._temp.unlink(missing_ok=True)
            self._release_viewer()
            raise
        self.result = self.path
        self._release_viewer()
        return self.path

    def _release_viewer(self) -> None:
        """Let the viewers' feed finish, waiting at most ``VIEWER_CLOSE_TIMEOUT_S``; one warning if it does not."""
        viewer, self._viewer = self._viewer, None
        if viewer is not None and (problem := viewer.finish(VIEWER_CLOSE_TIMEOUT_S)) is not None:
            self._warn(f"the Rerun viewer stream to {', '.join(self.viewer_urls)} {problem}; {self.path} is written")

    def abort(self) -> None:
        """Stop recording without producing the file."""
        if self._closed:
            return
        self._closed = True
        try:
            self._file.disconnect()
        finally:
            self._temp.unlink(missing_ok=True)
            self._release_viewer()

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


class _ViewerFeed:
    """The viewers' stream, fed from a queue by its own thread, so that a viewer that stops taking data (Rerun's
    gRPC sink then blocks its sender) never blocks the recording; :meth:`finish` waits a bounded time."""

    def __init__(self, stream: rr.RecordingStream):
        self._stream = stream
        self._calls: queue.SimpleQueue = queue.SimpleQueue()
        self._failure: Exception | None = None
        self._thread = threading.Thread(target=self._feed, name="rerun-viewer-feed", daemon=True)
        self._thread.start()

    def _feed(self) -> None:
        while (call := self._calls.get()) is not None:
            method, args, kwargs = call
            try:
                getattr(self._stream, method)(*args, **kwargs)
            except Exception as exc:  # a viewer that went away: keep draining, report once at the end
                self._failure = self._failure or exc
        try:
            self._stream.flush(timeout_sec=VIEWER_CLOSE_TIMEOUT_S)
            self._stream.disconnect()
        except Exception as exc:
            self._failure = self._failure or exc

    def send(self, method: str, *args, **kwargs) -> None:
        self._calls.put((method, args, kwargs))

    def finish(self, timeout_s: float) -> str | None:
        """Hand over the rest and close; None when done, else what went wrong (the stream is then abandoned)."""
        self._calls.put(None)
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            rr.unregister_shutdown()  # Rerun's exit handler would wait for the stalled stream forever
            return f"did not take the recording within {timeout_s:g} s; gave up on it"
        return None if self._failure is None else f"failed ({self._failure})"


class _Tee:
    """The logging calls the recording makes, sent to the file's stream and to the viewers' feed."""

    def __init__(self, file: rr.RecordingStream, viewer: _ViewerFeed):
        self._file = file
        self._viewer = viewer

    def _both(self, method: str, *args, **kwargs) -> None:
        getattr(self._file, method)(*args, **kwargs)
        self._viewer.send(method, *args, **kwargs)

    def log(self, *args, **kwargs) -> None:
        self._both("log", *args, **kwargs)

    def send_columns(self, *args, **kwargs) -> None:
        self._both("send_columns", *args, **kwargs)

    def send_blueprint(self, *args, **kwargs) -> None:
        self._both("send_blueprint", *args, **kwargs)

    def send_recording_name(self, name: str) -> None:
        self._both("send_recording_name", name)


def _check_complete(path: Path) -> None:
    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # Rerun warns (RerunWarning) about a file without footer
        try:
            if not RrdReader(path).recordings():
                raise RecordingError(path, "no recording in the file")
        except (RuntimeError, ValueError, Warning) as exc:
            raise RecordingError(path, f"incomplete recording: {exc}") from None


def open_recording(path: Path | str, *, application_id: str = APPLICATION_ID, name: str | None = None,
                   spawn: bool = False, connect_url: str | None = None, warn: Warn = print_warning,
                   scene_stride: int = 1, enabled: bool = True) -> Recording:
    """Start a recording to ``path`` (normally ``<run dir>/recording.rrd``, :data:`RECORDING_FILE`).

    ``spawn``: also start a viewer (port 9876) and stream to it; ``connect_url``: also stream to a running
    viewer (``rerun+http://HOST:PORT/proxy``; a malformed URL raises :class:`ConfigError`); a viewer that
    cannot be reached → one ``warn(message)``, the file is still written. ``enabled=False`` gives a recording
    that does nothing (``--no-record``). ``scene_stride``: log the 3D scene every that many control ticks
    (1 = every tick; the time series are always every tick). ``name``: the recording's name in the viewer.
    """
    return Recording(Path(path), application_id=application_id, name=name, spawn=spawn, connect_url=connect_url,
                     warn=warn, scene_stride=scene_stride, enabled=enabled)


def record_run(outcome, path: Path | str, *, spawn: bool = False, connect_url: str | None = None,
               warn: Warn = print_warning, scene_stride: int = 1) -> Path | None:
    """``run``: record one :class:`~csm_pipeline.experiment.RunOutcome` to ``path``; the file's path."""
    results = outcome.results
    with open_recording(path, name=f"{results['task']} x{results['speed']:g}", spawn=spawn,
                        connect_url=connect_url, warn=warn, scene_stride=scene_stride) as recording:
        recording.log_outcome(outcome)
    return recording.result


def record_sweep(run_results: Sequence[Mapping], logs: Mapping[tuple[float, str], SimulationLog],
                 path: Path | str, *, spawn: bool = False, connect_url: str | None = None,
                 warn: Warn = print_warning, scene_stride: int = 1) -> Path | None:
    """``sweep``: record every speed's run under ``/speed_<s>/`` plus the summary; ``run_results`` are the runs'
    ``results.json`` structures (one per speed), ``logs`` the tick logs by (speed, controller) — what
    :func:`csm_pipeline.sweep.collect` and :func:`csm_pipeline.sweep.logs` return. The file's path."""
    name = f"{run_results[0]['task']} sweep" if run_results else "sweep"
    with open_recording(path, name=name, spawn=spawn, connect_url=connect_url, warn=warn,
                        scene_stride=scene_stride) as recording:
        for run in run_results:
            speed = run["speed"]
            recording.log_run(run, {c: logs[(speed, c)] for c in run["controllers"] if (speed, c) in logs}, sweep=True)
    return recording.result
