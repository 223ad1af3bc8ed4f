"""``csm-pipeline tune``: per controller, the gross and fine speed factors of the shortest cycle that passes
with the fine moves tracked within a required precision.

Each controller's search (:mod:`.search`) asks for batches of (gross, fine) speed pairs;
the scheduler here runs the batches of every controller side by side on ``jobs`` worker processes, so both
cores stay busy while one search bisects. Every run is saved as it finishes
(``tune_runs/<controller>/gross_<g>_fine_<f>.json``); the same command on the same directory reuses them, so an
interrupted tune resumes without redoing work (the searches are deterministic and ask for the same points).
The chosen point of each controller is then verified by a fresh run (``verify.json``), whose figures are the
answer.

**The gain axis**: each controller is tuned over servo bandwidths too (``bandwidths``, default max, 0.5max and
20 rad/s; a fixed value above a joint's max is taken at max, so no gain above it is tried; csm-1978 keeps the
paper's 20 rad/s): every candidate's speed bracket (the first's whole, the others' without the grid points whose
plan alone lasts as long as the best ok cycle so far), then the speed search of the candidate whose bracket holds
the shortest ok cycle (:func:`~csm_pipeline.study.search.gain_search`). Runs are saved under
``tune_runs/<controller>/bandwidth_<b>/``.

**Settling before a fine move**: a fine move starts where the move before it was accepted as settled, so a tune
at precision P would otherwise measure that move's tolerance (the task's 1 mm pre-grasp) instead of the
controller. As a cell's in-position zone before a precise move (ABB's ``fine``, KUKA's exact stop), every move a
fine move follows must settle within ``FINE_ENTRY_FRACTION`` × P (or its own tolerance, if tighter): the fine
move's own error keeps the rest of P, and the settling time it costs counts in the cycle.

The directory remembers what it was started with (``tune_request.json``). The runs go to local worker processes
or, with ``scheduler``, to the workers of a Dask cluster (:mod:`.workers`, :mod:`.cluster`); this process saves
each as it comes back.

**Monte Carlo over model error** (``model_error_samples`` K): each point the search asks for runs on K seeded
worlds (seeds ``seed`` … ``seed`` + K − 1; ``.../gross_<g>_fine_<f>/seed_<n>.json``), and the search sees the
point through its 95th percentiles (:mod:`.statistics`, nearest rank, a run that did not
pass counting as +∞): a point is ok when at least 95 % of the seeds pass with their fine-move error within the
precision, and its cycle time is the 95th-percentile one — the tune answers for 95 % of the arms.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

from csm_pipeline.execution.metrics import ControllerMetrics
from csm_pipeline.execution.servo import BandwidthChoice
from csm_pipeline.execution.simulate import settle_tolerances
from csm_pipeline.io.records import read_result, to_record, write_result
from csm_pipeline.io.run_store import (
    FORMAT_VERSION,
    RESULTS_FILE,
    SWEEP_FILE,
    TUNE_FILE,
    TUNE_REQUEST_FILE,
    TUNE_RUNS_FOLDER,
    check_setup,
    claimed_directory,
    job_directory,
    new_run_dir,
    write_json,
)
from csm_pipeline.progress import Progress, Say
from csm_pipeline.robots import load_robot
from csm_pipeline.study.cluster import job_workers
from csm_pipeline.study.jobs import JobContext, check_table_size, job_setup, planned, prepare_context, simulate_job
from csm_pipeline.study.models import check_model_option
from csm_pipeline.study.requests import FINE_ENTRY_FRACTION, RunRequest, TuneRequest
from csm_pipeline.study.results import PointRecord
from csm_pipeline.study.search import LOWEST_SPEED, GainSearchResult, Outcome, Point, gain_search, max_gain_runs
from csm_pipeline.study.statistics import METHOD, PERCENTILE, point_statistics, ranked
from csm_pipeline.study.workers import JobRunner, Workers
from csm_pipeline.tasks import load_task
from csm_pipeline.tasks.spec import MoveStep

CSM = "csm"


@dataclass(frozen=True)
class TuneOutcome:
    directory: Path
    summary: dict  # the tune.json structure
    ran: int  # runs simulated by this call (the rest were read back)


def run_path(directory: Path, controller: str, bandwidth: str, point: Point, seed: int | None = None) -> Path:
    name = f"gross_{point.gross_speed!r}_fine_{point.fine_speed!r}"
    folder = directory / TUNE_RUNS_FOLDER / controller / f"bandwidth_{bandwidth}"
    return folder / f"{name}.json" if seed is None else folder / name / f"seed_{seed}.json"


def verify_path(directory: Path, controller: str, seed: int | None = None) -> Path:
    folder = directory / TUNE_RUNS_FOLDER / controller
    return folder / "verify.json" if seed is None else folder / "verify" / f"seed_{seed}.json"


def run_tune(
    request: TuneRequest,
    directory: Path,
    *,
    progress: Progress | None = None,
    workers: Workers | None = None,
    say: Say | None = None,
) -> TuneOutcome:
    """Run (or resume) the tune in ``directory`` on ``workers`` (default: the request's: a local pool, or the
    cluster at its scheduler); ``say``: a line per identification (``--model identified``), before the runs."""
    request = request.validated()
    task = load_task(request.run.task)
    robot = load_robot(task.robot)
    request = replace(
        request,
        run=replace(request.run.for_robot(robot), fine_entry_tolerance_mm=FINE_ENTRY_FRACTION * request.precision_mm),
    )
    # a model that is not one of the task's robot, and a table of it too big to build, are refused before the claim
    check_table_size(request.run, check_model_option(request.run, robot))
    if workers is None:
        with job_workers(request.jobs, request.scheduler) as workers:  # an unreachable scheduler: before the claim
            return run_tune(request, directory, progress=progress, workers=workers, say=say)
    with claimed_directory(
        directory, TUNE_REQUEST_FILE, request.identity(), "tune", (RESULTS_FILE, SWEEP_FILE)
    ) as directory:
        return _tune_claimed(request, directory, task.name, robot.spec.name, progress, workers, say)


def _tune_claimed(
    request: TuneRequest,
    directory: Path,
    task: str,
    robot: str,
    progress: Progress | None,
    workers: Workers,
    say: Say | None,
) -> TuneOutcome:
    seeds = tuple(request.run.seed if seed is None else seed for seed in request.seeds)
    run_request, context = prepare_context(request.run, seeds=seeds, progress=say)  # once, before the workers
    check_setup(directory, {"seeds": to_record(job_setup(context, seeds))}, "tune")
    names = request.run.controllers
    candidates = {name: {b.text: b for b in request.candidates(name)} for name in names}

    def plan_duration_s(point: Point) -> float:
        """A cycle at ``point`` is never shorter than its plan (moves and dwells): the gain search's bound (the
        shortest seed's, where each seed's model plans its own)."""
        at = replace(run_request, gross_speed=point.gross_speed, fine_speed=point.fine_speed)
        return min(planned(context, replace(at, seed=seed)).motion_time_s for seed in seeds)

    searches = {
        name: gain_search(
            request.precision_mm, tuple(candidates[name]), lower_bound=plan_duration_s, max_speed=request.max_speed
        )
        for name in names
    }
    total = sum(max_gain_runs(len(candidates[name]), LOWEST_SPEED, request.max_speed) + 1 for name in names) * len(
        request.seeds
    )
    with workers.runner(context, total) as runner:
        state = _Scheduler(run_request, candidates, request.seeds, directory, runner, progress, total)
        results = state.run_searches(searches)
        verified = state.verify(
            {name: (result.bandwidth, result.result.best) for name, result in results.items() if result.result.met}
        )
    summary = tune_summary(request, task, robot, results, verified, _tolerances(context, run_request))
    write_json(directory / TUNE_FILE, summary)
    if progress is not None:
        progress(total, total, "")
    return TuneOutcome(directory, summary, state.ran)


def execute_tune(
    request: TuneRequest,
    out_dir: Path | None,
    *,
    progress: Progress | None = None,
    say: Say | None = None,
    finish: Callable[[TuneOutcome], object] | None = None,
) -> TuneOutcome:
    """The ``tune`` command: run (or resume) the searches and write ``tune.json``, then ``finish(outcome)``
    (what the command adds: the reports) while the directory is still held."""
    request = request.validated()
    with job_workers(request.jobs, request.scheduler) as workers:  # first: an unreachable scheduler writes nothing
        directory = out_dir if out_dir is not None else new_run_dir(f"{load_task(request.run.task).name}-tune")
        with job_directory(directory, "tune", created=out_dir is None):
            outcome = run_tune(request, directory, progress=progress, workers=workers, say=say)
            if finish is not None:
                finish(outcome)
    return outcome


class _Scheduler:
    """Runs the points the searches ask for (each on every seed) on a :class:`JobRunner`, reading back the runs
    a previous call already saved and saving each new one as it comes back."""

    def __init__(
        self,
        run_request: RunRequest,
        candidates: dict[str, dict[str, BandwidthChoice]],
        seeds: tuple[int | None, ...],
        directory: Path,
        runner: JobRunner,
        progress: Progress | None,
        total: int,
    ):
        self._run = run_request
        self._candidates = candidates
        self._seeds = seeds
        self._directory = directory
        self._runner = runner
        self._progress = progress
        self._total = total
        self._done = 0
        self.ran = 0

    def _tick(self, finished: str) -> None:
        self._done += 1
        if self._progress is not None:
            self._progress(min(self._done, self._total), self._total, finished)

    def _gather(self, paths: dict[tuple, tuple[Path, bool]]) -> dict[tuple, PointRecord]:
        """Run (or read back, unless fresh) every (controller, point, seed) job; tick the progress as each
        finishes; save each new record as it comes back."""
        done: dict[tuple, PointRecord] = {}
        for key, (path, fresh) in paths.items():
            if not fresh and path.exists():
                done[key] = read_result(path, PointRecord)
                self._tick(_label(*key))
            else:
                self.ran += 1
                name, bandwidth, point, seed = key
                self._runner.submit(
                    key, _point_job, (self._run, name, self._candidates[name][bandwidth], point, seed), _label(*key)
                )
        while self._runner.running:
            key, record = self._runner.next_finished()
            write_result(paths[key][0], record)
            done[key] = record
            self._tick(_label(*key))
        return done

    def _outcomes(self, records: dict[tuple, PointRecord], points: list[tuple]) -> dict[tuple, Outcome]:
        return {
            (name, bandwidth, point): outcome_over_seeds(
                {seed: records[name, bandwidth, point, seed].metrics for seed in self._seeds}
            )
            for name, bandwidth, point in points
        }

    def run_searches(self, searches: dict) -> dict[str, GainSearchResult]:
        """Drive every search to its end, one round of batches at a time (all controllers' batches together)."""
        results: dict[str, GainSearchResult] = {}
        asking = {}
        for name, search in searches.items():
            asking[name] = next(search)
        while asking:
            points = [(name, bandwidth, point) for name, batch in asking.items() for bandwidth, point in batch]
            records = self._gather(
                {(*key, seed): (run_path(self._directory, *key, seed), False) for key in points for seed in self._seeds}
            )
            outcomes = self._outcomes(records, points)
            following = {}
            for name, batch in asking.items():
                try:
                    following[name] = searches[name].send([outcomes[name, *pair] for pair in batch])
                except StopIteration as stop:
                    results[name] = stop.value
            asking = following
        return {name: results[name] for name in searches}

    def verify(self, best: dict[str, tuple[str, Point]]) -> dict[str, Outcome]:
        """Fresh runs at each controller's chosen bandwidth and point (read back only if this tune already
        verified it)."""
        jobs = {}
        for name, (bandwidth, point) in best.items():
            for seed in self._seeds:
                path = verify_path(self._directory, name, seed)
                saved = read_result(path, PointRecord) if path.exists() else None
                fresh = saved is None or (saved.gross_speed, saved.fine_speed, saved.bandwidth) != (
                    point.gross_speed,
                    point.fine_speed,
                    bandwidth,
                )
                jobs[name, bandwidth, point, seed] = (path, fresh)
        keys = [(name, bandwidth, point) for name, (bandwidth, point) in best.items()]
        return {key[0]: outcome for key, outcome in self._outcomes(self._gather(jobs), keys).items()}


def _label(name: str, bandwidth: str, point: Point, seed: int | None) -> str:
    return f"{name} at {bandwidth} gross {point.gross_speed:.3g} fine {point.fine_speed:.3g}" + (
        "" if seed is None else f" seed {seed}"
    )


def _outcome(metrics: ControllerMetrics) -> Outcome:
    return Outcome(
        passed=bool(metrics.success),
        fine_max_error_mm=metrics.fine_max_error_mm,
        cycle_time_s=float(metrics.cycle_time_s),
        limiting_step=limiting_step(metrics),
    )


def outcome_over_seeds(metrics_by_seed: dict[int | None, ControllerMetrics]) -> Outcome:
    """What the search sees of a point: its one run, or over its seeds the 95th percentiles (nearest rank, a run
    that did not pass as +∞), so that the point is ok exactly when at least 95 % of the seeds pass within the
    precision. A point that does not pass on 95 % shows the seeds' nearest-rank 95th percentiles of their own
    figures (as one failed run shows its own); ``samples`` and ``success_rate`` say how many passed."""
    if list(metrics_by_seed) == [None]:
        return _outcome(metrics_by_seed[None])
    stats = point_statistics(metrics_by_seed)
    cycle, error = stats["cycle_time_s"], stats["fine_max_error_mm"]
    counted = dict(samples=stats["samples"], success_rate=stats["success_rate"])
    if cycle["p95"] is not None:
        return Outcome(
            passed=True,
            fine_max_error_mm=error["p95"],
            cycle_time_s=cycle["p95"],
            limiting_step=limiting_step(metrics_by_seed[error["p95_seed"]]),
            **counted,
        )
    error95, seed = ranked(
        {seed: math.inf if m.fine_max_error_mm is None else m.fine_max_error_mm for seed, m in metrics_by_seed.items()},
        PERCENTILE,
    )
    cycle95, _ = ranked({seed: float(m.cycle_time_s) for seed, m in metrics_by_seed.items()}, PERCENTILE)
    return Outcome(
        passed=False,
        fine_max_error_mm=error95,
        cycle_time_s=cycle95,
        limiting_step=None if error95 is None else limiting_step(metrics_by_seed[seed]),
        **counted,
    )


def limiting_step(metrics: ControllerMetrics) -> str | None:
    """The name of the fine move with the largest max tracking error (the one that sets the fine-move error)."""
    fine = [s for s in metrics.steps if s.kind == "fine" and s.max_error_mm is not None]
    return max(fine, key=lambda s: s.max_error_mm).name if fine else None


def _point_job(
    context: JobContext, argument: tuple[RunRequest, str, BandwidthChoice, Point, int | None]
) -> PointRecord:
    """One run where a worker runs it: controller ``name`` at the bandwidth and the point's speeds (on ``seed``'s
    world); its record."""
    run_request, name, bandwidth, point, seed = argument
    request = replace(
        run_request,
        gross_speed=point.gross_speed,
        fine_speed=point.fine_speed,
        controllers=(name,),
        bandwidth=bandwidth,
    )
    if seed is not None:
        request = replace(request, seed=seed)
    simulated, _ = simulate_job(context, request, name)
    return PointRecord(
        FORMAT_VERSION,
        name,
        bandwidth.text,
        point.gross_speed,
        point.fine_speed,
        simulated.metrics,
        seed,
        simulated.cycles,
    )


def _tolerances(context: JobContext, run_request: RunRequest) -> list[dict]:
    """The settle tolerance of every move of the task as the tune holds them (tune.md says which it used)."""
    moves = [step for step in context.task.steps if isinstance(step, MoveStep)]
    held = settle_tolerances(moves, run_request.fine_entry_tolerance_mm)
    return [
        {"step": move.name, "kind": move.kind, "task_tolerance_mm": move.tolerance_mm, "tolerance_mm": used}
        for move, used in zip(moves, held, strict=True)
    ]


def _floor(result: GainSearchResult, request: TuneRequest) -> dict:
    """Why a controller never met the precision: the smallest fine-move error any passing run reached (over its
    bandwidths), where and at which speeds, and how it changed from the slowest to the fastest passing run (a floor
    that slowing down does not lower is set by something other than tracking lag: a load the servo sags under,
    friction)."""
    passing = [
        (b, p, o)
        for b, search in result.searches.items()
        for p, o in search.history
        if o.passed and o.fine_max_error_mm is not None
    ]
    window = f"[{LOWEST_SPEED:g}, {request.max_speed:g}]"
    if not passing:
        return {
            "best_fine_max_error_mm": None,
            "reason": f"no run at speeds in {window} passes (some move never settles within its tolerance)",
        }
    bandwidth, point, best = min(passing, key=lambda item: item[2].fine_max_error_mm)
    slowest = min(passing, key=lambda item: max(item[1].gross_speed, item[1].fine_speed))
    fastest = max(passing, key=lambda item: min(item[1].gross_speed, item[1].fine_speed))
    return {
        "best_fine_max_error_mm": best.fine_max_error_mm,
        "best_bandwidth": bandwidth,
        "best_gross_speed": point.gross_speed,
        "best_fine_speed": point.fine_speed,
        "limiting_step": best.limiting_step,
        "reason": (
            f"no speed in {window} at any of its bandwidths tracks the fine moves within "
            f"{request.precision_mm:g} mm: the smallest fine-move error of a passing run is "
            f"{best.fine_max_error_mm:.3g} mm (bandwidth {bandwidth}, gross {point.gross_speed:.3g}, fine "
            f"{point.fine_speed:.3g}), in '{best.limiting_step}'; {slowest[2].fine_max_error_mm:.3g} mm at the "
            f"slowest passing run, {fastest[2].fine_max_error_mm:.3g} mm at the fastest"
        ),
    }


def tune_summary(
    request: TuneRequest,
    task: str,
    robot: str,
    results: dict[str, GainSearchResult],
    verified: dict[str, Outcome],
    tolerances: list[dict],
) -> dict:
    """``tune.json``: per controller its answer (the bandwidth and speeds, figures from the verification run)
    and every run the search made; the CSM's throughput gain over every other controller that met the
    precision; the settle tolerances used. Monte Carlo: every figure is the point's 95th percentile over its
    seeds, with the fraction of seeds that passed (``success_rate``)."""
    samples = len(request.seeds)
    controllers = {}
    for name, gain in results.items():
        result = gain.result
        runs = [
            {
                "bandwidth": b,
                "gross_speed": p.gross_speed,
                "fine_speed": p.fine_speed,
                "passed": o.passed,
                "fine_max_error_mm": o.fine_max_error_mm,
                "cycle_time_s": o.cycle_time_s,
                "limiting_step": o.limiting_step,
                "ok": o.ok(request.precision_mm),
            }
            | ({} if o.success_rate is None else {"success_rate": o.success_rate})
            for b, search in gain.searches.items()
            for p, o in search.history
        ]
        candidates = {
            b: {"met": search.met, "runs": search.runs * samples}
            | ({"cycle_time_s": search.best_outcome.cycle_time_s} if search.met else {})
            for b, search in gain.searches.items()
        }
        entry = {
            "met": result.met,
            "runs": (len(runs) + (1 if result.met else 0)) * samples,
            "search_runs": runs,
            "hit_max_speed": result.hit_max_speed,
            "bandwidths": candidates,
        }
        if result.met:
            check = verified[name]
            entry |= {
                "bandwidth": gain.bandwidth,
                "gross_speed": result.best.gross_speed,
                "fine_speed": result.best.fine_speed,
                "cycle_time_s": check.cycle_time_s,
                "cycles_per_hour": 3600.0 / check.cycle_time_s,
                "fine_max_error_mm": check.fine_max_error_mm,
                "limiting_step": check.limiting_step,
                "verified": check.ok(request.precision_mm),
                "search_cycle_time_s": result.best_outcome.cycle_time_s,
            } | ({} if check.success_rate is None else {"success_rate": check.success_rate})
        else:
            entry |= _floor(gain, request)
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
        "cycles": request.run.cycles,  # a learning controller's figures are its last cycle's
        "settle_tolerances": tolerances,
        "fine_entry_fraction": FINE_ENTRY_FRACTION,
        "bandwidths": [b.text for b in request.bandwidths],
        "method": (
            "per controller and candidate bandwidth (at most max; csm-1978: the paper's 20 rad/s): one speed "
            "for both kinds of move on the grid "
            f"{LOWEST_SPEED:g}·2^k up to {request.max_speed:g} (all of it: error need not be monotonic), "
            "then the fine speed with the gross moves at the fastest ok grid speed (the grid above it, then "
            "geometric bisection to 2 %), then the gross speed the same way with the fine moves at that "
            "speed, for the bandwidth whose grid holds the shortest ok cycle; the answer is the ok run with the "
            "shortest cycle, verified by a fresh run; every move a fine move follows settles within "
            f"{FINE_ENTRY_FRACTION:g} x the precision (or its own tolerance, if tighter)"
            + (
                ""
                if request.model_error_samples is None
                else f"; every point on {samples} seeded worlds (seeds {request.seeds[0]}-{request.seeds[-1]}, model "
                f"error {request.run.model_error:g}), judged by its 95th percentiles ({METHOD}): ok when at "
                "least 95 % of the seeds pass within the precision, its cycle time the 95th-percentile one"
            )
        ),
        "model_error_samples": request.model_error_samples,
        "controllers": controllers,
        "csm_throughput_gain": gains,
    }
