"""``csm-pipeline tune``: per controller, the gross and fine speed factors of the shortest cycle that passes
with the fine moves tracked within a required precision.

Each controller's search (:mod:`csm_pipeline.tuning.search`) asks for batches of (gross, fine) speed pairs;
the scheduler here runs the batches of every controller side by side on ``jobs`` worker processes, so both
cores stay busy while one search bisects. Every run is saved as it finishes
(``tune_runs/<controller>/gross_<g>_fine_<f>.json``); the same command on the same directory reuses them, so an
interrupted tune resumes without redoing work (the searches are deterministic and ask for the same points).
The chosen point of each controller is then verified by a fresh run (``verify.json``), whose figures are the
answer. The directory remembers what it was started with (``tune_request.json``).
"""

from __future__ import annotations

import math
import multiprocessing
import os
import queue
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from csm_pipeline.errors import ConfigError
from csm_pipeline.execution.metrics import run_metrics
from csm_pipeline.experiment import RESULTS_FILE, RunRequest
from csm_pipeline.io.run_store import (
    FORMAT_VERSION,
    SWEEP_FILE,
    TUNE_FILE,
    TUNE_REQUEST_FILE,
    TUNE_RUNS_FOLDER,
    claimed_directory,
    directory_lock,
    new_run_dir,
    prepare_run_dir,
    read_record,
    write_json,
)
from csm_pipeline.jobs import check_table_size, ignore_interrupts, prepare_tables, simulate_job
from csm_pipeline.planning.limits import MAX_SPEED, MIN_SPEED
from csm_pipeline.robots import load_robot
from csm_pipeline.tasks import load_task
from csm_pipeline.tuning.search import MIN_SPEED as SEARCH_MIN_SPEED
from csm_pipeline.tuning.search import Outcome, Point, SearchResult, max_runs, speed_search

DEFAULT_MAX_SPEED = 4.0
CSM = "csm"

Progress = Callable[[int, int, str], None]  # (runs done, most runs in all, the run that just finished or "")


@dataclass(frozen=True)
class TuneRequest:
    run: RunRequest  # its speeds are what the search sets
    precision_mm: float
    max_speed: float = DEFAULT_MAX_SPEED
    jobs: int | None = None

    def validated(self) -> TuneRequest:
        self.run.validated()
        if self.run.gross_speed is not None or self.run.fine_speed is not None:
            raise ConfigError("tune", "--gross-speed/--fine-speed", (self.run.gross_speed, self.run.fine_speed),
                              "tune chooses both speeds; give neither")
        if isinstance(self.precision_mm, bool) or not (math.isfinite(self.precision_mm) and 0 < self.precision_mm <= 100):
            raise ConfigError("tune", "precision", self.precision_mm, "must be a number of mm in (0, 100]")
        low = max(MIN_SPEED, SEARCH_MIN_SPEED)
        if isinstance(self.max_speed, bool) or not (math.isfinite(self.max_speed) and low <= self.max_speed <= MAX_SPEED):
            raise ConfigError("tune", "max_speed", self.max_speed, f"must be a speed factor in [{low:g}, {MAX_SPEED:g}]")
        if self.jobs is not None and self.jobs < 1:
            raise ConfigError("tune", "jobs", self.jobs, "must be >= 1")
        return self

    def identity(self) -> dict:
        """What makes two tunes the same (resume is only allowed onto the same); controllers as a set."""
        run = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self.run).items()
               if k not in ("speed", "use_cache", "controllers")}
        return {"run": run, "controllers": sorted(self.run.controllers), "precision_mm": self.precision_mm,
                "max_speed": self.max_speed}


@dataclass(frozen=True)
class TuneOutcome:
    directory: Path
    summary: dict  # the tune.json structure
    ran: int  # runs simulated by this call (the rest were read back)


def run_path(directory: Path, controller: str, point: Point) -> Path:
    return directory / TUNE_RUNS_FOLDER / controller / f"gross_{point.gross_speed!r}_fine_{point.fine_speed!r}.json"


def verify_path(directory: Path, controller: str) -> Path:
    return directory / TUNE_RUNS_FOLDER / controller / "verify.json"


def run_tune(request: TuneRequest, directory: Path, *, progress: Progress | None = None) -> TuneOutcome:
    request = request.validated()
    task = load_task(request.run.task)
    robot = load_robot(task.robot)
    request = replace(request, run=replace(request.run, world=request.run.world_config(robot).profile))
    directory = prepare_run_dir(directory)
    check_table_size(request.run, robot)  # a table too big to build is refused before the claim
    with claimed_directory(directory, TUNE_REQUEST_FILE, request.identity(), "tune", (RESULTS_FILE, SWEEP_FILE)):
        return _tune_claimed(request, directory, task.name, robot.spec.name, progress)


def _tune_claimed(request: TuneRequest, directory: Path, task: str, robot: str, progress: Progress | None) -> TuneOutcome:
    run_request = prepare_tables(request.run)  # once, before the workers
    names = request.run.controllers
    searches = {name: speed_search(request.precision_mm, max_speed=request.max_speed) for name in names}
    total = len(names) * (max_runs(SEARCH_MIN_SPEED, request.max_speed) + 1)
    state = _Scheduler(run_request, directory, request.jobs, progress, total)
    completed = False
    try:
        results = state.run_searches(searches)
        verified = state.verify({name: result.best for name, result in results.items() if result.met})
        completed = True
    finally:
        state.close(completed)
    summary = tune_summary(request, task, robot, results, verified)
    write_json(directory / TUNE_FILE, summary)
    if progress is not None:
        progress(total, total, "")
    return TuneOutcome(directory, summary, state.ran)


def execute_tune(request: TuneRequest, out_dir: Path | None, *, progress: Progress | None = None) -> TuneOutcome:
    """The ``tune`` command: run (or resume) the searches, then write ``tune.json``, ``tune.md`` and the plot."""
    from csm_pipeline.io.report_files import write_tune_reports

    request = request.validated()
    directory = out_dir if out_dir is not None else new_run_dir(f"{load_task(request.run.task).name}-tune")
    with directory_lock(prepare_run_dir(directory), "tune"):
        outcome = run_tune(request, directory, progress=progress)
        write_tune_reports(outcome.directory, outcome.summary)
    return outcome


class _Scheduler:
    """Runs the points the searches ask for, in worker processes (or inline with one job), reading back the
    points a previous call already saved. Leaving it by an exception (Ctrl-C) stops the workers at once."""

    def __init__(self, run_request: RunRequest, directory: Path, jobs: int | None, progress: Progress | None, total: int):
        self._run = run_request
        self._directory = directory
        self._progress = progress
        self._total = total
        self._done = 0
        self.ran = 0
        self._finished: queue.SimpleQueue = queue.SimpleQueue()  # (key, record, error) of each finished job
        workers = jobs or os.cpu_count() or 1
        self._pool = None
        if workers > 1:
            context = multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn")
            self._pool = context.Pool(workers, initializer=ignore_interrupts)

    def close(self, completed: bool) -> None:
        if self._pool is not None:
            if completed:
                self._pool.close()
                self._pool.join()
            else:
                self._pool.terminate()

    def _tick(self, finished: str) -> None:
        self._done += 1
        if self._progress is not None:
            self._progress(min(self._done, self._total), self._total, finished)

    def _submit(self, key: tuple[str, Point], path: Path, fresh: bool) -> dict | None:
        """The saved record at ``path`` (unless ``fresh``), or None: a job now runs that will write it."""
        if not fresh and path.exists():
            return read_record(path)
        argument = (self._run, *key, str(path))
        self.ran += 1
        if self._pool is None:
            return _point_job(argument)
        self._pool.apply_async(_point_job, (argument,), callback=lambda record: self._finished.put((key, record, None)),
                               error_callback=lambda error: self._finished.put((key, None, error)))
        return None

    def _gather(self, paths: dict[tuple, tuple[Path, bool]]) -> dict[tuple, dict]:
        """Run or read back every job; tick the progress as each finishes."""
        done: dict[tuple, dict] = {}
        running = 0
        for key, (path, fresh) in paths.items():
            record = self._submit(key, path, fresh)
            if record is None:
                running += 1
            else:
                done[key] = record
                self._tick(_label(*key))
        for _ in range(running):
            key, record, error = self._finished.get()
            if error is not None:
                raise error
            done[key] = record
            self._tick(_label(*key))
        return done

    def run_searches(self, searches: dict) -> dict[str, SearchResult]:
        """Drive every search to its end, one round of batches at a time (all controllers' batches together)."""
        results: dict[str, SearchResult] = {}
        asking = {}
        for name, search in searches.items():
            asking[name] = next(search)
        while asking:
            records = self._gather({(name, point): (run_path(self._directory, name, point), False)
                                    for name, batch in asking.items() for point in batch})
            following = {}
            for name, batch in asking.items():
                outcomes = [_outcome(records[name, point]["metrics"]) for point in batch]
                try:
                    following[name] = searches[name].send(outcomes)
                except StopIteration as stop:
                    results[name] = stop.value
            asking = following
        return {name: results[name] for name in searches}

    def verify(self, best: dict[str, Point]) -> dict[str, dict]:
        """A fresh run at each controller's chosen point (read back only if this tune already verified it)."""
        jobs = {}
        for name, point in best.items():
            path = verify_path(self._directory, name)
            saved = read_record(path) if path.exists() else None
            fresh = saved is None or (saved["gross_speed"], saved["fine_speed"]) != (point.gross_speed, point.fine_speed)
            jobs[name, point] = (path, fresh)
        return {name: record for (name, _), record in self._gather(jobs).items()}


def _label(name: str, point: Point) -> str:
    return f"{name} gross {point.gross_speed:.3g} fine {point.fine_speed:.3g}"


def _outcome(metrics: dict) -> Outcome:
    return Outcome(passed=bool(metrics["success"]), fine_max_error_mm=metrics["fine_max_error_mm"],
                   cycle_time_s=float(metrics["cycle_time_s"]), limiting_step=limiting_step(metrics))


def limiting_step(metrics: dict) -> str | None:
    """The name of the fine move with the largest max tracking error (the one that sets the fine-move error)."""
    fine = [s for s in metrics["steps"] if s["kind"] == "fine" and s.get("max_error_mm") is not None]
    return max(fine, key=lambda s: s["max_error_mm"])["name"] if fine else None


def _point_job(argument: tuple[RunRequest, str, Point, str]) -> dict:
    """One run in a worker: controller ``name`` at the point's speeds; saves and returns its record."""
    run_request, name, point, path = argument
    request = replace(run_request, gross_speed=point.gross_speed, fine_speed=point.fine_speed, controllers=(name,))
    log, _ = simulate_job(request, name)
    record = {"format_version": FORMAT_VERSION, "controller": name, "gross_speed": point.gross_speed,
              "fine_speed": point.fine_speed, "metrics": run_metrics(log)}
    write_json(Path(path), record)
    return record


def _floor(result: SearchResult, request: TuneRequest) -> dict:
    """Why a controller never met the precision: the smallest fine-move error any passing run reached, where and
    at which speeds, and how it changed from the slowest to the fastest passing run (a floor that slowing down
    does not lower is set by something other than tracking lag: a load the servo sags under, friction)."""
    passing = [(p, o) for p, o in result.history if o.passed and o.fine_max_error_mm is not None]
    window = f"[{SEARCH_MIN_SPEED:g}, {request.max_speed:g}]"
    if not passing:
        return {"best_fine_max_error_mm": None,
                "reason": f"no run at speeds in {window} passes (some move never settles within its tolerance)"}
    point, best = min(passing, key=lambda item: item[1].fine_max_error_mm)
    slowest = min(passing, key=lambda item: max(item[0].gross_speed, item[0].fine_speed))
    fastest = max(passing, key=lambda item: min(item[0].gross_speed, item[0].fine_speed))
    return {
        "best_fine_max_error_mm": best.fine_max_error_mm,
        "best_gross_speed": point.gross_speed,
        "best_fine_speed": point.fine_speed,
        "limiting_step": best.limiting_step,
        "reason": (f"no speed in {window} tracks the fine moves within {request.precision_mm:g} mm: the smallest "
                   f"fine-move error of a passing run is {best.fine_max_error_mm:.3g} mm (gross {point.gross_speed:.3g}, "
                   f"fine {point.fine_speed:.3g}), in '{best.limiting_step}'; "
                   f"{slowest[1].fine_max_error_mm:.3g} mm at the slowest passing run, "
                   f"{fastest[1].fine_max_error_mm:.3g} mm at the fastest"),
    }


def tune_summary(request: TuneRequest, task: str, robot: str, results: dict[str, SearchResult],
                 verified: dict[str, dict]) -> dict:
    """``tune.json``: per controller its answer (from the verification run) and every run the search made; the
    CSM's throughput gain over every other controller that met the precision."""
    controllers = {}
    for name, result in results.items():
        runs = [{"gross_speed": p.gross_speed, "fine_speed": p.fine_speed, "passed": o.passed,
                 "fine_max_error_mm": o.fine_max_error_mm, "cycle_time_s": o.cycle_time_s,
                 "limiting_step": o.limiting_step, "ok": o.ok(request.precision_mm)} for p, o in result.history]
        entry = {"met": result.met, "runs": result.runs + (1 if result.met else 0), "search_runs": runs,
                 "hit_max_speed": result.hit_max_speed}
        if result.met:
            metrics = verified[name]["metrics"]
            entry |= {
                "gross_speed": result.best.gross_speed,
                "fine_speed": result.best.fine_speed,
                "cycle_time_s": metrics["cycle_time_s"],
                "cycles_per_hour": 3600.0 / metrics["cycle_time_s"],
                "fine_max_error_mm": metrics["fine_max_error_mm"],
                "limiting_step": limiting_step(metrics),
                "verified": bool(metrics["success"]) and metrics["fine_max_error_mm"] is not None
                and metrics["fine_max_error_mm"] <= request.precision_mm,
                "search_cycle_time_s": result.best_outcome.cycle_time_s,
            }
        else:
            entry |= _floor(result, request)
        controllers[name] = entry
    gains = {}
    if controllers.get(CSM, {}).get("met"):
        for name, entry in controllers.items():
            if name != CSM and entry["met"]:
                gains[name] = controllers[CSM]["cycles_per_hour"] / entry["cycles_per_hour"]
    return {
        "format_version": FORMAT_VERSION,
        "task": task,
        "robot": robot,
        "precision_mm": request.precision_mm,
        "max_speed": request.max_speed,
        "world": request.run.world,
        "method": ("per controller: one speed for both kinds of move on the grid "
                   f"{SEARCH_MIN_SPEED:g}·2^k up to {request.max_speed:g} (all of it: error need not be monotonic), "
                   "then the fine speed with the gross moves at the fastest ok grid speed (the grid above it, then "
                   "geometric bisection to 2 %), then the gross speed the same way with the fine moves at that "
                   "speed; the answer is the ok run with the shortest cycle, verified by a fresh run"),
        "controllers": controllers,
        "csm_throughput_gain": gains,
    }
