"""One controller's run as a job of a larger command (``sweep``, ``tune``): what a worker process computes.

Each worker keeps the task, robot and tables it loaded (``lru_cache``), so a worker running many jobs of the
same task reads the table once. The tables must already be in the cache (the command builds them first, in
its own process).
"""

from __future__ import annotations

import signal
from dataclasses import replace
from functools import lru_cache

from csm_pipeline.execution.control_laws import CSM_1978, PAPER_TABLE
from csm_pipeline.execution.simulate import SimulationLog, simulate
from csm_pipeline.experiment import (
    RunRequest,
    make_law,
    nominal_inertia,
    planning_dynamics,
    run_summary,
    servo_gains,
    servo_settings,
    simulation_config,
    table_levels,
)
from csm_pipeline.io.table_store import load_or_build
from csm_pipeline.planning.planner import plan_task
from csm_pipeline.robots import Robot, load_robot
from csm_pipeline.table import TableRequest
from csm_pipeline.table.build import check_build_size
from csm_pipeline.tasks import load_task
from csm_pipeline.world.task_analysis import analyse_task_world


@lru_cache(maxsize=None)
def paper_table(robot_name: str):
    return load_or_build(load_robot(robot_name), PAPER_TABLE, use_cache=True)


@lru_cache(maxsize=None)
def job_context(task_name: str, levels: int):
    task = load_task(task_name)
    robot = load_robot(task.robot)
    table = load_or_build(robot, TableRequest(levels=levels), use_cache=True)
    return task, robot, table


@lru_cache(maxsize=8)
def job_plan(run_request: RunRequest):
    """The plan at the request's gross and fine speeds, the world it meets and the servo settings (shared by the
    jobs of one speed)."""
    task, robot, table = job_context(run_request.task, run_request.levels)
    gross, fine = run_request.speeds
    plan = plan_task(task, gross, planning_dynamics(run_request.torque_model, table), fine_speed=fine)
    world = analyse_task_world(robot, run_request.world_config(robot), plan, task, run_request.period_s)
    servo = servo_settings(run_request, robot, table, nominal_inertia(robot), world)
    return plan, world, servo


def simulate_job(run_request: RunRequest, name: str) -> tuple[SimulationLog, dict]:
    """Controller ``name`` on the request's task at its speeds (``levels`` set): the tick log and the run's
    ``results.json`` structure without its ``controllers``."""
    task, robot, table = job_context(run_request.task, run_request.levels)
    plan, world, servo = job_plan(run_request)
    nominal = nominal_inertia(robot)
    gains = servo_gains(name, run_request, robot, nominal, servo)
    paper = paper_table(task.robot) if CSM_1978 in run_request.controllers else None
    log = simulate(plan, robot, task, make_law(name, robot, table, run_request.lookup, nominal, paper), gains,
                   simulation_config(run_request, robot, world))
    run = run_summary(run_request, task, robot, table, plan, servo, world, {}, paper)
    del run["controllers"]
    return log, run


def check_table_size(run_request: RunRequest, robot: Robot) -> None:
    """Refuse the run's table levels if the table would be too big to build (:func:`check_build_size`), before
    the command claims a directory."""
    check_build_size(robot, TableRequest(levels=table_levels(run_request, robot)))


def prepare_tables(run_request: RunRequest) -> RunRequest:
    """Build (or read) the tables the jobs need, in this process, and return the request with its levels set,
    so that every worker reads the same cached table."""
    task = load_task(run_request.task)
    robot = load_robot(task.robot)
    levels = table_levels(run_request, robot)
    load_or_build(robot, TableRequest(levels=levels), use_cache=True)
    if CSM_1978 in run_request.controllers:
        load_or_build(robot, PAPER_TABLE, use_cache=True)
    run_request.payload.declared(robot, task)  # a part the controllers cannot be told of is refused here
    return replace(run_request, levels=levels)


def ignore_interrupts() -> None:
    """A worker process's initializer: Ctrl-C (SIGINT to the whole process group) is the parent's to handle; it
    stops the workers, so they print no traceback of their own."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
