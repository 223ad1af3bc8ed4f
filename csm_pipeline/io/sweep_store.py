"""Per-job files of a sweep directory: ``results/speed_<s>/<controller>.json`` and the tick log
``logs/speed_<s>/<controller>.npz``; in a Monte Carlo sweep (``--model-error-samples``) one more folder level
per seed, ``.../speed_<s>/seed_<n>/<controller>.*``. The log is written first and the result last, so a result
file on disk means the job finished whole."""

from __future__ import annotations

import io
import json
import zipfile
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from csm_pipeline.errors import OutputPathError, excerpt
from csm_pipeline.execution.simulate import SimulationLog, StepRecord
from csm_pipeline.io.atomic import write_atomically
from csm_pipeline.io.records import RecordError, from_record
from csm_pipeline.io.run_store import read_record

_ARRAY_FIELDS = (
    "t",
    "q",
    "v",
    "q_measured",
    "v_measured",
    "q_d",
    "v_d",
    "a_d",
    "tau",
    "tau_commanded",
    "tau_model",
    "cell",
    "clamped",
    "effort_limits",
    "bandwidth_rad_s",
)


@dataclass(frozen=True)
class JobPaths:
    result: Path
    log: Path


def job_paths(directory: Path, speed: float, controller: str, seed: int | None = None) -> JobPaths:
    """The job's files; ``seed`` only in a Monte Carlo sweep."""
    folder = f"speed_{float(speed)!r}"  # repr: distinct speeds never share a folder
    if seed is not None:
        folder = f"{folder}/seed_{int(seed)}"
    return JobPaths(
        directory / "results" / folder / f"{controller}.json", directory / "logs" / folder / f"{controller}.npz"
    )


def save_log_bytes(path: Path, data: bytes) -> None:
    """A log as :func:`log_bytes` gave it (a worker compresses it; the command writes it)."""
    write_atomically(path, lambda stream: stream.write(data))


def log_bytes(log: SimulationLog) -> bytes:
    """The log as the ``.npz`` file's bytes (compressed)."""
    arrays = {name: getattr(log, name) for name in _ARRAY_FIELDS}
    arrays |= {f"tool_{k}": v for k, v in log.tool_points.items()}
    steps = [
        {
            f.name: (getattr(s, f.name).tolist() if isinstance(getattr(s, f.name), np.ndarray) else getattr(s, f.name))
            for f in fields(StepRecord)
        }
        for s in log.steps
    ]
    meta = {
        "controller": log.controller,
        "failure": log.failure,
        "payload_mass_kg": log.payload_mass_kg,
        "steps": steps,
    }
    arrays["meta"] = np.array(json.dumps(meta))
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    return buffer.getvalue()


def load_log(path: Path) -> SimulationLog:
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {name: data[name] for name in data.files}
        meta = json.loads(str(arrays.pop("meta")))
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, json.JSONDecodeError) as exc:
        raise OutputPathError(path, f"not a readable run log: {exc}") from None
    steps = tuple(
        StepRecord(**{**s, "p_target_W": None if s["p_target_W"] is None else np.asarray(s["p_target_W"])})
        for s in meta["steps"]
    )
    log = SimulationLog(
        controller=meta["controller"],
        steps=steps,
        failure=meta["failure"],
        payload_mass_kg=meta["payload_mass_kg"],
        **{name: arrays[name] for name in _ARRAY_FIELDS},
    )
    log.tool_points.update({k.removeprefix("tool_"): v for k, v in arrays.items() if k.startswith("tool_")})
    return log


def sample_seeds(directory: Path) -> list[int]:
    """The seeds a Monte Carlo sweep directory holds results of (none: a plain sweep)."""
    return sorted(
        {
            int(path.name.removeprefix("seed_"))
            for path in (directory / "results").glob("speed_*/seed_*")
            if path.is_dir() and path.name.removeprefix("seed_").isdigit()
        }
    )


def collect(directory: Path, kind: type, seed: int | None = None) -> list:
    """The saved job results grouped into one run result (a ``kind``: the run result class) per speed; in a Monte
    Carlo sweep directory, those of ``seed`` (default: its first seed). A job's file holds its run without the
    other controllers and its own metrics (``run``, ``controller``, ``metrics``; a learning controller's ``cycles``)."""
    if seed is None:
        seeds = sample_seeds(directory)
        seed = seeds[0] if seeds else None
    by_speed: dict[float, dict] = {}
    pattern = "speed_*/*.json" if seed is None else f"speed_*/seed_{int(seed)}/*.json"
    for path in sorted((directory / "results").glob(pattern)):
        job = read_record(path)
        try:
            run = by_speed.setdefault(job["run"]["speed"], {**job["run"], "controllers": {}, "cycles": {}})
            run["controllers"][job["controller"]] = job["metrics"]
            if job.get("cycles"):  # a learning controller's every cycle (a job saved before them has none)
                run["cycles"][job["controller"]] = job["cycles"]
        except (KeyError, TypeError) as exc:
            raise OutputPathError(path, f"not a csm-pipeline job result (lacks {excerpt(str(exc))})") from None
    try:
        return [from_record(kind, by_speed[s]) for s in sorted(by_speed)]
    except RecordError as exc:
        raise OutputPathError(
            directory / "results", f"holds a job result this csm-pipeline cannot read ({exc})"
        ) from None


def collect_samples(directory: Path, kind: type) -> dict[int, list] | None:
    """Every seed's run results (``kind``) of a Monte Carlo sweep directory (None: a plain sweep)."""
    seeds = sample_seeds(directory)
    return {seed: collect(directory, kind, seed) for seed in seeds} if seeds else None


def logs(directory: Path, run_results: list) -> dict[tuple[float, str], SimulationLog]:
    """The saved tick logs of every (speed, controller) job, for the recording (in a Monte Carlo sweep, the
    runs' own seed: the first, the only one whose logs are kept)."""
    seeded = bool(sample_seeds(directory))
    return {
        (run.speed, name): load_log(job_paths(directory, run.speed, name, run.request.seed if seeded else None).log)
        for run in run_results
        for name in run.controllers
    }
