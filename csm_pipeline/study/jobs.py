"""The jobs of the commands: what every job shares (:class:`JobContext`: the task, the controllers' models and
their tables, built once in the command's process by :func:`prepare_context`) and what a worker computes (a
controller's simulation at a request's speeds and seed). A worker loads the robot models itself, once (a Drake
plant does not travel): the task's robot, the world's truth, and the controllers' model (:mod:`.models`), each
checked against the digest the command's process saw. A job is a pure function of its argument and the context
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
from csm_pipeline.execution.control_laws import CSM_1978, PAPER_TABLE, ControlLaw
from csm_pipeline.execution.drive_feedforward import DriveFeedforward
from csm_pipeline.execution.flexible_loop import JointDrive
from csm_pipeline.execution.max_servo import nominal_inertia
from csm_pipeline.execution.metrics import ControllerMetrics, run_metrics
from csm_pipeline.execution.servo import ServoGains
from csm_pipeline.execution.simulate import SimulationConfig, SimulationLog, simulate
from csm_pipeline.io import plan_store
from csm_pipeline.io.table_store import load_or_build, robot_source
from csm_pipeline.planning.dynamics import arm_models
from csm_pipeline.planning.plan import Plan
from csm_pipeline.robots import Robot, load_robot
from csm_pipeline.study.models import ModelSummary, controller_models
from csm_pipeline.study.requests import RunRequest, is_learning
from csm_pipeline.study.results import ResolutionRuns, RunResult, TableSummary, run_result
from csm_pipeline.study.setup import (
    drive_feedforward,
    drive_variants,
    learning_config,
    make_law,
    planning_dynamics,
    servo_settings,
    simulation_config,
    table_request,
)
from csm_pipeline.table import ConfigurationSpaceTable
from csm_pipeline.table.build import check_build_size
from csm_pipeline.tasks import Task, load_task
from csm_pipeline.world.task_analysis import analyse_task_world
from csm_pipeline.world.truth import resolution_changes


@dataclass(frozen=True)
class ControllerModel:
    """The model the controllers of a run are built from: where a worker loads it (``source``), its tables (the
    table's ``model_sha256`` is the model's content digest) and what ``results.json`` says of it."""

    source: str
    table: ConfigurationSpaceTable
    paper: ConfigurationSpaceTable | None  # csm-1978's table, if it runs
    summary: ModelSummary


@dataclass(frozen=True, eq=False)
class JobContext:
    """What the jobs of one command share; ``key`` names it (the task file, the world's robot, the table
    levels) for the caches a worker keeps between jobs; ``models``: the controllers' model by seed (None: the
    one of every seed); ``truth_sha256``: the content digest of the task's robot, the world's; ``plan_cache``:
    plans are read from and kept in the plan cache (:mod:`csm_pipeline.io.plan_store`) of the machine a job
    runs on."""

    key: str
    task: Task
    models: dict[int | None, ControllerModel]
    truth_sha256: str
    plan_cache: bool = True  # read and keep plans in the plan cache of the machine the job runs on

    def model(self, seed: int) -> ControllerModel:
        """The controllers' model on seed ``seed``'s world."""
        return self.models[seed] if seed in self.models else self.models[None]


@dataclass(frozen=True)
class SeedSetup:
    """What a job's defaults resolved to on one seed's world, which its request does not say (a sweep's or tune's
    :data:`~csm_pipeline.io.run_store.SETUP_FILE`): the controllers' model's content digest and its table's grid."""

    model_sha256: str
    table_dims: tuple[str, ...]
    levels: int | tuple[int, ...]
    held_joints: tuple[str, ...]
    payload_table_dims: tuple[str, ...] | None

    @classmethod
    def of(cls, model: ControllerModel) -> SeedSetup:
        table = TableSummary.of(model.table)
        return cls(
            model.summary.content_sha256, table.table_dims, table.levels, table.held_joints, table.payload_table_dims
        )


def job_setup(context: JobContext, seeds: tuple[int, ...]) -> dict[int, SeedSetup]:
    """Per seed of ``seeds``, what its jobs' defaults resolved to (:class:`SeedSetup`)."""
    return {seed: SeedSetup.of(context.model(seed)) for seed in seeds}


def check_table_size(run_request: RunRequest, robot: Robot) -> None:
    """Refuse the run's table levels if the table would be too big to build (:func:`check_build_size`), before
    the command claims a directory."""
    check_build_size(robot, table_request(run_request, robot))


def prepare_context(
    run_request: RunRequest,
    *,
    use_cache: bool = True,
    task: Task | None = None,
    robot: Robot | None = None,
    seeds: tuple[int, ...] | None = None,
    progress: Callable[[str], None] | None = None,
) -> tuple[RunRequest, JobContext]:
    """Build (or read) the controllers' models (:func:`~.models.controller_models`; ``seeds``: the worlds the
    jobs meet, default the request's) and the tables the jobs need, in this process: the request with its levels
    set, and the context every worker is given (``task`` and ``robot``: the request's, when the caller has
    loaded them; ``progress``: a line per identification and per table). Its key holds a digest of the task's
    content, so a process that runs a task file again after it changed plans it again."""
    task = load_task(run_request.task) if task is None else task
    robot = load_robot(task.robot) if robot is None else robot
    seeds = (run_request.seed,) if seeds is None else seeds
    paper_runs = CSM_1978 in run_request.controllers
    tables: dict[str, tuple[ConfigurationSpaceTable, ConfigurationSpaceTable | None]] = {}
    levels_of: dict[str, int] = {}
    models = {}
    for seed, (model, summary) in controller_models(run_request, robot, task.robot, seeds, progress=progress).items():
        sha = model.spec.content_sha256
        if sha not in tables:  # seeds that share a model share its tables
            # the model's own table design: an identified arm depends on every joint a little (table_request)
            chosen = table_request(run_request, model)
            levels_of[sha] = chosen.levels
            if progress is not None:
                held = "".join(f", {name} held at home" for name in chosen.held_joints)
                progress(f"table: {model.spec.name}, {levels_of[sha]} levels{held}")
            table = load_or_build(model, chosen, use_cache=use_cache)
            paper = load_or_build(model, PAPER_TABLE, use_cache=use_cache) if paper_runs else None
            tables[sha] = (table, paper)
        run_request.payload.declared(model, task)  # a part the controllers cannot be told of is refused here
        models[seed] = ControllerModel(robot_source(model), *tables[sha], summary)
    distinct = set(levels_of.values())
    levels = distinct.pop() if len(distinct) == 1 else run_request.levels  # one value: the request's, set
    digest = hashlib.sha256(repr(task).encode()).hexdigest()[:16]
    key = f"{task.source}|{digest}|{robot.spec.content_sha256}|{levels}|{paper_runs}"
    context = JobContext(key, task, models, robot.spec.content_sha256, use_cache)
    return replace(run_request, levels=levels), context


@lru_cache(maxsize=8)
def _robot(source: str, model_sha256: str) -> Robot:
    """A robot model (the world's or the controllers'), loaded once per worker process; it must be the model
    the command's process saw (on a cluster, the same files must be at the same path on every worker)."""
    robot = load_robot(source)
    if robot.spec.content_sha256 != model_sha256:
        raise TableModelMismatchError(source, robot.spec.name, model_sha256, robot.spec.content_sha256)
    return robot


def _robots(context: JobContext, run_request: RunRequest) -> tuple[Robot, Robot, ControllerModel]:
    """The world's robot (the task's), the controllers' model robot on the request's seed, and that model."""
    model = context.model(run_request.seed)
    truth = _robot(context.task.robot, context.truth_sha256)
    return truth, _robot(model.source, model.table.metadata.model_sha256), model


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
    jobs of one speed and seed). The world is the task's robot with the request's model error; what a servo
    designer knows of it (its nominal inertias) comes from the controllers' model."""
    truth, robot, model = _robots(context, run_request)
    plan = planned(context, run_request)

    def world_and_servo():
        config = run_request.world_config(truth)
        world = analyse_task_world(truth, config, plan, context.task, run_request.period_s, model=robot)
        return world, servo_settings(run_request, robot, model.table, nominal_inertia(robot), world, context.task)

    world, servo = _WORLDS.get((context.key, run_request), world_and_servo)
    return plan, world, servo


def planned(context: JobContext, run_request: RunRequest) -> Plan:
    """The plan at the request's gross and fine speeds on the controllers' model (kept for the jobs that follow,
    and in the plan cache): a cell plans on the model it has."""
    _, robot, model = _robots(context, run_request)
    gross, fine = run_request.speeds
    sha = model.table.metadata.model_sha256
    on_model = None if sha == context.truth_sha256 else sha  # the datasheet's plans keep their key
    return _PLANS.get(
        (context.key, sha, gross, fine, run_request.torque_model),
        lambda: _cached_plan(context, robot, model.table, gross, fine, run_request.torque_model, on_model),
    )


def _cached_plan(
    context: JobContext,
    robot: Robot,
    table: ConfigurationSpaceTable | None,
    gross: float,
    fine: float,
    torque_model: str,
    model_sha256: str | None = None,
) -> Plan:
    """The plan on ``robot`` from the context's plan cache, or planned (and kept there); ``table``: the
    planner's torque model with ``torque_model`` table; ``model_sha256``: the digest of ``robot`` when it is not
    the task's (the controllers' model plans on itself)."""
    task = context.task
    dynamics = planning_dynamics(torque_model, table)

    def make() -> Plan:
        from csm_pipeline.planning.planner import plan_task  # the planners are imported only to plan

        return plan_task(task, gross, dynamics, fine_speed=fine, robot=robot)

    if not context.plan_cache:
        return make()
    frame = task.tool.frame or robot.spec.tool_frame
    models = lru_cache(maxsize=1)(lambda: arm_models(robot, frame, np.asarray(task.tool.p_FT), task.part, dynamics))
    on_model = {} if model_sha256 is None else {"model": model_sha256}
    key = plan_store.plan_key(context=context.key, gross=gross, fine=fine, torque_model=torque_model, **on_model)
    path = plan_store.default_cache_dir() / f"{task.name}-{key}{plan_store.PLAN_SUFFIX}"
    return plan_store.load_or_plan(path, make, lambda holding: models()[1 if holding else 0])


@dataclass(frozen=True)
class ControllerRun:
    """One controller's simulation at a request: ``log``, the tick log of its (last) cycle; a learning
    controller's ``cycles``, every cycle's metrics (the first at index 0), and ``first``, its first cycle's log
    (empty and None for a controller without learning: it runs one cycle, the same in every cycle of one world,
    whose encoders and draws are seeded per run); ``resolution``, the headline run on the request's other
    resolution worlds (:func:`~csm_pipeline.world.truth.resolution_changes` after the first; None: one world), a
    learning controller's with the correction its last cycle ran."""

    log: SimulationLog
    cycles: tuple[ControllerMetrics, ...] = ()
    first: SimulationLog | None = None
    resolution: ResolutionRuns | None = None

    @property
    def metrics(self) -> ControllerMetrics:
        """The headline metrics: the last cycle's (what a learning cell does once it has learned)."""
        return self.cycles[-1] if self.cycles else run_metrics(self.log)


@dataclass(frozen=True)
class ControllerSetup:
    """What one controller's simulation takes, as :func:`simulate_controller` builds it: the world's robot
    (``truth``), the controllers' model of it (``model``), the plan, the law, its gains, the simulation's
    configuration, the drive feedforward, and, for a learning controller, per joint the nominal drives its update is
    designed on."""

    plan: Plan
    truth: Robot
    model: Robot
    task: Task
    law: ControlLaw
    gains: ServoGains
    config: SimulationConfig
    feedforward: DriveFeedforward | None
    drives: list[list[JointDrive]] | None  # a learning controller's only

    def arguments(self) -> tuple:
        """The leading arguments of :func:`~csm_pipeline.execution.simulate.simulate` (and of ``simulate_cycles``)."""
        return (self.plan, self.truth, self.task, self.law, self.gains, self.config, self.feedforward)


def controller_setup(context: JobContext, run_request: RunRequest, name: str) -> ControllerSetup:
    """Controller ``name``'s simulation on the context's task at the request's speeds (``levels`` set): the world is
    the task's robot; the control law, its gains, drive feedforward and a learning update's drives come from the
    controllers' model."""
    truth, robot, model = _robots(context, run_request)
    plan, world, servo = job_plan(context, run_request)
    return ControllerSetup(
        plan,
        truth,
        robot,
        context.task,
        make_law(name, robot, model.table, run_request.lookup, servo.nominal_inertia, model.paper),
        servo.gains(name, robot.spec.effort_limits),
        simulation_config(run_request, robot, world),
        drive_feedforward(name, run_request, robot, world.config.profile),
        drive_variants(robot, world) if is_learning(name) else None,  # a bare model without a drive: none
    )


def simulate_controller(
    context: JobContext, run_request: RunRequest, name: str, progress: Callable[[float], None] | None = None
) -> ControllerRun:
    """Controller ``name`` (:func:`controller_setup`); a learning controller runs ``run_request.cycles`` cycles in
    one world (:func:`~csm_pipeline.execution.learning.simulate_cycles`, the request's update,
    :func:`~csm_pipeline.study.setup.learning_config`, designed on the model's drives). With ``resolution`` K > 1
    its headline run (a learning controller's last cycle, with the correction it ran) is run again on the K − 1
    worlds of :func:`~csm_pipeline.world.truth.resolution_changes` after the first. ``progress``: called with the
    simulated time (s), every simulation scaled into one plan's duration (a run's progress counts each controller
    up to that)."""
    setup = controller_setup(context, run_request, name)
    learning = is_learning(name)
    first_runs = run_request.cycles if learning else 1
    runs, planned_s = first_runs + run_request.resolution - 1, setup.plan.motion_time_s

    def reported(done: int) -> Callable[[float], None] | None:
        if progress is None:
            return None
        return lambda t_s: progress(planned_s * (done + min(t_s / planned_s, 1.0)) / runs)

    correction = None
    if not learning:
        run = ControllerRun(simulate(*setup.arguments(), reported(0)))
    else:
        from csm_pipeline.execution.learning import simulate_cycles  # SciPy's signal tools: imported only to learn

        learned = simulate_cycles(
            *setup.arguments(),
            learning_config(run_request),
            setup.drives,
            progress=None if progress is None else (lambda cycle, t_s: reported(cycle)(t_s)),
            model=setup.model,
        )
        run = ControllerRun(learned.logs[-1], tuple(learned.metrics()), learned.logs[0])
        correction = learned.corrections[-1].torque
    if run_request.resolution == 1:
        return run
    changes, others = resolution_changes(run_request.resolution)[1:], []
    for k, change in enumerate(changes):
        world = replace(setup, config=replace(setup.config, world=replace(setup.config.world, friction_change=change)))
        log = simulate(*world.arguments(), reported(first_runs + k), torque_offsets=correction)
        others.append(run_metrics(log))
    return replace(run, resolution=ResolutionRuns(changes, tuple(others)))


def simulate_job(context: JobContext, run_request: RunRequest, name: str) -> tuple[ControllerRun, RunResult]:
    """:func:`simulate_controller`'s run and the run's result without its controllers' metrics."""
    simulated = simulate_controller(context, run_request, name)
    plan, world, servo = job_plan(context, run_request)
    truth, robot, model = _robots(context, run_request)
    run = run_result(
        run_request, context.task, truth, model.table, plan, servo, world, {}, model.paper, model=model.summary
    )
    return simulated, run


_CLOCKS = None  # each of a run's simulations' simulated time so far, s: shared memory forked workers inherit


def simulation_clocks(count: int):
    """``count`` shared clocks (zero) that :func:`controller_job` advances; made before a run's workers fork."""
    global _CLOCKS
    _CLOCKS = multiprocessing.RawArray("d", count)
    return _CLOCKS


def controller_job(context: JobContext, argument: tuple[RunRequest, str, int]) -> ControllerRun:
    """One controller of a ``run`` where a worker runs it: :func:`simulate_controller` of (request, name), its
    simulated time kept in clock ``slot`` of :func:`simulation_clocks` (where the worker inherited them)."""
    run_request, name, slot = argument
    clocks = _CLOCKS

    def advanced(t_s: float) -> None:
        clocks[slot] = t_s

    return simulate_controller(context, run_request, name, None if clocks is None else advanced)
