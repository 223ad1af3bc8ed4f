"""The desired trajectory of each executive phase, for a Drake ``TrajectorySource``.

The source outputs [θ_d, θ̇_d, θ̈_d] (3n). The executive gives it one trajectory per phase (with
``TrajectorySource.UpdateTrajectory`` between simulation advances): a plan segment shifted to start at
the phase's control tick, or a hold (a configuration at rest). The controller reads the source only at its
ticks, so a move is its plan samples at the control period as a ``DiscreteTimeTrajectory`` on the tick times
(k0 + k)·T themselves: at every tick the source returns the plan's exact sample at plan time
``t_start_s + k·T`` (the last sample is the segment's end), and a read between ticks is an error, not an
interpolation. (A first-order hold through the same samples reads the same values at the ticks but costs
Drake a polynomial per sample and row to build: 20 ms a move of 1.5 s.)
"""

from __future__ import annotations

import numpy as np
from pydrake.trajectories import DiscreteTimeTrajectory, PiecewisePolynomial

from csm_pipeline.planning.plan import Plan

TICK_TOLERANCE = 1e-9  # of the period: how near a tick a read must be to get that tick's sample


def segment_ticks(duration_s: float, period_s: float) -> int:
    """Control ticks a segment of ``duration_s`` takes (its duration rounded up to the period)."""
    return int(np.ceil(duration_s / period_s - 1e-9))


class PlanPhases:
    def __init__(self, plan: Plan, period_s: float):
        self._n = len(plan.joint_names)
        self._period_s = float(period_s)
        self._samples = []  # per segment, its samples (ticks + 1, 3n, 1), one (3n, 1) matrix per tick
        for segment in plan.segments:
            ticks = segment_ticks(segment.duration_s, self._period_s)
            t = segment.t_start_s + np.minimum(np.arange(ticks + 1) * self._period_s, segment.duration_s)
            self._samples.append(list(np.hstack([segment.q(t), segment.qd(t), segment.qdd(t)])[:, :, None]))

    def ticks(self, index: int) -> int:
        """Control ticks segment ``index`` takes (its duration rounded up to the period)."""
        return len(self._samples[index]) - 1

    def move(self, index: int, tick0: int) -> DiscreteTimeTrajectory:
        """Segment ``index`` starting at control tick ``tick0``: its sample k at the tick time (tick0 + k)·T."""
        return self.at_ticks(self._samples[index], tick0)

    def at_ticks(self, samples, tick0: int) -> DiscreteTimeTrajectory:
        """``samples`` (rows, each a column vector) from control tick ``tick0``: row k at tick time (tick0 + k)·T."""
        times = self._period_s * (tick0 + np.arange(len(samples)))
        return DiscreteTimeTrajectory(times.tolist(), list(samples), TICK_TOLERANCE * self._period_s)

    def hold(self, q: np.ndarray) -> PiecewisePolynomial:
        return PiecewisePolynomial(np.r_[np.asarray(q, dtype=float), np.zeros(2 * self._n)].reshape(-1, 1))

    def constant(self, value: np.ndarray) -> PiecewisePolynomial:
        """``value`` at every time."""
        return PiecewisePolynomial(np.asarray(value, dtype=float).reshape(-1, 1))
