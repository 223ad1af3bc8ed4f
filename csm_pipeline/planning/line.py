"""A straight tool-point line in Cartesian space and the joint path that follows it.

The line runs from the tool point at the start configuration to the target position; the tool orientation
is interpolated along it (spherical linear interpolation from the start orientation to the target's; held
when they agree). The path parameter ``s`` is the arc length along the line in metres. IK is solved at knots
along the line, each seeded from the previous one, and the joint path q(s) is the cubic spline through the
knots. Intervals where the spline's tool point strays from the line by more than the allowed deviation are
bisected (a new IK knot at the midpoint) until every interval is within it; the deviation is then measured
on a denser grid and recorded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from csm_pipeline.errors import InfeasibleMotionError
from csm_pipeline.planning.curves import PiecewiseCubic
from csm_pipeline.planning.ik import ToolKinematics

MAX_LINE_DEVIATION_M = 1e-4
INITIAL_KNOT_SPACING_M = 0.01
CHECKS_PER_INTERVAL = 16
MEASURES_PER_INTERVAL = 64
MAX_BISECTIONS = 10
MIN_LINE_LENGTH_M = 1e-6


@dataclass(frozen=True)
class LinePath:
    """Joint path q(s) along the line p_WT(s) = p_start + s·u, s ∈ [0, length_m]."""

    p_start: np.ndarray
    direction: np.ndarray
    length_m: float
    s_knots: np.ndarray
    q_knots: np.ndarray
    max_deviation_m: float
    spline: PiecewiseCubic

    def q(self, s: np.ndarray) -> np.ndarray:
        return self.spline(s)

    def dq(self, s: np.ndarray) -> np.ndarray:
        return self.spline(s, 1)

    def ddq(self, s: np.ndarray) -> np.ndarray:
        return self.spline(s, 2)

    def dddq_max(self) -> np.ndarray:
        """Per-joint max |q'''(s)|: the cubic spline's third derivative is constant on each knot interval."""
        second = self.spline(self.s_knots, 2)
        return np.max(np.abs(np.diff(second, axis=0) / np.diff(self.s_knots)[:, None]), axis=0)


def plan_line(
    kinematics: ToolKinematics, q_start: np.ndarray, X_WT_end: RigidTransform, max_deviation_m: float
) -> LinePath:
    """IK along the straight line from the tool point at ``q_start`` to ``X_WT_end``, densified until the
    spline joint path's tool point stays within ``max_deviation_m`` of the line."""
    from toppra import SplineInterpolator  # the not-a-knot cubic splines of the gross moves; only to plan

    X_WT_start = kinematics.pose(q_start)
    p_start = X_WT_start.translation()
    offset = X_WT_end.translation() - p_start
    length = float(np.linalg.norm(offset))
    if length < MIN_LINE_LENGTH_M:
        raise InfeasibleMotionError(f"a fine move must move the tool point; this line is {length * 1e3:.4f} mm long")
    direction = offset / length
    q_start_quat = X_WT_start.rotation().ToQuaternion()
    q_end_quat = X_WT_end.rotation().ToQuaternion()

    def pose_at(s: float) -> RigidTransform:
        fraction = s / length
        return RigidTransform(RotationMatrix(q_start_quat.slerp(fraction, q_end_quat)), p_start + s * direction)

    count = max(2, math.ceil(length / INITIAL_KNOT_SPACING_M) + 1)
    s_knots = np.linspace(0.0, length, count)
    q_knots = [np.asarray(q_start, dtype=float)]
    for s in s_knots[1:]:
        q_knots.append(_solve(kinematics, pose_at(s), q_knots[-1], s))
    q_knots = np.array(q_knots)

    for _ in range(MAX_BISECTIONS + 1):
        spline = SplineInterpolator(s_knots, q_knots)
        worst = _interval_deviations(spline, s_knots, p_start, direction, kinematics, CHECKS_PER_INTERVAL)
        bad = np.flatnonzero(worst > max_deviation_m)
        if bad.size == 0:
            break
        new_s = 0.5 * (s_knots[bad] + s_knots[bad + 1])
        new_q = [_solve(kinematics, pose_at(s), q_knots[k], s) for k, s in zip(bad, new_s, strict=True)]
        order = np.argsort(np.concatenate([s_knots, new_s]), kind="stable")
        s_knots = np.concatenate([s_knots, new_s])[order]
        q_knots = np.concatenate([q_knots, np.array(new_q)])[order]
    else:
        raise InfeasibleMotionError(
            f"the joint path cannot follow the line within {max_deviation_m * 1e3:g} mm even with "
            f"{len(s_knots)} IK points (worst {worst.max() * 1e3:.3f} mm; a singularity or a branch change "
            "on the way?)"
        )
    measured = _interval_deviations(spline, s_knots, p_start, direction, kinematics, MEASURES_PER_INTERVAL)
    return LinePath(
        p_start=p_start,
        direction=direction,
        length_m=length,
        s_knots=s_knots,
        q_knots=q_knots,
        max_deviation_m=float(measured.max()),
        spline=PiecewiseCubic.from_spline(spline.cspl),
    )


def _solve(kinematics: ToolKinematics, X_WT: RigidTransform, seed: np.ndarray, s: float) -> np.ndarray:
    try:
        return kinematics.solve(X_WT, seed)
    except InfeasibleMotionError as exc:
        raise InfeasibleMotionError(f"at {s * 1e3:.2f} mm along the line: {exc.reason}") from None


def _interval_deviations(
    spline,
    s_knots: np.ndarray,
    p_start: np.ndarray,
    direction: np.ndarray,
    kinematics: ToolKinematics,
    per_interval: int,
) -> np.ndarray:
    """The largest line deviation of the spline inside each knot interval."""
    fractions = np.arange(1, per_interval) / per_interval
    s = (s_knots[:-1, None] + np.diff(s_knots)[:, None] * fractions[None, :]).ravel()
    distances = _distance_from_line(kinematics.points(spline(s)), p_start, direction)
    return distances.reshape(len(s_knots) - 1, per_interval - 1).max(axis=1)


def _distance_from_line(points: np.ndarray, p_start: np.ndarray, direction: np.ndarray) -> np.ndarray:
    relative = points - p_start
    along = relative @ direction
    return np.linalg.norm(relative - along[:, None] * direction, axis=1)
