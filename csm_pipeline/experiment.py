"""``csm-pipeline run``: plan a task, execute it under each controller, measure cycle time and precision.

One function, :func:`run_experiment`, does the whole job for the CLI: load the task and its robot, build
(or reuse from the cache) the configuration-space table, plan the task at the speed factor, derive the
shared servo gains, simulate each requested controller, compute the metrics. :func:`write_results`
stores them as ``results.json`` in the run directory.

Controllers: ``csm``, ``pd``, ``stanford``, ``computed-torque`` and ``csm-1978``; ``all`` runs the five. Each
is configured as a cell would run it: its servo at the request's bandwidth (default ``max``: per joint the
highest its own sampled loop allows with a 3 dB margin, :func:`servo_settings`) and every model term it can
honestly have (:func:`model_terms`: in the realistic world csm and computed torque add the datasheet's friction
and transmission feedforward). ``csm-1978`` is the paper's whole design: its table, its nearest lookup and its
low-gain servo (20 rad/s), whatever the request's bandwidth. ``pd-max`` is an old name of ``pd`` (at ``max``).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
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
from csm_pipeline.execution.drive_feedforward import DRIVE_TERMS, DriveFeedforward, check_drive_terms
from csm_pipeline.execution.flexible_loop import MAX_RULE, JointDrive, gain_margin, max_bandwidth
from csm_pipeline.execution.metrics import run_metrics
from csm_pipeline.execution.servo import (
    DEFAULT_DAMPING,
    PAPER_BANDWIDTH,
    BandwidthChoice,
    ServoGains,
    max_stable_bandwidth,
    rigid_gain_margin,
)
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
from csm_pipeline.world.model_error import DEFAULT_FRICTION_ERROR
from csm_pipeline.world.sensors import velocity_filter_alpha
from csm_pipeline.world.task_analysis import TaskWorld

PD_MAX = "pd-max"  # the old name of pd at max
ALIASES = {PD_MAX: "pd"}
ALIAS_NOTE = "pd-max is pd at --bandwidth max, now the default for every controller"
PAYLOAD_AWARE = ("csm", "stanford", "computed-torque")  # the laws that use a declared part
DRIVE_AWARE = ("csm", "computed-torque")  # the laws that add the drive feedforward (the paper's Eq. 1 has none)
SCHEDULED = ("stanford",)  # gains scheduled by J_ii(θ) / J_ii(home): its own loop, its own max
# Default table resolution of a run: the most levels per dimension that keep the table within this many
# cells (16 for the Stanford arm's 4-D table, 9 for the UR5's 5-D one).
DEFAULT_CELL_BUDGET = 65536
ALL_CONTROLLERS = CONTROLLER_NAMES
RESULTS_FILE = "results.json"
TORQUE_MODELS = ("exact", "table")


@dataclass(frozen=True)
class RunRequest:
    """What ``run`` does. ``bandwidth`` and ``damping`` set the one servo gain rule for all (csm-1978 keeps the
    paper's bandwidth); ``drive_feedforward``: the drive terms csm and computed torque add in the realistic world."""

    task: str
    speed: float = 1.0
    gross_speed: float | None = None  # the gross moves' speed factor; None: ``speed``
    fine_speed: float | None = None  # the fine moves' speed factor; None: ``speed``
    controllers: tuple[str, ...] = ALL_CONTROLLERS
    levels: int | None = None  # None: the cell-budget default (see table_levels)
    lookup: str = "multilinear"  # csm's and stanford's lookup in the run's table (csm-1978 always nearest)
    bandwidth: BandwidthChoice = BandwidthChoice()  # max
    damping: float = DEFAULT_DAMPING
    period_s: float = 1e-3
    seed: int = 0  # the model-error draw and the encoder noise
    world: str | None = None  # ideal | realistic; None: realistic if the robot states its drives, else ideal
    model_error: float = DEFAULT_MODEL_ERROR
    friction_error: float = DEFAULT_FRICTION_ERROR  # the realistic world's friction against the datasheet's
    drive_feedforward: tuple[str, ...] = DRIVE_TERMS
    encoder_noise: float = 0.0
    encoder_resolution: float = 0.0
    torque_model: str = "exact"  # the planner's torque constraint: Drake's exact dynamics, or the table
    use_cache: bool = True
    payload_knowledge: str = "declared"  # what the controllers are told of the part at grasp: none | declared
    payload_error: float = 0.0  # the declared mass and inertia are the part's × (1 + payload_error)
    fine_entry_tolerance_mm: float | None = None  # at most this settle tolerance before a fine move (None: the task's)

    @classmethod
    def from_options(cls, *, controllers: str, levels: int | None, bandwidth: str | None = None,
                     drive_feedforward: str | None = None, **options) -> RunRequest:
        """From CLI options: ``controllers`` is ``all`` or a comma list (``pd-max`` read as ``pd``);
        ``bandwidth`` as :meth:`BandwidthChoice.parse` reads it; ``drive_feedforward`` a comma list or ``none``;
        None means the default."""
        names = ALL_CONTROLLERS if controllers.strip() == "all" else controller_names(controllers)
        chosen = {} if bandwidth is None else {"bandwidth": BandwidthChoice.parse(bandwidth)}
        if drive_feedforward is not None:
            words = tuple(t.strip() for t in drive_feedforward.split(",") if t.strip())
            chosen["drive_feedforward"] = () if words == ("none",) else words
        return cls(controllers=names, levels=levels, **chosen, **options).validated()

    def for_robot(self, robot: Robot) -> RunRequest:
        """The request with its world profile set for ``robot`` (:meth:`world_config`), checked against it."""
        self.bandwidth.resolve(np.ones(robot.spec.num_joints), robot.spec.num_joints)  # one value or one per joint
        return replace(self, world=self.world_config(robot).profile)

    def world_config(self, robot: Robot) -> WorldConfig:
        """The world this request runs on (the default: realistic when the robot states its drives)."""
        profile = self.world or ("realistic" if robot.spec.drive is not None else "ideal")
        if profile == "realistic" and (self.encoder_noise or self.encoder_resolution):
            raise ConfigError("--encoder-noise/--encoder-resolution", "encoder", (self.encoder_noise, self.encoder_resolution),
                              "apply to the ideal world only; the realistic world's encoders are the robot's drive "
                              "section (encoder_counts_per_rev): use --world ideal")
        return WorldConfig(profile=profile, model_error=self.model_error, seed=self.seed,
                           friction_error=self.friction_error).validated(robot)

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
        self.bandwidth.checked()
        check_drive_terms(self.drive_feedforward)
        for name in ("damping", "period_s"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ConfigError("run", name, value, "must be a finite number > 0")
        WorldConfig(self.world or WORLD_PROFILES[0], self.model_error, self.seed, self.friction_error).checked()
        self.payload.checked()
        if self.torque_model not in TORQUE_MODELS:
            raise ConfigError("run", "torque_model", self.torque_model, f"allowed: {', '.join(TORQUE_MODELS)}")
        entry = self.fine_entry_tolerance_mm
        if entry is not None and (isinstance(entry, bool) or not (np.isfinite(entry) and entry > 0)):
            raise ConfigError("run", "fine_entry_tolerance_mm", entry, "must be a number of mm > 0")
        for name in ("encoder_noise", "encoder_resolution"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ConfigError("run", name, value, "must be a finite number >= 0")
        return self


def controller_names(text: str) -> tuple[str, ...]:
    """A comma list of controllers, old names read as their new ones (:data:`ALIASES`)."""
    return tuple(ALIASES.get(c.strip(), c.strip()) for c in text.split(","))


def alias_notes(text: str) -> list[str]:
    """One line per old controller name in ``text``, saying what it now means."""
    return [ALIAS_NOTE] if any(c.strip() == PD_MAX for c in text.split(",")) else []


@dataclass(frozen=True)
class ControllerServo:
    """One controller's servo in a run, per joint: its bandwidth, the ``max`` its own loop allows (rad/s) and
    the factor its gains could grow by before that loop turns unstable (``inf``: beyond 1e4); the bandwidth it
    was asked for (``max``, ``0.5max``, ``20``) and the model terms it uses."""

    bandwidth_rad_s: np.ndarray
    max_bandwidth_rad_s: np.ndarray
    gain_margin: np.ndarray
    setting: str
    model_terms: tuple[str, ...]

    def unstable_joints(self) -> list[int]:
        return [int(k) for k in np.flatnonzero(self.gain_margin < 1.0)]

    def to_dict(self) -> dict:
        return {"bandwidth": self.setting, "bandwidth_rad_s": self.bandwidth_rad_s.tolist(),
                "max_bandwidth_rad_s": self.max_bandwidth_rad_s.tolist(),
                "gain_margin": [None if math.isinf(m) else float(m) for m in self.gain_margin],
                "model_terms": list(self.model_terms)}


@dataclass(frozen=True)
class ServoSettings:
    """The run's servo rule (damping, period, the inertias the gains are set at, the rule behind ``max``) and
    each controller's :class:`ControllerServo`."""

    damping: float
    period_s: float
    nominal_inertia: np.ndarray
    max_rule: str
    controllers: dict[str, ControllerServo]

    def gains(self, name: str, effort_limits: np.ndarray) -> ServoGains:
        return ServoGains.from_rule(self.controllers[name].bandwidth_rad_s, self.damping, self.nominal_inertia,
                                    effort_limits)

    def to_dict(self) -> dict:
        """results.json ``servo``."""
        return {"damping": self.damping, "period_s": self.period_s, "nominal_inertia": self.nominal_inertia.tolist(),
                "max_rule": self.max_rule, "controllers": {name: c.to_dict() for name, c in self.controllers.items()}}

    def warnings(self, joint_names: tuple[str, ...]) -> list[str]:
        """One line per controller whose loop is unstable at its bandwidth (a gain margin below 1)."""
        lines = []
        for name, servo in self.controllers.items():
            joints = servo.unstable_joints()
            if joints:
                listed = ", ".join(f"{joint_names[k]} (margin {servo.gain_margin[k]:.2g}, max "
                                   f"{servo.max_bandwidth_rad_s[k]:.3g} rad/s)" for k in joints)
                lines.append(f"{name} at --bandwidth {servo.setting}: its sampled loop is unstable on {listed}")
        return lines


@dataclass(frozen=True)
class RunOutcome:
    results: dict
    logs: dict[str, SimulationLog]
    table: ConfigurationSpaceTable


Progress = Callable[[str], None]
SimulationProgress = Callable[[float, float], None]  # (simulated seconds done, in all)
WATCH_S = 0.25  # how often a run's progress is reported


def run_experiment(request: RunRequest, *, progress: Progress | None = None, jobs: int | None = None,
                   warn: Progress | None = None, simulated: SimulationProgress | None = None) -> RunOutcome:
    """The whole run: the tables, the plan, its world and servo settings in this process, then every controller's
    simulation, side by side in ``jobs`` local worker processes (default one per core; 1: here, one after
    another). The workers are forked after the plan is made and inherit it; each simulation is a pure function of
    the request, so where it ran changes no number. ``warn``: a line per controller whose loop is unstable,
    before it is simulated; ``simulated``: called every ``WATCH_S`` while the simulations run and once at the end,
    with the simulated time done and the plan's total over the controllers (:func:`_watching`)."""
    from csm_pipeline.jobs import (  # jobs builds on this module
        LocalWorkers,
        controller_job,
        job_plan,
        prepare_context,
        simulation_clocks,
    )

    request = request.validated()
    task = load_task(request.task)
    robot = load_robot(task.robot)
    request = request.for_robot(robot)
    say = progress or (lambda message: None)
    say(f"table: {robot.spec.name}, {table_levels(request, robot)} levels")
    job_request, context = prepare_context(request, use_cache=request.use_cache, task=task, robot=robot)  # levels set
    table, paper = context.table, context.paper
    gross, fine = request.speeds
    say(f"plan: {task.name} at speed {gross:g} (gross), {fine:g} (fine)")
    plan, world, servo = job_plan(context, job_request)
    say(f"world: {world.config.profile}, model error {world.config.model_error:g} (seed {world.config.seed})")
    for line in servo.warnings(robot.spec.joint_names):
        (warn or say)(line)
    logs: dict[str, SimulationLog] = {}
    clocks = simulation_clocks(len(request.controllers))
    with _watching(clocks, plan.motion_time_s, simulated), LocalWorkers(jobs).runner(context, len(clocks)) as runner:
        for slot, name in enumerate(request.controllers):
            bandwidth = servo.controllers[name].bandwidth_rad_s
            say(f"simulate: {name} at {np.min(bandwidth):.4g}-{np.max(bandwidth):.4g} rad/s")
            runner.submit(name, controller_job, (job_request, name, slot), name)
        while runner.running:
            name, log = runner.next_finished()
            logs[name] = log
            clocks[request.controllers.index(name)] = math.inf  # done: counts in full
    logs = {name: logs[name] for name in request.controllers}
    metrics = {name: run_metrics(log) for name, log in logs.items()}
    return RunOutcome(results=run_summary(request, task, robot, table, plan, servo, world, metrics, paper), logs=logs,
                      table=table)


@contextmanager
def _watching(clocks, planned_s: float, simulated: SimulationProgress | None) -> Iterator[None]:
    """While inside, ``simulated(done, total)`` every ``WATCH_S`` from a helper thread: the simulations' clocks
    summed, each counted up to the plan's duration (settling runs past it; a finished one counts in full)."""
    from csm_pipeline.jobs import interrupts_to_this_thread  # jobs builds on this module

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


def simulation_config(request: RunRequest, robot: Robot, world: TaskWorld) -> SimulationConfig:
    return SimulationConfig(period_s=request.period_s, encoder=request.encoder(robot.spec.num_joints),
                            world=world.config, link_inertia_range=(world.link_inertia_min, world.link_inertia_max),
                            payload=request.payload, fine_entry_tolerance_mm=request.fine_entry_tolerance_mm)


def model_terms(name: str, request: RunRequest, robot: Robot, task, profile: str) -> tuple[str, ...]:
    """What controller ``name`` models: the rigid arm (or its gravity and diagonal inertia), the declared part,
    and in the realistic world the drive terms of the request."""
    rigid = {"pd": (), "stanford": ("gravity", "diagonal inertia")}.get(name, ("rigid body",))
    part = ("payload",) if name in PAYLOAD_AWARE and request.payload.declared(robot, task) is not None else ()
    drive = request.drive_feedforward if name in DRIVE_AWARE and profile == "realistic" else ()
    return (*rigid, *part, *drive)


def drive_feedforward(name: str, request: RunRequest, robot: Robot, profile: str) -> DriveFeedforward | None:
    """The drive feedforward of controller ``name`` from the datasheet (None: it has none)."""
    if name not in DRIVE_AWARE or profile != "realistic" or not request.drive_feedforward:
        return None
    return DriveFeedforward.from_datasheet(robot.spec.drive, robot.spec.velocity_limits, request.drive_feedforward)


IDEAL_MAX_RULE = ("one bandwidth for all joints: the highest at which every joint's sampled rigid loop (exact state, "
                  "no delay) keeps a 6 dB gain margin at its smallest inertia over the table's grid relative to the "
                  "inertia its gains are set at")


def servo_settings(request: RunRequest, robot: Robot, table: ConfigurationSpaceTable, nominal: np.ndarray,
                   world: TaskWorld, task) -> ServoSettings:
    """Every requested controller's servo (results.json ``servo``): ``max`` from its own loop on the nominal
    model (the Stanford scheme's schedule makes its loop see the inertia its gains are set at everywhere), its
    bandwidth (csm-1978: the paper's), and the gain margin there. The world's own values are never used."""
    n = robot.spec.num_joints
    if world.config.profile == "ideal":
        ratio = smallest_inertia_ratio(table, nominal)

        def loop_max(scheduled: bool) -> np.ndarray:
            worst = np.ones(n) if scheduled else ratio
            return np.full(n, max_stable_bandwidth(request.period_s, request.damping, worst))

        def margins(bandwidth: np.ndarray, scheduled: bool) -> np.ndarray:
            return np.array([rigid_gain_margin(bandwidth[i], request.damping, 1.0 if scheduled else ratio[i],
                                               request.period_s) for i in range(n)])
        rule = IDEAL_MAX_RULE
    else:
        variants = drive_variants(robot, world)
        alpha = velocity_filter_alpha(request.period_s)

        def loop_max(scheduled: bool) -> np.ndarray:
            return max_bandwidth(request.damping, nominal, variants, request.period_s, alpha, scheduled)

        def margins(bandwidth: np.ndarray, scheduled: bool) -> np.ndarray:
            return np.array([gain_margin(bandwidth[i], request.damping, float(nominal[i]), variants[i],
                                         request.period_s, alpha, scheduled) for i in range(n)])
        rule = MAX_RULE
    maxima = {scheduled: loop_max(scheduled) for scheduled in {name in SCHEDULED for name in request.controllers}}
    controllers = {}
    for name in request.controllers:
        scheduled = name in SCHEDULED
        choice = PAPER_BANDWIDTH if name == CSM_1978 else request.bandwidth
        bandwidth = choice.resolve(maxima[scheduled], n)
        controllers[name] = ControllerServo(bandwidth, maxima[scheduled], margins(bandwidth, scheduled), choice.text,
                                            model_terms(name, request, robot, task, world.config.profile))
    return ServoSettings(request.damping, request.period_s, nominal, rule, controllers)


def drive_variants(robot: Robot, world: TaskWorld) -> list[list[JointDrive]]:
    """Per joint, its linear drive model at the smallest and the largest link inertia of the task on the
    nominal model, with the datasheet's drive (a servo is designed from what is known, not from the world's own
    inertias or drives)."""
    drive = robot.spec.drive
    return [[JointDrive(float(drive.motor_inertia[i]), float(J), float(drive.stiffness[i]), float(drive.damping[i]),
                        float(drive.viscous_friction[i]), float(2.0 * np.pi * drive.current_loop_bandwidth_hz[i]))
             for J in (world.nominal_link_inertia_min[i], world.nominal_link_inertia_max[i])]
            for i in range(robot.spec.num_joints)]


def run_summary(request: RunRequest, task, robot: Robot, table: ConfigurationSpaceTable, plan, servo: ServoSettings,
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
        "request": request_record(request),
        "plan_duration_s": plan.motion_time_s,  # the plan's moves and events (dwells) end to end
        "plan_segments": [
            {"step": s.step_index, "name": s.name, "kind": s.kind, "duration_s": s.duration_s,
             "bound_duration_s": getattr(s, "bound_duration_s", None)}
            for s in plan.segments
        ],
        "servo": servo.to_dict(),
        "world": world.summary(robot),
        "payload": payload_summary(request, task, robot),
        "table": _table_summary(table_accounting),
        "table_csm_1978": None if paper is None else _table_summary(accounting(paper)),
        "controllers": metrics,
    }


def request_record(request: RunRequest) -> dict:
    """The request as JSON-ready values (tuples as lists, the bandwidth as its text)."""
    record = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(request).items()}
    return record | {"bandwidth": request.bandwidth.text}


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
    if name == "pd":
        return IndependentJointPD(robot.spec.num_joints)
    if name == CSM_1978:
        if paper is None:
            raise ValueError("csm-1978 needs the paper's table")
        return PaperConfigurationSpaceMethod(paper)
    if name == "stanford":
        return StanfordScheme(table, lookup, nominal)
    if name == "csm":
        return ConfigurationSpaceMethod(table, lookup)
    if name == "computed-torque":
        return ComputedTorque(robot.plant, robot.tool_frame.body().name())
    raise ConfigError("run", "controller", name, f"allowed: {', '.join(ALL_CONTROLLERS)}")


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
                jobs: int | None = None, warn: Progress | None = None,
                simulated: SimulationProgress | None = None,
                record: Callable[[RunOutcome, Path], Path | None] | None = None) -> tuple[RunOutcome, Path, Path | None]:
    """The ``run`` command: check the output directory first (a named one must be writable and hold no
    results yet), run (``jobs``: :func:`run_experiment`'s), write ``results.json`` and the reports, then
    ``record(outcome, run_dir)`` (the recording's path) while the directory is still held."""
    request = request.validated()
    task = load_task(request.task)
    request.for_robot(load_robot(task.robot))  # refused before a directory is claimed
    with job_directory(new_run_dir(task.name) if out_dir is None else out_dir, "run",
                       created=out_dir is None) as run_dir:
        # every file a run writes, and a sweep's (an interrupted sweep would later overwrite this run)
        refuse_existing(run_dir, (RESULTS_FILE, *REPORT_FILES, RECORDING_FILE, SWEEP_FILE, *SWEEP_FOLDERS,
                                  TUNE_REQUEST_FILE, TUNE_FILE, TUNE_RUNS_FOLDER))
        outcome = run_experiment(request, progress=progress, jobs=jobs, warn=warn, simulated=simulated)
        write_results(outcome, run_dir)
        from csm_pipeline.reports.directory import report_directory

        report_directory(run_dir, [outcome.results])
        recording = record(outcome, run_dir) if record is not None else None
    return outcome, run_dir, recording
