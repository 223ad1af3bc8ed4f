"""The desired trajectory of each executive phase, for a Drake ``TrajectorySource``.

The source outputs [θ_d, θ̇_d, θ̈_d] (3n). The executive gives it one trajectory per phase (with
``TrajectorySource.UpdateTrajectory`` between simulation advances): a plan segment shifted to start at
the phase's control tick, or a hold (a configuration at rest). Each segment is sampled once at the
control period and followed by first-order hold between samples, so at every control tick
(k0 + k)·T the source returns the plan's exact sample at plan time ``t_start_s + k·T`` (the last sample is
the segment's end).
"""

from __future__ import annotations

import numpy as np
from pydrake.trajectories import PiecewisePolynomial

from csm_pipeline.planning.plan import Plan


class PlanPhases:
    def __init__(self, plan: Plan, period_s: float):
        self._n = len(plan.joint_names)
        self._period_s = float(period_s)
        self._samples = []
        for segment in plan.segments:
            ticks = int(np.ceil(segment.duration_s / self._period_s - 1e-9))
            t = segment.t_start_s + np.minimum(np.arange(ticks + 1) * self._period_s, segment.duration_s)
            self._samples.append(np.hstack([segment.q(t), segment.qd(t), segment.qdd(t)]).T.copy())

    def ticks(self, index: int) -> int:
        """Control ticks segment ``index`` takes (its duration rounded up to the period)."""
        return self._samples[index].shape[1] - 1

    def move(self, index: int, tick0: int) -> PiecewisePolynomial:
        """Segment ``index`` starting at control tick ``tick0`` (its breaks the tick times k·T themselves)."""
        samples = self._samples[index]
        breaks = self._period_s * (tick0 + np.arange(samples.shape[1]))
        return PiecewisePolynomial.FirstOrderHold(breaks, samples)

    def hold(self, q: np.ndarray) -> PiecewisePolynomial:
        return PiecewisePolynomial(np.r_[np.asarray(q, dtype=float), np.zeros(2 * self._n)].reshape(-1, 1))
