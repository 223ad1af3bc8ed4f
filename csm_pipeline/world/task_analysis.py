"""What a task meets in its world: the link-side inertias along the plan, the lowest drive resonances.

The plan is sampled (``SAMPLES_PER_SEGMENT`` configurations per move), with the part added to the hand over
the moves that carry it, twice: on the world's plant (model error included) — per joint its smallest and
largest link-side diagonal inertia M_jj(q) set the integration step and the largest the lowest locked-motor
resonance f = √(K / M_jj) / 2π that results report (the world's K) — and on the nominal model (the controllers'
model of the arm: the datasheet, or an identified one), whose range is what a servo designer knows
(``nominal_link_inertia_*``: the loop analysis behind ``max``; the controllers never see the world's values).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from csm_pipeline.planning.plan import Event, Plan
from csm_pipeline.robots import Robot
from csm_pipeline.robots.drive import DriveParameters, locked_motor_resonance_hz
from csm_pipeline.tasks import Task
from csm_pipeline.world.model_error import DrivePerturbation, LinkPerturbation
from csm_pipeline.world.payload import Payload
from csm_pipeline.world.truth import WorldConfig, integration_step, truth_plant

SAMPLES_PER_SEGMENT = 25


@dataclass(frozen=True)
class TaskWorld:
    config: WorldConfig
    link_inertia_min: np.ndarray
    link_inertia_max: np.ndarray
    lowest_resonance_hz: np.ndarray | None  # None in the ideal (rigid) world
    time_step_s: float
    perturbations: tuple  # the model-error draw, one LinkPerturbation per link
    nominal_link_inertia_min: np.ndarray
    nominal_link_inertia_max: np.ndarray
    drive: DriveParameters | None = None  # the world's drives (realistic)
    drive_perturbation: DrivePerturbation | None = None  # their draw from the datasheet's (None: the datasheet's)

    def summary(self, robot: Robot) -> WorldSummary:
        names = robot.spec.joint_names
        realistic = self.config.profile == "realistic"
        return WorldSummary(
            profile=self.config.profile,
            model_error=self.config.model_error,
            friction_error=self.config.friction_error if realistic else None,
            seed=self.config.seed,
            drive=self.drive.to_dict(names) if realistic else None,
            drive_factors=None if self.drive_perturbation is None else self.drive_perturbation.to_dict(names),
            lowest_resonance_hz=None
            if self.lowest_resonance_hz is None
            else dict(zip(names, self.lowest_resonance_hz.tolist(), strict=True)),
            time_step_s=self.time_step_s,
            link_perturbations=tuple(self.perturbations),
        )


@dataclass(frozen=True)
class WorldSummary:
    """The world a run met (``results.json`` ``world``): its profile and seeded errors, its drives per joint
    (realistic: ``{parameter: {joint: value}}``) and their factors against the datasheet, the lowest locked-motor
    resonance, the integration step, and the links' perturbations."""

    profile: str
    model_error: float
    friction_error: float | None
    seed: int
    drive: dict[str, dict[str, float]] | None
    drive_factors: dict[str, dict[str, float]] | None
    lowest_resonance_hz: dict[str, float] | None
    time_step_s: float | None
    link_perturbations: tuple[LinkPerturbation, ...]


def analyse_task_world(
    robot: Robot, config: WorldConfig, plan: Plan, task: Task, period_s: float, *, model: Robot | None = None
) -> TaskWorld:
    """The world of ``robot`` (the task's, the truth) under ``config`` along ``plan``; its nominal inertias
    from ``model``, the controllers' model of it (default: ``robot`` itself, the datasheet)."""
    config = config.validated(robot)
    truth = truth_plant(robot, config)
    low, high = _link_inertia_range(truth, robot, plan, task, config.profile)
    if (model is None or model is robot) and not truth.perturbations:  # the datasheet, and the world is it
        nominal_low, nominal_high = low, high
    else:
        model = robot if model is None else model
        nominal = truth_plant(model, replace(config.validated(model), model_error=0.0))
        nominal_low, nominal_high = _link_inertia_range(nominal, model, plan, task, config.profile)
    if config.profile == "ideal":
        return TaskWorld(config, low, high, None, period_s, truth.perturbations, nominal_low, nominal_high)
    drive = truth.drive
    return TaskWorld(
        config,
        low,
        high,
        locked_motor_resonance_hz(drive.stiffness, high),
        integration_step(period_s, drive, low),
        truth.perturbations,
        nominal_low,
        nominal_high,
        drive,
        truth.drive_perturbation,
    )


def segment_link_inertias(robot: Robot, plan: Plan, task: Task) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per plan segment (``plan.segments`` order), per joint, the smallest and largest link-side M_jj over its
    ``SAMPLES_PER_SEGMENT`` samples on the nominal model of the realistic world (the datasheet's links, no rotor
    inertia, the part held from grasp to release): what a controller's designer knows of each move."""
    nominal = truth_plant(robot, WorldConfig("realistic", model_error=0.0, friction_error=0.0))
    return [(d.min(axis=0), d.max(axis=0)) for d in _segment_diagonals(nominal, robot, plan, task, "realistic")]


def _link_inertia_range(truth, robot: Robot, plan: Plan, task: Task, profile: str) -> tuple[np.ndarray, np.ndarray]:
    """Per joint, the smallest and largest link-side M_jj over the plan's samples on ``truth``'s plant."""
    diagonals = np.concatenate(_segment_diagonals(truth, robot, plan, task, profile))
    return diagonals.min(axis=0), diagonals.max(axis=0)


def _segment_diagonals(truth, robot: Robot, plan: Plan, task: Task, profile: str) -> list[np.ndarray]:
    """Per plan segment, the link-side M_jj (``SAMPLES_PER_SEGMENT``, n) at its samples on ``truth``'s plant, the
    part held from grasp to release (the realistic world's plant has no rotor inertia; the ideal one's armature is
    taken off)."""
    plant, instance = truth.plant, truth.instance
    n = robot.spec.num_joints
    context = plant.CreateDefaultContext()
    truth.set_inertias(context)
    payload = None
    if task.part is not None:
        tool = plant.GetFrameByName(task.tool.frame or robot.spec.tool_frame, instance)
        payload = Payload(plant, tool, np.asarray(task.tool.p_FT, dtype=float), task.part)
    armature = np.zeros(n) if profile == "realistic" else robot.spec.armature
    segments = []
    for item in plan.items:
        if isinstance(item, Event):
            if payload is not None and item.kind == "grasp":
                payload.attach(context)
            elif payload is not None and item.kind == "release":
                payload.detach(context)
            continue
        times = np.linspace(item.t_start_s, item.t_start_s + item.duration_s, SAMPLES_PER_SEGMENT)
        diagonals = []
        for q in np.asarray(item.q(times)).reshape(len(times), n):  # q(t): one row per sample
            plant.SetPositions(context, instance, q)
            diagonals.append(np.diag(plant.CalcMassMatrix(context)) - armature)
        segments.append(np.array(diagonals))
    return segments
