"""``csm-pipeline sweep``: the same task at several speeds under each controller, resumable.

The table is built (or read from the cache) once, in this process, before any worker starts. Each
(speed, controller) pair is one job run by a worker process (default: one per core); its result is saved
as ``results/speed_<s>/<controller>.json`` (and its tick log as ``logs/speed_<s>/<controller>.npz`` for the
recording) the moment it finishes. Running the same command on the same directory again skips the pairs
already saved, so an interrupted sweep (Ctrl-C, a crash) resumes without losing or redoing work. The
directory remembers what it was started with (``sweep.json``); a re-run with other settings is refused.
"""

from __future__ import annotations

import math
import multiprocessing
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from csm_pipeline.errors import ConfigError
from csm_pipeline.execution.metrics import run_metrics
from csm_pipeline.experiment import RunRequest
from csm_pipeline.jobs import check_table_size, ignore_interrupts, prepare_tables, simulate_job
from csm_pipeline.io.run_store import (
    FORMAT_VERSION,
    SWEEP_FILE,
    claimed_directory,
    directory_lock,
    new_run_dir,
    prepare_run_dir,
    read_record,
    write_json,
)
from csm_pipeline.io.sweep_store import job_paths, load_log, save_log
from csm_pipeline.planning.limits import MAX_SPEED, MIN_SPEED
from csm_pipeline.robots import load_robot
from csm_pipeline.tasks import load_task

DEFAULT_SPEEDS = (0.5, 1.0, 1.5, 2.0, 3.0, 4.0)


@dataclass(frozen=True)
class SweepRequest:
    run: RunRequest  # its ``speed`` is ignored: ``speeds`` are swept
    speeds: tuple[float, ...] = DEFAULT_SPEEDS
    jobs: int | None = None

    def validated(self) -> SweepRequest:
        self.run.validated()
        if self.run.gross_speed is not None and self.run.fine_speed is not None:
            raise ConfigError("sweep", "--gross-speed/--fine-speed", (self.run.gross_speed, self.run.fine_speed),
                              "give at most one: the swept speed sets the other (with both, every speed is the same run)")
        if not self.speeds:
            raise ConfigError("sweep", "speeds", "", "give at least one speed")
        for speed in self.speeds:
            if not (isinstance(speed, (int, float)) and math.isfinite(speed) and MIN_SPEED <= speed <= MAX_SPEED):
                raise ConfigError("--speeds", "speeds", speed,
                                  f"each speed factor must be a finite number in [{MIN_SPEED:g}, {MAX_SPEED:g}]")
        speeds = tuple(float(s) for s in self.speeds)
        if len(set(speeds)) != len(speeds):
            raise ConfigError("sweep", "speeds", list(speeds), "each speed once")
        if self.jobs is not None and self.jobs < 1:
            raise ConfigError("sweep", "jobs", self.jobs, "must be >= 1")
        return replace(self, speeds=tuple(sorted(speeds)))

    def identity(self) -> dict:
        """What makes two sweeps the same (resume is only allowed onto the same); controllers as a set."""
        run = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self.run).items() if k not in ("speed", "use_cache")}
        run["controllers"] = sorted(run["controllers"])
        return {"run": run, "speeds": list(self.speeds)}


@dataclass(frozen=True)
class SweepOutcome:
    directory: Path
    run_results: list[dict]  # one run result (the results.json structure) per speed
    ran: int
    skipped: int


Progress = Callable[[int, int, str], None]  # (runs done, runs in all, the job that just finished or "")


def run_sweep(request: SweepRequest, directory: Path, *, progress: Progress | None = None) -> SweepOutcome:
    request = request.validated()
    task = load_task(request.run.task)
    robot = load_robot(task.robot)
    directory = prepare_run_dir(directory)
    request = replace(request, run=replace(request.run, world=request.run.world_config(robot).profile))
    check_table_size(request.run, robot)  # a table too big to build is refused before the claim
    with claimed_directory(directory, SWEEP_FILE, request.identity(), "sweep", ("results.json",)):
        return _run_claimed(request, directory, progress)


def _run_claimed(request: SweepRequest, directory: Path, progress: Progress | None) -> SweepOutcome:
    request = replace(request, run=prepare_tables(request.run))  # once, before the workers: all read one table
    jobs = [(speed, name) for speed in request.speeds for name in request.run.controllers]
    pending = [job for job in jobs if not job_paths(directory, *job).result.exists()]
    done = len(jobs) - len(pending)
    if progress is not None:
        progress(done, len(jobs), "")
    workers = min(request.jobs or os.cpu_count() or 1, max(len(pending), 1))
    arguments = [(request.run, speed, name, str(directory)) for speed, name in pending]
    if workers == 1:
        for argument in arguments:
            finished = _job(argument)
            done += 1
            if progress is not None:
                progress(done, len(jobs), finished)
    else:
        context = multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn")
        with context.Pool(workers, initializer=ignore_interrupts) as pool:  # leaving it terminates the workers
            for finished in pool.imap_unordered(_job, arguments):
                done += 1
                if progress is not None:
                    progress(done, len(jobs), finished)
    return SweepOutcome(directory, collect(directory), ran=len(pending), skipped=len(jobs) - len(pending))


def execute_sweep(request: SweepRequest, out_dir: Path | None, *, progress: Progress | None = None) -> tuple[SweepOutcome, dict]:
    """The ``sweep`` command: run (or resume) the sweep, then write the combined ``results.json`` and the
    reports."""
    from csm_pipeline.reports.directory import report_directory

    request = request.validated()
    directory = out_dir if out_dir is not None else new_run_dir(f"{load_task(request.run.task).name}-sweep")
    with directory_lock(prepare_run_dir(directory), "sweep"):
        outcome = run_sweep(request, directory, progress=progress)
        write_json(outcome.directory / "results.json",
                   {"format_version": FORMAT_VERSION, "task": outcome.run_results[0]["task"],
                    "speeds": list(request.speeds), "runs": outcome.run_results})
        summary, _ = report_directory(outcome.directory, outcome.run_results)
    return outcome, summary


def collect(directory: Path) -> list[dict]:
    """The saved job results grouped into one run result per speed (the ``results.json`` structure)."""
    by_speed: dict[float, dict] = {}
    for path in sorted((directory / "results").glob("speed_*/*.json")):
        job = read_record(path)
        run = by_speed.setdefault(job["run"]["speed"], {**job["run"], "controllers": {}})
        run["controllers"][job["controller"]] = job["metrics"]
    return [by_speed[s] for s in sorted(by_speed)]


def logs(directory: Path, run_results: list[dict]) -> dict[tuple[float, str], object]:
    """The saved tick logs of every (speed, controller) job, for the recording."""
    return {(run["speed"], name): load_log(job_paths(directory, run["speed"], name).log)
            for run in run_results for name in run["controllers"]}


def _job(argument: tuple[RunRequest, float, str, str]) -> str:
    """One (speed, controller) run in a worker: simulate, save the log, then the result (the marker). Returns
    the job's name for the progress display."""
    run_request, speed, name, directory = argument
    log, run = simulate_job(replace(run_request, speed=speed), name)
    paths = job_paths(Path(directory), speed, name)
    save_log(paths.log, log)
    write_json(paths.result, {"format_version": FORMAT_VERSION, "controller": name, "run": run,
                              "metrics": run_metrics(log)})
    return f"speed {speed:g} {name}"
