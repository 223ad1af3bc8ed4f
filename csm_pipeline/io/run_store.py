"""Run directories and their JSON files.

A run directory is new for every run unless the user names one: ``runs/<task>-<YYYYmmdd-HHMMSS>`` with a
``-2``, ``-3`` … suffix if that exists, so a previous run is never overwritten. Files are written
atomically (a reader sees the old file or the whole new one).

A job (run, sweep, tune, report) holds its directory with :func:`directory_lock` while it works: an exclusive
``flock`` on ``.csm-pipeline.lock`` (holding the owner's pid), so a second job on the same directory is
refused instead of racing it; the kernel drops the lock when its owner dies, so a crashed job's lock is never
in the way. Every file the tool reads back carries ``format_version`` (:data:`FORMAT_VERSION`), checked on
read by :func:`read_record`.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import time
from collections.abc import Iterator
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


FORMAT_VERSION = 1  # of results.json, sweep.json, the sweep's and tune's per-run files, tune_request.json, tune.json
LOCK_FILE = ".csm-pipeline.lock"
RECORDING_FILE = "recording.rrd"
SWEEP_FILE = "sweep.json"
SWEEP_FOLDERS = ("results", "logs")  # a sweep's per-job results and tick logs
TUNE_REQUEST_FILE = "tune_request.json"  # what a tune directory was started with
TUNE_FILE = "tune.json"
TUNE_RUNS_FOLDER = "tune_runs"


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
            raise ConfigError(str(path), field, new, f"this directory's {kind} was started with {old!r}; use another --out")
        return
    for name in foreign:
        if (directory / name).exists():
            raise OutputPathError(directory, f"holds {name}; a {kind} never takes over another job's directory, "
                                             "use another --out")
    write_json(path, identity)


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


def prepare_run_dir(path: Path) -> Path:
    """A user-named run directory: created if missing; must be a writable directory."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputPathError(path, f"cannot create the run directory: {exc.strerror or exc}") from None
    probe = path / ".csm-pipeline-write-test"
    try:
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise OutputPathError(path, f"not writable: {exc.strerror}") from None
    return path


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
        raise OutputPathError(path, f"format_version {excerpt(data.get('format_version'))}: this csm-pipeline reads "
                                    f"format {FORMAT_VERSION} only; re-run the job that wrote it (in another directory)")
    return data


_HELD: set[Path] = set()  # directories this process holds (a job's steps may each ask for its lock)


@contextmanager
def directory_lock(directory: Path, job: str) -> Iterator[None]:
    """Hold ``directory`` for one job: a second job on it (another process) is refused naming the holder."""
    key = directory.resolve()
    if key in _HELD:
        yield
        return
    path = directory / LOCK_FILE
    while True:
        try:
            handle = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise OutputPathError(path, f"cannot create the lock file: {exc.strerror}") from None
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            owner = _lock_owner(handle)
            os.close(handle)
            if exc.errno not in (errno.EAGAIN, errno.EACCES):
                raise OutputPathError(path, f"cannot lock: {exc.strerror}") from None
            raise OutputPathError(directory, f"in use by another csm-pipeline job ({owner}); wait for it to finish "
                                             "or use another --out") from None
        if _same_file(handle, path):  # not a lock file its previous holder removed just now
            break
        os.close(handle)
    _HELD.add(key)
    try:
        os.ftruncate(handle, 0)
        os.write(handle, f"{job}, pid {os.getpid()}\n".encode())
        yield
    finally:
        _HELD.discard(key)
        path.unlink(missing_ok=True)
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


@contextmanager
def job_directory(directory: Path, job: str, *, created: bool = False) -> Iterator[Path]:
    """Hold ``directory`` (created if missing, :func:`prepare_run_dir`) for one ``job`` (:func:`directory_lock`);
    yields it. A directory this made (or that the caller just made: ``created``) and that is empty when the job
    fails is removed: a refused command leaves no empty directory behind."""
    created = created or not directory.exists()
    directory = prepare_run_dir(directory)
    try:
        with directory_lock(directory, job):
            yield directory
    except BaseException:
        if created and directory.is_dir() and not any(directory.iterdir()):  # the lock file is gone by now
            directory.rmdir()
        raise


@contextmanager
def claimed_directory(directory: Path, marker: str, identity: dict, kind: str, foreign: tuple[str, ...]) -> Iterator[Path]:
    """Hold ``directory`` for a resumable job (a sweep, a tune; :func:`job_directory`), claim it
    (:func:`claim_directory`), and delete the hidden temporary files (``.<name>.<random>.tmp``) an interrupted
    run of the same job left anywhere under it. Yields the directory.

    A job that fails before it saved anything (a refusal found late, e.g. a target no configuration reaches)
    leaves the directory as it found it: the claim it made is taken back (and a directory it made removed)."""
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
            if claimed and not any(path.is_file() for path in made):  # it saved nothing
                for folder in sorted(made, key=lambda path: len(path.parts), reverse=True):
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
