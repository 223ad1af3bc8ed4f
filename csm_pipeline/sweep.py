"""``csm-pipeline sweep``: the same task at several speeds under each controller, resumable.

The table is built (or read from the cache) once, in this process, before any worker starts, and given to
each worker once (:mod:`csm_pipeline.jobs`). Each (speed, controller) pair is one job, run by a local worker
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
statistics over the seeds are :mod:`csm_pipeline.reports.monte_carlo`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from csm_pipeline.errors import ConfigError
from csm_pipeline.execution.metrics import run_metrics
from csm_pipeline.experiment import RunRequest
from csm_pipeline.io.run_store import (
    FORMAT_VERSION,
    SWEEP_FILE,
    claimed_directory,
    job_directory,
    new_run_dir,
    read_record,
    write_json,
)
from csm_pipeline.io.sweep_store import job_paths, load_log, log_bytes, save_log_bytes
from csm_pipeline.jobs import (
    JobContext,
    Workers,
    check_table_size,
    job_plan,
    job_workers,
    prepare_context,
    simulate_job,
)
from csm_pipeline.planning.limits import MAX_SPEED, MIN_SPEED
from csm_pipeline.robots import load_robot
from csm_pipeline.tasks import load_task

DEFAULT_SPEEDS = (0.5, 1.0, 1.5, 2.0, 3.0, 4.0)
MAX_SAMPLES = 10_000  # model-error samples per point


def check_samples(samples: int | None, run: RunRequest, source: str) -> None:
    """``--model-error-samples``: None, or an integer in [1, MAX_SAMPLES] on a world the seed changes."""
    if samples is None:
        return
    if isinstance(samples, bool) or not isinstance(samples, int) or not 1 <= samples <= MAX_SAMPLES:
        raise ConfigError(source, "model_error_samples", samples, f"must be an integer in [1, {MAX_SAMPLES}]")
    if samples > 1 and run.model_error == 0.0 and run.encoder_noise == 0.0:
        raise ConfigError(source, "--model-error-samples", samples,
                          "with --model-error 0 every seed is the same world; give a model error F > 0")


def check_scheduler(scheduler: str | None, jobs: int | None, source: str) -> None:
    if scheduler is not None and not scheduler.strip():
        raise ConfigError(source, "--scheduler", scheduler, "give the scheduler's address, e.g. tcp://host:8786")
    if scheduler is not None and jobs is not None:
        raise ConfigError(source, "--jobs", jobs, "sets local worker processes; with --scheduler the cluster's "
                                                  "workers run the jobs: give one of the two")


@dataclass(frozen=True)
class SweepRequest:
    run: RunRequest  # its ``speed`` is ignored: ``speeds`` are swept
    speeds: tuple[float, ...] = DEFAULT_SPEEDS
    jobs: int | None = None
    model_error_samples: int | None = None  # K: every point on seeds run.seed ... run.seed + K - 1
    scheduler: str | None = None  # a Dask scheduler's address; None: the local process pool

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
        check_samples(self.model_error_samples, self.run, "sweep")
        check_scheduler(self.scheduler, self.jobs, "sweep")
        return replace(self, speeds=tuple(sorted(speeds)))

    @property
    def seeds(self) -> tuple[int, ...] | None:
        """The Monte Carlo seeds (None: one world, ``run.seed``, in the plain layout)."""
        if self.model_error_samples is None:
            return None
        return tuple(range(self.run.seed, self.run.seed + self.model_error_samples))

    def identity(self) -> dict:
        """What makes two sweeps the same (resume is only allowed onto the same); controllers as a set. Where
        the jobs run is not part of it: a sweep started on a cluster may resume locally."""
        run = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self.run).items() if k not in ("speed", "use_cache")}
        run["controllers"] = sorted(run["controllers"])
        identity = {"run": run, "speeds": list(self.speeds)}
        if self.model_error_samples is not None:
            identity["model_error_samples"] = self.model_error_samples
        return identity


@dataclass(frozen=True)
class SweepOutcome:
    directory: Path
    run_results: list[dict]  # one run result (the results.json structure) per speed (Monte Carlo: the first seed's)
    ran: int
    skipped: int
    samples: dict[int, list[dict]] | None = None  # Monte Carlo: the run results of every seed


Progress = Callable[[int, int, str], None]  # (runs done, runs in all, the job that just finished or "")


def run_sweep(request: SweepRequest, directory: Path, *, progress: Progress | None = None,
              workers: Workers | None = None, warn: Callable[[str], None] | None = None) -> SweepOutcome:
    """Run (or resume) the sweep in ``directory`` on ``workers`` (default: the request's: a local pool, or the
    cluster at its scheduler); ``warn``: a line per controller whose loop is unstable, before the jobs start."""
    request = request.validated()
    task = load_task(request.run.task)
    robot = load_robot(task.robot)
    request = replace(request, run=request.run.for_robot(robot))
    check_table_size(request.run, robot)  # a table too big to build is refused before the claim
    if workers is None:
        with job_workers(request.jobs, request.scheduler) as workers:  # an unreachable scheduler: before the claim
            return run_sweep(request, directory, progress=progress, workers=workers, warn=warn)
    with claimed_directory(directory, SWEEP_FILE, request.identity(), "sweep", ("results.json",)) as directory:
        return _run_claimed(request, directory, progress, workers, warn)


def _run_claimed(request: SweepRequest, directory: Path, progress: Progress | None, workers: Workers,
                 warn: Callable[[str], None] | None) -> SweepOutcome:
    run_request, context = prepare_context(request.run)  # once, before the workers: all get one table
    seeds = request.seeds
    jobs = [(speed, seed, name) for speed in request.speeds for seed in (seeds or (None,))
            for name in request.run.controllers]
    pending = [job for job in jobs if not job_paths(directory, job[0], job[2], job[1]).result.exists()]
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
            runner.submit((speed, seed, name), _job, (run_request, speed, seed, name, keep_log),
                          _label(speed, seed, name))
        while runner.running:
            (speed, seed, name), (record, log) = runner.next_finished()
            _save(directory, speed, seed, name, record, log)
            done += 1
            if progress is not None:
                progress(done, len(jobs), _label(speed, seed, name))
    samples = None if seeds is None else {seed: collect(directory, seed) for seed in seeds}
    return SweepOutcome(directory, collect(directory, None if seeds is None else seeds[0]), ran=len(pending),
                        skipped=len(jobs) - len(pending), samples=samples)


def execute_sweep(request: SweepRequest, out_dir: Path | None, *, progress: Progress | None = None,
                  record: Callable[[SweepOutcome], Path | None] | None = None,
                  warn: Callable[[str], None] | None = None) -> tuple[SweepOutcome, dict, Path | None]:
    """The ``sweep`` command: run (or resume) the sweep, then write the combined ``results.json`` and the
    reports (and, for a Monte Carlo sweep, the statistics over the seeds), then ``record(outcome)`` (the
    recording's path) while the directory is still held."""
    from csm_pipeline.reports.directory import report_directory

    request = request.validated()
    with job_workers(request.jobs, request.scheduler) as workers:  # first: an unreachable scheduler writes nothing
        directory = out_dir if out_dir is not None else new_run_dir(f"{load_task(request.run.task).name}-sweep")
        with job_directory(directory, "sweep", created=out_dir is None):
            outcome = run_sweep(request, directory, progress=progress, workers=workers, warn=warn)
            results = {"format_version": FORMAT_VERSION, "task": outcome.run_results[0]["task"],
                       "speeds": list(request.speeds), "runs": outcome.run_results}
            if outcome.samples is not None:
                results["samples"] = [{"seed": seed, "runs": runs} for seed, runs in outcome.samples.items()]
            write_json(outcome.directory / "results.json", results)
            summary, _ = report_directory(outcome.directory, outcome.run_results, outcome.samples)
            recording = record(outcome) if record is not None else None
    return outcome, summary, recording


def sample_seeds(directory: Path) -> list[int]:
    """The seeds a Monte Carlo sweep directory holds results of (none: a plain sweep)."""
    return sorted({int(path.name.removeprefix("seed_")) for path in (directory / "results").glob("speed_*/seed_*")
                   if path.is_dir() and path.name.removeprefix("seed_").isdigit()})


def collect(directory: Path, seed: int | None = None) -> list[dict]:
    """The saved job results grouped into one run result per speed (the ``results.json`` structure); in a
    Monte Carlo sweep directory, those of ``seed`` (default: its first seed)."""
    if seed is None:
        seeds = sample_seeds(directory)
        seed = seeds[0] if seeds else None
    by_speed: dict[float, dict] = {}
    pattern = "speed_*/*.json" if seed is None else f"speed_*/seed_{int(seed)}/*.json"
    for path in sorted((directory / "results").glob(pattern)):
        job = read_record(path)
        run = by_speed.setdefault(job["run"]["speed"], {**job["run"], "controllers": {}})
        run["controllers"][job["controller"]] = job["metrics"]
    return [by_speed[s] for s in sorted(by_speed)]


def collect_samples(directory: Path) -> dict[int, list[dict]] | None:
    """Every seed's run results of a Monte Carlo sweep directory (None: a plain sweep)."""
    seeds = sample_seeds(directory)
    return {seed: collect(directory, seed) for seed in seeds} if seeds else None


def logs(directory: Path, run_results: list[dict]) -> dict[tuple[float, str], object]:
    """The saved tick logs of every (speed, controller) job, for the recording (in a Monte Carlo sweep, the
    runs' own seed: the first, the only one whose logs are kept)."""
    seed = (lambda run: run["request"]["seed"]) if sample_seeds(directory) else (lambda run: None)
    return {(run["speed"], name): load_log(job_paths(directory, run["speed"], name, seed(run)).log)
            for run in run_results for name in run["controllers"]}


def _label(speed: float, seed: int | None, name: str) -> str:
    return f"speed {speed:g} {name}" + ("" if seed is None else f" seed {seed}")


def _job(context: JobContext, argument: tuple[RunRequest, float, int | None, str, bool]) -> tuple[dict, bytes | None]:
    """One (speed, seed, controller) run where a worker runs it: the result record and (if kept) the tick log
    as the bytes of its file."""
    run_request, speed, seed, name, keep_log = argument
    request = replace(run_request, speed=speed) if seed is None else replace(run_request, speed=speed, seed=seed)
    log, run = simulate_job(context, request, name)
    record = {"format_version": FORMAT_VERSION, "controller": name, "run": run, "metrics": run_metrics(log)}
    return record, log_bytes(log) if keep_log else None


def _save(directory: Path, speed: float, seed: int | None, name: str, record: dict, log: bytes | None) -> None:
    """A job's files, the log first and the result (the marker of a finished job) last."""
    paths = job_paths(directory, speed, name, seed)
    if log is not None:
        save_log_bytes(paths.log, log)
    write_json(paths.result, record)
