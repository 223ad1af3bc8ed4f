"""Log one run (its controllers' :class:`~csm_pipeline.execution.simulate.SimulationLog`) and the summary of
all runs into a Rerun recording stream, column by column (``send_columns``); static things (geometry, paths,
series styles, metrics) with one ``log(..., static=True)`` each. Entity paths: see the package docstring.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields

import numpy as np
import pyarrow as pa
import rerun as rr

from csm_pipeline.execution.metrics import ControllerMetrics
from csm_pipeline.execution.simulate import SimulationLog, StepRecord
from csm_pipeline.recording.alignment import aligned_step_starts, aligned_time_in_step, aligned_times
from csm_pipeline.recording.scene import (
    FIXTURE_RGBA,
    RobotScene,
    compose,
    fixture_boxes,
    part_shape,
    quaternions_xyzw,
    translation,
)
from csm_pipeline.reports.documents import CYCLE_ENTRY, controller_color, step_table
from csm_pipeline.robots import Robot
from csm_pipeline.study.results import RunResult
from csm_pipeline.tasks import Task

TIMELINE = "sim_time"  # duration timeline: simulation time (s)
ALIGNED_TIMELINE = "aligned_time"  # duration timeline: step-aligned time (s), see .alignment
MOVE_KINDS = ("gross", "fine")
SCENE_RATE_HZ = 30.0  # the moving 3D scene's rate: video rate (the poses are the forward kinematics of q_actual,
# stored at every tick, so nothing is lost)
PATH_RATE_HZ = 100.0  # the static tool paths' points (no per-row cost: a fast gross move stays smooth)

DESIRED_COLOR = (200, 200, 200)
TOLERANCE_COLOR = (240, 240, 240)
PAUSE_STEP_S = 1e-6  # the tolerance line's drop to 0 at a step boundary takes this long on the aligned axis
LIMIT_COLOR = (220, 30, 30)
PLAN_TOLERANCE = 1e-9  # rad or m: a controller's setpoints within this of the plan's at every tick are the plan's
_SCALARS = next(iter(rr.Scalars.columns(scalars=np.zeros(1)))).descriptor  # the Scalars:scalars component
PLAN_TIME_EPS_S = 5e-7  # an aligned time within this of a plan row's is that row's instant


def speed_prefix(speed: float) -> str:
    """The entity prefix of a sweep's run at one speed factor: ``/speed_<s>`` (``%g``, e.g. ``/speed_1.5``)."""
    return f"/speed_{speed:g}"


@dataclass(frozen=True)
class RunLayout:
    """What the blueprint needs of one logged run."""

    prefix: str
    speed: float
    controllers: tuple[str, ...]
    max_tolerance_mm: float  # the largest settle tolerance of the task's moves (the error view's scale)
    workspace: np.ndarray  # (2, 3): the lower and upper corners of the robot's fixed bodies and tool paths (m)


def _times(t: np.ndarray, aligned: np.ndarray | None = None) -> list[rr.TimeColumn]:
    columns = [rr.TimeColumn(TIMELINE, duration=_nanos(t))]
    if aligned is not None:
        columns.append(rr.TimeColumn(ALIGNED_TIMELINE, duration=_nanos(aligned)))
    return columns


def _aligned(aligned: np.ndarray) -> list[rr.TimeColumn]:
    return [rr.TimeColumn(ALIGNED_TIMELINE, duration=_nanos(aligned))]


def _nanos(t: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(t, dtype=float) * 1e9).astype(np.int64).astype("timedelta64[ns]")


def _scalars(rec: rr.RecordingStream, path: str, times, values: np.ndarray, single: bool = False) -> None:
    """One row per time; a (K, n) array gives n series (one batch of n scalars per row). ``single``: stored in
    single precision (float32, a relative resolution of 6e-8; the viewer plots it as it does float64)."""
    values = np.asarray(values, dtype=float)
    if not single:
        rec.send_columns(path, indexes=times, columns=rr.Scalars.columns(scalars=values))
        return
    rows, width = values.shape[0], (values.shape[1] if values.ndim == 2 else 1)
    array = pa.array(values.astype(np.float32).ravel(), type=pa.float32())
    rec.send_columns(
        path,
        indexes=times,
        columns=[rr.ComponentColumn(_SCALARS, rr.AnyBatchValue(_SCALARS, array), lengths=np.full(rows, width))],
    )


def _style(
    rec: rr.RecordingStream, path: str, names, colors, width: float = 1.5, aggregation: str | None = None
) -> None:
    """Series names, colours, widths; ``aggregation`` where points are denser than pixels: ``MinMax`` keeps each
    pixel's extremes (a one-tick spike stays visible), ``Off`` draws every point (the tolerance's step edges)."""
    names = [names] if isinstance(names, str) else list(names)
    rec.log(
        path,
        rr.SeriesLines(names=names, colors=list(colors), widths=[width] * len(names), aggregation_policy=aggregation),
        static=True,
    )


def _aligned_scalars(
    rec: rr.RecordingStream, path: str, t: np.ndarray, aligned: np.ndarray, values: np.ndarray, single: bool = False
) -> None:
    """A 1 kHz series on ``aligned_time``, plus a NaN row wherever the aligned axis pauses this controller (it
    finished a step before the slowest one), so the plot breaks there instead of drawing a line across the pause.
    The rows are the ticks, in order; their simulation time is their step's start (the step log) plus the offset."""
    _scalars(rec, path, _aligned(aligned), values, single)
    dt = np.diff(t)
    pauses = np.flatnonzero(np.diff(aligned) > dt + 0.5 * np.median(dt)) if t.size > 1 else np.zeros(0, dtype=int)
    if pauses.size:
        gaps = np.full((pauses.size,) + np.shape(values)[1:], np.nan)
        _scalars(rec, path, _aligned(aligned[pauses] + 0.5 * dt[pauses]), gaps, single)


def cycle_entries(
    result: RunResult, logs: Mapping[str, SimulationLog], first_logs: Mapping[str, SimulationLog]
) -> tuple[dict[str, SimulationLog], dict[str, ControllerMetrics]]:
    """The logs and metrics of a run by the name each is recorded under: a learning controller ``<c>`` that ran
    N > 1 cycles as ``<c>/cycle_1`` (its first cycle, ``first_logs``) and ``<c>/cycle_<N>`` (its last), which
    ``aligned_time`` draws one over the other with the rest; any other controller under its own name."""
    entries, metrics = {}, {}
    for name, log in logs.items():
        cycles = result.cycles.get(name, ())
        if len(cycles) > 1 and name in first_logs:
            for number, cycle_log, cycle_metrics in ((1, first_logs[name], cycles[0]), (len(cycles), log, cycles[-1])):
                entries[f"{name}{CYCLE_ENTRY}{number}"] = cycle_log
                metrics[f"{name}{CYCLE_ENTRY}{number}"] = cycle_metrics
        else:
            entries[name], metrics[name] = log, result.controllers[name]
    return entries, metrics


def log_run_entities(
    rec: rr.RecordingStream,
    prefix: str,
    speed: float,
    logs: Mapping[str, SimulationLog],
    robot: Robot,
    task: Task,
    scene: RobotScene,
    metrics: Mapping[str, ControllerMetrics] | None,
    scene_rate_hz: float = SCENE_RATE_HZ,
) -> RunLayout:
    joints = tuple(j.name for j in robot.spec.joints)
    starts = aligned_step_starts(logs)
    aligned = {name: aligned_times(log.t, log.steps, starts) for name, log in logs.items()}
    own_plan = _log_plan(rec, prefix, logs, aligned, joints, scene_rate_hz)
    for name, log in logs.items():
        _log_controller_series(
            rec,
            f"{prefix}/controllers/{name}",
            name,
            log,
            joints,
            aligned[name],
            starts,
            (metrics or {}).get(name),
            name in own_plan,
        )
        _log_controller_world(
            rec, f"{prefix}/world/{name}", name, log, aligned[name], task, scene, scene_rate_hz, name in own_plan
        )
    _log_steps_and_limits(rec, prefix, logs, starts, robot)
    # the first controller that got to the release places the fixture
    any(_log_fixture(rec, f"{prefix}/world/fixture", log, task, scene) for log in logs.values())
    tolerances = [s.tolerance_mm for log in logs.values() for s in log.steps if s.tolerance_mm is not None]
    return RunLayout(prefix, float(speed), tuple(logs), max(tolerances, default=1.0), _workspace(logs, scene))


def _workspace(logs: Mapping[str, SimulationLog], scene: RobotScene) -> np.ndarray:
    points = [X[:, 3][None] for X in scene.fixed_poses().values()]
    points += [log.tool_points[which] for log in logs.values() for which in ("actual", "desired") if log.t.size]
    points = np.concatenate(points + [np.zeros((1, 3))])
    return np.stack([points.min(axis=0), points.max(axis=0)])


# --- time series per controller -------------------------------------------------------------------------------


def _held_rows(values: np.ndarray) -> np.ndarray:
    """The rows of ``values`` (K, n) to keep so that holding each kept row until the next reproduces every row:
    the first and last of every run of equal rows (a held setpoint) and every row inside a change."""
    if values.shape[0] <= 2:
        return np.arange(values.shape[0])
    same_as_previous = np.all(values[1:] == values[:-1], axis=1)
    keep = np.ones(values.shape[0], dtype=bool)
    keep[1:-1] = ~(same_as_previous[:-1] & same_as_previous[1:])
    return np.flatnonzero(keep)


def held_values(kept_t: np.ndarray, kept: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The value held at each time of ``t``: the last row of ``kept`` (at ``kept_t``, sorted) at or before it
    (within half a microsecond, the rounding of a recorded time)."""
    return kept[np.clip(np.searchsorted(kept_t, np.asarray(t) + PLAN_TIME_EPS_S, side="right") - 1, 0, None)]


def _log_plan(
    rec,
    prefix: str,
    logs: Mapping[str, SimulationLog],
    aligned: Mapping[str, np.ndarray],
    joints: Sequence[str],
    rate_hz: float,
) -> set[str]:
    """What every controller of the run was told to do, stored once on ``aligned_time``: ``<P>/plan/q_desired``
    (the setpoints at their changes) and, for the 3D scene, ``<P>/world/plan/tool_point`` (the desired tool point
    at the scene rate) and ``<P>/world/plan/tool_path`` (static). Each step's rows come from the controller that
    took longest over it (the one whose ticks span the step on the aligned axis).

    Returns the controllers whose setpoints differ from the plan (by more than :data:`PLAN_TOLERANCE` at any
    tick): those keep their own ``q_desired`` and desired tool point (none today: the executive plays the same
    planned trajectory to every controller, step by step)."""
    logs = {name: log for name, log in logs.items() if log.t.size}
    longest: dict[int, tuple[float, str, int]] = {}  # step index -> (duration, controller, position in its steps)
    for name, log in logs.items():
        for order, step in enumerate(log.steps):
            end = float(log.t[-1]) if order == len(log.steps) - 1 else step.t_end_s
            if step.step_index not in longest or end - step.t_start_s > longest[step.step_index][0]:
                longest[step.step_index] = (end - step.t_start_s, name, order)
    rows_t, rows_q, rows_p = [], [], []
    for index in sorted(longest):
        _, name, order = longest[index]
        log = logs[name]
        step_starts = np.array([s.t_start_s for s in log.steps])
        owner = np.clip(np.searchsorted(step_starts, log.t + 1e-9, side="right") - 1, 0, None)
        ticks = np.flatnonzero(owner == order)
        rows_t.append(aligned[name][ticks])
        rows_q.append(log.q_d[ticks])
        rows_p.append(log.tool_points["desired"][ticks])
    if not rows_t:
        return set(logs)
    t, q_d, p_d = np.concatenate(rows_t), np.concatenate(rows_q), np.concatenate(rows_p)
    held = _held_rows(q_d)
    _scalars(rec, f"{prefix}/plan/q_desired", _aligned(t[held]), q_d[held])
    _style(rec, f"{prefix}/plan/q_desired", [f"{j} desired" for j in joints], [DESIRED_COLOR] * len(joints), 1.0)
    path = scene_ticks(t, max(rate_hz, PATH_RATE_HZ))
    rec.log(
        f"{prefix}/world/plan/tool_path",
        rr.LineStrips3D([p_d[path]], colors=[DESIRED_COLOR], radii=[0.0015]),
        static=True,
    )
    ticks = scene_ticks(t, rate_hz)
    rec.send_columns(
        f"{prefix}/world/plan/tool_point", indexes=_aligned(t[ticks]), columns=rr.Points3D.columns(positions=p_d[ticks])
    )
    rec.log(
        f"{prefix}/world/plan/tool_point", rr.Points3D.from_fields(colors=[DESIRED_COLOR], radii=[0.006]), static=True
    )
    return {
        name
        for name, log in logs.items()
        if not np.allclose(held_values(t[held], q_d[held], aligned[name]), log.q_d, rtol=0, atol=PLAN_TOLERANCE)
    }


def _log_controller_series(
    rec,
    base: str,
    name: str,
    log: SimulationLog,
    joints: Sequence[str],
    aligned: np.ndarray,
    starts: np.ndarray,
    metrics: Mapping | None,
    own_plan: bool,
) -> None:
    color = controller_color(name)
    # joint positions: one entity per quantity, one series per joint (not in the default views)
    if own_plan:  # setpoints that differ from the run's plan
        held = _held_rows(log.q_d)
        _scalars(rec, f"{base}/q_desired", _aligned(aligned[held]), log.q_d[held])
        _style(rec, f"{base}/q_desired", [f"{name} {j} desired" for j in joints], [DESIRED_COLOR] * len(joints), 1.0)
    _aligned_scalars(rec, f"{base}/q_actual", log.t, aligned, log.q, single=True)
    _style(
        rec, f"{base}/q_actual", [f"{name} {j} actual" for j in joints], [_joint_color(k) for k in range(len(joints))]
    )
    # commanded torque as a fraction of the effort limit (the applied torque is this clipped to [-1, 1])
    _aligned_scalars(rec, f"{base}/effort_ratio", log.t, aligned, log.tau_commanded / log.effort_limits, single=True)
    _style(rec, f"{base}/effort_ratio", [f"{name} {j}" for j in joints], [color] * len(joints), 1.0, "MinMax")

    error = 1e3 * np.linalg.norm(log.tool_points["actual"] - log.tool_points["desired"], axis=1)
    _aligned_scalars(rec, f"{base}/tool_error_mm", log.t, aligned, error)
    _style(rec, f"{base}/tool_error_mm", f"{name}", [color], 2.0, "MinMax")
    if np.any(log.cell >= 0):
        held = _held_rows(log.cell[:, None])
        _scalars(rec, f"{base}/cell", _aligned(aligned[held]), log.cell[held].astype(float))
        _style(rec, f"{base}/cell", f"{name} table cell", [color], 1.0)

    texts, levels, at, at_aligned = _step_annotations(log, starts)
    if texts:
        rec.send_columns(
            f"{base}/steps",
            indexes=_times(np.asarray(at), np.asarray(at_aligned)),
            columns=rr.TextLog.columns(text=texts, level=levels),
        )
    if metrics is not None:
        rec.log(
            f"{base}/metrics",
            rr.TextDocument(controller_markdown(name, metrics), media_type="text/markdown"),
            static=True,
        )


def _joint_color(j: int) -> tuple[int, int, int]:
    return [
        (31, 119, 180),
        (255, 127, 14),
        (44, 160, 44),
        (214, 39, 40),
        (148, 103, 189),
        (140, 86, 75),
        (227, 119, 194),
        (127, 127, 127),
    ][j % 8]


def _step_annotations(log: SimulationLog, starts: np.ndarray) -> tuple[list[str], list[str], list[float], list[float]]:
    """The step log of one controller: (texts, levels, sim times, aligned times), in time order."""
    rows: list[tuple[float, int, float, str, str]] = []
    for order, step in enumerate(log.steps):
        label = f"step {step.step_index} {step.kind} '{step.name}'"

        def row(t: float, k: int, text: str, level: str = "INFO", step=step, order=order) -> None:
            rows.append((t, 3 * order + k, aligned_time_in_step(t, step, starts), text, level))

        if step.kind in MOVE_KINDS:
            row(step.t_start_s, 0, f"{label}: start (tolerance {step.tolerance_mm:g} mm)")
            row(
                step.t_move_end_s,
                1,
                f"{label}: trajectory done after {step.t_move_end_s - step.t_start_s:.3f} s, settling",
            )
            done = (
                f"in position within {step.tolerance_mm:g} mm by the controller's reading"
                if step.settled
                else f"NOT in position within {step.tolerance_mm:g} mm (timeout)"
            )
            final = (
                ""
                if step.final_error_mm is None
                else f"; the true tool point {step.final_error_mm:.3f} mm from the target"
            )
            row(
                step.t_end_s,
                2,
                f"{label}: {done} after {step.t_end_s - step.t_move_end_s:.3f} s{final}",
                "INFO" if step.settled else "WARN",
            )
        else:
            row(step.t_start_s, 0, f"{label}: {step.t_end_s - step.t_start_s:.3f} s")
    if log.failure is not None:
        t_stop = float(log.t[-1]) if log.t.size else 0.0
        last = log.steps[-1] if log.steps else None
        at = aligned_time_in_step(t_stop, last, starts) if last is not None else t_stop
        rows.append((t_stop, 3 * len(log.steps), at, f"failure: {log.failure}", "ERROR"))
    rows.sort(key=lambda r: (r[0], r[1]))
    return [r[3] for r in rows], [r[4] for r in rows], [r[0] for r in rows], [r[2] for r in rows]


def _fmt(value) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def controller_markdown(name: str, metrics: ControllerMetrics) -> str:
    """One controller's metrics (every scalar of them) and its per-step table."""
    lines = [f"# {name}", "", "| metric | value |", "|---|---|"]
    lines += [
        f"| {field.name} | {_fmt(getattr(metrics, field.name))} |"
        for field in fields(metrics)
        if field.name not in ("steps", "composition", "bandwidth_rad_s")
    ]
    lines.append("| bandwidth_rad_s (per joint) | " + ", ".join(f"{b:.3g}" for b in metrics.bandwidth_rad_s) + " |")
    if metrics.steps:
        lines += ["", *step_table(metrics.steps)]
    return "\n".join(lines)


# --- what every controller of a run shares: the steps on the aligned axis, the torque limits ----------------------


def _log_steps_and_limits(
    rec, prefix: str, logs: Mapping[str, SimulationLog], starts: np.ndarray, robot: Robot
) -> None:
    """``<P>/steps/tolerance_mm``: each move's settle tolerance over its span on the aligned axis, dropping to 0 at
    every step boundary (so the boundaries show as ticks); ``<P>/steps/names``: a text entry per step start;
    ``<P>/limits/effort_ratio``: the ±1 lines of the torque view; ``<P>/limits/effort``: the limits (static)."""
    steps: dict[int, StepRecord] = {}
    for log in logs.values():
        for step in log.steps:
            steps.setdefault(step.step_index, step)
    if not steps:
        return
    t, value, names = [], [], []
    for index in sorted(steps):
        step = steps[index]
        tolerance = step.tolerance_mm if step.tolerance_mm is not None else 0.0
        t += [starts[index], starts[index] + PAUSE_STEP_S, starts[index + 1] - PAUSE_STEP_S]
        value += [0.0, tolerance, tolerance]
        names.append(
            f"step {index} {step.kind} '{step.name}'"
            + (f" (tolerance {step.tolerance_mm:g} mm)" if step.tolerance_mm is not None else "")
        )
    t.append(starts[-1])
    value.append(0.0)
    aligned = [rr.TimeColumn(ALIGNED_TIMELINE, duration=_nanos(np.array(t)))]
    _scalars(rec, f"{prefix}/steps/tolerance_mm", aligned, np.array(value))
    _style(
        rec, f"{prefix}/steps/tolerance_mm", "settle tolerance (0 at step boundaries)", [TOLERANCE_COLOR], 1.5, "Off"
    )
    rec.send_columns(
        f"{prefix}/steps/names",
        indexes=[rr.TimeColumn(ALIGNED_TIMELINE, duration=_nanos(starts[sorted(steps)]))],
        columns=rr.TextLog.columns(text=names, level=["INFO"] * len(names)),
    )

    t_end = max((float(log.t[-1]) for log in logs.values() if log.t.size), default=0.0)
    ends = _times(np.array([0.0, t_end]), np.array([0.0, starts[-1]]))
    _scalars(rec, f"{prefix}/limits/effort_ratio", ends, np.array([[1.0, -1.0], [1.0, -1.0]]))
    _style(rec, f"{prefix}/limits/effort_ratio", ["effort limit", "-effort limit"], [LIMIT_COLOR] * 2, 2.0)
    limits = next(iter(logs.values())).effort_limits
    units = ["N m" if j.kind == "revolute" else "N" for j in robot.spec.joints]
    rec.log(
        f"{prefix}/limits/effort",
        rr.AnyValues(
            joint=[j.name for j in robot.spec.joints], effort_limit=np.asarray(limits, dtype=float), unit=units
        ),
        static=True,
    )


# --- the 3D world per controller ------------------------------------------------------------------------------------


def _transform_columns(X: np.ndarray) -> rr.ComponentColumnList:
    return rr.Transform3D.columns(translation=X[:, :, 3], quaternion=quaternions_xyzw(X[:, :, :3]))


def _static_transform(X: np.ndarray, scale: np.ndarray | None = None) -> rr.Transform3D:
    return rr.Transform3D(translation=X[:, 3], quaternion=quaternions_xyzw(X[:, :3]), scale=scale)


def scene_ticks(t: np.ndarray, rate_hz: float) -> np.ndarray:
    """The ticks the 3D scene is logged at: one every 1/rate_hz of simulation time (every tick if the control
    period is longer), and the last tick."""
    if t.size < 2:
        return np.arange(t.size)
    stride = max(1, int(round(1.0 / (float(rate_hz) * float(np.median(np.diff(t)))))))
    ticks = np.arange(0, t.size, stride)
    return ticks if ticks[-1] == t.size - 1 else np.append(ticks, t.size - 1)


def _log_controller_world(
    rec,
    base: str,
    name: str,
    log: SimulationLog,
    aligned: np.ndarray,
    task: Task,
    scene: RobotScene,
    rate_hz: float,
    own_plan: bool,
) -> None:
    color = controller_color(name)
    if log.t.size == 0:
        return
    for body, X in scene.fixed_poses().items():
        rec.log(f"{base}/robot/{body}", _static_transform(X), static=True)
    for i, visual in enumerate(scene.visuals):
        path = f"{base}/robot/{visual.body}/visual_{i}"
        rec.log(path, _static_transform(visual.X_BG, visual.scale), visual.archetype, static=True)

    ticks = scene_ticks(log.t, rate_hz)
    times = _aligned(aligned[ticks])
    X_WB, X_WF = scene.poses(log.q[ticks], task.tool.frame)
    for body, X in X_WB.items():
        rec.send_columns(f"{base}/robot/{body}", indexes=times, columns=_transform_columns(X))

    path = scene_ticks(log.t, max(rate_hz, PATH_RATE_HZ))
    paths = [("actual", log.tool_points["actual"], color)]
    if own_plan:  # a desired path that differs from the run's plan
        paths.append(("desired", log.tool_points["desired"], DESIRED_COLOR))
    for which, points, point_color in paths:
        rec.log(
            f"{base}/tool_path/{which}",
            rr.LineStrips3D([points[path]], colors=[point_color], radii=[0.0015]),
            static=True,
        )
        rec.send_columns(
            f"{base}/tool_point/{which}", indexes=times, columns=rr.Points3D.columns(positions=points[ticks])
        )
        rec.log(f"{base}/tool_point/{which}", rr.Points3D.from_fields(colors=[point_color], radii=[0.006]), static=True)

    if task.part is not None:
        _log_part(rec, f"{base}/part", log, aligned, task, X_WF, ticks)


def _held_interval(steps: Sequence[StepRecord], t_end: float) -> tuple[float, float] | None:
    grasp = next((s for s in steps if s.kind == "grasp"), None)
    if grasp is None:
        return None
    release = next((s for s in steps if s.kind == "release" and s.t_start_s >= grasp.t_start_s), None)
    return grasp.t_start_s, (release.t_start_s if release is not None else t_end)


def _log_part(
    rec, path: str, log: SimulationLog, aligned: np.ndarray, task: Task, X_WF: np.ndarray, ticks: np.ndarray
) -> None:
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
    times_aligned = aligned[ticks][rows].copy()
    times_aligned[0] = aligned[ticks][0]
    rec.send_columns(path, indexes=_aligned(times_aligned), columns=_transform_columns(X_WP))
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
    rec.log(
        path,
        _static_transform(X_fixture),
        rr.Boxes3D(centers=centers, half_sizes=half_sizes, colors=[color], fill_mode="solid"),
        static=True,
    )
    return True


# --- the summary of all runs --------------------------------------------------------------------------------------


def log_summary(
    rec: rr.RecordingStream, runs: Sequence[RunLayout], plot_png: bytes | None, table_markdown: str
) -> None:
    """``/summary/cycle_vs_precision``: the report's cycle-time-versus-precision plot (an encoded PNG, real axes);
    ``/summary/table``: the metrics table of every run (markdown)."""
    if plot_png is not None:
        rec.log("/summary/cycle_vs_precision", rr.EncodedImage(contents=plot_png, media_type="image/png"), static=True)
    rec.log("/summary/table", rr.TextDocument(table_markdown, media_type="text/markdown"), static=True)
