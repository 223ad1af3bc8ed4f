"""The ``pd`` servo at ``max`` for any set of configurations: the bandwidth rule of ``run`` on top of the loop
analyses, without a table or a task.

``run`` takes a joint's smallest and largest inertia from its table's grid (ideal world) or its task's plan
(realistic world); a motion that is not a task (an identification's excitation) gives its own configurations
here. Both worlds' rules are :mod:`~csm_pipeline.execution.servo`'s and
:mod:`~csm_pipeline.execution.flexible_loop`'s, on the nominal model and the datasheet's drives only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from csm_pipeline.execution.flexible_loop import MAX_RULE, datasheet_drives, max_bandwidth
from csm_pipeline.execution.servo import (
    DEFAULT_DAMPING,
    ServoGains,
    max_stable_bandwidth,
)
from csm_pipeline.robots import Robot
from csm_pipeline.world.sensors import velocity_filter_alpha

IDEAL_MAX_RULE = (
    "one bandwidth for all joints: the highest at which every joint's sampled rigid loop (exact state, "
    "no delay) keeps a 6 dB gain margin at its smallest inertia over the motion relative to the "
    "inertia its gains are set at"
)


@dataclass(frozen=True)
class MaxServo:
    """The servo at ``max``: its gains, the rule that set the bandwidth, and the per-joint inertia range
    (kg·m² or kg, the nominal model's diagonal; link side only in the realistic world) it was set for."""

    gains: ServoGains
    rule: str
    inertia_min: np.ndarray
    inertia_max: np.ndarray


def nominal_inertia(robot: Robot) -> np.ndarray:
    """The diagonal of the nominal inertia matrix at the home pose (rotor inertia included): the gain rule's J_ii."""
    return diagonal_inertias(robot, np.asarray(robot.spec.home_q, dtype=float)[None, :])[0]


def diagonal_inertias(robot: Robot, configurations: np.ndarray) -> np.ndarray:
    """(K, n): the nominal model's mass-matrix diagonal at each row of ``configurations`` (rotor inertia included)."""
    context = robot.plant.CreateDefaultContext()
    out = np.empty((len(configurations), robot.spec.num_joints))
    for k, q in enumerate(configurations):
        robot.plant.SetPositions(context, q)
        out[k] = np.diag(robot.plant.CalcMassMatrix(context))
    return out


def max_servo(
    robot: Robot, profile: str, period_s: float, configurations: np.ndarray, damping: float = DEFAULT_DAMPING
) -> MaxServo:
    """The unscheduled servo (``pd``'s) at ``max`` over ``configurations`` (K, n) on world ``profile``: ideal, one
    bandwidth from the sampled rigid loop at each joint's smallest inertia ratio; realistic, per joint from the
    two-mass loop at its smallest and largest link inertia with the datasheet's drive."""
    nominal = nominal_inertia(robot)
    diagonals = diagonal_inertias(robot, np.asarray(configurations, dtype=float))
    if profile == "ideal":
        ratio = diagonals.min(axis=0) / nominal
        bandwidth = np.full(robot.spec.num_joints, max_stable_bandwidth(period_s, damping, ratio))
        low, high, rule = diagonals.min(axis=0), diagonals.max(axis=0), IDEAL_MAX_RULE
    else:
        drive = robot.spec.drive
        link = diagonals - robot.spec.armature
        low, high, rule = link.min(axis=0), link.max(axis=0), MAX_RULE
        variants = datasheet_drives(drive, low, high)
        bandwidth = max_bandwidth(damping, nominal, variants, period_s, velocity_filter_alpha(period_s))
    gains = ServoGains.from_rule(bandwidth, damping, nominal, robot.spec.effort_limits)
    return MaxServo(gains, rule, low, high)
