"""``csm-pipeline run``: plan a task, execute it under each controller, measure cycle time and precision.

:func:`run_experiment` does the whole job: load the task and its robot, build (or reuse from the cache) the
configuration-space table, plan the task at the speed factor, derive each controller's servo settings
(:mod:`.setup`), simulate each requested controller, compute the metrics. :func:`execute_run` is the command:
it claims the run directory, runs, and writes ``results.json`` and the reports.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeVar

import numpy as np

from csm_pipeline.execution.simulate import SimulationLog
from csm_pipeline.io.records import write_result
from csm_pipeline.io.run_store import (
    CYCLES_FIGURE,
    RECORDING_FILE,
    REPORT_FILES,
    RESULTS_FILE,
    SWEEP_FILE,
    SWEEP_FOLDERS,
    TUNE_FILE,
    TUNE_REQUEST_FILE,
    TUNE_RUNS_FOLDER,
    job_directory,
    new_run_dir,
    refuse_existing,
)
from csm_pipeline.progress import Say, SimulationProgress
from csm_pipeline.robots import load_robot
from csm_pipeline.study.jobs import ControllerRun, controller_job, job_plan, prepare_context, simulation_clocks
from csm_pipeline.study.models import DATASHEET, check_model_option
from csm_pipeline.study.requests import RunRequest
from csm_pipeline.study.results import RunResult, run_result
from csm_pipeline.study.workers import LocalWorkers, interrupts_to_this_thread
from csm_pipeline.table import ConfigurationSpaceTable
from csm_pipeline.tasks import load_task

T = TypeVar("T")  # what a command's finish adds


@dataclass(frozen=True)
class RunOutcome:
    """A run's result, its controllers' tick logs (for the recording; a learning controller's: its last cycle's),
    the table it used, and each learning controller's first cycle's log (``first_logs``)."""

    result: RunResult
    logs: dict[str, SimulationLog]
    table: ConfigurationSpaceTable
    first_logs: dict[str, SimulationLog] = field(default_factory=dict)


WATCH_S = 0.25  # how often a run's progress is reported


def run_experiment(
    request: RunRequest,
    *,
    progress: Say | None = None,
    jobs: int | None = None,
    warn: Say | None = None,
    simulated: SimulationProgress | None = None,
) -> RunOutcome:
    """The whole run: the tables, the plan, its world and servo settings in this process, then every controller's
    simulation, side by side in ``jobs`` local worker processes (default one per core; 1: here, one after
    another). The workers are forked after the plan is made and inherit it; each simulation is a pure function of
    the request, so where it ran changes no number. ``warn``: a line per controller whose loop is unstable,
    before it is simulated; ``simulated``: called every ``WATCH_S`` while the simulations run and once at the end,
    with the simulated time done and the plan's total over the controllers (:func:`_watching`)."""
    request = request.validated()
    task = load_task(request.task)
    robot = load_robot(task.robot)
    request = request.for_robot(robot)
    say = progress or (lambda message: None)
    job_request, context = prepare_context(  # levels set
        request, use_cache=request.use_cache, task=task, robot=robot, progress=say
    )
    model = context.model(request.seed)
    if model.summary.model != DATASHEET:
        say(f"model: {model.summary.model}")
    gross, fine = request.speeds
    say(f"plan: {task.name} at speed {gross:g} (gross), {fine:g} (fine)")
    plan, world, servo = job_plan(context, job_request)
    say(f"world: {world.config.profile}, model error {world.config.model_error:g} (seed {world.config.seed})")
    for line in servo.warnings(robot.spec.joint_names):
        (warn or say)(line)
    runs: dict[str, ControllerRun] = {}
    clocks = simulation_clocks(len(request.controllers))
    with _watching(clocks, plan.motion_time_s, simulated), LocalWorkers(jobs).runner(context, len(clocks)) as runner:
        for slot, name in enumerate(request.controllers):
            bandwidth = servo.controllers[name].bandwidth_rad_s
            say(f"simulate: {name} at {np.min(bandwidth):.4g}-{np.max(bandwidth):.4g} rad/s")
            runner.submit(name, controller_job, (job_request, name, slot), name)
        while runner.running:
            name, finished = runner.next_finished()
            runs[name] = finished
            clocks[request.controllers.index(name)] = math.inf  # done: counts in full
    runs = {name: runs[name] for name in request.controllers}
    metrics = {name: run.metrics for name, run in runs.items()}
    cycles = {name: run.cycles for name, run in runs.items() if run.cycles}
    resolution = {name: run.resolution for name, run in runs.items() if run.resolution is not None}
    return RunOutcome(
        result=run_result(
            request,
            task,
            robot,
            model.table,
            plan,
            servo,
            world,
            metrics,
            model.paper,
            cycles=cycles,
            model=model.summary,
            resolution=resolution,
        ),
        logs={name: run.log for name, run in runs.items()},
        table=model.table,
        first_logs={name: run.first for name, run in runs.items() if run.first is not None},
    )


@contextmanager
def _watching(clocks, planned_s: float, simulated: SimulationProgress | None) -> Iterator[None]:
    """While inside, ``simulated(done, total)`` every ``WATCH_S`` from a helper thread: the simulations' clocks
    summed, each counted up to the plan's duration (settling runs past it; a finished one counts in full)."""
    if simulated is None:
        yield
        return
    total = planned_s * len(clocks)
    stop = threading.Event()

    def report() -> None:
        simulated(float(sum(min(t, planned_s) for t in clocks)), total)

    def watch() -> None:
        while not stop.wait(WATCH_S):
            report()

    with interrupts_to_this_thread():  # the watcher never takes a Ctrl-C
        thread = threading.Thread(target=watch, name="simulation-progress", daemon=True)
        thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()
    report()


def write_results(outcome: RunOutcome, run_dir: Path) -> Path:
    path = run_dir / RESULTS_FILE
    write_result(path, outcome.result)
    return path


def execute_run(
    request: RunRequest,
    out_dir: Path | None,
    *,
    progress: Say | None = None,
    jobs: int | None = None,
    warn: Say | None = None,
    simulated: SimulationProgress | None = None,
    finish: Callable[[RunOutcome, Path], T] | None = None,
) -> tuple[RunOutcome, Path, T | None]:
    """The ``run`` command: check the output directory first (a named one must be writable and hold no
    results yet), run (``jobs``: :func:`run_experiment`'s), write ``results.json``, then ``finish(outcome,
    run_dir)`` (what the command adds: the reports, the recording) while the directory is still held."""
    request = request.validated()
    task = load_task(request.task)
    robot = load_robot(task.robot)
    check_model_option(request.for_robot(robot), robot)  # refused before a directory is claimed
    with job_directory(
        new_run_dir(task.name) if out_dir is None else out_dir, "run", created=out_dir is None
    ) as run_dir:
        # every file a run writes, and a sweep's (an interrupted sweep would later overwrite this run)
        refuse_existing(
            run_dir,
            (
                RESULTS_FILE,
                *REPORT_FILES,
                CYCLES_FIGURE,
                RECORDING_FILE,
                SWEEP_FILE,
                *SWEEP_FOLDERS,
                TUNE_REQUEST_FILE,
                TUNE_FILE,
                TUNE_RUNS_FOLDER,
            ),
        )
        outcome = run_experiment(request, progress=progress, jobs=jobs, warn=warn, simulated=simulated)
        write_results(outcome, run_dir)
        finished = finish(outcome, run_dir) if finish is not None else None
    return outcome, run_dir, finished
