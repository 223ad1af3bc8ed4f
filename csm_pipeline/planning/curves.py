"""The plain-numpy curves a timed plan is made of, so that a plan outlives the planners that made it.

TOPP-RA and SciPy make the splines and the timing; a plan keeps only their numbers (breakpoints and
polynomial coefficients, the timing's grid), evaluated here. A plan evaluated from these curves is the same
whether it was planned in this process or read back from the plan cache, and reading it back needs neither
planner.

* :class:`PiecewiseCubic` — a C² cubic spline x(s) (SciPy's piecewise-polynomial layout), vectorised over s,
  with its first and second derivatives.
* :class:`ConstantAccelerationTiming` — TOPP-RA's constant-acceleration time parameterisation of a path:
  between grid points s_i, s_{i+1} with path speeds ṡ_i, ṡ_{i+1} the path acceleration is constant,
  u_i = (ṡ_{i+1}² − ṡ_i²) / (2 (s_{i+1} − s_i)), and the interval takes 2 (s_{i+1} − s_i) / (ṡ_i + ṡ_{i+1}).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PiecewiseCubic:
    """x(s) = Σ_k c[k, i] (s − breaks[i])^(3−k) on [breaks[i], breaks[i+1]] (extrapolated from the end
    intervals outside). ``breaks`` (m + 1,), ``coefficients`` (4, m, dof)."""

    breaks: np.ndarray
    coefficients: np.ndarray

    @staticmethod
    def from_spline(spline) -> PiecewiseCubic:
        """From a SciPy ``CubicSpline`` (or any cubic ``PPoly`` over a vector)."""
        coefficients = np.asarray(spline.c, dtype=float)
        if coefficients.ndim != 3 or coefficients.shape[0] != 4:
            raise ValueError(f"a cubic spline of vectors has coefficients (4, m, dof); got {coefficients.shape}")
        return PiecewiseCubic(np.array(spline.x, dtype=float), coefficients.copy())

    @property
    def dof(self) -> int:
        return self.coefficients.shape[2]

    def __call__(self, s: np.ndarray, order: int = 0) -> np.ndarray:
        """x (order 0), x' (1) or x'' (2) at path parameters s: (len(s), dof) for an array, (dof,) for a scalar."""
        scalar = np.ndim(s) == 0
        s = np.atleast_1d(np.asarray(s, dtype=float))
        i = np.clip(np.searchsorted(self.breaks, s, side="right") - 1, 0, self.breaks.size - 2)
        dx = (s - self.breaks[i])[:, None]
        c0, c1, c2, c3 = (self.coefficients[k, i] for k in range(4))
        if order == 0:
            out = ((c0 * dx + c1) * dx + c2) * dx + c3
        elif order == 1:
            out = (3.0 * c0 * dx + 2.0 * c1) * dx + c2
        elif order == 2:
            out = 6.0 * c0 * dx + 2.0 * c1
        else:
            raise ValueError(f"order must be 0, 1 or 2, got {order}")
        return out[0] if scalar else out


@dataclass(frozen=True)
class ConstantAccelerationTiming:
    """s(t) through grid points ``gridpoints`` (N,) at path speeds ``speeds`` (N,) ≥ 0 (TOPP-RA's result), at
    constant path acceleration between them; ``times`` (N,) when each grid point is reached, ``accelerations``
    (N − 1,) per interval."""

    gridpoints: np.ndarray
    speeds: np.ndarray
    times: np.ndarray
    accelerations: np.ndarray

    @staticmethod
    def from_speeds(gridpoints: np.ndarray, speeds: np.ndarray) -> ConstantAccelerationTiming:
        s = np.array(gridpoints, dtype=float)
        speed = np.array(speeds, dtype=float)
        if s.ndim != 1 or s.shape != speed.shape or s.size < 2 or not np.all(speed >= 0.0):
            raise ValueError("a timing needs at least two grid points with one path speed >= 0 each")
        ds = np.diff(s)
        accelerations = 0.5 * (speed[1:] ** 2 - speed[:-1] ** 2) / ds
        times = np.concatenate(([0.0], np.cumsum(2.0 * ds / (speed[:-1] + speed[1:]))))
        return ConstantAccelerationTiming(s, speed, times, accelerations)

    @property
    def duration_s(self) -> float:
        return float(self.times[-1])

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """s, ṡ, s̈ at times t (s; the last interval continues past the end)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        i = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, self.accelerations.size - 1)
        dt = t - self.times[i]
        u, v = self.accelerations[i], self.speeds[i]
        return self.gridpoints[i] + dt * v + 0.5 * dt**2 * u, v + dt * u, u
