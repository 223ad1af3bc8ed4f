"""Read a task YAML file into a typed, validated :class:`~csm_pipeline.tasks.spec.Task`.

A task is named by the stem of a file in the shipped ``tasks/`` folder, or given as a path to a ``.yaml``
file. Every bad value raises :class:`~csm_pipeline.errors.ConfigError` naming the file, the dotted field path
(``steps[3].target.p_WT``) and the value. Checks that need the robot model (one entry per joint, task limits
within the robot's, reachability) are made by the planner, which names the same file and field.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from csm_pipeline.config import as_float, as_float_list, as_path_text, as_str, check_fields, read_yaml_mapping
from csm_pipeline.errors import ConfigError, FileProblemError, RobotNotFoundError, TaskNotFoundError, shorten
from csm_pipeline.robots import resolve_robot, shipped_robot_names
from csm_pipeline.shipped import shipped_dir
from csm_pipeline.tasks.spec import (
    DEFAULT_EFFORT_FRACTION,
    MOVE_KINDS,
    DwellStep,
    GraspStep,
    HomeTarget,
    JointTarget,
    MoveStep,
    Part,
    PoseTarget,
    ReleaseStep,
    Step,
    Target,
    Task,
    TaskLimits,
    ToolPoint,
)

TASK_SUFFIXES = (".yaml", ".yml")
STEP_TYPES = ("move", "grasp", "release", "dwell")
_HOME = "home"

_REQUIRED = {"robot", "steps"}
_OPTIONAL = {"title", "tool", "part", "limits", "start"}
MAX_TOOL_SPEED_MM_S = 5000.0  # a fine move's tool speed cap at speed factor 1: up to 5 m/s
_STEP_FIELDS = {
    "move": ({"type", "kind", "target", "tolerance_mm"}, {"name", "via", "speed_limit_mm_s"}),
    "grasp": ({"type"}, {"name"}),
    "release": ({"type"}, {"name"}),
    "dwell": ({"type", "duration_s"}, {"name"}),
}


def shipped_task_names() -> list[str]:
    return sorted(p.stem for p in shipped_dir("tasks").glob("*.yaml"))


def resolve_task_path(name_or_path: str | Path) -> Path:
    """A shipped task name (file stem) or a path to a task ``.yaml`` → the file's path."""
    text = str(name_or_path)
    if text in shipped_task_names():
        return shipped_dir("tasks") / f"{text}.yaml"
    path = Path(text).expanduser()
    if path.suffix.lower() in TASK_SUFFIXES:
        return path
    raise TaskNotFoundError(text, shipped_task_names())


MAX_DWELL_S = 60.0
TOLERANCE_RANGE_MM = (1e-3, 100.0)
MAX_DISTANCE_M = 10.0  # a position or offset (p_WT, p_FT, p_TP): farther than any arm here reaches
MAX_ANGLE_DEG = 360.0  # each roll, pitch, yaw
MAX_PART_MASS_KG = 1000.0
MAX_PART_INERTIA_KGM2 = 1000.0  # each entry of the part's inertia about its centre of mass


def _position(value: Any, source: str, field: str) -> tuple[float, float, float]:
    """``[x, y, z]`` in metres, at most :data:`MAX_DISTANCE_M` from the origin of its frame."""
    position = as_float_list(value, source, field, length=3)
    if math.hypot(*position) > MAX_DISTANCE_M:
        raise ConfigError(source, field, list(position), f"must lie within {MAX_DISTANCE_M:g} m of its frame's origin")
    return position


def _angles(value: Any, source: str, field: str) -> tuple[float, float, float]:
    """``[roll, pitch, yaw]`` in degrees, each in [-:data:`MAX_ANGLE_DEG`, :data:`MAX_ANGLE_DEG`]."""
    angles = as_float_list(value, source, field, length=3)
    for k, angle in enumerate(angles):
        if abs(angle) > MAX_ANGLE_DEG:
            raise ConfigError(
                source, f"{field}[{k}]", angle, f"an angle lies in [-{MAX_ANGLE_DEG:g}, {MAX_ANGLE_DEG:g}] deg"
            )
    return angles


def _tolerance(value, source: str, field: str) -> float:
    tolerance = as_float(value, source, field, positive=True)
    low, high = TOLERANCE_RANGE_MM
    if not low <= tolerance <= high:
        raise ConfigError(source, field, tolerance, f"a settle tolerance lies in [{low:g}, {high:g}] mm")
    return tolerance


def load_task(name_or_path: str | Path) -> Task:
    path = resolve_task_path(name_or_path)
    source = str(path)
    data = read_yaml_mapping(path)
    check_fields(data, source, "", _REQUIRED, _OPTIONAL)
    part = _part(data["part"], source) if "part" in data else None
    steps = _steps(data["steps"], source, part)
    return Task(
        name=path.stem,
        title=as_str(data["title"], source, "title") if "title" in data else path.stem,
        source=source,
        robot=_robot(data["robot"], source, path.parent),
        tool=_tool(data["tool"], source) if "tool" in data else ToolPoint(),
        part=part,
        limits=_limits(data["limits"], source) if "limits" in data else TaskLimits(),
        start=_target(data["start"], source, "start") if "start" in data else HomeTarget(),
        steps=steps,
    )


def _mapping(value: Any, source: str, field: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ConfigError(source, field, value, "must be a mapping of fields")
    return value


def _robot(value: Any, source: str, folder: Path) -> str:
    """A shipped robot name, or a robot.yaml/.urdf/.sdf path (relative to the task file's folder)."""
    name = as_path_text(value, source, "robot")
    if name in shipped_robot_names():
        return name
    path = Path(name).expanduser()
    path = path if path.is_absolute() else folder / path
    try:
        resolve_robot(path)
    except RobotNotFoundError:
        allowed = f"not a shipped robot ({', '.join(shipped_robot_names())}) nor a robot.yaml/.urdf/.sdf path"
        raise ConfigError(source, "robot", name, allowed) from None
    except FileProblemError as exc:
        raise ConfigError(source, "robot", name, f"{shorten(str(exc.path), 200)}: {exc.reason}") from None
    return str(path)


def _tool(value: Any, source: str) -> ToolPoint:
    data = _mapping(value, source, "tool")
    check_fields(data, source, "tool", set(), {"frame", "p_FT"})
    return ToolPoint(
        frame=as_str(data["frame"], source, "tool.frame") if "frame" in data else None,
        p_FT=_position(data["p_FT"], source, "tool.p_FT") if "p_FT" in data else (0.0, 0.0, 0.0),
    )


def _part(value: Any, source: str) -> Part:
    data = _mapping(value, source, "part")
    check_fields(data, source, "part", {"name", "mass_kg", "inertia_kgm2", "p_TP"}, set())
    inertia = as_float_list(data["inertia_kgm2"], source, "part.inertia_kgm2", length=6)
    for k, entry in enumerate(inertia):
        if abs(entry) > MAX_PART_INERTIA_KGM2:
            raise ConfigError(
                source,
                f"part.inertia_kgm2[{k}]",
                entry,
                f"must lie in [-{MAX_PART_INERTIA_KGM2:g}, {MAX_PART_INERTIA_KGM2:g}] kg m^2",
            )
    ixx, iyy, izz, ixy, ixz, iyz = inertia
    moments = np.linalg.eigvalsh(np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]))
    slack = 1e-12 + 1e-9 * float(np.abs(moments).max())
    if moments.min() < -slack or 2.0 * moments.max() > moments.sum() + slack:
        raise ConfigError(
            source,
            "part.inertia_kgm2",
            list(inertia),
            "[Ixx, Iyy, Izz, Ixy, Ixz, Iyz] about the centre of mass must be physically valid: principal moments "
            ">= 0, each at most the sum of the other two",
        )
    mass = as_float(data["mass_kg"], source, "part.mass_kg", positive=True)
    if mass > MAX_PART_MASS_KG:
        raise ConfigError(source, "part.mass_kg", mass, f"must be in (0, {MAX_PART_MASS_KG:g}] kg")
    return Part(
        name=as_str(data["name"], source, "part.name"),
        mass_kg=mass,
        inertia_kgm2=inertia,
        p_TP=_position(data["p_TP"], source, "part.p_TP"),
    )


def _limits(value: Any, source: str) -> TaskLimits:
    data = _mapping(value, source, "limits")
    names = ("velocity_limits", "acceleration_limits", "jerk_limits")
    check_fields(data, source, "limits", set(), {*names, "effort_fraction"})
    lists = {
        key: as_float_list(data[key], source, f"limits.{key}", positive=True) if key in data else None for key in names
    }
    fraction = DEFAULT_EFFORT_FRACTION
    if "effort_fraction" in data:
        fraction = as_float(data["effort_fraction"], source, "limits.effort_fraction", positive=True)
        if fraction > 1.0:
            raise ConfigError(source, "limits.effort_fraction", fraction, "must be in (0, 1]")
    return TaskLimits(effort_fraction=fraction, **lists)


def _target(value: Any, source: str, field: str) -> Target:
    """``home``, ``{q: [...]}`` or ``{p_WT: [x, y, z], rpy_deg: [roll, pitch, yaw]}``."""
    if value == _HOME:
        return HomeTarget()
    if not isinstance(value, dict):
        raise ConfigError(
            source, field, value, "must be 'home', a mapping {q: [...]} or a mapping {p_WT: [...], rpy_deg: [...]}"
        )
    if "q" in value:
        check_fields(value, source, field, {"q"}, set())
        return JointTarget(q=as_float_list(value["q"], source, f"{field}.q"))
    check_fields(value, source, field, {"p_WT", "rpy_deg"}, set())
    return PoseTarget(
        p_WT=_position(value["p_WT"], source, f"{field}.p_WT"),
        rpy_deg=_angles(value["rpy_deg"], source, f"{field}.rpy_deg"),
    )


def _steps(value: Any, source: str, part: Part | None) -> tuple[Step, ...]:
    if not isinstance(value, list) or not value:
        raise ConfigError(source, "steps", value, "must be a non-empty list of steps")
    steps = tuple(_step(item, source, f"steps[{i}]") for i, item in enumerate(value))
    holding = False
    for i, step in enumerate(steps):
        if isinstance(step, GraspStep):
            if part is None:
                raise ConfigError(source, f"steps[{i}].type", "grasp", "a grasp needs a part: add a 'part' section")
            if holding:
                raise ConfigError(source, f"steps[{i}].type", "grasp", "the part is already grasped")
            holding = True
        elif isinstance(step, ReleaseStep):
            if not holding:
                raise ConfigError(source, f"steps[{i}].type", "release", "no part is grasped here")
            holding = False
    return steps


def _step(value: Any, source: str, field: str) -> Step:
    data = _mapping(value, source, field)
    if "type" not in data:
        raise ConfigError(source, f"{field}.type", None, f"missing required field; allowed: {', '.join(STEP_TYPES)}")
    kind = data["type"]
    if kind not in STEP_TYPES:
        raise ConfigError(source, f"{field}.type", kind, f"allowed: {', '.join(STEP_TYPES)}")
    required, optional = _STEP_FIELDS[kind]
    check_fields(data, source, field, required, optional)
    name = as_str(data["name"], source, f"{field}.name") if "name" in data else ""
    if kind == "grasp":
        return GraspStep(name=name)
    if kind == "release":
        return ReleaseStep(name=name)
    if kind == "dwell":
        duration = as_float(data["duration_s"], source, f"{field}.duration_s", positive=True)
        if duration > MAX_DWELL_S:
            raise ConfigError(
                source, f"{field}.duration_s", duration, f"a dwell of a cell cycle lasts at most {MAX_DWELL_S:g} s"
            )
        return DwellStep(duration_s=duration, name=name)
    move_kind = data["kind"]
    if move_kind not in MOVE_KINDS:
        raise ConfigError(source, f"{field}.kind", move_kind, f"allowed: {', '.join(MOVE_KINDS)}")
    via: tuple[Target, ...] = ()
    if "via" in data:
        if move_kind != "gross":
            raise ConfigError(source, f"{field}.via", data["via"], "via points are allowed on gross moves only")
        if not isinstance(data["via"], list) or not data["via"]:
            raise ConfigError(source, f"{field}.via", data["via"], "must be a non-empty list of targets")
        via = tuple(_target(v, source, f"{field}.via[{k}]") for k, v in enumerate(data["via"]))
    speed_limit = None
    if "speed_limit_mm_s" in data:
        if move_kind != "fine":
            raise ConfigError(
                source,
                f"{field}.speed_limit_mm_s",
                data["speed_limit_mm_s"],
                "a tool speed limit is allowed on fine moves only",
            )
        speed_limit = as_float(data["speed_limit_mm_s"], source, f"{field}.speed_limit_mm_s", positive=True)
        if speed_limit > MAX_TOOL_SPEED_MM_S:
            raise ConfigError(
                source, f"{field}.speed_limit_mm_s", speed_limit, f"must be in (0, {MAX_TOOL_SPEED_MM_S:g}] mm/s"
            )
    return MoveStep(
        kind=move_kind,
        target=_target(data["target"], source, f"{field}.target"),
        tolerance_mm=_tolerance(data["tolerance_mm"], source, f"{field}.tolerance_mm"),
        via=via,
        name=name,
        speed_limit_mm_s=speed_limit,
    )
