"""Open a recording: the ``.rrd`` file (always), optionally a spawned viewer and/or a running one.

The file is written by Rerun's file sink under a temporary name beside the target
(``.recording.rrd.<random>.tmp``); :meth:`Recording.close` sends the default blueprint, flushes, closes the
sinks (which makes Rerun write the file's footer and join its writer thread), checks the file reads back
with its footer, fsyncs it and renames it over the target. A crash or an exception inside the ``with``
block leaves no ``recording.rrd`` (the temporary file is removed on an exception; a killed process leaves
only the hidden ``.tmp``).

A viewer is only attached if it answers within a second: its port accepts a TCP connection and, for a
plain ``rerun+http`` URL, answers the HTTP/2 connection preface with its SETTINGS frame (as every gRPC server
must). An unreachable ``connect_url``, a server that takes the connection but never answers or a viewer that
cannot be spawned gives one warning (through ``warn``) and the recording goes to the file only; Rerun's own
retry loop and log spam are never started.

This process writes the file only. Once the file is complete and in place, a child process
(:mod:`.viewer_stream`) streams it to the attached viewers; the command waits for that child at most
:data:`VIEWER_WAIT_S` seconds, then kills it and warns once: a viewer that answers the handshake and then
stalls, at any point, costs at most that wait and one warning, and never the file.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import uuid
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from urllib.parse import urlsplit

import rerun as rr

from csm_pipeline.errors import ConfigError, CsmPipelineError, OutputPathError
from csm_pipeline.execution.metrics import ControllerMetrics
from csm_pipeline.execution.simulate import SimulationLog
from csm_pipeline.recording.blueprint import default_blueprint
from csm_pipeline.recording.run import (
    SCENE_RATE_HZ,
    RunLayout,
    cycle_entries,
    log_run_entities,
    log_summary,
    speed_prefix,
)
from csm_pipeline.recording.scene import RobotScene
from csm_pipeline.reports.world import world_text
from csm_pipeline.robots import Robot, load_robot
from csm_pipeline.study.results import RunResult
from csm_pipeline.tasks import Task, load_task

APPLICATION_ID = "csm-pipeline"
DEFAULT_VIEWER_PORT = 9876
DEFAULT_VIEWER_URL = f"rerun+http://127.0.0.1:{DEFAULT_VIEWER_PORT}/proxy"
URL_SCHEMES = ("rerun", "rerun+http", "rerun+https")
CONNECT_TIMEOUT_S = 1.0
VIEWER_WAIT_S = 10.0  # the longest a command waits for its viewers to take the finished recording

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
        raise ConfigError(
            "recording",
            "connect_url",
            url,
            f"allowed: {'|'.join(URL_SCHEMES)}://HOST[:PORT]/proxy, e.g. {DEFAULT_VIEWER_URL}",
        )
    return url


def _unreachable(url: str) -> str | None:
    """None if a viewer answers at the URL (see the module docstring), else why not."""
    parts = urlsplit(url)
    port = parts.port or (80 if parts.scheme == "rerun+http" else 443)
    try:
        with socket.create_connection((parts.hostname, port), timeout=CONNECT_TIMEOUT_S) as connection:
            if parts.scheme == "rerun+http":  # plaintext gRPC (HTTP/2): the server speaks first after the preface
                connection.sendall(_HTTP2_PREFACE + _HTTP2_EMPTY_SETTINGS)
                header = _receive(connection, 9)
                if len(header) < 9 or header[3] != _HTTP2_SETTINGS_TYPE:
                    return "it took the connection but did not answer as a gRPC server"
        return None
    except TimeoutError:
        return f"it took the connection but did not answer within {CONNECT_TIMEOUT_S:g} s"
    except OSError as exc:
        return exc.strerror or str(exc) or type(exc).__name__


_HTTP2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n"
_HTTP2_SETTINGS_TYPE = 0x4
_HTTP2_EMPTY_SETTINGS = bytes([0, 0, 0, _HTTP2_SETTINGS_TYPE, 0, 0, 0, 0, 0])  # length 0, type, flags, stream 0


def _receive(connection: socket.socket, size: int) -> bytes:
    """Up to ``size`` bytes (fewer if the peer closes); the socket's timeout bounds each wait."""
    data = b""
    while len(data) < size and (chunk := connection.recv(size - len(data))):
        data += chunk
    return data


class Recording:
    """One ``.rrd`` file being written (see :func:`open_recording`). Use as a context manager."""

    def __init__(
        self,
        path: Path,
        *,
        application_id: str,
        name: str | None,
        spawn: bool,
        connect_url: str | None,
        warn: Warn,
        scene_rate_hz: float,
        enabled: bool,
    ):
        self.path = Path(path)
        self.result: Path | None = None
        self.viewer_urls: list[str] = []
        self._warn = warn
        if not scene_rate_hz > 0:
            raise ConfigError("recording", "scene_rate_hz", scene_rate_hz, "must be a positive number of Hz")
        self._scene_rate_hz = float(scene_rate_hz)
        self._runs: list[RunLayout] = []
        self._results: list[RunResult] = []  # the results logged, for the summary
        self._scenes: dict[tuple[str, str], RobotScene] = {}
        self._robots: dict[str, Robot] = {}
        self._tasks: dict[str, Task] = {}
        self._closed = not enabled
        self._stream: rr.RecordingStream | None = None
        self._temp = self.path.parent / f".{self.path.name}.{uuid.uuid4().hex[:8]}.tmp"
        if not enabled:
            return
        if connect_url is not None:
            check_viewer_url(connect_url)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputPathError(self.path.parent, f"cannot create the directory: {exc.strerror}") from None
        stream = rr.RecordingStream(application_id, recording_id=uuid.uuid4())
        if not stream.is_enabled():
            warn("Rerun logging is disabled (environment variable RERUN): no recording written")
            self._closed = True
            return
        try:
            sink = rr.FileSink(self._temp)
        except Exception as exc:  # Rerun raises a plain exception when it cannot create the file
            raise OutputPathError(self.path, f"cannot write the recording: {exc}") from None
        urls = ([self._spawn(stream)] if spawn else []) + ([connect_url] if connect_url else [])
        for url in dict.fromkeys(u for u in urls if u):
            reason = _unreachable(url)
            if reason is not None:
                warn(f"no Rerun viewer reachable at {url} ({reason}); recording to {self.path} only")
                continue
            self.viewer_urls.append(url)
        stream.set_sinks(sink)
        if name:
            stream.send_recording_name(name)
        self._stream = stream

    def _spawn(self, stream: rr.RecordingStream) -> str | None:
        """Start a viewer listening on the default port (reuses one already there); its URL, or None."""
        if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            self._warn(
                f"cannot spawn a Rerun viewer: no display (DISPLAY/WAYLAND_DISPLAY unset); "
                f"recording to {self.path} only"
            )
            return None
        executable = Path(sys.executable).with_name("rerun")
        try:
            rr.spawn(
                port=DEFAULT_VIEWER_PORT,
                connect=False,
                recording=stream,
                executable_path=str(executable) if executable.is_file() else None,
            )
        except Exception as exc:  # no executable, no display, ...: the file is still written
            self._warn(f"could not spawn a Rerun viewer ({exc}); recording to {self.path} only")
            return None
        return DEFAULT_VIEWER_URL

    @property
    def enabled(self) -> bool:
        return self._stream is not None

    # --- logging ----------------------------------------------------------------------------------------------

    def log_run(
        self,
        result: RunResult,
        logs: Mapping[str, SimulationLog],
        *,
        sweep: bool = False,
        metrics: Mapping[str, ControllerMetrics] | None = None,
    ) -> None:
        """Log one run: its result (the task, the speed and the controllers' metrics are read), ``logs`` its
        controllers' logs by name (``metrics``: theirs by the same names; None: the result's).

        ``sweep=False`` (``run``): entities at ``/world/...`` and ``/controllers/...``; ``sweep=True``: under
        ``/speed_<s>/`` (``s`` = the run's speed factor, ``%g``), so that several speeds share one recording.
        """
        task = self._task(result.request.task)
        speed = float(result.speed)
        prefix = speed_prefix(speed) if sweep else ""
        if self._stream is not None:
            self._stream.log(
                f"{prefix}/about_world", rr.TextDocument(world_text(result), media_type="text/markdown"), static=True
            )
            self._results.append(result)
        self.log_logs(
            logs,
            robot=self._robot(task.robot),
            task=task,
            speed=speed,
            metrics=result.controllers if metrics is None else metrics,
            prefix=speed_prefix(speed) if sweep else "",
        )

    def log_outcome(self, outcome, *, sweep: bool = False) -> None:
        """:meth:`log_run` of a :class:`~csm_pipeline.study.run.RunOutcome`, a learning controller's first and
        last cycles side by side (:func:`~csm_pipeline.recording.run.cycle_entries`)."""
        logs, metrics = cycle_entries(outcome.result, outcome.logs, outcome.first_logs)
        self.log_run(outcome.result, logs, sweep=sweep, metrics=metrics)

    def log_logs(
        self,
        logs: Mapping[str, SimulationLog],
        *,
        robot: Robot,
        task: Task,
        speed: float,
        metrics: Mapping[str, Mapping] | None = None,
        prefix: str = "",
    ) -> None:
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
        self._runs.append(
            log_run_entities(
                self._stream, prefix, speed, logs, robot, task, self._scenes[key], metrics, self._scene_rate_hz
            )
        )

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
        stream = self._stream
        try:
            if self._runs:
                plot, table = _summary_documents(self._results)
                log_summary(stream, self._runs, plot, table)
            stream.send_blueprint(default_blueprint(self._runs), make_active=True, make_default=True)
            stream.flush()
            stream.disconnect()  # drops the sinks: the file sink writes its footer and joins its writer thread
            _check_complete(self._temp)
            try:
                with open(self._temp, "rb") as handle:
                    os.fsync(handle.fileno())
                os.replace(self._temp, self.path)
            except OSError as exc:  # a directory in the way, no permission, a full disk
                raise OutputPathError(self.path, f"cannot write the recording: {exc.strerror}") from None
        except BaseException:
            self._temp.unlink(missing_ok=True)
            raise
        self.result = self.path
        if self.viewer_urls:
            _send_to_viewers(self.path, self.viewer_urls, self._warn)
        return self.path

    def abort(self) -> None:
        """Stop recording without producing the file."""
        if self._closed:
            return
        self._closed = True
        try:
            self._stream.disconnect()
        finally:
            self._temp.unlink(missing_ok=True)

    def __enter__(self) -> Recording:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def _summary_documents(results: Sequence[RunResult]) -> tuple[bytes | None, str]:
    """The report's cycle-time-versus-precision PNG and metrics tables of the runs logged with their results
    (the same documents ``report.md`` holds; none for logs recorded without results)."""
    from csm_pipeline.reports.documents import cycle_time_plot_png, recording_summary_markdown
    from csm_pipeline.reports.throughput import summary

    if not results:
        return None, "# Summary\n\nNo results were recorded with these logs."
    run_summary = summary(list(results))
    return cycle_time_plot_png(run_summary), recording_summary_markdown(run_summary)


def _send_to_viewers(path: Path, urls: list[str], warn: Warn) -> None:
    """Stream the finished file at ``path`` to the viewers at ``urls`` from a child process, waiting for it at
    most :data:`VIEWER_WAIT_S` (then it is killed); anything short of success is one warning."""
    # run as a file, -P keeping its folder off sys.path: the child imports Rerun alone, not this package (pydrake)
    command = [sys.executable, "-P", str(Path(__file__).with_name("viewer_stream.py")), str(path), *urls]
    viewers = ", ".join(urls)
    try:
        done = subprocess.run(
            command,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            errors="replace",
            timeout=VIEWER_WAIT_S,
            check=False,
        )
    except subprocess.TimeoutExpired:  # run() has killed the child and reaped it
        warn(
            f"the Rerun viewer at {viewers} did not take the recording within {VIEWER_WAIT_S:g} s (stalled?); "
            f"stopped streaming to it, the recording is in {path}"
        )
        return
    except OSError as exc:
        warn(f"could not start streaming to the Rerun viewer at {viewers} ({exc.strerror}); the recording is in {path}")
        return
    if done.returncode != 0:
        reason = (done.stderr.strip().splitlines() or [f"exit code {done.returncode}"])[-1]
        warn(f"streaming to the Rerun viewer at {viewers} failed ({reason}); the recording is in {path}")


def _check_complete(path: Path) -> None:
    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # Rerun warns (RerunWarning) about a file without footer
        try:
            if not RrdReader(path).recordings():
                raise RecordingError(path, "no recording in the file")
        except (RuntimeError, ValueError, Warning) as exc:
            raise RecordingError(path, f"incomplete recording: {exc}") from None


def open_recording(
    path: Path | str,
    *,
    application_id: str = APPLICATION_ID,
    name: str | None = None,
    spawn: bool = False,
    connect_url: str | None = None,
    warn: Warn = print_warning,
    scene_rate_hz: float = SCENE_RATE_HZ,
    enabled: bool = True,
) -> Recording:
    """Start a recording to ``path`` (normally ``<run dir>/recording.rrd``, :data:`RECORDING_FILE`).

    ``spawn``: also start a viewer (port 9876) and stream to it; ``connect_url``: also stream to a running
    viewer (``rerun+http://HOST:PORT/proxy``; a malformed URL raises :class:`ConfigError`); a viewer that
    cannot be reached → one ``warn(message)``, the file is still written. ``enabled=False`` gives a recording
    that does nothing (``--no-record``). ``scene_rate_hz``: the rate the 3D scene is logged at (default
    30 Hz; the time series are always every control tick). ``name``: the recording's name in the viewer.
    """
    return Recording(
        Path(path),
        application_id=application_id,
        name=name,
        spawn=spawn,
        connect_url=connect_url,
        warn=warn,
        scene_rate_hz=scene_rate_hz,
        enabled=enabled,
    )


def record_run(
    outcome,
    path: Path | str,
    *,
    spawn: bool = False,
    connect_url: str | None = None,
    warn: Warn = print_warning,
    scene_rate_hz: float = SCENE_RATE_HZ,
) -> Path | None:
    """``run``: record one :class:`~csm_pipeline.study.run.RunOutcome` to ``path``; the file's path."""
    result = outcome.result
    with open_recording(
        path,
        name=f"{result.task} x{result.speed:g}",
        spawn=spawn,
        connect_url=connect_url,
        warn=warn,
        scene_rate_hz=scene_rate_hz,
    ) as recording:
        recording.log_outcome(outcome)
    return recording.result


def record_sweep(
    run_results: Sequence[RunResult],
    logs: Mapping[tuple[float, str], SimulationLog],
    path: Path | str,
    *,
    spawn: bool = False,
    connect_url: str | None = None,
    warn: Warn = print_warning,
    scene_rate_hz: float = SCENE_RATE_HZ,
) -> Path | None:
    """``sweep``: record every speed's run under ``/speed_<s>/`` plus the summary; ``run_results`` are the runs'
    results (one per speed), ``logs`` the tick logs by (speed, controller) — what
    :func:`csm_pipeline.io.sweep_store.collect` and :func:`csm_pipeline.io.sweep_store.logs` return. The file's path."""
    name = f"{run_results[0].task} sweep" if run_results else "sweep"
    with open_recording(
        path, name=name, spawn=spawn, connect_url=connect_url, warn=warn, scene_rate_hz=scene_rate_hz
    ) as recording:
        for run in run_results:
            speed = run.speed
            recording.log_run(run, {c: logs[(speed, c)] for c in run.controllers if (speed, c) in logs}, sweep=True)
    return recording.result
