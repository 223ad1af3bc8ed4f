"""Run directories and their JSON files.

A run directory is new for every run unless the user names one: ``runs/<task>-<YYYYmmdd-HHMMSS>`` with a
``-2``, ``-3`` … suffix if that exists, so a previous run is never overwritten. Files are written
atomically (a reader sees the old file or the whole new one).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from csm_pipeline.errors import OutputPathError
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
