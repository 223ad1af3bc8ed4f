"""Run directories and their JSON files.

A run directory is new for every run unless the user names one: ``runs/<task>-<YYYYmmdd-HHMMSS>`` with a
``-2``, ``-3`` … suffix if that exists, so a previous run is never overwritten. Files are written
atomically (a reader sees the old file or the whole new one).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from csm_pipeline.errors import ConfigError, OutputPathError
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
    if path.exists():
        previous = read_json(path)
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


def read_json(path: Path) -> object:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise OutputPathError(path, "file not found") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise OutputPathError(path, f"not readable JSON: {exc}") from None
