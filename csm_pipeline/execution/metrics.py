"""Cycle time and precision of one simulated run (numpy only).

Tool-point error is the distance between the tool point of the desired and of the actual joint positions
(forward kinematics of each logged tick), in mm. Over a move's trajectory phase it measures tracking; at a
step's end (measured in the plant when the executive ends the step), ``final_error_mm`` is the distance from
the true tool point to the move's target: what the reading the executive decided on left.

* ``cycle_time_s`` = ``motion_time_s`` (trajectory phases) + ``settle_time_s`` (holding the last setpoint until the
  controller's reading is in position) + ``dwell_time_s`` (grasp, release, dwell steps); ``fine_motion_time_s`` and
  ``gross_motion_time_s`` split the motion time, and ``composition`` gives the shares of the cycle (fine, gross,
  dwell, settle);
* ``fine_max_error_mm`` / ``fine_rms_error_mm``: over the trajectory phases of the fine moves;
* ``carrying_max_error_mm``: over the trajectory phases of the moves made while the part is held (between a
  grasp and its release), gross and fine;
* ``place_error_mm``: the final error of the move that ends at the first release (the insert);
* ``peak_effort_ratio``: max |τ_commanded| / effort limit (above 1: the actuator saturated);
* ``saturated_fraction``: fraction of ticks on which some actuator saturated;
* ``success``: no divergence and every move in position (by the controller's reading, as the executive decides
  it) before the timeout; otherwise
  ``failure`` says why (a diverged run stops, and its ``cycle_time_s`` is the time it stopped; a move that
  timed out is named, and the run goes on).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from csm_pipeline.execution.simulate import SimulationLog, StepRecord

MOVE_KINDS = ("gross", "fine")


@dataclass(frozen=True)
class StepMetrics:
    """One step of a run: its times, and for a move its tracking over the trajectory phase (max, RMS), its
    final error, the tolerance it had to settle within, how long that took and whether it did (None: not a
    move)."""

    step: int
    name: str
    kind: str
    t_start_s: float
    t_end_s: float
    duration_s: float | None = None  # a grasp, release or dwell
    tolerance_mm: float | None = None
    max_error_mm: float | None = None
    rms_error_mm: float | None = None
    final_error_mm: float | None = None
    settle_time_s: float | None = None
    success: bool | None = None

    @property
    def is_move(self) -> bool:
        return self.kind in MOVE_KINDS


@dataclass(frozen=True)
class Composition:
    """The shares of a cycle spent in fine motion, gross motion, dwells and settling (sum 1)."""

    fine: float
    gross: float
    dwell: float
    settle: float


@dataclass(frozen=True)
class ControllerMetrics:
    """Cycle time and precision of one controller's run (the module docstring defines each)."""

    success: bool
    failure: str | None
    cycle_time_s: float
    motion_time_s: float
    fine_motion_time_s: float
    gross_motion_time_s: float
    settle_time_s: float
    dwell_time_s: float
    fine_max_error_mm: float | None
    fine_rms_error_mm: float | None
    carrying_max_error_mm: float | None
    place_error_mm: float | None
    peak_effort_ratio: float
    saturated_fraction: float
    table_clamped_fraction: float | None
    bandwidth_rad_s: tuple[float, ...]  # per joint
    payload_mass_kg: float | None
    steps: tuple[StepMetrics, ...]
    composition: Composition


def run_metrics(log: SimulationLog) -> ControllerMetrics:
    actual, desired = log.tool_points["actual"], log.tool_points["desired"]
    tracking_mm = 1e3 * np.linalg.norm(actual - desired, axis=1)
    moves = [step for step in log.steps if step.kind in MOVE_KINDS]
    steps = [_step_metrics(log, step, tracking_mm) for step in log.steps]

    fine = np.zeros(log.t.shape, dtype=bool)
    for step in moves:
        if step.kind == "fine":
            fine |= _during(log.t, step.t_start_s, step.t_move_end_s)
    fine_errors = tracking_mm[fine]
    carrying = np.zeros(log.t.shape, dtype=bool)
    for step in _carrying_moves(log.steps):
        carrying |= _during(log.t, step.t_start_s, step.t_move_end_s)
    carrying_errors = tracking_mm[carrying]

    place = _place_step(log.steps)
    place_error = next((s.final_error_mm for s in steps if place is not None and s.step == place.step_index), None)
    ratio = np.abs(log.tau_commanded) / log.effort_limits
    table_ticks = log.cell >= 0
    return ControllerMetrics(
        success=log.failure is None and len(log.steps) > 0,
        failure=log.failure,
        cycle_time_s=_cycle_time(log),
        motion_time_s=float(sum(s.t_move_end_s - s.t_start_s for s in moves)),
        fine_motion_time_s=_motion_time(moves, "fine"),
        gross_motion_time_s=_motion_time(moves, "gross"),
        settle_time_s=float(sum(s.t_end_s - s.t_move_end_s for s in moves)),
        dwell_time_s=float(sum(s.t_end_s - s.t_start_s for s in log.steps if s.kind not in MOVE_KINDS)),
        fine_max_error_mm=float(np.max(fine_errors)) if fine_errors.size else None,
        fine_rms_error_mm=float(np.sqrt(np.mean(fine_errors**2))) if fine_errors.size else None,
        carrying_max_error_mm=float(np.max(carrying_errors)) if carrying_errors.size else None,
        place_error_mm=place_error,
        peak_effort_ratio=float(np.max(ratio)) if ratio.size else 0.0,
        saturated_fraction=float(np.mean(np.any(ratio > 1.0, axis=1))) if ratio.size else 0.0,
        table_clamped_fraction=float(np.mean(log.clamped[table_ticks])) if np.any(table_ticks) else None,
        bandwidth_rad_s=tuple(np.asarray(log.bandwidth_rad_s, dtype=float).tolist()),
        payload_mass_kg=log.payload_mass_kg,
        steps=tuple(steps),
        composition=_composition(log, moves),
    )


def _motion_time(moves: list[StepRecord], kind: str) -> float:
    return float(sum(s.t_move_end_s - s.t_start_s for s in moves if s.kind == kind))


def _composition(log: SimulationLog, moves: list[StepRecord]) -> Composition:
    cycle = _cycle_time(log)
    if cycle <= 0.0:
        return Composition(0.0, 0.0, 0.0, 0.0)
    dwell = sum(s.t_end_s - s.t_start_s for s in log.steps if s.kind not in MOVE_KINDS)
    settle = sum(s.t_end_s - s.t_move_end_s for s in moves)
    return Composition(
        fine=_motion_time(moves, "fine") / cycle,
        gross=_motion_time(moves, "gross") / cycle,
        dwell=float(dwell) / cycle,
        settle=float(settle) / cycle,
    )


def _cycle_time(log: SimulationLog) -> float:
    """The end of the last step; for a run stopped by a divergence (mid-step), the time it stopped."""
    ends = [log.steps[-1].t_end_s] if log.steps else []
    return float(max(ends + ([log.t[-1]] if log.t.size else [0.0])))


def _during(t: np.ndarray, start: float, end: float) -> np.ndarray:
    return (t >= start - 1e-9) & (t <= end + 1e-9)


def _carrying_moves(steps: tuple[StepRecord, ...]) -> list[StepRecord]:
    """The moves made while the part is held."""
    held, out = False, []
    for step in steps:
        if step.kind in ("grasp", "release"):
            held = step.kind == "grasp"
        elif held and step.kind in MOVE_KINDS:
            out.append(step)
    return out


def _place_step(steps: tuple[StepRecord, ...]) -> StepRecord | None:
    """The move right before the first release: where the part is put."""
    previous = None
    for step in steps:
        if step.kind == "release":
            return previous
        if step.kind in MOVE_KINDS:
            previous = step
    return None


def _step_metrics(log: SimulationLog, step: StepRecord, tracking_mm: np.ndarray) -> StepMetrics:
    times = dict(step=step.step_index, name=step.name, kind=step.kind, t_start_s=step.t_start_s, t_end_s=step.t_end_s)
    if step.kind not in MOVE_KINDS:
        return StepMetrics(**times, duration_s=step.t_end_s - step.t_start_s)
    phase = tracking_mm[_during(log.t, step.t_start_s, step.t_move_end_s)]
    return StepMetrics(
        **times,
        tolerance_mm=step.tolerance_mm,
        max_error_mm=float(np.max(phase)) if phase.size else None,
        rms_error_mm=float(np.sqrt(np.mean(phase**2))) if phase.size else None,
        final_error_mm=step.final_error_mm,
        settle_time_s=step.t_end_s - step.t_move_end_s,
        success=step.settled,
    )
