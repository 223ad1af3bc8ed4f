"""Run directories and their JSON files.

A run directory is new for every run unless the user names one: ``runs/<task>-<YYYYmmdd-HHMMSS>`` with a
``-2``, ``-3`` … suffix if that exists, so a previous run is never overwritten. Files are written
atomically (a reader sees the old file or the whole new one).

A job (run, sweep, tune, report) holds its directory while it works: an exclusive ``flock`` on
``.csm-pipeline.lock`` (holding the owner's pid), so a second job on the same directory is refused instead of
racing it; the kernel drops the lock when its owner dies, so a crashed job's lock is never in the way. Every
job that writes a directory claims it one way (:func:`job_directory`): create it or open it, lock it, and only
then check it and look at what it holds; a failed job removes only what it created itself, and only while it
still holds the lock, so a job that lost the claim never touches the winner's directory. Every file the tool
reads back carries ``format_version`` (:data:`FORMAT_VERSION`), checked on read by :func:`read_record`.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from csm_pipeline.errors import ConfigError, OutputPathError, excerpt, one_line, shorten
from csm_pipeline.io.atomic import write_atomically

DEFAULT_RUNS_DIR = Path("runs")


def new_run_dir(task_name: str, parent: Path = DEFAULT_RUNS_DIR) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    for attempt in range(1, 1000):
        path = parent / (f"{task_name}-{stamp}" + ("" if attempt == 1 else f"-{attempt}"))
        try:
            path.mkdir(parents=True, exist_ok=False)
            return path
        except FileExistsError:
            continue
        except OSError as exc:
            raise OutputPathError(path, f"cannot create the run directory: {exc.strerror}") from None
    raise OutputPathError(parent, "no free run directory name")


# Of results.json, sweep.json, the sweep's and tune's per-run files, tune_request.json and tune.json (2: each
# controller's servo, the drives' draw).
FORMAT_VERSION = 2
LOCK_FILE = ".csm-pipeline.lock"
RECORDING_FILE = "recording.rrd"
SWEEP_FILE = "sweep.json"
SWEEP_FOLDERS = ("results", "logs")  # a sweep's per-job results and tick logs
TUNE_REQUEST_FILE = "tune_request.json"  # what a tune directory was started with
SETUP_FILE = "setup.json"  # what a sweep's or tune's defaults resolved to: per seed, the model and its table
TUNE_FILE = "tune.json"
TUNE_RUNS_FOLDER = "tune_runs"
IDENTIFY_FILE = "identify.json"  # an identify directory's figures
ROBOT_FOLDER = "robot"  # the robot folder identify writes beside them
ROBOT_DESCRIPTION_FILE = "robot.yaml"  # in it, what load_robot reads


def refuse_existing(directory: Path, names: tuple[str, ...]) -> None:
    """A run never overwrites: the first of ``names`` already in ``directory`` is an error naming it."""
    for name in names:
        if (directory / name).exists():
            raise OutputPathError(directory / name, "exists: a previous run is never overwritten; choose another --out")


def claim_directory(directory: Path, marker: str, identity: dict, kind: str, foreign: tuple[str, ...]) -> None:
    """Mark ``directory`` as this ``kind`` of job's (``marker`` holds its ``identity``), or check that it already
    is: resuming with other settings is refused naming the first setting that differs, and a directory holding
    one of ``foreign`` (another job's files) is never taken over."""
    path = directory / marker
    identity = {"format_version": FORMAT_VERSION, **identity}
    if path.exists():
        previous = read_record(path)
        if previous != identity:
            field, old, new = _first_difference(previous, identity)
            raise ConfigError(
                str(path), field, new, f"this directory's {kind} was started with {old!r}; use another --out"
            )
        return
    for name in foreign:
        if (directory / name).exists():
            raise OutputPathError(
                directory, f"holds {name}; a {kind} never takes over another job's directory, use another --out"
            )
    write_json(path, identity)


def check_setup(
    directory: Path, setup: dict, kind: str, earlier: Callable[[], Iterable[tuple[Path, dict]]] = tuple
) -> None:
    """Record what the defaults of a resumable job resolved to (``setup``: per seed the controllers' model and its
    table, in :data:`SETUP_FILE`), or check that the directory's saved runs had the same. The request alone does
    not say it: a csm-pipeline with another default table design or identification would mix its runs with the
    saved ones, so a difference is refused naming the first. ``earlier``: for a directory saved before this file,
    saved runs' files and what each records of the same (compared where it says it), read only then."""
    path = directory / SETUP_FILE
    setup = {"format_version": FORMAT_VERSION, **setup}
    if path.exists():
        _refuse_difference(path, read_record(path), setup, kind)
        return
    for source, recorded in earlier():
        _refuse_difference(source, recorded, _within(setup, recorded), kind)
    write_json(path, setup)


def _refuse_difference(source: Path, previous: dict, current: dict, kind: str) -> None:
    field, old, new = _first_difference(previous, current)
    if field:
        raise ConfigError(
            str(source),
            field,
            new,
            f"this directory's {kind} ran its saved runs with {excerpt(old)}; this csm-pipeline resolves its defaults "
            "otherwise (a newer default table or identification): use another --out",
        )


def _within(current: dict, recorded: dict) -> dict:
    """The part of ``current`` whose keys ``recorded`` has."""
    return {
        key: _within(current[key], value)
        if isinstance(value, dict) and isinstance(current[key], dict)
        else current[key]
        for key, value in recorded.items()
        if key in current
    }


def _first_difference(previous: dict, current: dict, prefix: str = "") -> tuple[str, object, object]:
    for key in sorted(set(previous) | set(current)):
        old, new = previous.get(key), current.get(key)
        if isinstance(old, dict) and isinstance(new, dict):
            found = _first_difference(old, new, f"{prefix}{key}.")
            if found[0]:
                return found
        elif old != new:
            return f"{prefix}{key}", old, new
    return "", None, None


def write_json(path: Path, data: object) -> None:
    text = json.dumps(data, indent=2, allow_nan=False)
    write_atomically(path, lambda stream: stream.write(text.encode() + b"\n"))


def read_record(path: Path) -> dict:
    """A JSON object this tool wrote, of this :data:`FORMAT_VERSION` (another version's file is refused, not
    misread)."""
    data = read_json(path)
    if not isinstance(data, dict):
        raise OutputPathError(path, f"not a csm-pipeline file: a JSON {type(data).__name__}, not an object")
    if data.get("format_version") != FORMAT_VERSION:
        raise OutputPathError(
            path,
            f"format_version {excerpt(data.get('format_version'))}: this csm-pipeline reads "
            f"format {FORMAT_VERSION} only; re-run the job that wrote it (in another directory)",
        )
    return data


_HELD: set[Path] = set()  # directories this process holds (a job's steps may each ask for its lock)


@contextmanager
def directory_lock(directory: Path, job: str) -> Iterator[None]:
    """Hold the existing ``directory`` for one job: a second job on it (another process) is refused naming the
    holder."""
    key = directory.resolve()
    if key in _HELD:
        yield
        return
    handle = _lock(directory, job)
    if handle is None:
        raise OutputPathError(directory / LOCK_FILE, "cannot create the lock file: No such file or directory")
    _HELD.add(key)
    try:
        yield
    finally:
        _HELD.discard(key)
        _unlock(directory, handle)


def _lock(directory: Path, job: str) -> int | None:
    """The open lock file of ``directory``, flock'ed, with ``job`` and this pid written in it; None if
    ``directory`` is gone (its maker removed it on a refusal: the caller claims afresh)."""
    path = directory / LOCK_FILE
    while True:
        try:
            handle = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            if isinstance(exc, FileNotFoundError) and not directory.is_dir():
                return None
            raise OutputPathError(path, f"cannot create the lock file: {exc.strerror}") from None
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            owner = _lock_owner(handle)
            os.close(handle)
            if exc.errno not in (errno.EAGAIN, errno.EACCES):
                raise OutputPathError(path, f"cannot lock: {exc.strerror}") from None
            raise OutputPathError(
                directory, f"in use by another csm-pipeline job ({owner}); wait for it to finish or use another --out"
            ) from None
        if _same_file(handle, path):  # not a lock file its previous holder removed just now
            break
        os.close(handle)
    try:
        os.ftruncate(handle, 0)
        os.write(handle, f"{job}, pid {os.getpid()}\n".encode())
    except OSError as exc:
        _unlock(directory, handle)
        raise OutputPathError(path, f"cannot write the lock file: {exc.strerror}") from None
    return handle


def _unlock(directory: Path, handle: int) -> None:
    """Remove the lock file (unless that was done already), then let go of its lock: a job that opened it
    meanwhile is refused (it is still held), one that opens the path afterwards makes a new one."""
    path = directory / LOCK_FILE
    if _same_file(handle, path):  # while held, nobody else can put another file at this path
        path.unlink()
    os.close(handle)


def _lock_owner(handle: int) -> str:
    try:
        return one_line(shorten(os.pread(handle, 200, 0).decode(errors="replace").strip())) or "starting"
    except OSError:
        return "unknown"


def _same_file(handle: int, path: Path) -> bool:
    try:
        return os.path.samestat(os.fstat(handle), os.stat(path))
    except FileNotFoundError:
        return False


def _make_directory(directory: Path) -> bool:
    """Create ``directory`` (and its missing parents); True if this call made it, False if it was there."""
    try:
        directory.parent.mkdir(parents=True, exist_ok=True)
        directory.mkdir()
        return True
    except FileExistsError:
        if not directory.is_dir():
            raise OutputPathError(directory, "exists and is not a directory; choose another --out") from None
        return False
    except OSError as exc:
        raise OutputPathError(directory, f"cannot create the run directory: {exc.strerror or exc}") from None


def _check_writable(directory: Path) -> None:
    probe = directory / ".csm-pipeline-write-test"  # one name will do: only the lock's holder probes
    try:
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise OutputPathError(directory, f"not writable: {exc.strerror}") from None


@contextmanager
def job_directory(directory: Path, job: str, *, created: bool = False) -> Iterator[Path]:
    """Claim ``directory`` for one ``job`` and yield it: create it or open it, lock it (as
    :func:`directory_lock`; a directory removed before it was locked is claimed afresh), then check it is
    writable. A job that fails while the directory holds nothing but its lock, in a directory
    this call made (or the caller just made: ``created``), removes it before letting go of the lock: a
    refused command leaves no empty directory behind, and never removes one another job holds."""
    if directory.resolve() in _HELD:
        yield directory
        return
    while True:
        made = _make_directory(directory) or created
        handle = _lock(directory, job)
        if handle is not None:
            break
    key = directory.resolve()
    _HELD.add(key)
    try:
        _check_writable(directory)
        yield directory
    except BaseException:
        if made:
            (directory / LOCK_FILE).unlink(missing_ok=True)
            try:
                directory.rmdir()
            except OSError:  # it holds files: this job's, or the lock of one that came after the unlink
                pass
        raise
    finally:
        _HELD.discard(key)
        _unlock(directory, handle)


@contextmanager
def claimed_directory(
    directory: Path, marker: str, identity: dict, kind: str, foreign: tuple[str, ...]
) -> Iterator[Path]:
    """Hold ``directory`` for a resumable job (a sweep, a tune; :func:`job_directory`), claim it
    (:func:`claim_directory`), and delete the hidden temporary files (``.<name>.<random>.tmp``) an interrupted
    run of the same job left anywhere under it. Yields the directory.

    A job that fails before it saved anything (a refusal found late, e.g. a target no configuration reaches)
    leaves the directory as it found it: the claim it made is taken back (with its :data:`SETUP_FILE`, and a
    directory it made removed)."""
    with job_directory(directory, kind) as directory:
        claimed = not (directory / marker).exists()
        claim_directory(directory, marker, identity, kind, foreign)
        for path in directory.rglob(".*.tmp"):
            if path.is_file():
                path.unlink(missing_ok=True)
        before = set(directory.rglob("*"))  # the claim, the lock and what was there
        try:
            yield directory
        except BaseException:
            made = set(directory.rglob("*")) - before
            setup = directory / SETUP_FILE  # part of the claim, written once the defaults are resolved
            if claimed and not any(path.is_file() and path != setup for path in made):  # it saved nothing
                setup.unlink(missing_ok=True)
                for folder in sorted(made - {setup}, key=lambda path: len(path.parts), reverse=True):
                    folder.rmdir()
                (directory / marker).unlink()
            raise


def read_json(path: Path) -> object:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise OutputPathError(path, "file not found") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise OutputPathError(path, f"not readable JSON: {exc}") from None


RESULTS_FILE = "results.json"  # a run's results, or a sweep's combined ones
REPORT_FILES = ("report.md", "report.json", "metrics.csv", "cycle_time_vs_precision.png")


CYCLES_FIGURE = "error_per_cycle.png"  # a report's, when a learning controller ran more than one cycle


TUNE_REPORT_FILES = ("tune.md", "tune_runs.png")


MONTE_CARLO_FILES = ("monte_carlo.md", "monte_carlo.json", "monte_carlo_runs.csv", "monte_carlo.png")
