"""From an excitation run's telemetry to the samples the estimate fits: one averaged, filtered period.

What is measured is what a controller has: the positions it read and the torques it applied, at the control rate.
The steady periods (after the ramp) are averaged tick by tick (periodic excitation: the average keeps the motion
and shrinks the noise by √periods), the torque moved one tick on in the realistic world (it acts from the tick
after the one that computed it), then:

* the position is low-passed by a zero-phase Butterworth filter and differentiated twice by central differences,
  all with periodic wrap (the averaged period is one period of a periodic signal, so no edge transient);
* the regressor's columns and the torque are filtered by the same filter ("parallel filtering", Gautier 1997), so
  that the Coulomb term's steps are smoothed in Y exactly as they are in τ, then decimated.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import butter, sosfiltfilt

from csm_pipeline.identification.closed_loop import Telemetry
from csm_pipeline.identification.regressor import Regressor

FILTER_ORDER = 4
CUTOFF_PER_HARMONIC = 5.0  # cutoff / top harmonic: passes the motion unaltered, stops the encoder steps' noise
DECIMATED_RATE_PER_CUTOFF = 10.0  # samples per second kept, per Hz of cutoff: well above Nyquist


@dataclass(frozen=True)
class Measurement:
    """One averaged period: at each kept sample (time ``t`` in s from the period's start) the filtered position,
    velocity and acceleration (K, n), the filtered regressor Y (K, n, p) and torque (K, n); the filter's cutoff."""

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    Y: np.ndarray
    tau: np.ndarray
    cutoff_hz: float
    periods: int


def _periodic_filter(x: np.ndarray, sos: np.ndarray) -> np.ndarray:
    """Zero-phase filter of one period of a periodic signal (axis 0), padded by its own wrap."""
    pad = len(x)
    padded = np.concatenate((x[-pad:], x, x[:pad]), axis=0)
    return sosfiltfilt(sos, padded, axis=0, padtype=None)[pad:-pad]


def _periodic_derivative(x: np.ndarray, dt: float) -> np.ndarray:
    return (np.roll(x, -1, axis=0) - np.roll(x, 1, axis=0)) / (2.0 * dt)


def measure(
    telemetry: Telemetry, regressor: Regressor, period_s: float, harmonics: int, control_period_s: float, delayed: bool
) -> Measurement:
    """The averaged period of ``telemetry`` (its first period, the ramp, dropped). ``delayed``: the world applies
    each torque from the next tick (the realistic world)."""
    ticks = round(period_s / control_period_s)
    periods = len(telemetry.t) // ticks - 1
    steady = slice(ticks, ticks * (periods + 1))
    q = telemetry.q_measured[steady].reshape(periods, ticks, -1).mean(axis=0)
    tau = telemetry.tau[steady].reshape(periods, ticks, -1).mean(axis=0)
    if delayed:
        tau = np.roll(tau, 1, axis=0)
    cutoff = CUTOFF_PER_HARMONIC * harmonics / period_s
    sos = butter(FILTER_ORDER, cutoff, fs=1.0 / control_period_s, output="sos")
    q = _periodic_filter(q, sos)
    v = _periodic_derivative(q, control_period_s)
    a = _periodic_derivative(v, control_period_s)
    Y = regressor(q, v, a)
    step = max(1, int(1.0 / (DECIMATED_RATE_PER_CUTOFF * cutoff * control_period_s)))
    kept = slice(0, None, step)
    Y_filtered = _periodic_filter(Y.reshape(ticks, -1), sos).reshape(Y.shape)[kept]
    return Measurement(
        np.arange(ticks)[kept] * control_period_s,
        q[kept],
        v[kept],
        a[kept],
        Y_filtered,
        _periodic_filter(tau, sos)[kept],
        cutoff,
        periods,
    )
