"""A run's result, typed: the servo settings of its controllers, what it planned, the world it met, the part,
the tables, and each controller's metrics (:class:`RunResult`; ``results.json`` is its record,
:mod:`csm_pipeline.io.records`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from csm_pipeline.execution.metrics import ControllerMetrics
from csm_pipeline.execution.servo import ServoGains
from csm_pipeline.io.run_store import FORMAT_VERSION
from csm_pipeline.robots import Robot
from csm_pipeline.robots.inertial_parameters import PARAMETER_NAMES
from csm_pipeline.study.models import ModelSummary
from csm_pipeline.study.requests import PAYLOAD_AWARE, RunRequest, base_controller
from csm_pipeline.table import ConfigurationSpaceTable
from csm_pipeline.table.accounting import accounting
from csm_pipeline.world.task_analysis import TaskWorld, WorldSummary


@dataclass(frozen=True)
class ControllerServo:
    """One controller's servo in a run, per joint: its bandwidth, the ``max`` its own loop allows (rad/s) and
    the factor its gains could grow by before that loop turns unstable (``inf``: beyond 1e4); the bandwidth it
    was asked for and the model terms it uses."""

    bandwidth: str  # as asked for: max, 0.5max, 20
    bandwidth_rad_s: np.ndarray
    max_bandwidth_rad_s: np.ndarray
    gain_margin: np.ndarray
    model_terms: tuple[str, ...]

    def unstable_joints(self) -> list[int]:
        return [int(k) for k in np.flatnonzero(self.gain_margin < 1.0)]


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
        return ServoGains.from_rule(
            self.controllers[name].bandwidth_rad_s, self.damping, self.nominal_inertia, effort_limits
        )

    def warnings(self, joint_names: tuple[str, ...]) -> list[str]:
        """One line per controller whose loop is unstable at its bandwidth (a gain margin below 1)."""
        lines = []
        for name, servo in self.controllers.items():
            joints = servo.unstable_joints()
            if joints:
                listed = ", ".join(
                    f"{joint_names[k]} (margin {servo.gain_margin[k]:.2g}, max "
                    f"{servo.max_bandwidth_rad_s[k]:.3g} rad/s)"
                    for k in joints
                )
                lines.append(f"{name} at --bandwidth {servo.bandwidth}: its sampled loop is unstable on {listed}")
        return lines


@dataclass(frozen=True)
class PlanSegmentSummary:
    """One segment of the plan: its step, kind and duration, and (a move) its torque-limited lower bound."""

    step: int
    name: str
    kind: str
    duration_s: float
    bound_duration_s: float | None


@dataclass(frozen=True)
class PayloadSummary:
    """The part, what the controllers were told of it, and which of them use it."""

    part: str | None
    mass_kg: float | None
    knowledge: str
    error: float
    declared_parameters: dict[str, float] | None
    frame: str
    compensated_by: tuple[str, ...]


@dataclass(frozen=True)
class TableSummary:
    """The size of a configuration-space table (:func:`~csm_pipeline.table.accounting.accounting`); the payload
    fields are None when it holds no payload terms."""

    table_dims: tuple[str, ...]
    levels: int | tuple[int, ...]
    cells: int
    coefficients_per_cell: dict[str, int]
    words: int
    bytes: int
    dtype: str
    payload: bool
    payload_table_dims: tuple[str, ...] | None = None
    payload_coefficients_per_cell: dict[str, int] | None = None
    payload_words: int | None = None
    payload_bytes: int | None = None
    held_joints: tuple[str, ...] = ()  # joints the coefficients depend on that the table holds at home

    @classmethod
    def of(cls, table: ConfigurationSpaceTable) -> TableSummary:
        counts = accounting(table)
        levels = counts["levels"]
        return cls(
            table_dims=tuple(counts["table_dims"]),
            levels=levels if isinstance(levels, int) else tuple(levels),
            cells=counts["cells"],
            coefficients_per_cell=counts["coefficients_per_cell"],
            words=counts["words"],
            bytes=counts["bytes"],
            dtype=counts["dtype"],
            payload=counts["payload"],
            payload_table_dims=tuple(counts["payload_table_dims"]) if counts["payload"] else None,
            payload_coefficients_per_cell=counts.get("payload_coefficients_per_cell"),
            payload_words=counts.get("payload_words"),
            payload_bytes=counts.get("payload_bytes"),
            held_joints=table.metadata.held_joints,
        )


@dataclass(frozen=True)
class ResolutionRuns:
    """A controller's headline run again on worlds that differ from the run's by physically nothing (``run
    --resolution``): per world its motors' Coulomb friction change (relative, after the draws) and its metrics.
    With the headline's (change 0), the spread of every figure is what the run resolves."""

    changes: tuple[float, ...]
    metrics: tuple[ControllerMetrics, ...]


@dataclass(frozen=True)
class RunResult:
    """One speed of a run (``results.json``): the request, the plan, the servo settings, the world, the part,
    the tables (``table_csm_1978``: the paper's, if csm-1978 ran) and each controller's metrics. ``cycles``: per
    learning controller, every cycle's metrics in the order run (its ``controllers`` entry is the last's, what
    the learned cell does); a controller without learning runs one cycle, the same in every cycle of one world.
    ``resolution``: per controller, its headline run on the other worlds of ``request.resolution``."""

    format_version: int
    task: str
    robot: str
    speed: float
    gross_speed: float
    fine_speed: float
    request: RunRequest
    plan_duration_s: float  # the plan's moves and events (dwells) end to end
    plan_segments: tuple[PlanSegmentSummary, ...]
    servo: ServoSettings
    world: WorldSummary
    payload: PayloadSummary
    table: TableSummary
    table_csm_1978: TableSummary | None
    controllers: dict[str, ControllerMetrics]
    cycles: dict[str, tuple[ControllerMetrics, ...]] = field(default_factory=dict)
    model: ModelSummary | None = None  # the controllers' model (None: a result from before --model, the datasheet)
    resolution: dict[str, ResolutionRuns] = field(default_factory=dict)


def run_result(
    request: RunRequest,
    task,
    robot: Robot,
    table: ConfigurationSpaceTable,
    plan,
    servo: ServoSettings,
    world: TaskWorld,
    metrics: dict[str, ControllerMetrics],
    paper: ConfigurationSpaceTable | None = None,
    cycles: dict[str, tuple[ControllerMetrics, ...]] | None = None,
    model: ModelSummary | None = None,
    resolution: dict[str, ResolutionRuns] | None = None,
) -> RunResult:
    """The result of one speed on the world of ``robot`` (the task's; ``paper``: csm-1978's table, if it ran;
    ``cycles``: the learning controllers' metrics per cycle; ``model``: the controllers' model, whose tables
    ``table`` and ``paper`` are; ``resolution``: each controller's runs on the resolution worlds)."""
    gross, fine = request.speeds
    segments = tuple(
        PlanSegmentSummary(s.step_index, s.name, s.kind, s.duration_s, getattr(s, "bound_duration_s", None))
        for s in plan.segments
    )
    return RunResult(
        format_version=FORMAT_VERSION,
        task=task.name,
        robot=robot.spec.name,
        speed=request.speed,
        gross_speed=gross,
        fine_speed=fine,
        request=request,
        plan_duration_s=plan.motion_time_s,
        plan_segments=segments,
        servo=servo,
        world=world.summary(robot),
        payload=payload_summary(request, task, robot),
        table=TableSummary.of(table),
        table_csm_1978=None if paper is None else TableSummary.of(paper),
        controllers=dict(metrics),
        cycles=dict(cycles or {}),
        model=model,
        resolution=dict(resolution or {}),
    )


def payload_summary(request: RunRequest, task, robot: Robot) -> PayloadSummary:
    declared = request.payload.declared(robot, task)
    return PayloadSummary(
        part=None if task.part is None else task.part.name,
        mass_kg=None if task.part is None else task.part.mass_kg,
        knowledge=request.payload_knowledge,
        error=request.payload_error,
        declared_parameters=None if declared is None else dict(zip(PARAMETER_NAMES, declared.tolist(), strict=True)),
        frame="the hand body's origin and axes",
        compensated_by=()
        if declared is None
        else tuple(c for c in request.controllers if base_controller(c) in PAYLOAD_AWARE),
    )


@dataclass(frozen=True)
class JobRecord:
    """One (speed, seed, controller) job of a sweep, as saved under ``results/``: the run without its other
    controllers, and this controller's metrics."""

    format_version: int
    controller: str
    run: RunResult  # its ``controllers`` empty
    metrics: ControllerMetrics
    cycles: tuple[ControllerMetrics, ...] = ()  # a learning controller's, every cycle's (``metrics``: the last's)


@dataclass(frozen=True)
class SeedRuns:
    seed: int
    runs: tuple[RunResult, ...]


@dataclass(frozen=True)
class SweepResult:
    """A sweep's combined ``results.json``: one run result per speed (a Monte Carlo sweep: the first seed's), and
    every seed's in ``samples``."""

    format_version: int
    task: str
    speeds: tuple[float, ...]
    runs: tuple[RunResult, ...]
    samples: tuple[SeedRuns, ...] | None = None


@dataclass(frozen=True)
class PointRecord:
    """One run a tune made (``tune_runs/``): controller, bandwidth and speeds (and seed), and its metrics."""

    format_version: int
    controller: str
    bandwidth: str
    gross_speed: float
    fine_speed: float
    metrics: ControllerMetrics
    seed: int | None = None
    cycles: tuple[ControllerMetrics, ...] = ()  # a learning controller's, every cycle's (``metrics``: the last's)
