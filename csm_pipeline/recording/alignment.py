"""The step-aligned time of a run (numpy only): one time axis on which every controller's step k starts at the
same instant, so that the same motion of different controllers is drawn one over the other.

Step k of the task starts, on the aligned axis, at ``S_k = sum over the steps i < k of the longest duration any
controller of the run took for step i`` (its motion, then its settling or dwell); a tick of step k at simulation
time t is at ``S_k + (t - t_start_k)``. The motion of a move is planned, so it lasts the same for every
controller and coincides on this axis; each controller's settling follows, and where one settled sooner than the
slowest, its series pauses until the next step starts. The mapping is strictly increasing per controller (each
step's span is at least that controller's duration), so every row keeps its order.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from csm_pipeline.execution.simulate import SimulationLog, StepRecord

_EPS_S = 1e-9


def aligned_step_starts(logs: Mapping[str, SimulationLog]) -> np.ndarray:
    """``S`` (steps + 1,): the aligned start of every task step, and the aligned end of the last one.

    A controller whose run stopped inside a step (a divergence) adds its ticks after that step's recorded end
    to the step's duration, so its last ticks stay on the axis."""
    count = max((s.step_index for log in logs.values() for s in log.steps), default=-1) + 1
    durations = np.zeros(count)
    for log in logs.values():
        for k, step in enumerate(log.steps):
            end = step.t_end_s
            if k == len(log.steps) - 1 and log.t.size:
                end = max(end, float(log.t[-1]))
            durations[step.step_index] = max(durations[step.step_index], end - step.t_start_s)
    return np.concatenate([[0.0], np.cumsum(durations)])


def aligned_times(t: np.ndarray, steps: Sequence[StepRecord], starts: np.ndarray) -> np.ndarray:
    """The aligned time of each simulation time in ``t`` (one controller's ticks) given its ``steps`` and the
    run's :func:`aligned_step_starts`. A tick at a step boundary belongs to the step that starts there."""
    t = np.asarray(t, dtype=float)
    if not steps:
        return t.copy()
    step_starts = np.array([s.t_start_s for s in steps])
    index = np.array([s.step_index for s in steps])
    k = np.clip(np.searchsorted(step_starts, t + _EPS_S, side="right") - 1, 0, None)
    return starts[index[k]] + (t - step_starts[k])


def aligned_time_in_step(t: float, step: StepRecord, starts: np.ndarray) -> float:
    """The aligned time of an instant of ``step`` (its start, trajectory end or end): unlike
    :func:`aligned_times`, the end of a step stays in that step."""
    return float(starts[step.step_index] + (t - step.t_start_s))
