"""A run's result: the servo settings of its controllers and the ``results.json`` structure of one speed."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from csm_pipeline.execution.servo import (
    ServoGains,
)
from csm_pipeline.io.run_store import (
    FORMAT_VERSION,
)
from csm_pipeline.robots import Robot
from csm_pipeline.robots.inertial_parameters import PARAMETER_NAMES
from csm_pipeline.study.requests import PAYLOAD_AWARE, RunRequest
from csm_pipeline.table import ConfigurationSpaceTable
from csm_pipeline.table.accounting import accounting
from csm_pipeline.world.task_analysis import TaskWorld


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
        return {
            "bandwidth": self.setting,
            "bandwidth_rad_s": self.bandwidth_rad_s.tolist(),
            "max_bandwidth_rad_s": self.max_bandwidth_rad_s.tolist(),
            "gain_margin": [None if math.isinf(m) else float(m) for m in self.gain_margin],
            "model_terms": list(self.model_terms),
        }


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

    def to_dict(self) -> dict:
        """results.json ``servo``."""
        return {
            "damping": self.damping,
            "period_s": self.period_s,
            "nominal_inertia": self.nominal_inertia.tolist(),
            "max_rule": self.max_rule,
            "controllers": {name: c.to_dict() for name, c in self.controllers.items()},
        }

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
                lines.append(f"{name} at --bandwidth {servo.setting}: its sampled loop is unstable on {listed}")
        return lines


def run_summary(
    request: RunRequest,
    task,
    robot: Robot,
    table: ConfigurationSpaceTable,
    plan,
    servo: ServoSettings,
    world: TaskWorld,
    metrics: dict[str, dict],
    paper: ConfigurationSpaceTable | None = None,
) -> dict:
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
            {
                "step": s.step_index,
                "name": s.name,
                "kind": s.kind,
                "duration_s": s.duration_s,
                "bound_duration_s": getattr(s, "bound_duration_s", None),
            }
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
    keys = (
        "table_dims",
        "levels",
        "cells",
        "coefficients_per_cell",
        "words",
        "bytes",
        "dtype",
        "payload",
        "payload_table_dims",
        "payload_coefficients_per_cell",
        "payload_words",
        "payload_bytes",
    )
    return {key: table_accounting[key] for key in keys if key in table_accounting}
