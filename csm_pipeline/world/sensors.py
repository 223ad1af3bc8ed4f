"""The servo's sensors in the realistic world: incremental motor encoders and a velocity estimate.

Each joint's motor position (expressed at the joint) is read as a whole number of encoder counts,
θ̂ = r · round(θ_m / r) with r = 2π / (counts per motor revolution × gear ratio) rad (m), and the velocity
is estimated from those readings only, never taken from the true state: the backward difference over one
control period, low-pass filtered (first order, corner ``VELOCITY_FILTER_HZ``),

    v̂_k = α v̂_{k−1} + (1 − α) (θ̂_k − θ̂_{k−1}) / T,    α = exp(−2π f_v T).

The system is sampled: its discrete state [θ̂_{k−1}, v̂_{k−1}] is updated at every control tick, and its
output [θ̂_k, v̂_k] is computed from the motor position at the tick, so the controller ticking at the same
instant reads that tick's measurement.

Ports: input ``motor_state`` [θ_m, θ̇_m] (2n; only θ_m is read); output ``measured_state`` [θ̂, v̂] (2n).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from csm_pipeline.world import _kernel

VELOCITY_FILTER_HZ = 200.0


def velocity_filter_alpha(period_s: float, filter_hz: float = VELOCITY_FILTER_HZ) -> float:
    """The velocity estimate's filter pole α = exp(−2π f_v T)."""
    return float(np.exp(-2.0 * np.pi * filter_hz * period_s))


def quantise(position: np.ndarray, resolution: np.ndarray) -> np.ndarray:
    """Whole encoder counts times the resolution (rad or m)."""
    return resolution * np.round(position / resolution)


class MotorEncoders(LeafSystem):
    def __init__(self, resolution: np.ndarray, period_s: float, filter_hz: float = VELOCITY_FILTER_HZ):
        super().__init__()
        n = len(resolution)
        self._n = n
        self._resolution = np.ascontiguousarray(resolution, dtype=float)
        self._period_s = float(period_s)
        self._alpha = velocity_filter_alpha(period_s, filter_hz)
        self.filter_hz = float(filter_hz)
        self.set_name("encoders")
        self._motor_state = self.DeclareVectorInputPort("motor_state", 2 * n)
        self._previous = self.DeclareDiscreteState(2 * n)
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self._update)
        self._measured = self.DeclareVectorOutputPort(
            "measured_state", 2 * n, self._calc_measured, {self.xd_ticket(), self._motor_state.ticket()}
        )

    def get_motor_state_input_port(self):
        return self._motor_state

    def get_measured_state_output_port(self):
        return self._measured

    @property
    def resolution(self) -> np.ndarray:
        return self._resolution

    def set_state(self, context: Context, motor_position: np.ndarray) -> None:
        """At rest: the last reading is the count at ``motor_position``, the speed estimate zero."""
        reading = quantise(np.asarray(motor_position, dtype=float), self._resolution)
        context.SetDiscreteState(self._previous, np.concatenate([reading, np.zeros(self._n)]))

    def _calc_measured(self, context: Context, output: BasicVector) -> None:
        """The reading and the velocity estimate at the context's motor position (compiled,
        :mod:`csm_pipeline.world._kernel`)."""
        _kernel.encoders(
            self._resolution,
            self._alpha,
            self._period_s,
            context.get_discrete_state(self._previous).get_value(),
            self._motor_state.Eval(context),
            output.get_mutable_value(),
        )

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        # The tick's measurement, from the output port's cache (the controller ticking now has evaluated it).
        discrete_state.get_mutable_vector(self._previous).SetFromVector(self._measured.Eval(context))
