"""``csm-pipeline sweep``: the same task at several speeds under each controller, resumable.

The table is built (or read from the cache) once, in this process, before any worker starts, and given to
each worker once (:mod:`.jobs`). Each (speed, controller) pair is one job, run by a local worker
process (default: one per core) or, with ``scheduler``, by the workers of a Dask cluster; its result is saved
by this process as ``results/speed_<s>/<controller>.json`` (and its tick log as
``logs/speed_<s>/<controller>.npz`` for the recording) the moment it comes back. Running the same command on
the same directory again skips the pairs already saved, so an interrupted sweep (Ctrl-C, a crash) resumes
without losing or redoing work, wherever its jobs ran. The directory remembers what it was started with
(``sweep.json``); a re-run with other settings is refused.

**Monte Carlo over model error** (``model_error_samples`` K): every (speed, controller) pair runs on K seeded
worlds, seeds ``seed`` … ``seed`` + K − 1 (0 … K − 1 by default), each a job of its own saved under
``seed_<n>/``. Tick logs are kept for the first seed only (the recording and ``report.md`` show that world, as
``sweep --seed <first>`` would; any other seed's run is reproduced exactly by ``run --seed N``); the
statistics over the seeds are :mod:`.statistics`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import TypeVar

from csm_pipeline.io.records import to_record, write_result
from csm_pipeline.io.run_store import (
    FORMAT_VERSION,
    RESULTS_FILE,
    SWEEP_FILE,
    check_setup,
    claimed_directory,
    job_directory,
    new_run_dir,
    read_record,
)
from csm_pipeline.io.sweep_store import collect, job_paths, log_bytes, save_log_bytes
from csm_pipeline.progress import Progress, Say
from csm_pipeline.robots import load_robot
from csm_pipeline.study.cluster import job_workers
from csm_pipeline.study.jobs import (
    JobContext,
    SeedSetup,
    check_table_size,
    job_plan,
    job_setup,
    prepare_context,
    simulate_job,
)
from csm_pipeline.study.models import check_model_option
from csm_pipeline.study.requests import RunRequest, SweepRequest
from csm_pipeline.study.results import JobRecord, RunResult, SeedRuns, SweepResult
from csm_pipeline.study.workers import Workers
from csm_pipeline.tasks import load_task

T = TypeVar("T")  # what a command's finish adds


@dataclass(frozen=True)
class SweepOutcome:
    directory: Path
    run_results: list[RunResult]  # one per speed (Monte Carlo: the first seed's)
    ran: int
    skipped: int
    samples: dict[int, list[RunResult]] | None = None  # Monte Carlo: the run results of every seed


def run_sweep(
    request: SweepRequest,
    directory: Path,
    *,
    progress: Progress | None = None,
    workers: Workers | None = None,
    warn: Callable[[str], None] | None = None,
    say: Say | None = None,
) -> SweepOutcome:
    """Run (or resume) the sweep in ``directory`` on ``workers`` (default: the request's: a local pool, or the
    cluster at its scheduler); ``warn``: a line per controller whose loop is unstable, before the jobs start;
    ``say``: a line per identification (``--model identified``), before them."""
    request = request.validated()
    task = load_task(request.run.task)
    robot = load_robot(task.robot)
    request = replace(request, run=request.run.for_robot(robot))
    # a model that is not one of the task's robot, and a table of it too big to build, are refused before the claim
    check_table_size(request.run, check_model_option(request.run, robot))
    if workers is None:
        with job_workers(request.jobs, request.scheduler) as workers:  # an unreachable scheduler: before the claim
            return run_sweep(request, directory, progress=progress, workers=workers, warn=warn, say=say)
    with claimed_directory(directory, SWEEP_FILE, request.identity(), "sweep", (RESULTS_FILE,)) as directory:
        return _run_claimed(request, directory, progress, workers, warn, say)


def _run_claimed(
    request: SweepRequest,
    directory: Path,
    progress: Progress | None,
    workers: Workers,
    warn: Callable[[str], None] | None,
    say: Say | None,
) -> SweepOutcome:
    seeds = request.seeds
    # once, before the workers: all get the models and tables (--model identified: one per seed)
    run_request, context = prepare_context(request.run, seeds=seeds, progress=say)
    jobs = [
        (speed, seed, name)
        for speed in request.speeds
        for seed in (seeds or (None,))
        for name in request.run.controllers
    ]
    saved = [job for job in jobs if job_paths(directory, job[0], job[2], job[1]).result.exists()]
    setup = job_setup(context, seeds or (run_request.seed,))
    check_setup(
        directory, {"seeds": to_record(setup)}, "sweep", lambda: _recorded_setups(directory, saved, run_request.seed)
    )
    pending = [job for job in jobs if job not in saved]
    if pending and warn is not None:  # the servo at the first speed to run (the bandwidths barely move with it)
        _, _, servo = job_plan(context, replace(run_request, speed=pending[0][0]))
        for line in servo.warnings(load_robot(context.task.robot).spec.joint_names):
            warn(line)
    done = len(jobs) - len(pending)
    if progress is not None:
        progress(done, len(jobs), "")
    with workers.runner(context, len(pending)) as runner:
        for speed, seed, name in pending:
            keep_log = seed is None or seed == seeds[0]
            runner.submit(
                (speed, seed, name), _job, (run_request, speed, seed, name, keep_log), _label(speed, seed, name)
            )
        while runner.running:
            (speed, seed, name), (record, log) = runner.next_finished()
            _save(directory, speed, seed, name, record, log)
            done += 1
            if progress is not None:
                progress(done, len(jobs), _label(speed, seed, name))
    samples = None if seeds is None else {seed: collect(directory, RunResult, seed) for seed in seeds}
    return SweepOutcome(
        directory,
        collect(directory, RunResult, None if seeds is None else seeds[0]),
        ran=len(pending),
        skipped=len(jobs) - len(pending),
        samples=samples,
    )


def execute_sweep(
    request: SweepRequest,
    out_dir: Path | None,
    *,
    progress: Progress | None = None,
    warn: Say | None = None,
    say: Say | None = None,
    finish: Callable[[SweepOutcome], T] | None = None,
) -> tuple[SweepOutcome, T | None]:
    """The ``sweep`` command: run (or resume) the sweep, write the combined ``results.json``, then
    ``finish(outcome)`` (what the command adds: the reports, the recording) while the directory is still held."""
    request = request.validated()
    with job_workers(request.jobs, request.scheduler) as workers:  # first: an unreachable scheduler writes nothing
        directory = out_dir if out_dir is not None else new_run_dir(f"{load_task(request.run.task).name}-sweep")
        with job_directory(directory, "sweep", created=out_dir is None):
            outcome = run_sweep(request, directory, progress=progress, workers=workers, warn=warn, say=say)
            samples = (
                None
                if outcome.samples is None
                else tuple(SeedRuns(seed, tuple(runs)) for seed, runs in outcome.samples.items())
            )
            write_result(
                outcome.directory / RESULTS_FILE,
                SweepResult(
                    FORMAT_VERSION, outcome.run_results[0].task, request.speeds, tuple(outcome.run_results), samples
                ),
            )
            finished = finish(outcome) if finish is not None else None
    return outcome, finished


def _recorded_setups(
    directory: Path, saved: list[tuple[float, int | None, str]], default_seed: int
) -> tuple[tuple[Path, dict], ...]:
    """What the first saved run of each seed records of its model and table (:class:`SeedSetup`'s fields), for a
    directory saved before its setup file (the check then compares them)."""
    first: dict[int, Path] = {}
    for speed, seed, name in saved:
        first.setdefault(default_seed if seed is None else seed, job_paths(directory, speed, name, seed).result)
    recorded = []
    for seed, path in first.items():
        run = read_record(path).get("run")
        table = run.get("table") if isinstance(run, dict) else None
        if not isinstance(table, dict):
            continue  # not a job result: collecting the results names it
        said = {f.name: table[f.name] for f in fields(SeedSetup) if f.name in table}
        if isinstance(run.get("model"), dict) and "content_sha256" in run["model"]:  # a run from before --model: none
            said["model_sha256"] = run["model"]["content_sha256"]
        recorded.append((path, {"seeds": {str(seed): said}}))
    return tuple(recorded)


def _label(speed: float, seed: int | None, name: str) -> str:
    return f"speed {speed:g} {name}" + ("" if seed is None else f" seed {seed}")


def _job(
    context: JobContext, argument: tuple[RunRequest, float, int | None, str, bool]
) -> tuple[JobRecord, bytes | None]:
    """One (speed, seed, controller) run where a worker runs it: the result record and (if kept) the tick log
    as the bytes of its file."""
    run_request, speed, seed, name, keep_log = argument
    request = replace(run_request, speed=speed) if seed is None else replace(run_request, speed=speed, seed=seed)
    simulated, run = simulate_job(context, request, name)
    record = JobRecord(FORMAT_VERSION, name, run, simulated.metrics, simulated.cycles)
    return record, log_bytes(simulated.log) if keep_log else None


def _save(directory: Path, speed: float, seed: int | None, name: str, record: JobRecord, log: bytes | None) -> None:
    """A job's files, the log first and the result (the marker of a finished job) last."""
    paths = job_paths(directory, speed, name, seed)
    if log is not None:
        save_log_bytes(paths.log, log)
    write_result(paths.result, record)
