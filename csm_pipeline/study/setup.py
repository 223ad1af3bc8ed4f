"""The setup of one run, from what a controller may know: the table's levels, the servo settings of every
controller (its bandwidth, its ``max``, its gain margin and model terms), its control law and drive feedforward,
and the simulator's configuration. The world's own values are never used here."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from csm_pipeline.errors import ConfigError
from csm_pipeline.execution.control_laws import (
    CSM_1978,
    ComputedTorque,
    ConfigurationSpaceMethod,
    ControlLaw,
    IndependentJointPD,
    PaperConfigurationSpaceMethod,
    StanfordScheme,
)
from csm_pipeline.execution.drive_feedforward import DriveFeedforward
from csm_pipeline.execution.flexible_loop import MAX_RULE, JointDrive, datasheet_drives, gain_margin, max_bandwidth
from csm_pipeline.execution.servo import (
    PAPER_BANDWIDTH,
    max_stable_bandwidth,
    rigid_gain_margin,
)
from csm_pipeline.execution.simulate import SimulationConfig
from csm_pipeline.io.table_store import load_or_build
from csm_pipeline.planning.planner import plan_task
from csm_pipeline.robots import Robot, load_robot
from csm_pipeline.study.requests import (
    DRIVE_AWARE,
    KNOWN_CONTROLLERS,
    LEARNING_TERM,
    PAYLOAD_AWARE,
    SCHEDULED,
    RunRequest,
    base_controller,
    is_learning,
)
from csm_pipeline.study.results import ControllerServo, ServoSettings
from csm_pipeline.table import ConfigurationSpaceTable, TableRequest, checked_cell_budget, designed_request
from csm_pipeline.tasks import load_task
from csm_pipeline.world.sensors import velocity_filter_alpha
from csm_pipeline.world.task_analysis import TaskWorld

if TYPE_CHECKING:
    from csm_pipeline.execution.learning import LearningConfig


def simulation_config(request: RunRequest, robot: Robot, world: TaskWorld) -> SimulationConfig:
    return SimulationConfig(
        period_s=request.period_s,
        encoder=request.encoder(robot.spec.num_joints),
        world=world.config,
        link_inertia_range=(world.link_inertia_min, world.link_inertia_max),
        payload=request.payload,
        fine_entry_tolerance_mm=request.fine_entry_tolerance_mm,
    )


def model_terms(name: str, request: RunRequest, robot: Robot, task, profile: str) -> tuple[str, ...]:
    """What controller ``name`` models: the rigid arm (or its gravity and diagonal inertia), the declared part,
    in the realistic world the drive terms of the request, and a learning controller its learned correction."""
    law = base_controller(name)
    rigid = {"pd": (), "stanford": ("gravity", "diagonal inertia")}.get(law, ("rigid body",))
    part = ("payload",) if law in PAYLOAD_AWARE and request.payload.declared(robot, task) is not None else ()
    drive = request.drive_feedforward if law in DRIVE_AWARE and profile == "realistic" else ()
    learned = (LEARNING_TERM,) if is_learning(name) else ()
    return (*rigid, *part, *drive, *learned)


def drive_feedforward(name: str, request: RunRequest, robot: Robot, profile: str) -> DriveFeedforward | None:
    """The drive feedforward of controller ``name`` from the datasheet (None: it has none)."""
    if base_controller(name) not in DRIVE_AWARE or profile != "realistic" or not request.drive_feedforward:
        return None
    return DriveFeedforward.from_datasheet(robot.spec.drive, robot.spec.velocity_limits, request.drive_feedforward)


IDEAL_MAX_RULE = (
    "one bandwidth for all joints: the highest at which every joint's sampled rigid loop (exact state, "
    "no delay) keeps a 6 dB gain margin at its smallest inertia over the table's grid relative to the "
    "inertia its gains are set at"
)


def servo_settings(
    request: RunRequest, robot: Robot, table: ConfigurationSpaceTable, nominal: np.ndarray, world: TaskWorld, task
) -> ServoSettings:
    """Every requested controller's servo (results.json ``servo``): ``max`` from its own loop on the nominal
    model (the Stanford scheme's schedule makes its loop see the inertia its gains are set at everywhere), its
    bandwidth (csm-1978: the paper's), and the gain margin there; a learning controller's servo is its base
    law's. The world's own values are never used."""
    n = robot.spec.num_joints
    if world.config.profile == "ideal":
        ratio = smallest_inertia_ratio(table, nominal)

        def loop_max(scheduled: bool) -> np.ndarray:
            worst = np.ones(n) if scheduled else ratio
            return np.full(n, max_stable_bandwidth(request.period_s, request.damping, worst))

        def margins(bandwidth: np.ndarray, scheduled: bool) -> np.ndarray:
            return np.array(
                [
                    rigid_gain_margin(bandwidth[i], request.damping, 1.0 if scheduled else ratio[i], request.period_s)
                    for i in range(n)
                ]
            )

        rule = IDEAL_MAX_RULE
    else:
        variants = drive_variants(robot, world)
        alpha = velocity_filter_alpha(request.period_s)

        def loop_max(scheduled: bool) -> np.ndarray:
            return max_bandwidth(request.damping, nominal, variants, request.period_s, alpha, scheduled)

        def margins(bandwidth: np.ndarray, scheduled: bool) -> np.ndarray:
            return np.array(
                [
                    gain_margin(
                        bandwidth[i],
                        request.damping,
                        float(nominal[i]),
                        variants[i],
                        request.period_s,
                        alpha,
                        scheduled,
                    )
                    for i in range(n)
                ]
            )

        rule = MAX_RULE
    maxima = {
        scheduled: loop_max(scheduled)
        for scheduled in {base_controller(name) in SCHEDULED for name in request.controllers}
    }
    controllers = {}
    for name in request.controllers:
        scheduled = base_controller(name) in SCHEDULED
        choice = PAPER_BANDWIDTH if name == CSM_1978 else request.bandwidth
        bandwidth = choice.resolve(maxima[scheduled], n)
        controllers[name] = ControllerServo(
            choice.text,
            bandwidth,
            maxima[scheduled],
            margins(bandwidth, scheduled),
            model_terms(name, request, robot, task, world.config.profile),
        )
    return ServoSettings(request.damping, request.period_s, nominal, rule, controllers)


LINK_LEAD_TICKS = 8  # the link-estimate design's phase lead: it raises the shoulder's corner ~20 -> 49 Hz


def learning_config(request: RunRequest) -> LearningConfig:
    """A learning controller's update for ``request``: from the link's estimated error with Q's corner per move
    and a phase lead, the design that learns the link's swing (docs/learning.md#learning-from-the-link; the better
    one on both shipped arms), or from the motor encoders' error (Q's corner per joint)."""
    from csm_pipeline.execution.learning import LearningConfig  # SciPy's signal tools: imported only to learn

    if request.learn_from == "motor":
        return LearningConfig(cycles=request.cycles)
    return LearningConfig(
        cycles=request.cycles, error_source="link-estimate", corner_per_move=True, lead_ticks=LINK_LEAD_TICKS
    )


def drive_variants(robot: Robot, world: TaskWorld) -> list[list[JointDrive]]:
    """Per joint, its linear drive model at the smallest and the largest link inertia of the task on the
    nominal model, with the datasheet's drive (a servo is designed from what is known, not from the world's own
    inertias or drives)."""
    return datasheet_drives(robot.spec.drive, world.nominal_link_inertia_min, world.nominal_link_inertia_max)


def plan_with(
    task_name: str,
    speed: float,
    torque_model: str,
    *,
    gross_speed: float | None = None,
    fine_speed: float | None = None,
):
    """``csm-pipeline plan``: the task's plan with the chosen torque model (the table from the cache)."""
    request = RunRequest(
        task_name, speed, gross_speed=gross_speed, fine_speed=fine_speed, torque_model=torque_model
    ).validated()
    gross, fine = request.speeds
    if torque_model == "exact":
        return plan_task(task_name, gross, fine_speed=fine)
    task = load_task(task_name)
    robot = load_robot(task.robot)
    table = load_or_build(robot, table_request(request, robot))
    return plan_task(task, gross, planning_dynamics(torque_model, table), fine_speed=fine)


def planning_dynamics(torque_model: str, table: ConfigurationSpaceTable):
    """The planner's arm model: None (Drake's exact inverse dynamics) or the table, looked up multilinearly."""
    return None if torque_model == "exact" else table.lookup("multilinear").inverse_dynamics


def table_request(request: RunRequest, robot: Robot) -> TableRequest:
    """The run's table: the request's levels over every joint the coefficients depend on, or by default the
    design (:func:`~csm_pipeline.table.designed_request`: the levels of the request's cell budget, else the default
    one, holding a weakly coupled joint at home where the other dimensions' resolution is worth more)."""
    if request.levels is not None:
        return TableRequest(levels=request.levels)
    return designed_request(robot, checked_cell_budget(request.table_cells, "run", False))


def make_law(
    name: str,
    robot: Robot,
    table: ConfigurationSpaceTable,
    lookup: str,
    nominal: np.ndarray,
    paper: ConfigurationSpaceTable | None = None,
) -> ControlLaw:
    """The controller ``name``'s model term (a learning controller's: its base law's; the correction it learns
    is added by :func:`~csm_pipeline.execution.learning.simulate_cycles`); ``paper``: the paper's table
    (:data:`PAPER_TABLE`), for csm-1978."""
    name = base_controller(name)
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
    raise ConfigError("run", "controller", name, f"allowed: {', '.join(KNOWN_CONTROLLERS)}")


def smallest_inertia_ratio(table: ConfigurationSpaceTable, nominal: np.ndarray) -> np.ndarray:
    """Per joint, min over the table's nodes of J_ii(θ) / J_ii(home) (read from the stored diagonal slots)."""
    n, layout = table.n, table.layout
    part = next(p for p in table.tables if p.slot_start <= n < p.slot_stop)  # the table holding J
    joints = np.arange(n)
    diagonal = part.node_values(n + layout.pair_of[joints, joints])
    return np.min(diagonal, axis=0) / nominal
