"""Log one run (its controllers' :class:`~csm_pipeline.execution.simulate.SimulationLog`) and the sweep
summary into a Rerun recording stream, column by column (``send_columns``); static things (geometry, paths,
series styles, metrics) with one ``log(..., static=True)`` each. Entity paths: see the package docstring.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import rerun as rr

from csm_pipeline.execution.simulate import SimulationLog, StepRecord
from csm_pipeline.recording.scene import (
    FIXTURE_RGBA,
    RobotScene,
    compose,
    fixture_boxes,
    part_shape,
    quaternions_xyzw,
    translation,
)
from csm_pipeline.robots import Robot
from csm_pipeline.tasks import Task

TIMELINE = "sim_time"  # duration timeline: simulation time (s)
SPEED_TIMELINE = "speed_percent"  # sequence timeline of the summary: round(100 x speed factor)
MOVE_KINDS = ("gross", "fine")
SUMMARY_METRICS = ("cycle_time_s", "fine_max_error_mm", "fine_rms_error_mm", "place_error_mm")

CONTROLLER_COLORS = {
    "csm": (31, 119, 180), "csm-1978": (23, 190, 207), "pd": (255, 127, 14), "stanford": (44, 160, 44),
    "computed-torque": (214, 39, 40), "pd-max": (148, 103, 189),
}
_OTHER_COLORS = [(140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34)]
DESIRED_COLOR = (200, 200, 200)


def controller_color(name: str) -> tuple[int, int, int]:
    return CONTROLLER_COLORS.get(name) or _OTHER_COLORS[sum(map(ord, name)) % len(_OTHER_COLORS)]


def speed_prefix(speed: float) -> str:
    """The entity prefix of a sweep's run at one speed factor: ``/speed_<s>`` (``%g``, e.g. ``/speed_1.5``)."""
    return f"/speed_{speed:g}"


@dataclass(frozen=True)
class RunLayout:
    """What one logged run holds, for the blueprint and the summary."""

    prefix: str
    speed: float
    controllers: tuple[str, ...]
    joints: tuple[str, ...]
    table_controllers: tuple[str, ...]
    has_fixture: bool
    metrics: Mapping[str, Mapping]


def _times(t: np.ndarray) -> list[rr.TimeColumn]:
    nanos = np.round(np.asarray(t, dtype=float) * 1e9).astype(np.int64)
    return [rr.TimeColumn(TIMELINE, duration=nanos.astype("timedelta64[ns]"))]


def _scalars(rec: rr.RecordingStream, path: str, times, values: np.ndarray) -> None:
    rec.send_columns(path, indexes=times, columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=float)))


def _style(rec: rr.RecordingStream, path: str, name: str, color, width: float = 1.5) -> None:
    rec.log(path, rr.SeriesLines(names=name, colors=[color], widths=width), static=True)


def log_run_entities(rec: rr.RecordingStream, prefix: str, speed: float, logs: Mapping[str, SimulationLog], robot: Robot,
            task: Task, scene: RobotScene, metrics: Mapping[str, Mapping] | None, scene_stride: int) -> RunLayout:
    joints = tuple(j.name for j in robot.spec.joints)
    for name, log in logs.items():
        _log_controller_series(rec, f"{prefix}/controllers/{name}", name, log, robot, (metrics or {}).get(name))
        _log_controller_world(rec, f"{prefix}/world/{name}", name, log, task, scene, scene_stride)
    # the first controller that got to the release places the fixture
    has_fixture = any(_log_fixture(rec, f"{prefix}/world/fixture", log, task, scene) for log in logs.values())
    return RunLayout(prefix, float(speed), tuple(logs), joints,
                     tuple(name for name, log in logs.items() if np.any(log.cell >= 0)), has_fixture, dict(metrics or {}))


# --- time series per controller -------------------------------------------------------------------------------


def _log_controller_series(rec, base: str, name: str, log: SimulationLog, robot: Robot, metrics: Mapping | None) -> None:
    times = _times(log.t)
    color = controller_color(name)
    for j, joint in enumerate(robot.spec.joints):
        unit, torque_unit = ("rad", "N m") if joint.kind == "revolute" else ("m", "N")
        path = f"{base}/joints/{joint.name}"
        _scalars(rec, f"{path}/q_desired", times, log.q_d[:, j])
        _scalars(rec, f"{path}/q_actual", times, log.q[:, j])
        _scalars(rec, f"{path}/error", times, log.q[:, j] - log.q_d[:, j])
        _style(rec, f"{path}/q_desired", f"{joint.name} desired ({unit})", DESIRED_COLOR)
        _style(rec, f"{path}/q_actual", f"{joint.name} actual ({unit})", color)
        _style(rec, f"{path}/error", f"{joint.name} actual - desired ({unit})", _joint_color(j))

        path = f"{base}/torque/{joint.name}"
        _scalars(rec, f"{path}/applied", times, log.tau[:, j])
        _scalars(rec, f"{path}/commanded", times, log.tau_commanded[:, j])
        if log.t.size:  # the limits as horizontal lines over the run: two samples each
            ends, limit = _times(log.t[[0, -1]]), float(log.effort_limits[j])
            _scalars(rec, f"{path}/limit_upper", ends, np.full(2, limit))
            _scalars(rec, f"{path}/limit_lower", ends, np.full(2, -limit))
        _style(rec, f"{path}/applied", f"{joint.name} applied ({torque_unit})", color)
        _style(rec, f"{path}/commanded", f"{joint.name} commanded ({torque_unit})", DESIRED_COLOR, 1.0)
        for side in ("upper", "lower"):
            _style(rec, f"{path}/limit_{side}", f"{joint.name} limit ({torque_unit})", (90, 90, 90), 1.0)

    actual, desired = log.tool_points["actual"], log.tool_points["desired"]
    _scalars(rec, f"{base}/tool_error_mm", times, 1e3 * np.linalg.norm(actual - desired, axis=1))
    _style(rec, f"{base}/tool_error_mm", f"{name} tool-point error (mm)", color)
    if np.any(log.cell >= 0):
        _scalars(rec, f"{base}/cell", times, log.cell.astype(float))
        _style(rec, f"{base}/cell", f"{name} table cell", color, 1.0)

    texts, levels, at = _step_annotations(log)
    if texts:
        rec.send_columns(f"{base}/steps", indexes=_times(np.asarray(at)), columns=rr.TextLog.columns(text=texts, level=levels))
    if metrics is not None:
        rec.log(f"{base}/metrics", rr.TextDocument(_metrics_markdown(name, metrics), media_type="text/markdown"), static=True)


def _joint_color(j: int) -> tuple[int, int, int]:
    return [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
            (227, 119, 194), (127, 127, 127)][j % 8]


def _step_annotations(log: SimulationLog) -> tuple[list[str], list[str], list[float]]:
    rows: list[tuple[float, int, str, str]] = []
    for order, step in enumerate(log.steps):
        label = f"step {step.step_index} {step.kind} '{step.name}'"
        if step.kind in MOVE_KINDS:
            rows.append((step.t_start_s, 3 * order, f"{label}: start (tolerance {step.tolerance_mm:g} mm)", "INFO"))
            rows.append((step.t_move_end_s, 3 * order + 1, f"{label}: trajectory done, settling", "INFO"))
            done = "settled" if step.settled else "NOT settled (timeout)"
            rows.append((step.t_end_s, 3 * order + 2, f"{label}: {done} after {step.t_end_s - step.t_start_s:.3f} s",
                         "INFO" if step.settled else "WARN"))
        else:
            rows.append((step.t_start_s, 3 * order, f"{label}: {step.t_end_s - step.t_start_s:.3f} s", "INFO"))
    if log.failure is not None:
        rows.append((float(log.t[-1]) if log.t.size else 0.0, 3 * len(log.steps), f"failure: {log.failure}", "ERROR"))
    rows.sort()
    return [r[2] for r in rows], [r[3] for r in rows], [r[0] for r in rows]


def _fmt(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def _metrics_markdown(name: str, metrics: Mapping) -> str:
    lines = [f"# {name}", "", "| metric | value |", "|---|---|"]
    lines += [f"| {key} | {_fmt(value)} |" for key, value in metrics.items() if key != "steps"]
    steps = metrics.get("steps") or []
    if steps:
        lines += ["", "| step | kind | name | duration (s) | max err (mm) | final err (mm) | ok |", "|---|---|---|---|---|---|---|"]
        for s in steps:
            duration = s.get("duration_s", s.get("t_end_s", 0.0) - s.get("t_start_s", 0.0))
            lines.append(f"| {s.get('step')} | {s.get('kind')} | {s.get('name')} | {_fmt(duration)} | "
                         f"{_fmt(s.get('max_error_mm'))} | {_fmt(s.get('final_error_mm'))} | {_fmt(s.get('success'))} |")
    return "\n".join(lines)


# --- the 3D world per controller ------------------------------------------------------------------------------------


def _transform_columns(X: np.ndarray) -> rr.ComponentColumnList:
    return rr.Transform3D.columns(translation=X[:, :, 3], quaternion=quaternions_xyzw(X[:, :, :3]))


def _static_transform(X: np.ndarray, scale: np.ndarray | None = None) -> rr.Transform3D:
    return rr.Transform3D(translation=X[:, 3], quaternion=quaternions_xyzw(X[:, :3]), scale=scale)


def _scene_ticks(count: int, stride: int) -> np.ndarray:
    ticks = np.arange(0, count, max(1, int(stride)))
    return ticks if count == 0 or ticks[-1] == count - 1 else np.append(ticks, count - 1)


def _log_controller_world(rec, base: str, name: str, log: SimulationLog, task: Task, scene: RobotScene,
                          scene_stride: int) -> None:
    color = controller_color(name)
    if log.t.size == 0:
        return
    for body, X in scene.fixed_poses().items():
        rec.log(f"{base}/robot/{body}", _static_transform(X), static=True)
    for i, visual in enumerate(scene.visuals):
        path = f"{base}/robot/{visual.body}/visual_{i}"
        rec.log(path, _static_transform(visual.X_BG, visual.scale), visual.archetype, static=True)

    ticks = _scene_ticks(log.t.size, scene_stride)
    times = _times(log.t[ticks])
    X_WB, X_WF = scene.poses(log.q[ticks], task.tool.frame)
    for body, X in X_WB.items():
        rec.send_columns(f"{base}/robot/{body}", indexes=times, columns=_transform_columns(X))

    actual, desired = log.tool_points["actual"], log.tool_points["desired"]
    rec.log(f"{base}/tool_path/desired", rr.LineStrips3D([desired], colors=[DESIRED_COLOR], radii=[0.0015]), static=True)
    rec.log(f"{base}/tool_path/actual", rr.LineStrips3D([actual], colors=[color], radii=[0.0015]), static=True)
    for which, points, point_color in (("desired", desired, DESIRED_COLOR), ("actual", actual, color)):
        rec.send_columns(f"{base}/tool_point/{which}", indexes=times,
                         columns=rr.Points3D.columns(positions=points[ticks]))
        rec.log(f"{base}/tool_point/{which}", rr.Points3D.from_fields(colors=[point_color], radii=[0.006]), static=True)

    if task.part is not None:
        _log_part(rec, f"{base}/part", log, task, X_WF, ticks)


def _held_interval(steps: Sequence[StepRecord], t_end: float) -> tuple[float, float] | None:
    grasp = next((s for s in steps if s.kind == "grasp"), None)
    if grasp is None:
        return None
    release = next((s for s in steps if s.kind == "release" and s.t_start_s >= grasp.t_start_s), None)
    return grasp.t_start_s, (release.t_start_s if release is not None else t_end)


def _log_part(rec, path: str, log: SimulationLog, task: Task, X_WF: np.ndarray, ticks: np.ndarray) -> None:
    """The part sits at its grasp pose until the grasp, rides with the tool frame until the release, then stays."""
    held = _held_interval(log.steps, float(log.t[-1]))
    if held is None:
        return
    t = log.t[ticks]
    X_FP = translation(np.asarray(task.tool.p_FT, dtype=float) + np.asarray(task.part.p_TP, dtype=float))
    inside = np.flatnonzero((t >= held[0] - 1e-9) & (t <= held[1] + 1e-9))
    if inside.size == 0:
        return
    rows = np.concatenate([[inside[0]], inside])
    X_WP = compose(X_WF[rows], X_FP)
    times = t[rows].copy()
    times[0] = t[0]
    rec.send_columns(path, indexes=_times(times), columns=_transform_columns(X_WP))
    rec.log(path, part_shape(task.part).archetype(), static=True)


def _log_fixture(rec, path: str, log: SimulationLog, task: Task, scene: RobotScene) -> bool:
    """A block with a hole at the place target: the part's pose at the end of the move before the first release
    (from the desired joint positions, so the same for every controller); depth = that move's travel."""
    if task.part is None or log.t.size == 0:
        return False
    place = None
    for step in log.steps:
        if step.kind == "release":
            break
        if step.kind in MOVE_KINDS:
            place = step
    else:
        return False
    if place is None:
        return False
    k = np.searchsorted(log.t, [place.t_start_s - 1e-9, place.t_move_end_s - 1e-9]).clip(0, log.t.size - 1)
    _, X_WF = scene.poses(log.q_d[k], task.tool.frame)
    X_FP = translation(np.asarray(task.tool.p_FT, dtype=float) + np.asarray(task.part.p_TP, dtype=float))
    X_start, X_end = compose(X_WF, X_FP)
    travel = X_end[:, 3] - X_start[:, 3]
    axis = X_end[:, 2]
    sign = 1.0 if float(travel @ axis) >= 0 else -1.0
    X_fixture = X_end.copy()
    if sign < 0:  # make the fixture frame's z point into the hole
        X_fixture[:, :3] = X_end[:, :3] @ np.diag([1.0, -1.0, -1.0])
    shape = part_shape(task.part)
    centers, half_sizes = fixture_boxes(shape, float(np.linalg.norm(travel)))
    color = [int(255 * c) for c in FIXTURE_RGBA]
    rec.log(path, _static_transform(X_fixture),
            rr.Boxes3D(centers=centers, half_sizes=half_sizes, colors=[color], fill_mode="solid"), static=True)
    return True


# --- sweep summary ------------------------------------------------------------------------------------------------------


def log_summary(rec: rr.RecordingStream, runs: Sequence[RunLayout]) -> None:
    """Cycle time and precision per (speed, controller): scalars on the ``speed_percent`` timeline, a static
    cycle-time-versus-fine-max-error scatter (Points2D, x = cycle time s, y = error mm) and a markdown table."""
    by_controller: dict[str, list[tuple[float, Mapping]]] = {}
    for run in runs:
        for name in run.controllers:
            if name in run.metrics:
                by_controller.setdefault(name, []).append((run.speed, run.metrics[name]))
    table = ["# cycle time vs precision", "",
             "| speed | controller | success | cycle time (s) | fine max err (mm) | fine rms err (mm) | place err (mm) |",
             "|---|---|---|---|---|---|---|"]
    for name, rows in by_controller.items():
        rows.sort(key=lambda row: row[0])
        color = controller_color(name)
        for metric in SUMMARY_METRICS:
            kept = [(s, m[metric]) for s, m in rows if m.get(metric) is not None]
            if not kept:
                continue
            path = f"/summary/{name}/{metric}"
            speeds = np.array([round(100 * s) for s, _ in kept], dtype=np.int64)
            rec.send_columns(path, indexes=[rr.TimeColumn(SPEED_TIMELINE, sequence=speeds)],
                             columns=rr.Scalars.columns(scalars=np.array([v for _, v in kept], dtype=float)))
            rec.log(path, rr.SeriesLines(names=f"{name} {metric}", colors=[color]), static=True)
        points = [(s, m) for s, m in rows if m.get("cycle_time_s") is not None and m.get("fine_max_error_mm") is not None]
        if points:
            xy = np.array([[m["cycle_time_s"], m["fine_max_error_mm"]] for _, m in points])
            labels = [f"{name} x{s:g}" + ("" if m.get("success") else " (failed)") for s, m in points]
            rec.log(f"/summary/cycle_vs_precision/{name}",
                    rr.Points2D(xy, colors=[color], labels=labels, radii=rr.Radius.ui_points(6.0)), static=True)
            if len(points) > 1:
                rec.log(f"/summary/cycle_vs_precision/{name}/curve", rr.LineStrips2D([xy], colors=[color]), static=True)
        for s, m in rows:
            table.append(f"| {s:g} | {name} | {_fmt(m.get('success'))} | {_fmt(m.get('cycle_time_s'))} | "
                         f"{_fmt(m.get('fine_max_error_mm'))} | {_fmt(m.get('fine_rms_error_mm'))} | "
                         f"{_fmt(m.get('place_error_mm'))} |")
    rec.log("/summary/table", rr.TextDocument("\n".join(table), media_type="text/markdown"), static=True)
