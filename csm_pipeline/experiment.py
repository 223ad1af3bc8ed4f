"""``csm-pipeline run``: plan a task, execute it under each controller, measure cycle time and precision.

One function, :func:`run_experiment`, does the whole job for the CLI: load the task and its robot, build
(or reuse from the cache) the configuration-space table, plan the task at the speed factor, derive the
shared servo gains, simulate each requested controller, compute the metrics. :func:`write_results`
stores them as ``results.json`` in the run directory.

Controllers: ``csm``, ``pd``, ``stanford``, ``computed-torque`` at one bandwidth, and ``pd-max``, the same
independent-joint servo at the highest bandwidth the control period allows
(:func:`~csm_pipeline.execution.servo.max_stable_bandwidth`): the fair best case of the present
controllers. ``all`` runs the five.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from csm_pipeline.errors import ConfigError
from csm_pipeline.execution.encoder import Encoder
from csm_pipeline.execution.payload_knowledge import PayloadKnowledge
from csm_pipeline.execution.control_laws import (
    CONTROLLER_NAMES,
    CSM_1978,
    ComputedTorque,
    ConfigurationSpaceMethod,
    ControlLaw,
    IndependentJointPD,
    PaperConfigurationSpaceMethod,
    StanfordScheme,
)
from csm_pipeline.execution.metrics import run_metrics
from csm_pipeline.execution.flexible_loop import PD_MAX_RULE, JointDrive, gain_margin, pd_max_bandwidth
from csm_pipeline.execution.servo import DEFAULT_BANDWIDTH_RAD_S, DEFAULT_DAMPING, ServoGains, max_stable_bandwidth
from csm_pipeline.execution.simulate import SimulationConfig, SimulationLog
from csm_pipeline.io.report_files import REPORT_FILES
from csm_pipeline.io.run_store import (
    FORMAT_VERSION,
    RECORDING_FILE,
    SWEEP_FILE,
    SWEEP_FOLDERS,
    TUNE_FILE,
    TUNE_REQUEST_FILE,
    TUNE_RUNS_FOLDER,
    job_directory,
    new_run_dir,
    refuse_existing,
    write_json,
)
from csm_pipeline.io.table_store import load_or_build
from csm_pipeline.planning.limits import check_speed
from csm_pipeline.planning.planner import plan_task
from csm_pipeline.robots import Robot, load_robot
from csm_pipeline.robots.inertial_parameters import PARAMETER_NAMES
from csm_pipeline.table import LOOKUP_MODES, ConfigurationSpaceTable, TableRequest, detect_dependence
from csm_pipeline.table.build import MAX_LEVELS, MIN_LEVELS
from csm_pipeline.table.accounting import accounting
from csm_pipeline.tasks import load_task
from csm_pipeline.world import DEFAULT_MODEL_ERROR, WORLD_PROFILES, WorldConfig
from csm_pipeline.world.sensors import velocity_filter_alpha
from csm_pipeline.world.task_analysis import TaskWorld

PD_MAX = "pd-max"
PAYLOAD_AWARE = ("csm", "stanford", "computed-torque")  # the laws that use a declared part
# Default table resolution of a run: the most levels per dimension that keep the table within this many
# cells (16 for the Stanford arm's 4-D table, 9 for the UR5's 5-D one).
DEFAULT_CELL_BUDGET = 65536
ALL_CONTROLLERS = (*CONTROLLER_NAMES, PD_MAX)
RESULTS_FILE = "results.json"
TORQUE_MODELS = ("exact", "table")


@dataclass(frozen=True)
class RunRequest:
    """What ``run`` does. ``bandwidth_rad_s`` and ``damping`` set the one servo gain rule for all."""

    task: str
    speed: float = 1.0
    gross_speed: float | None = None  # the gross moves' speed factor; None: ``speed``
    fine_speed: float | None = None  # the fine moves' speed factor; None: ``speed``
    controllers: tuple[str, ...] = ALL_CONTROLLERS
    levels: int | None = None  # None: the cell-budget default (see table_levels)
    lookup: str = "multilinear"  # csm's and stanford's lookup in the run's table (csm-1978 always nearest)
    bandwidth_rad_s: float = DEFAULT_BANDWIDTH_RAD_S
    damping: float = DEFAULT_DAMPING
    period_s: float = 1e-3
    seed: int = 0  # the model-error draw and the encoder noise
    world: str | None = None  # ideal | realistic; None: realistic if the robot states its drives, else ideal
    model_error: float = DEFAULT_MODEL_ERROR
    encoder_noise: float = 0.0
    encoder_resolution: float = 0.0
    torque_model: str = "exact"  # the planner's torque constraint: Drake's exact dynamics, or the table
    use_cache: bool = True
    payload_knowledge: str = "declared"  # what the controllers are told of the part at grasp: none | declared
    payload_error: float = 0.0  # the declared mass and inertia are the part's × (1 + payload_error)

    @classmethod
    def from_options(cls, *, controllers: str, levels: int | None, bandwidth_rad_s: float | None, **options) -> RunRequest:
        """From CLI options: ``controllers`` is ``all`` or a comma list; None means the default."""
        names = ALL_CONTROLLERS if controllers.strip() == "all" else tuple(c.strip() for c in controllers.split(","))
        bandwidth = {} if bandwidth_rad_s is None else {"bandwidth_rad_s": bandwidth_rad_s}
        return cls(controllers=names, levels=levels, **bandwidth, **options).validated()

    def world_config(self, robot: Robot) -> WorldConfig:
        """The world this request runs on (the default: realistic when the robot states its drives)."""
        profile = self.world or ("realistic" if robot.spec.drive is not None else "ideal")
        if profile == "realistic" and (self.encoder_noise or self.encoder_resolution):
            raise ConfigError("--encoder-noise/--encoder-resolution", "encoder", (self.encoder_noise, self.encoder_resolution),
                              "apply to the ideal world only; the realistic world's encoders are the robot's drive "
                              "section (encoder_counts_per_rev): use --world ideal")
        return WorldConfig(profile=profile, model_error=self.model_error, seed=self.seed).validated(robot)

    def encoder(self, n: int) -> Encoder | None:
        if self.encoder_noise == 0.0 and self.encoder_resolution == 0.0:
            return None
        return Encoder(np.full(n, self.encoder_resolution), np.full(n, self.encoder_noise), self.seed)

    @property
    def payload(self) -> PayloadKnowledge:
        return PayloadKnowledge(self.payload_knowledge, self.payload_error)

    @property
    def speeds(self) -> tuple[float, float]:
        """(gross, fine) speed factors."""
        return (self.speed if self.gross_speed is None else self.gross_speed,
                self.speed if self.fine_speed is None else self.fine_speed)

    def validated(self) -> RunRequest:
        check_speed(self.speed)
        for option, value in (("--gross-speed", self.gross_speed), ("--fine-speed", self.fine_speed)):
            if value is not None:
                check_speed(value, option)
        unknown = [c for c in self.controllers if c not in ALL_CONTROLLERS]
        if unknown or not self.controllers:
            raise ConfigError("run", "controller", unknown[0] if unknown else "", f"allowed: {', '.join(ALL_CONTROLLERS)}, all")
        if len(set(self.controllers)) != len(self.controllers):
            raise ConfigError("run", "controller", ",".join(self.controllers), "name each controller once")
        if self.lookup not in LOOKUP_MODES:
            raise ConfigError("run", "lookup", self.lookup, f"allowed: {', '.join(LOOKUP_MODES)}")
        if self.levels is not None and (isinstance(self.levels, bool) or not isinstance(self.levels, int)
                                        or not MIN_LEVELS <= self.levels <= MAX_LEVELS):
            raise ConfigError("run", "levels", self.levels, f"must be an integer in [{MIN_LEVELS}, {MAX_LEVELS}]")
        for name in ("bandwidth_rad_s", "damping", "period_s"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ConfigError("run", name, value, "must be a finite number > 0")
        WorldConfig(self.world or WORLD_PROFILES[0], self.model_error, self.seed).checked()
        self.payload.checked()
        if self.torque_model not in TORQUE_MODELS:
            raise ConfigError("run", "torque_model", self.torque_model, f"allowed: {', '.join(TORQUE_MODELS)}")
        for name in ("encoder_noise", "encoder_resolution"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ConfigError("run", name, value, "must be a finite number >= 0")
        return self


@dataclass(frozen=True)
class RunOutcome:
    results: dict
    logs: dict[str, SimulationLog]
    table: ConfigurationSpaceTable


Progress = Callable[[str], None]


def run_experiment(request: RunRequest, *, progress: Progress | None = None, jobs: int | None = None) -> RunOutcome:
    """The whole run: the tables, the plan, its world and servo settings in this process, then every controller's
    simulation, side by side in ``jobs`` local worker processes (default one per core; 1: here, one after
    another). The workers are forked after the plan is made and inherit it; each simulation is a pure function of
    the request, so where it ran changes no number."""
    from csm_pipeline.jobs import LocalWorkers, controller_job, job_plan, prepare_context  # jobs builds on this module

    request = request.validated()
    task = load_task(request.task)
    robot = load_robot(task.robot)
    request = replace(request, world=request.world_config(robot).profile)
    say = progress or (lambda message: None)
    say(f"table: {robot.spec.name}, {table_levels(request, robot)} levels")
    job_request, context = prepare_context(request, use_cache=request.use_cache, task=task, robot=robot)  # levels set
    table, paper = context.table, context.paper
    gross, fine = request.speeds
    say(f"plan: {task.name} at speed {gross:g} (gross), {fine:g} (fine)")
    plan, world, servo = job_plan(context, job_request)
    say(f"world: {world.config.profile}, model error {world.config.model_error:g} (seed {world.config.seed})")
    nominal = nominal_inertia(robot)
    logs: dict[str, SimulationLog] = {}
    with LocalWorkers(jobs).runner(context, len(request.controllers)) as runner:
        for name in request.controllers:
            gains = servo_gains(name, request, robot, nominal, servo)
            say(f"simulate: {name} at {np.min(gains.bandwidth_rad_s):.4g}-{np.max(gains.bandwidth_rad_s):.4g} rad/s")
            runner.submit(name, controller_job, (job_request, name), name)
        while runner.running:
            name, log = runner.next_finished()
            logs[name] = log
    logs = {name: logs[name] for name in request.controllers}
    metrics = {name: run_metrics(log) for name, log in logs.items()}
    return RunOutcome(results=run_summary(request, task, robot, table, plan, servo, world, metrics, paper), logs=logs,
                      table=table)


def simulation_config(request: RunRequest, robot: Robot, world: TaskWorld) -> SimulationConfig:
    return SimulationConfig(period_s=request.period_s, encoder=request.encoder(robot.spec.num_joints),
                            world=world.config, link_inertia_range=(world.link_inertia_min, world.link_inertia_max),
                            payload=request.payload)


def servo_gains(name: str, request: RunRequest, robot: Robot, nominal: np.ndarray, servo: dict) -> ServoGains:
    """The controller's servo gains: the shared rule at the request's bandwidth, pd-max at its own."""
    bandwidth = np.asarray(servo["pd_max_bandwidth_rad_s"]) if name == PD_MAX else request.bandwidth_rad_s
    return ServoGains.from_rule(bandwidth, request.damping, nominal, robot.spec.effort_limits)


def servo_settings(request: RunRequest, robot: Robot, table: ConfigurationSpaceTable, nominal: np.ndarray,
                   world: TaskWorld) -> dict:
    """The run's servo settings (results.json ``servo``): the rule, pd-max's per-joint bandwidth and the rule
    that gave it, and in the realistic world the default servo's gain margin per joint."""
    settings = {"bandwidth_rad_s": request.bandwidth_rad_s, "damping": request.damping,
                "nominal_inertia": nominal.tolist(), "period_s": request.period_s}
    n = robot.spec.num_joints
    if world.config.profile == "ideal":
        bandwidth = max_stable_bandwidth(request.period_s, request.damping, smallest_inertia_ratio(table, nominal))
        return settings | {"pd_max_bandwidth_rad_s": [bandwidth] * n,
                           "pd_max_rule": "one bandwidth for all joints: the highest at which every joint's sampled "
                                          "rigid loop (exact state, no delay) keeps a 6 dB gain margin at its smallest "
                                          "inertia over the table's grid"}
    variants = drive_variants(robot, world)
    alpha = velocity_filter_alpha(request.period_s)
    bandwidth = pd_max_bandwidth(request.damping, nominal, variants, request.period_s, alpha)
    margins = [gain_margin(request.bandwidth_rad_s, request.damping, float(nominal[i]), variants[i], request.period_s,
                           alpha) for i in range(n)]
    # The factor the default servo's gains could grow by before its loop turns unstable (None: beyond 1e4).
    return settings | {"pd_max_bandwidth_rad_s": bandwidth.tolist(), "pd_max_rule": PD_MAX_RULE,
                       "gain_margin": [None if m == math.inf else m for m in margins]}


def drive_variants(robot: Robot, world: TaskWorld) -> list[list[JointDrive]]:
    """Per joint, its linear drive model at the smallest and the largest link inertia of the task on the
    nominal model (a servo is designed from what is known, not from the world's own inertias)."""
    drive = robot.spec.drive
    return [[JointDrive(float(drive.motor_inertia[i]), float(J), float(drive.stiffness[i]), float(drive.damping[i]),
                        float(drive.viscous_friction[i]), float(2.0 * np.pi * drive.current_loop_bandwidth_hz[i]))
             for J in (world.nominal_link_inertia_min[i], world.nominal_link_inertia_max[i])]
            for i in range(robot.spec.num_joints)]


def run_summary(request: RunRequest, task, robot: Robot, table: ConfigurationSpaceTable, plan, servo: dict,
                world: TaskWorld, metrics: dict[str, dict], paper: ConfigurationSpaceTable | None = None) -> dict:
    """The ``results.json`` structure of one speed (``paper``: csm-1978's table, if it ran)."""
    table_accounting = accounting(table)
    return {
        "format_version": FORMAT_VERSION,
        "task": task.name,
        "robot": robot.spec.name,
        "speed": request.speed,
        "gross_speed": request.speeds[0],
        "fine_speed": request.speeds[1],
        "request": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(request).items()},
        "plan_duration_s": plan.motion_time_s,  # the plan's moves and events (dwells) end to end
        "plan_segments": [
            {"step": s.step_index, "name": s.name, "kind": s.kind, "duration_s": s.duration_s,
             "bound_duration_s": getattr(s, "bound_duration_s", None)}
            for s in plan.segments
        ],
        "servo": servo,
        "world": world.summary(robot),
        "payload": payload_summary(request, task, robot),
        "table": _table_summary(table_accounting),
        "table_csm_1978": None if paper is None else _table_summary(accounting(paper)),
        "controllers": metrics,
    }


def payload_summary(request: RunRequest, task, robot: Robot) -> dict:
    """results.json ``payload``: the part, what the controllers were told of it, and which of them use it."""
    declared = request.payload.declared(robot, task)
    return {
        "part": None if task.part is None else task.part.name,
        "mass_kg": None if task.part is None else task.part.mass_kg,
        "knowledge": request.payload_knowledge,
        "error": request.payload_error,
        "declared_parameters": None if declared is None else dict(zip(PARAMETER_NAMES, declared.tolist())),
        "frame": "the hand body's origin and axes",
        "compensated_by": [] if declared is None else [c for c in request.controllers if c in PAYLOAD_AWARE],
    }


def _table_summary(table_accounting: dict) -> dict:
    keys = ("table_dims", "levels", "cells", "coefficients_per_cell", "words", "bytes", "dtype", "payload",
            "payload_table_dims", "payload_coefficients_per_cell", "payload_words", "payload_bytes")
    return {key: table_accounting[key] for key in keys if key in table_accounting}


def plan_with(task_name: str, speed: float, torque_model: str, *, gross_speed: float | None = None,
              fine_speed: float | None = None):
    """``csm-pipeline plan``: the task's plan with the chosen torque model (the table from the cache)."""
    request = RunRequest(task_name, speed, gross_speed=gross_speed, fine_speed=fine_speed,
                         torque_model=torque_model).validated()
    gross, fine = request.speeds
    if torque_model == "exact":
        return plan_task(task_name, gross, fine_speed=fine)
    task = load_task(task_name)
    robot = load_robot(task.robot)
    table = load_or_build(robot, TableRequest(levels=table_levels(request, robot)))
    return plan_task(task, gross, planning_dynamics(torque_model, table), fine_speed=fine)


def planning_dynamics(torque_model: str, table: ConfigurationSpaceTable):
    """The planner's arm model: None (Drake's exact inverse dynamics) or the table, looked up multilinearly."""
    return None if torque_model == "exact" else table.lookup("multilinear").inverse_dynamics


def table_levels(request: RunRequest, robot: Robot) -> int:
    """The request's levels, or the most levels per dimension within ``DEFAULT_CELL_BUDGET`` cells."""
    if request.levels is not None:
        return request.levels
    dependence = detect_dependence(robot)
    dims = max(len(dependence.inertia_joints), len(dependence.gravity_joints), 1)
    return max(2, int(math.floor(DEFAULT_CELL_BUDGET ** (1.0 / dims) + 1e-9)))


def make_law(name: str, robot: Robot, table: ConfigurationSpaceTable, lookup: str, nominal: np.ndarray,
             paper: ConfigurationSpaceTable | None = None) -> ControlLaw:
    """The controller ``name``'s model term; ``paper``: the paper's table (:data:`PAPER_TABLE`), for csm-1978."""
    if name in ("pd", PD_MAX):
        return IndependentJointPD(robot.spec.num_joints)
    if name == CSM_1978:
        if paper is None:
            raise ValueError("csm-1978 needs the paper's table")
        return PaperConfigurationSpaceMethod(paper)
    if name == "stanford":
        return StanfordScheme(table, lookup, nominal)
    if name == "csm":
        return ConfigurationSpaceMethod(table, lookup)
    return ComputedTorque(robot.plant, robot.tool_frame.body().name())


def nominal_inertia(robot: Robot) -> np.ndarray:
    """The diagonal of the inertia matrix at the home pose: the servo gain rule's J_ii."""
    context = robot.plant.CreateDefaultContext()
    robot.plant.SetPositions(context, np.asarray(robot.spec.home_q))
    return np.diag(robot.plant.CalcMassMatrix(context)).copy()


def smallest_inertia_ratio(table: ConfigurationSpaceTable, nominal: np.ndarray) -> np.ndarray:
    """Per joint, min over the table's nodes of J_ii(θ) / J_ii(home) (read from the stored diagonal slots)."""
    n, layout = table.n, table.layout
    part = next(p for p in table.tables if p.slot_start <= n < p.slot_stop)  # the table holding J
    joints = np.arange(n)
    diagonal = part.node_values(n + layout.pair_of[joints, joints])
    return np.min(diagonal, axis=0) / nominal


def write_results(outcome: RunOutcome, run_dir: Path) -> Path:
    path = run_dir / RESULTS_FILE
    write_json(path, outcome.results)
    return path


def execute_run(request: RunRequest, out_dir: Path | None, *, progress: Progress | None = None,
                jobs: int | None = None,
                record: Callable[[RunOutcome, Path], Path | None] | None = None) -> tuple[RunOutcome, Path, Path | None]:
    """The ``run`` command: check the output directory first (a named one must be writable and hold no
    results yet), run (``jobs``: :func:`run_experiment`'s), write ``results.json`` and the reports, then
    ``record(outcome, run_dir)`` (the recording's path) while the directory is still held."""
    request = request.validated()
    task = load_task(request.task)
    with job_directory(new_run_dir(task.name) if out_dir is None else out_dir, "run",
                       created=out_dir is None) as run_dir:
        # every file a run writes, and a sweep's (an interrupted sweep would later overwrite this run)
        refuse_existing(run_dir, (RESULTS_FILE, *REPORT_FILES, RECORDING_FILE, SWEEP_FILE, *SWEEP_FOLDERS,
                                  TUNE_REQUEST_FILE, TUNE_FILE, TUNE_RUNS_FOLDER))
        outcome = run_experiment(request, progress=progress, jobs=jobs)
        write_results(outcome, run_dir)
        from csm_pipeline.reports.directory import report_directory

        report_directory(run_dir, [outcome.results])
        recording = record(outcome, run_dir) if record is not None else None
    return outcome, run_dir, recording
