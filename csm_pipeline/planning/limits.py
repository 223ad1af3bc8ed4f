"""Speed scaling of the nominal limits: the :class:`ScaledLimits` a plan is timed and verified against.

With speed factor ``s``: velocity limits × s, acceleration × s², jerk × s³ (so a trajectory that only meets
kinematic limits runs in 1/s of the time). Torque limits are physical and never scale: they are
``effort_fraction`` × the actuators' effort limits at every speed, so at high ``s`` the torque constraint
binds and moves approach their torque-limited durations (``bound_duration_s``, gross and fine).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from csm_pipeline.errors import ConfigError
from csm_pipeline.robots import RobotSpec
from csm_pipeline.tasks import Task


@dataclass(frozen=True)
class ScaledLimits:
    """Per-joint limits at one speed factor (rad or m based SI units, efforts in N·m or N)."""

    speed: float
    position_lower: np.ndarray
    position_upper: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    effort: np.ndarray
    effort_fraction: float

    def to_dict(self) -> dict[str, list[float]]:
        return {
            "velocity": self.velocity.tolist(),
            "acceleration": self.acceleration.tolist(),
            "jerk": self.jerk.tolist(),
            "effort": self.effort.tolist(),
        }


MIN_SPEED = 0.01
MAX_SPEED = 100.0


def check_speed(speed: object, option: str = "--speed") -> float:
    """A speed factor must be a finite number in [MIN_SPEED, MAX_SPEED] (outside it a plan would take days
    to sample or ask for physically meaningless limits)."""
    if isinstance(speed, bool) or not isinstance(speed, (int, float)) or not math.isfinite(speed) or speed <= 0:
        raise ConfigError("option", option, speed, "the speed factor must be a finite number > 0")
    if not MIN_SPEED <= speed <= MAX_SPEED:
        raise ConfigError("option", option, speed, f"the speed factor must lie in [{MIN_SPEED:g}, {MAX_SPEED:g}]")
    return float(speed)


def scale_limits(spec: RobotSpec, task: Task, speed: float) -> ScaledLimits:
    """The task's nominal limits (the robot's unless the task sets its own, never above them) scaled by speed."""
    s = check_speed(speed)
    nominal = {
        "velocity_limits": spec.velocity_limits,
        "acceleration_limits": spec.acceleration_limits,
        "jerk_limits": spec.jerk_limits,
    }
    for key, robot_values in nominal.items():
        values = getattr(task.limits, key)
        if values is None:
            continue
        field = f"limits.{key}"
        if len(values) != spec.num_joints:
            raise ConfigError(task.source, field, list(values), f"must have one entry per joint ({spec.num_joints})")
        above = np.flatnonzero(np.asarray(values) > robot_values)
        if above.size:
            k = int(above[0])
            raise ConfigError(
                task.source,
                f"{field}[{k}]",
                values[k],
                f"must not exceed the robot's limit {robot_values[k]:g} for {spec.joint_names[k]}",
            )
        nominal[key] = np.asarray(values, dtype=float)
    return ScaledLimits(
        speed=s,
        position_lower=spec.position_lower,
        position_upper=spec.position_upper,
        velocity=nominal["velocity_limits"] * s,
        acceleration=nominal["acceleration_limits"] * s**2,
        jerk=nominal["jerk_limits"] * s**3,
        effort=spec.effort_limits * task.limits.effort_fraction,
        effort_fraction=task.limits.effort_fraction,
    )
