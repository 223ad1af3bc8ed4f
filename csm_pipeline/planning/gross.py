"""Gross moves: the time-optimal TOPP-RA parameterisation of a smooth joint path through via points.

Path: the cubic spline (not-a-knot ends; a straight line in joint space when there are no via points)
through start, via and target configurations, with the path parameter equal to the cumulative Euclidean
joint-space distance between them; checked against the joint limits on a dense grid. The move is rest to
rest, so consecutive segments join with q̇ = 0.

Timing: TOPP-RA (``toppra``, seidel solver, interpolation discretisation, its path speeds on the grid taken at
constant path acceleration between grid points, as its ``ParametrizeConstAccel`` output does, which cannot
overshoot the way the spline parametrizer can) with joint velocity, joint acceleration and
actuator torque constraints, each at :data:`PLANNING_MARGIN` of its limit; the result is then verified
against the full limits by sampling at the control rate (:mod:`csm_pipeline.planning.plan`). The torque
constraint evaluates ``inverse_dynamics(q, q̇, q̈)`` of the arm (carrying the part while it is held).

Lower bound: the same path and grid timed with the torque constraint alone at its full limit (velocity and
acceleration limits lifted) is the torque-limited time-optimal duration no speed factor can beat.

The move keeps the spline and the timing as plain numbers (:mod:`csm_pipeline.planning.curves`); TOPP-RA and
SciPy are imported only to plan.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from csm_pipeline.errors import InfeasibleMotionError
from csm_pipeline.planning.curves import ConstantAccelerationTiming, PiecewiseCubic
from csm_pipeline.planning.dynamics import InverseDynamics
from csm_pipeline.planning.limits import ScaledLimits

if TYPE_CHECKING:
    import toppra

# toppra logs a warning before returning None on failure; this layer raises instead. A NullHandler keeps
# those records off stderr unless the application configures logging.
logging.getLogger("toppra").addHandler(logging.NullHandler())

PLANNING_MARGIN = 0.99
MIN_GRID_POINTS = 300
GRID_POINTS_PER_INTERVAL = 150
_LIMIT_CHECKS_PER_INTERVAL = 200
_MIN_WAYPOINT_DISTANCE = 1e-9


@dataclass(frozen=True)
class GrossTrajectory:
    """q(t), q̇(t), q̈(t) for t ∈ [0, duration_s] (local time), vectorised over t: the joint path q(s) at the
    timing's s(t) (q̇ = q' ṡ, q̈ = q'' ṡ² + q' s̈)."""

    path: PiecewiseCubic
    timing: ConstantAccelerationTiming
    duration_s: float
    bound_duration_s: float

    def _state(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.timing.at(np.clip(np.atleast_1d(t), 0.0, self.duration_s))

    def q(self, t: np.ndarray) -> np.ndarray:
        s, _, _ = self._state(t)
        return self.path(s)

    def qd(self, t: np.ndarray) -> np.ndarray:
        s, sd, _ = self._state(t)
        return self.path(s, 1) * sd[:, None]

    def qdd(self, t: np.ndarray) -> np.ndarray:
        s, sd, sdd = self._state(t)
        return self.path(s, 2) * (sd**2)[:, None] + self.path(s, 1) * sdd[:, None]


def joint_path(waypoints: np.ndarray, limits: ScaledLimits, joint_names: tuple[str, ...]) -> toppra.SplineInterpolator:
    """The spline through the waypoints (rows), parameterised by cumulative joint distance, within limits."""
    import toppra

    steps = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
    if steps.min() < _MIN_WAYPOINT_DISTANCE:
        k = int(np.argmin(steps))
        what = "the target" if k == len(steps) - 1 else f"via point {k}"
        raise InfeasibleMotionError(f"{what} is the configuration the arm is already at: the move does not move")
    ss = np.concatenate([[0.0], np.cumsum(steps)])
    path = toppra.SplineInterpolator(ss, waypoints)
    fractions = np.arange(_LIMIT_CHECKS_PER_INTERVAL + 1) / _LIMIT_CHECKS_PER_INTERVAL
    dense = (ss[:-1, None] + np.diff(ss)[:, None] * fractions[None, :]).ravel()
    q = path(dense)
    below, above = q < limits.position_lower, q > limits.position_upper
    for bound, outside in ((limits.position_lower, below), (limits.position_upper, above)):
        if outside.any():
            sample, joint = np.argwhere(outside)[0]
            raise InfeasibleMotionError(
                f"the joint path through the via points leaves the joint limits: {joint_names[joint]} reaches "
                f"{q[sample, joint]:.4g} beyond its limit {bound[joint]:.4g} "
                f"(between waypoints {int(np.searchsorted(ss, dense[sample], side='right')) - 1} and the next)"
            )
    return path


def time_gross_move(
    waypoints: np.ndarray, limits: ScaledLimits, inverse_dynamics: InverseDynamics, joint_names: tuple[str, ...]
) -> GrossTrajectory:
    """Time-optimal rest-to-rest timing of the spline through ``waypoints`` (start, via..., target)."""
    import toppra.constraint

    path = joint_path(np.asarray(waypoints, dtype=float), limits, joint_names)
    intervals = len(waypoints) - 1
    grid = np.linspace(0.0, path.path_interval[1], max(MIN_GRID_POINTS, GRID_POINTS_PER_INTERVAL * intervals) + 1)
    torque = _torque_constraint(inverse_dynamics, PLANNING_MARGIN * limits.effort)
    constraints = [
        toppra.constraint.JointVelocityConstraint(PLANNING_MARGIN * limits.velocity),
        toppra.constraint.JointAccelerationConstraint(PLANNING_MARGIN * limits.acceleration),
        torque,
    ]
    timed = _toppra(constraints, path, grid)
    if timed is None:
        raise InfeasibleMotionError(_infeasible_reason(path, grid, inverse_dynamics, limits, joint_names))
    bound = _toppra([_torque_constraint(inverse_dynamics, limits.effort)], path, grid)
    if bound is None:
        raise InfeasibleMotionError("TOPP-RA found no torque-limited parameterisation for the lower bound")
    return GrossTrajectory(
        path=PiecewiseCubic.from_spline(path.cspl),
        timing=timed,
        duration_s=timed.duration_s,
        bound_duration_s=bound.duration_s,
    )


def _torque_constraint(
    inverse_dynamics: InverseDynamics, effort: np.ndarray
) -> toppra.constraint.JointTorqueConstraint:
    import toppra.constraint

    return toppra.constraint.JointTorqueConstraint(
        inverse_dynamics,
        np.column_stack([-effort, effort]),
        np.zeros(len(effort)),
        discretization_scheme=toppra.constraint.DiscretizationType.Interpolation,
    )


def _toppra(constraints: list, path: toppra.SplineInterpolator, grid: np.ndarray) -> ConstantAccelerationTiming | None:
    """The rest-to-rest timing of ``path`` on ``grid`` under ``constraints``; None if TOPP-RA finds none."""
    import toppra.algorithm

    instance = toppra.algorithm.TOPPRA(constraints, path, gridpoints=grid, solver_wrapper="seidel")
    instance.compute_parameterization(0.0, 0.0)
    data = instance.problem_data
    if data.return_code != toppra.algorithm.ParameterizationReturnCode.Ok:
        return None
    return ConstantAccelerationTiming.from_speeds(data.gridpoints, data.sd_vec)


def _infeasible_reason(
    path: toppra.SplineInterpolator,
    grid: np.ndarray,
    inverse_dynamics: InverseDynamics,
    limits: ScaledLimits,
    joint_names: tuple[str, ...],
) -> str:
    zero = np.zeros(path.dof)
    static = np.array([inverse_dynamics(q, zero, zero) for q in path(grid)])
    ratio = np.abs(static) / limits.effort
    sample, joint = np.unravel_index(np.argmax(ratio), ratio.shape)
    if ratio[sample, joint] > PLANNING_MARGIN:
        return (
            f"TOPP-RA found no feasible timing: holding the arm still on the path needs "
            f"{abs(static[sample, joint]):.4g} on {joint_names[joint]}, above its torque limit "
            f"{limits.effort[joint]:.4g} (effort_fraction {limits.effort_fraction:g} of the actuator's)"
        )
    return "TOPP-RA found no feasible timing under the velocity, acceleration and torque limits"
