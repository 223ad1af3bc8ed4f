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

from csm_pipeline.errors import OutputPathError
from csm_pipeline.execution.simulate import SimulationLog, StepRecord
from csm_pipeline.io.atomic import write_atomically
from csm_pipeline.io.run_store import FORMAT_VERSION, write_json

_ARRAY_FIELDS = ("t", "q", "v", "q_measured", "v_measured", "q_d", "v_d", "a_d", "tau", "tau_commanded", "tau_model",
                 "cell", "clamped", "effort_limits", "bandwidth_rad_s")


@dataclass(frozen=True)
class JobPaths:
    result: Path
    log: Path


def job_paths(directory: Path, speed: float, controller: str, seed: int | None = None) -> JobPaths:
    """The job's files; ``seed`` only in a Monte Carlo sweep."""
    folder = f"speed_{float(speed)!r}"  # repr: distinct speeds never share a folder
    if seed is not None:
        folder = f"{folder}/seed_{int(seed)}"
    return JobPaths(directory / "results" / folder / f"{controller}.json",
                    directory / "logs" / folder / f"{controller}.npz")


def save_log_bytes(path: Path, data: bytes) -> None:
    """A log as :func:`log_bytes` gave it (a worker compresses it; the command writes it)."""
    write_atomically(path, lambda stream: stream.write(data))


def log_bytes(log: SimulationLog) -> bytes:
    """The log as the ``.npz`` file's bytes (compressed)."""
    arrays = {name: getattr(log, name) for name in _ARRAY_FIELDS}
    arrays |= {f"tool_{k}": v for k, v in log.tool_points.items()}
    steps = [{f.name: (getattr(s, f.name).tolist() if isinstance(getattr(s, f.name), np.ndarray) else getattr(s, f.name))
              for f in fields(StepRecord)} for s in log.steps]
    meta = {"controller": log.controller, "failure": log.failure, "payload_mass_kg": log.payload_mass_kg,
            "steps": steps}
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
        controller=meta["controller"], steps=steps, failure=meta["failure"],
        payload_mass_kg=meta["payload_mass_kg"], **{name: arrays[name] for name in _ARRAY_FIELDS},
    )
    log.tool_points.update({k.removeprefix("tool_"): v for k, v in arrays.items() if k.startswith("tool_")})
    return log


MONTE_CARLO_FILES = ("monte_carlo.md", "monte_carlo.json", "monte_carlo_runs.csv", "monte_carlo.png")


def write_monte_carlo_reports(directory: Path, samples: dict[int, list[dict]]) -> list[Path]:
    """The statistics over a Monte Carlo sweep's seeds (:mod:`csm_pipeline.reports.monte_carlo`):
    ``monte_carlo.md``, ``monte_carlo.json``, every seed's figures, ``monte_carlo_runs.csv``, and their plot,
    ``monte_carlo.png``."""
    from csm_pipeline.reports.monte_carlo import markdown, plot_png, runs_csv, statistics

    stats = statistics(samples)
    write_json(directory / "monte_carlo.json", {"format_version": FORMAT_VERSION, **stats})
    for name, data in (("monte_carlo.md", markdown(stats).encode()), ("monte_carlo_runs.csv", runs_csv(samples).encode()),
                       ("monte_carlo.png", plot_png(stats, samples))):
        write_atomically(directory / name, lambda stream, data=data: stream.write(data))
    return [directory / name for name in MONTE_CARLO_FILES]
