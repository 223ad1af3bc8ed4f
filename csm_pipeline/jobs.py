"""The jobs of the larger commands (``sweep``, ``tune``): what a worker computes, and where it runs.

**What every job shares** (:class:`JobContext`): the task, the run's configuration-space table and, when
``csm-1978`` runs, the paper's table. The command builds or reads the tables once, in its own process
(:func:`prepare_context`), and the context is handed to each worker once — inherited by (or pickled into) a
local worker process when it starts, scattered to every worker of a Dask cluster — never rebuilt or re-read
per job. A worker loads the robot model itself, once (a Drake plant does not travel), and checks it is the
model the table was built from.

**Where jobs run** (:func:`job_workers`): by default a local process pool (one process per core, or
``--jobs``; inline with one); with a scheduler address, the workers of that Dask cluster
(:mod:`csm_pipeline.cluster`, imported only then). Either way a :class:`JobRunner` takes jobs
``function(context, argument)`` and hands back ``(key, result)`` as each finishes; the caller saves each
result the moment it comes back, in its own process, so workers need no access to the output directory. A job
is a pure function of its argument and the context (seeded), so where it ran never changes a number.
"""

from __future__ import annotations

import collections
import hashlib
import multiprocessing
import os
import queue
import signal
from abc import ABC, abstractmethod
from collections.abc import Callable, Hashable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

from csm_pipeline.errors import CsmPipelineError, JobError, TableModelMismatchError
from csm_pipeline.execution.control_laws import CSM_1978, PAPER_TABLE
from csm_pipeline.execution.simulate import SimulationLog, simulate
from csm_pipeline.experiment import (
    RunRequest,
    drive_feedforward,
    make_law,
    nominal_inertia,
    planning_dynamics,
    run_summary,
    servo_settings,
    simulation_config,
    table_levels,
)
from csm_pipeline.io import plan_store
from csm_pipeline.io.table_store import load_or_build
from csm_pipeline.planning.dynamics import arm_models
from csm_pipeline.planning.plan import Plan
from csm_pipeline.robots import Robot, load_robot
from csm_pipeline.table import ConfigurationSpaceTable, TableRequest
from csm_pipeline.table.build import check_build_size
from csm_pipeline.tasks import Task, load_task
from csm_pipeline.world.task_analysis import analyse_task_world


@dataclass(frozen=True, eq=False)
class JobContext:
    """What the jobs of one command share; ``key`` names it (the task file, the table's model and levels) for
    the caches a worker keeps between jobs; ``plan_cache``: plans are read from and kept in the plan cache
    (:mod:`csm_pipeline.io.plan_store`) of the machine a job runs on."""

    key: str
    task: Task
    table: ConfigurationSpaceTable
    paper: ConfigurationSpaceTable | None  # csm-1978's table, if it runs
    plan_cache: bool = True  # read and keep plans in the plan cache of the machine the job runs on


def check_table_size(run_request: RunRequest, robot: Robot) -> None:
    """Refuse the run's table levels if the table would be too big to build (:func:`check_build_size`), before
    the command claims a directory."""
    check_build_size(robot, TableRequest(levels=table_levels(run_request, robot)))


def prepare_context(run_request: RunRequest, *, use_cache: bool = True, task: Task | None = None,
                    robot: Robot | None = None) -> tuple[RunRequest, JobContext]:
    """Build (or read) the tables the jobs need, in this process: the request with its levels set, and the
    context every worker is given (``task`` and ``robot``: the request's, when the caller has loaded them). Its
    key holds a digest of the task's content, so a process that runs a task file again after it changed plans
    it again."""
    task = load_task(run_request.task) if task is None else task
    robot = load_robot(task.robot) if robot is None else robot
    levels = table_levels(run_request, robot)
    table = load_or_build(robot, TableRequest(levels=levels), use_cache=use_cache)
    paper = load_or_build(robot, PAPER_TABLE, use_cache=use_cache) if CSM_1978 in run_request.controllers else None
    run_request.payload.declared(robot, task)  # a part the controllers cannot be told of is refused here
    digest = hashlib.sha256(repr(task).encode()).hexdigest()[:16]
    key = f"{task.source}|{digest}|{robot.spec.content_sha256}|{levels}|{paper is not None}"
    return replace(run_request, levels=levels), JobContext(key, task, table, paper, use_cache)


@lru_cache(maxsize=4)
def _robot(source: str, model_sha256: str) -> Robot:
    """The robot model, loaded once per worker process; it must be the model the shipped table was built from
    (on a cluster, the same files must be at the same path on every worker)."""
    robot = load_robot(source)
    if robot.spec.content_sha256 != model_sha256:
        raise TableModelMismatchError(source, robot.spec.name, model_sha256, robot.spec.content_sha256)
    return robot


class _Recent:
    """A small least-recently-used cache of what consecutive jobs share (plans, worlds)."""

    def __init__(self, size: int):
        self._size = size
        self._items: collections.OrderedDict = collections.OrderedDict()

    def get(self, key: Hashable, make: Callable[[], object]):
        if key in self._items:
            self._items.move_to_end(key)
            return self._items[key]
        value = self._items[key] = make()
        if len(self._items) > self._size:
            self._items.popitem(last=False)
        return value


_PLANS = _Recent(8)  # by speeds: the plan does not depend on the seeded world
_WORLDS = _Recent(16)  # by the whole request (seed included)


def job_plan(context: JobContext, run_request: RunRequest):
    """The plan at the request's gross and fine speeds, the world it meets and the servo settings (shared by the
    jobs of one speed and seed)."""
    robot = _robot(context.task.robot, context.table.metadata.model_sha256)
    plan = planned(context, run_request)

    def world_and_servo():
        world = analyse_task_world(robot, run_request.world_config(robot), plan, context.task, run_request.period_s)
        return world, servo_settings(run_request, robot, context.table, nominal_inertia(robot), world, context.task)

    world, servo = _WORLDS.get((context.key, run_request), world_and_servo)
    return plan, world, servo


def planned(context: JobContext, run_request: RunRequest) -> Plan:
    """The plan at the request's gross and fine speeds (kept for the jobs that follow, and in the plan cache)."""
    robot = _robot(context.task.robot, context.table.metadata.model_sha256)
    gross, fine = run_request.speeds
    return _PLANS.get((context.key, gross, fine, run_request.torque_model),
                      lambda: _cached_plan(context, robot, gross, fine, run_request.torque_model))


def _cached_plan(context: JobContext, robot: Robot, gross: float, fine: float, torque_model: str) -> Plan:
    """The plan from the context's plan cache, or planned (and kept there)."""
    task = context.task
    dynamics = planning_dynamics(torque_model, context.table)

    def make() -> Plan:
        from csm_pipeline.planning.planner import plan_task  # the planners are imported only to plan

        return plan_task(task, gross, dynamics, fine_speed=fine)

    if not context.plan_cache:
        return make()
    frame = task.tool.frame or robot.spec.tool_frame
    models = lru_cache(maxsize=1)(lambda: arm_models(robot, frame, np.asarray(task.tool.p_FT), task.part, dynamics))
    key = plan_store.plan_key(context=context.key, gross=gross, fine=fine, torque_model=torque_model)
    path = plan_store.default_cache_dir() / f"{task.name}-{key}{plan_store.PLAN_SUFFIX}"
    return plan_store.load_or_plan(path, make, lambda holding: models()[1 if holding else 0])


def simulate_controller(context: JobContext, run_request: RunRequest, name: str,
                        progress: Callable[[float], None] | None = None) -> SimulationLog:
    """Controller ``name`` on the context's task at the request's speeds (``levels`` set): the tick log;
    ``progress``: :func:`~csm_pipeline.execution.simulate.simulate`'s."""
    task, table = context.task, context.table
    robot = _robot(task.robot, table.metadata.model_sha256)
    plan, world, servo = job_plan(context, run_request)
    law = make_law(name, robot, table, run_request.lookup, servo.nominal_inertia, context.paper)
    return simulate(plan, robot, task, law, servo.gains(name, robot.spec.effort_limits),
                    simulation_config(run_request, robot, world),
                    drive_feedforward(name, run_request, robot, world.config.profile), progress)


def simulate_job(context: JobContext, run_request: RunRequest, name: str) -> tuple[SimulationLog, dict]:
    """:func:`simulate_controller`'s log and the run's ``results.json`` structure without its ``controllers``."""
    log = simulate_controller(context, run_request, name)
    plan, world, servo = job_plan(context, run_request)
    task, table = context.task, context.table
    run = run_summary(run_request, task, _robot(task.robot, table.metadata.model_sha256), table, plan, servo, world, {},
                      context.paper)
    del run["controllers"]
    return log, run


_CLOCKS = None  # each of a run's simulations' simulated time so far, s: shared memory forked workers inherit


def simulation_clocks(count: int):
    """``count`` shared clocks (zero) that :func:`controller_job` advances; made before a run's workers fork."""
    global _CLOCKS
    _CLOCKS = multiprocessing.RawArray("d", count)
    return _CLOCKS


def controller_job(context: JobContext, argument: tuple[RunRequest, str, int]) -> SimulationLog:
    """One controller of a ``run`` where a worker runs it: :func:`simulate_controller` of (request, name), its
    simulated time kept in clock ``slot`` of :func:`simulation_clocks` (where the worker inherited them)."""
    run_request, name, slot = argument
    clocks = _CLOCKS

    def advanced(t_s: float) -> None:
        clocks[slot] = t_s

    return simulate_controller(context, run_request, name, None if clocks is None else advanced)


@contextmanager
def interrupts_to_this_thread() -> Iterator[None]:
    """Threads started inside (a pool's or a cluster client's helpers) never receive Ctrl-C: SIGINT is blocked
    while they start and they keep that mask, so the kernel delivers the signal to the thread that waits for
    the results. A SIGINT a helper thread took would only flag the interpreter while that wait, a lock no
    result ever releases, went on: the command would hang instead of stopping."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def ignore_interrupts() -> None:
    """Ctrl-C (SIGINT to the whole process group) is the parent's to handle; it stops the workers, so they
    print no traceback of their own."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


Job = Callable[[JobContext, object], object]  # a module-level function: it travels by name


def run_job(function: Job, context: JobContext, argument: object, label: str) -> object:
    """``function(context, argument)`` where a worker runs it; an error of ours comes back as one picklable
    :class:`JobError` naming the job (our errors' constructors take their data, which pickling would lose)."""
    try:
        return function(context, argument)
    except JobError:
        raise
    except CsmPipelineError as exc:
        raise JobError(label, str(exc)) from None


class JobRunner(ABC):
    """Runs jobs and hands back their results as they finish. Used as a context manager: leaving it normally
    waits for nothing (every submitted job was collected) and frees the workers; leaving it by an exception
    (Ctrl-C, a failed job) stops what is still running at once."""

    def __init__(self) -> None:
        self.running = 0

    @abstractmethod
    def submit(self, key: Hashable, function: Job, argument: object, label: str) -> None:
        """Start ``function(context, argument)``; ``label`` names the job in an error."""

    @abstractmethod
    def _next(self) -> tuple[Hashable, object]:
        """The key and result of a job that finished (blocking); raises the job's error."""

    def next_finished(self) -> tuple[Hashable, object]:
        if self.running <= 0:
            raise RuntimeError("no job is running")
        key, result = self._next()
        self.running -= 1
        return key, result

    @abstractmethod
    def close(self, completed: bool) -> None:
        """Free the workers (``completed``) or stop them at once."""

    def __enter__(self) -> JobRunner:
        return self

    def __exit__(self, kind, value, traceback) -> None:
        self.close(kind is None)


class InlineRunner(JobRunner):
    """One job at a time, in this process (``--jobs 1``), in the order submitted: each runs when its result is
    asked for, so the caller saves every result before the next job starts."""

    def __init__(self, context: JobContext):
        super().__init__()
        self._context = context
        self._waiting: collections.deque = collections.deque()

    def submit(self, key, function, argument, label) -> None:
        self._waiting.append((key, function, argument, label))
        self.running += 1

    def _next(self):
        key, function, argument, label = self._waiting.popleft()
        return key, run_job(function, self._context, argument, label)

    def close(self, completed: bool) -> None:
        self._waiting.clear()


_WORKER_CONTEXT: JobContext | None = None  # a pool worker's context, set once when it starts


def _start_pool_worker(context: JobContext) -> None:
    global _WORKER_CONTEXT
    ignore_interrupts()
    _WORKER_CONTEXT = context


def _pool_job(function: Job, argument: object, label: str) -> object:
    return run_job(function, _WORKER_CONTEXT, argument, label)


# How long the wait for a result blocks at a time. A Ctrl-C that comes just before that wait blocks (after the
# interpreter last looked for signals) flags the interpreter but interrupts nothing: an unbounded wait would go on
# for ever, and the command hang instead of stopping. A bounded one returns, and the interpreter raises it then.
INTERRUPT_CHECK_S = 0.2


class PoolRunner(JobRunner):
    """``workers`` local processes (forked where the platform allows: the context is then inherited, not
    copied), given the context once each as they start."""

    def __init__(self, context: JobContext, workers: int):
        super().__init__()
        method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
        with interrupts_to_this_thread():  # the pool's three handler threads start here
            self._pool = multiprocessing.get_context(method).Pool(workers, initializer=_start_pool_worker,
                                                                  initargs=(context,))
        self._finished: queue.SimpleQueue = queue.SimpleQueue()  # (key, result, error) of each finished job

    def submit(self, key, function, argument, label) -> None:
        self._pool.apply_async(_pool_job, (function, argument, label),
                               callback=lambda result: self._finished.put((key, result, None)),
                               error_callback=lambda error: self._finished.put((key, None, error)))
        self.running += 1

    def _next(self):
        while True:
            try:
                key, result, error = self._finished.get(timeout=INTERRUPT_CHECK_S)
                break
            except queue.Empty:
                continue  # back through the interpreter, which raises a Ctrl-C it was flagged
        if error is not None:
            raise error
        return key, result

    def close(self, completed: bool) -> None:
        if completed:
            self._pool.close()
            self._pool.join()
        else:
            self._pool.terminate()


class Workers(ABC):
    """Where a command's jobs run: :meth:`runner` starts a :class:`JobRunner` for one context."""

    @abstractmethod
    def runner(self, context: JobContext, jobs: int) -> JobRunner:
        """A runner for about ``jobs`` jobs sharing ``context``."""


@dataclass(frozen=True)
class LocalWorkers(Workers):
    processes: int | None = None  # None: one per core

    def runner(self, context: JobContext, jobs: int) -> JobRunner:
        workers = min(self.processes or os.cpu_count() or 1, max(jobs, 1))
        return InlineRunner(context) if workers == 1 else PoolRunner(context, workers)


@contextmanager
def job_workers(processes: int | None, scheduler: str | None) -> Iterator[Workers]:
    """The local pool, or the Dask cluster at ``scheduler`` (connected here: an unreachable one is a
    :class:`~csm_pipeline.errors.ClusterError` within :data:`~csm_pipeline.cluster.CONNECT_TIMEOUT_S` and
    :data:`~csm_pipeline.cluster.WORKER_WAIT_S`)."""
    if scheduler is None:
        yield LocalWorkers(processes)
        return
    from csm_pipeline.cluster import connect

    with connect(scheduler) as workers:
        yield workers
