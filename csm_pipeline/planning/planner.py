"""Turn a task into a verified :class:`~csm_pipeline.planning.plan.Plan`: :func:`plan_task`.

Steps run in order from the task's start configuration. Tool-pose targets are solved by IK seeded from the
configuration the arm is at (gross via points and targets in sequence), so the arm stays on its branch.
Gross moves are timed by TOPP-RA through their via points, fine moves by Ruckig along a straight tool-point
line whose joint path deviates from it by at most 0.1 mm (or the move's tolerance, if tighter); both are
torque-limited. Grasp, release and dwell become events; from a grasp to its release, moves are planned with
the part's mass and inertia on the tool (see :mod:`csm_pipeline.planning.dynamics`). The finished plan is
verified at the control rate before it is returned.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from csm_pipeline.errors import ConfigError, InfeasibleMotionError, PlanningError
from csm_pipeline.planning.dynamics import InverseDynamics, arm_models
from csm_pipeline.planning.fine import time_fine_move
from csm_pipeline.planning.gross import time_gross_move
from csm_pipeline.planning.ik import ToolKinematics
from csm_pipeline.planning.limits import ScaledLimits, check_speed, scale_limits
from csm_pipeline.planning.line import MAX_LINE_DEVIATION_M, plan_line
from csm_pipeline.planning.plan import Event, FineSegment, GrossSegment, Plan, ReachedTarget, Segment
from csm_pipeline.robots import Robot, load_robot
from csm_pipeline.tasks import (
    DwellStep,
    GraspStep,
    HomeTarget,
    JointTarget,
    MoveStep,
    PoseTarget,
    ReleaseStep,
    Target,
    Task,
    load_task,
    step_type,
)

# A fine move given as joint values must end on them, not on another IK branch with the same tool pose.
_BRANCH_TOLERANCE = 1e-4


def plan_task(
    task: Task | str | Path,
    speed: float = 1.0,
    inverse_dynamics: InverseDynamics | None = None,
    *,
    fine_speed: float | None = None,
    robot: Robot | None = None,
) -> Plan:
    """Plan ``task`` (a :class:`Task`, a shipped task name or a task file path): gross moves at speed factor
    ``speed``, fine moves at ``fine_speed`` (default: ``speed``), on ``robot`` (default: the task's; the
    controllers' model of it plans on that model's limits and dynamics).

    ``inverse_dynamics(q, v, a) -> tau`` models the arm for the torque constraint of gross and fine moves
    (default: Drake's exact inverse dynamics of the robot plant); while the part is held its contribution is
    added.
    """
    speed = check_speed(speed)
    fine_speed = speed if fine_speed is None else check_speed(fine_speed, "--fine-speed")
    task = task if isinstance(task, Task) else load_task(task)
    robot = load_robot(task.robot) if robot is None else robot
    limits = scale_limits(robot.spec, task, speed)
    fine_limits = limits if fine_speed == speed else scale_limits(robot.spec, task, fine_speed)
    frame = task.tool.frame or robot.spec.tool_frame
    kinematics = ToolKinematics(robot, frame, np.asarray(task.tool.p_FT), task.source)
    free, held = arm_models(robot, frame, np.asarray(task.tool.p_FT), task.part, inverse_dynamics)
    planner = _Planner(task, robot, limits, fine_limits, kinematics)
    q_start = planner.resolve(task.start, np.asarray(robot.spec.home_q, dtype=float), "start", -1)

    q = q_start
    clock = 0.0
    holding = False
    segments: list[Segment] = []
    events: list[Event] = []
    for index, step in enumerate(task.steps):
        if isinstance(step, MoveStep):
            segment = planner.move(index, step, q, clock, held if holding else free, holding)
            segments.append(segment)
            q, clock = segment.target.q, segment.t_end_s
            continue
        duration = step.duration_s if isinstance(step, DwellStep) else 0.0
        events.append(Event(index, step_type(step), step.name, clock, duration, q))
        holding = isinstance(step, GraspStep) or (holding and not isinstance(step, ReleaseStep))
        clock += duration

    plan = Plan(
        task=task.name,
        source=task.source,
        robot=robot.spec.name,
        joint_names=robot.spec.joint_names,
        speed=speed,
        fine_speed=fine_speed,
        limits=limits,
        q_start=q_start,
        segments=tuple(segments),
        events=tuple(events),
    )
    plan.verify()
    return plan


class _Planner:
    """Geometry and timing of one task's moves; failures become errors naming the step and its target."""

    def __init__(
        self,
        task: Task,
        robot: Robot,
        gross_limits: ScaledLimits,
        fine_limits: ScaledLimits,
        kinematics: ToolKinematics,
    ):
        self.task = task
        self.spec = robot.spec
        self.limits = {"gross": gross_limits, "fine": fine_limits}
        self.kinematics = kinematics

    def resolve(self, target: Target, seed: np.ndarray, field: str, index: int) -> np.ndarray:
        """Joint values for a target (IK seeded from ``seed`` for a tool pose)."""
        try:
            return self._resolve(target, seed, field)
        except InfeasibleMotionError as exc:
            if index < 0:
                raise ConfigError(self.task.source, field, target.describe(), exc.reason) from None
            raise PlanningError(self.task.source, index, f"{field} {target.describe()}", exc.reason) from None

    def _resolve(self, target: Target, seed: np.ndarray, field: str) -> np.ndarray:
        if isinstance(target, HomeTarget):
            return np.asarray(self.spec.home_q, dtype=float)
        if isinstance(target, JointTarget):
            n = self.spec.num_joints
            if len(target.q) != n:
                raise ConfigError(
                    self.task.source, f"{field}.q", list(target.q), f"must have one entry per joint ({n})"
                )
            q = np.asarray(target.q, dtype=float)
            for k in range(n):
                lo, hi = self.spec.position_lower[k], self.spec.position_upper[k]
                if not lo <= q[k] <= hi:
                    raise InfeasibleMotionError(
                        f"{self.spec.joint_names[k]} = {q[k]:g} is outside its limits [{lo:g}, {hi:g}]"
                    )
            return q
        return self.kinematics.solve(pose(target), seed)

    def move(
        self, index: int, step: MoveStep, q: np.ndarray, clock: float, dynamics: InverseDynamics, holding: bool
    ) -> Segment:
        field = f"steps[{index}]"
        waypoints = [q]
        for k, via in enumerate(step.via):
            waypoints.append(self.resolve(via, waypoints[-1], f"{field}.via[{k}]", index))
        limits = self.limits[step.kind]
        common = dict(
            step_index=index,
            name=step.name,
            t_start_s=clock,
            tolerance_mm=step.tolerance_mm,
            limits=limits,
            holding_part=holding,
            inverse_dynamics=dynamics,
        )
        try:
            if step.kind == "gross":
                waypoints.append(self._resolve(step.target, waypoints[-1], f"{field}.target"))
                timing = time_gross_move(np.array(waypoints), limits, dynamics, self.spec.joint_names)
                return GrossSegment(
                    **common,
                    duration_s=timing.duration_s,
                    target=self._reached(waypoints[-1]),
                    trajectory=timing,
                    bound_duration_s=timing.bound_duration_s,
                )
            X_WT_end = self._fine_end_pose(step.target, q, field)
            deviation = min(MAX_LINE_DEVIATION_M, step.tolerance_mm * 1e-3)
            line = plan_line(self.kinematics, q, X_WT_end, deviation)
            q_end = line.q_knots[-1]
            if not isinstance(step.target, PoseTarget):
                self._check_branch(q_end, self._resolve(step.target, q, f"{field}.target"))
            cap = None if step.speed_limit_mm_s is None else 1e-3 * step.speed_limit_mm_s * limits.speed
            timing = time_fine_move(line, limits, dynamics, self.spec.joint_names, cap)
            return FineSegment(
                **common,
                duration_s=timing.duration_s,
                target=self._reached(q_end),
                trajectory=timing,
                bound_duration_s=timing.bound_duration_s,
                line_deviation_mm=line.max_deviation_m * 1e3,
            )
        except InfeasibleMotionError as exc:
            raise PlanningError(self.task.source, index, step.target.describe(), exc.reason) from None

    def _fine_end_pose(self, target: Target, q: np.ndarray, field: str) -> RigidTransform:
        if isinstance(target, PoseTarget):
            return pose(target)
        return self.kinematics.pose(self._resolve(target, q, f"{field}.target"))

    def _check_branch(self, q_end: np.ndarray, q_target: np.ndarray) -> None:
        gap = np.abs(q_end - q_target)
        if gap.max() > _BRANCH_TOLERANCE:
            k = int(np.argmax(gap))
            raise InfeasibleMotionError(
                f"following the line reaches the target's tool pose with {self.spec.joint_names[k]} = "
                f"{q_end[k]:.4g}, not the given {q_target[k]:.4g} (another IK branch); give the target as a tool pose"
            )

    def _reached(self, q: np.ndarray) -> ReachedTarget:
        return ReachedTarget(q=np.array(q), X_WT=self.kinematics.pose(q))


def pose(target: PoseTarget) -> RigidTransform:
    """X_WT of a tool-pose target."""
    return RigidTransform(RollPitchYaw(np.radians(target.rpy_deg)), np.asarray(target.p_WT, dtype=float))
