"""Throughput and precision across speeds and controllers: the numbers behind every report (pure).

Input: one :class:`~csm_pipeline.study.results.RunResult` per speed (what ``csm-pipeline run`` saves as
results.json).

* **cycles/hour** = 3600 / ``cycle_time_s``.
* **meets tolerance** (pass): the run succeeded — every move was in position within the task's tolerance for it
  (``tolerance_mm``, the settle tolerance of the task file) by the controller's reading before the timeout; the
  waits that took are in the cycle time. The tracking precision of the fine moves is the other axis
  (``fine_max_error_mm``), compared at fixed levels below.
* **best throughput** per controller: the highest cycles/hour among its passing runs.
* **CSM gain over X at equal precision**: best passing cycles/hour of ``csm`` / that of X (None when either
  never passes).
* **throughput at precision P**: per controller, the highest cycles/hour among its successful runs whose
  fine-move max error is at most P mm, for P in :data:`PRECISION_LEVELS_MM` — the cycle-time-versus-precision
  curve read at fixed precisions, with the CSM's gain over pd and stanford at each (None where undefined).
* **cycles** (``run --cycles N`` with a learning controller): per speed, learning controller and cycle, its
  cycle time, fine-move max and RMS error, settle time, saturated share and pass (:class:`CycleRow`); that
  controller's row above is its last cycle's.
* **resolution** (``run --resolution K``): per speed and controller, the range of its cycle time and fine-move max
  over the K worlds it ran on, which differ by physically nothing (:class:`ResolutionSpan`).
* **time-optimal bound** per speed: the cycle with every gross move at its torque-limited time-optimal
  duration, fine moves and dwells as planned, and no settling — no controller can beat it at that speed;
  and the **torque floor**: every move at its torque-limited duration (``bound_duration_s``), dwells, no
  settling — what the actuators allow at any speed.
"""

from __future__ import annotations

from dataclasses import dataclass

from csm_pipeline.execution.metrics import Composition, StepMetrics
from csm_pipeline.study.results import RunResult

COMPARED = ("pd", "stanford")
PRECISION_LEVELS_MM = (0.5, 1.0, 2.0, 5.0, 10.0)


@dataclass(frozen=True)
class Row:
    speed: float
    gross_speed: float
    fine_speed: float
    controller: str
    cycle_time_s: float
    cycles_per_hour: float
    fine_max_error_mm: float | None
    fine_rms_error_mm: float | None
    place_error_mm: float | None
    success: bool
    meets_tolerance: bool
    composition: Composition | None = None  # shares of the cycle: fine, gross, dwell, settle
    motion_time_s: float | None = None
    settle_time_s: float | None = None
    dwell_time_s: float | None = None
    peak_effort_ratio: float | None = None  # max |commanded torque| / limit
    saturated_fraction: float | None = None  # share of ticks with some actuator at its limit
    failure: str | None = None
    steps: tuple[StepMetrics, ...] = ()
    model_terms: tuple[str, ...] = ()  # what the controller modelled
    bandwidth_rad_s: tuple[float, ...] = ()  # its servo's bandwidth per joint


@dataclass(frozen=True)
class CycleRow:
    """One cycle of a learning controller's run at one speed (``cycle`` from 1)."""

    speed: float
    controller: str
    cycle: int
    cycle_time_s: float
    fine_max_error_mm: float | None
    fine_rms_error_mm: float | None
    settle_time_s: float
    saturated_fraction: float
    success: bool


@dataclass(frozen=True)
class ResolutionSpan:
    """A controller's range over the runs that passed among its run's worlds (``run --resolution``: the headline's
    and the resolution worlds'): cycle (s) and fine-move max (mm), None where none passed; how many passed of how
    many worlds. A failed run's figures (a diverged run's cycle is the time it stopped) are no draw of the cell's."""

    cycle_s: tuple[float, float] | None
    fine_mm: tuple[float, float] | None
    passed: int
    worlds: int


def resolution_spans(run: RunResult) -> dict[str, ResolutionSpan]:
    """Per controller of ``run``, its :class:`ResolutionSpan` (over the headline alone where it ran on one
    world)."""
    out = {}
    for name, headline in run.controllers.items():
        runs = (headline, *(run.resolution[name].metrics if name in run.resolution else ()))
        passed = [m for m in runs if m.success and m.fine_max_error_mm is not None]
        cycle = [m.cycle_time_s for m in passed]
        fine = [m.fine_max_error_mm for m in passed]
        out[name] = ResolutionSpan(
            (min(cycle), max(cycle)) if passed else None,
            (min(fine), max(fine)) if passed else None,
            len(passed),
            len(runs),
        )
    return out


def cycle_rows(run_results: list[RunResult]) -> list[CycleRow]:
    """Every cycle of every learning controller that ran more than one, speed by speed."""
    return [
        CycleRow(
            run.speed,
            name,
            k,
            m.cycle_time_s,
            m.fine_max_error_mm,
            m.fine_rms_error_mm,
            m.settle_time_s,
            m.saturated_fraction,
            m.success,
        )
        for run in sorted(run_results, key=lambda r: r.speed)
        for name, cycles in run.cycles.items()
        if len(cycles) > 1
        for k, m in enumerate(cycles, start=1)
    ]


def rows(run_results: list[RunResult]) -> list[Row]:
    out = []
    for run in sorted(run_results, key=lambda r: r.speed):
        for name, m in run.controllers.items():
            servo = run.servo.controllers.get(name)
            cycle = m.cycle_time_s
            out.append(
                Row(
                    speed=run.speed,
                    gross_speed=run.gross_speed,
                    fine_speed=run.fine_speed,
                    controller=name,
                    cycle_time_s=cycle,
                    cycles_per_hour=3600.0 / cycle if cycle > 0 else 0.0,
                    fine_max_error_mm=m.fine_max_error_mm,
                    fine_rms_error_mm=m.fine_rms_error_mm,
                    place_error_mm=m.place_error_mm,
                    success=m.success,
                    meets_tolerance=meets_tolerance(m),
                    composition=m.composition,
                    motion_time_s=m.motion_time_s,
                    settle_time_s=m.settle_time_s,
                    dwell_time_s=m.dwell_time_s,
                    peak_effort_ratio=m.peak_effort_ratio,
                    saturated_fraction=m.saturated_fraction,
                    failure=m.failure,
                    steps=m.steps,
                    model_terms=() if servo is None else servo.model_terms,
                    bandwidth_rad_s=() if servo is None else tuple(servo.bandwidth_rad_s.tolist()),
                )
            )
    return out


def meets_tolerance(metrics: dict) -> bool:
    return bool(metrics.success)


def best_throughput(table_rows: list[Row]) -> dict[str, dict | None]:
    """Per controller, its passing run with the most cycles/hour (None if it never passes)."""
    best: dict[str, dict | None] = {}
    for row in table_rows:
        best.setdefault(row.controller, None)
        current = best[row.controller]
        if row.meets_tolerance and (current is None or row.cycles_per_hour > current["cycles_per_hour"]):
            best[row.controller] = {
                "speed": row.speed,
                "cycles_per_hour": row.cycles_per_hour,
                "cycle_time_s": row.cycle_time_s,
                "fine_max_error_mm": row.fine_max_error_mm,
            }
    return best


def csm_gains(best: dict[str, dict | None]) -> dict[str, float | None]:
    csm = best.get("csm")
    return {
        other: (
            csm["cycles_per_hour"] / best[other]["cycles_per_hour"]
            if csm is not None and best.get(other) is not None
            else None
        )
        for other in COMPARED
        if other in best
    }


def throughput_at_precision(table_rows: list[Row]) -> dict[str, dict[str, float | None]]:
    """{P: {controller: best cycles/h of its successful runs with fine max error <= P mm}}."""
    controllers = list(dict.fromkeys(row.controller for row in table_rows))
    out = {}
    for level in PRECISION_LEVELS_MM:
        out[f"{level:g}"] = {
            name: max(
                (
                    row.cycles_per_hour
                    for row in table_rows
                    if row.controller == name
                    and row.success
                    and row.fine_max_error_mm is not None
                    and row.fine_max_error_mm <= level
                ),
                default=None,
            )
            for name in controllers
        }
    return out


def csm_gains_at_precision(at_precision: dict[str, dict[str, float | None]]) -> dict[str, dict[str, float | None]]:
    return {
        level: {
            other: (
                by_controller["csm"] / by_controller[other]
                if by_controller.get("csm") is not None and by_controller.get(other) is not None
                else None
            )
            for other in COMPARED
            if other in by_controller
        }
        for level, by_controller in at_precision.items()
        if "csm" in by_controller
    }


def time_optimal_bounds(run_results: list[RunResult]) -> dict[float, float]:
    """Per speed, the cycle time with gross moves at their torque-limited bound (s)."""
    bounds = {}
    for run in run_results:
        motion = sum(s.bound_duration_s if s.kind == "gross" else s.duration_s for s in run.plan_segments)
        some = next(iter(run.controllers.values()))
        bounds[run.speed] = motion + some.dwell_time_s
    return bounds


def torque_floor(run_results: list[RunResult]) -> float:
    """Every move at its torque-limited duration plus the dwells (s), independent of speed."""
    run = run_results[0]
    some = next(iter(run.controllers.values()))
    return sum(s.bound_duration_s for s in run.plan_segments) + some.dwell_time_s


def summary(run_results: list[RunResult]) -> dict:
    """Everything a report shows (``report.json``): the first run's table, servo, world, part and controllers'
    model, a :class:`Row` per (speed, controller), the throughput figures and the learning controllers'
    cycles."""
    if not run_results:
        raise ValueError("no run results to report")
    first = run_results[0]
    table_rows = rows(run_results)
    best = best_throughput(table_rows)
    at_precision = throughput_at_precision(table_rows)
    return {
        "task": first.task,
        "robot": first.robot,
        "table": first.table,
        "servo": first.servo,
        "world": first.world,
        "payload": first.payload,
        "model": first.model,
        "speeds": sorted({r.speed for r in run_results}),
        "rows": table_rows,
        "best_throughput": best,
        "csm_gain_at_equal_precision": csm_gains(best),
        "throughput_at_precision": at_precision,
        "csm_gain_at_precision": csm_gains_at_precision(at_precision),
        "time_optimal_bound_s": {str(k): v for k, v in sorted(time_optimal_bounds(run_results).items())},
        "torque_floor_s": torque_floor(run_results),
        "tolerances_mm": _fine_tolerances(first),
        "cycles": cycle_rows(run_results),
        "resolution": {
            str(r.speed): resolution_spans(r) for r in sorted(run_results, key=lambda r: r.speed) if r.resolution
        },
    }


def _fine_tolerances(run: RunResult) -> dict[str, float]:
    some = next(iter(run.controllers.values()))
    return {step.name: step.tolerance_mm for step in some.steps if step.kind == "fine"}
