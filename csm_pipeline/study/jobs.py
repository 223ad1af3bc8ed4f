"""The jobs of the commands: what every job shares (:class:`JobContext`: the task and the tables, built once in
the command's process by :func:`prepare_context`) and what a worker computes (a controller's simulation at a
request's speeds and seed). A worker loads the robot model itself, once (a Drake plant does not travel), and
checks it is the model the table was built from. A job is a pure function of its argument and the context
(seeded), so where it ran never changes a number.
"""

from __future__ import annotations

import collections
import hashlib
import multiprocessing
from collections.abc import Callable, Hashable
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

from csm_pipeline.errors import TableModelMismatchError
from csm_pipeline.execution.control_laws import CSM_1978, PAPER_TABLE
from csm_pipeline.execution.max_servo import nominal_inertia
from csm_pipeline.execution.simulate import SimulationLog, simulate
from csm_pipeline.io import plan_store
from csm_pipeline.io.table_store import load_or_build
from csm_pipeline.planning.dynamics import arm_models
from csm_pipeline.planning.plan import Plan
from csm_pipeline.robots import Robot, load_robot
from csm_pipeline.study.requests import RunRequest
from csm_pipeline.study.results import RunResult, run_result
from csm_pipeline.study.setup import (
    drive_feedforward,
    make_law,
    planning_dynamics,
    servo_settings,
    simulation_config,
    table_levels,
)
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


def prepare_context(
    run_request: RunRequest, *, use_cache: bool = True, task: Task | None = None, robot: Robot | None = None
) -> tuple[RunRequest, JobContext]:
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
    return _PLANS.get(
        (context.key, gross, fine, run_request.torque_model),
        lambda: _cached_plan(context, robot, gross, fine, run_request.torque_model),
    )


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


def simulate_controller(
    context: JobContext, run_request: RunRequest, name: str, progress: Callable[[float], None] | None = None
) -> SimulationLog:
    """Controller ``name`` on the context's task at the request's speeds (``levels`` set): the tick log;
    ``progress``: :func:`~csm_pipeline.execution.simulate.simulate`'s."""
    task, table = context.task, context.table
    robot = _robot(task.robot, table.metadata.model_sha256)
    plan, world, servo = job_plan(context, run_request)
    law = make_law(name, robot, table, run_request.lookup, servo.nominal_inertia, context.paper)
    return simulate(
        plan,
        robot,
        task,
        law,
        servo.gains(name, robot.spec.effort_limits),
        simulation_config(run_request, robot, world),
        drive_feedforward(name, run_request, robot, world.config.profile),
        progress,
    )


def simulate_job(context: JobContext, run_request: RunRequest, name: str) -> tuple[SimulationLog, RunResult]:
    """:func:`simulate_controller`'s log and the run's result without its controllers' metrics."""
    log = simulate_controller(context, run_request, name)
    plan, world, servo = job_plan(context, run_request)
    task, table = context.task, context.table
    run = run_result(
        run_request, task, _robot(task.robot, table.metadata.model_sha256), table, plan, servo, world, {}, context.paper
    )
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
