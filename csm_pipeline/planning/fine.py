"""Fine moves: a jerk-limited, rest-to-rest Ruckig profile on the line's path parameter, torque-limited.

Ruckig point-to-point in joint space would not follow the line (each joint's profile has its own shape),
so Ruckig times the one-dimensional arc length s ∈ [0, L] along the line instead (time synchronisation is
then trivial: all joints move on q(s)), and the joint trajectory is q(s(t)) through the line's spline joint
path, with q̇ = q'(s) ṡ and q̈ = q''(s) ṡ² + q'(s) s̈. The tool point therefore stays on the line at every
speed, within the line's measured deviation.

Kinematic path limits come from the joint limits through the path derivatives, maximised over the line
(``Q1 = max|q'|``, ``Q2 = max|q''|``, ``Q3 = max|q'''|`` per joint): first-order limits V = min v/Q1,
A = min a/Q1, J = min j/Q1, then one factor λ ≤ 1 shrinks them to (λV, λ²A, λ³J) so that the worst-case sums
Q2 ṡ² + Q1 |s̈| ≤ a and Q3 |ṡ|³ + 3 Q2 |ṡ s̈| + Q1 |s⃛| ≤ j hold for every joint. λ does not depend on the
speed factor, so these limits scale as (s, s², s³) and the kinematic profile's duration as 1/s.

Torque: along the line the actuator torque is affine in s̈ and in ṡ,

    τ(s; ṡ, s̈) = a(s) s̈ + b(s) ṡ² + c(s) ṡ + g(s),   a = M q',  b = M q'' + C(q, q') q',  g = gravity,

(c collects torques linear in the velocity, e.g. joint damping; zero for the shipped robots). The four
coefficient vectors are evaluated exactly from the move's ``inverse_dynamics(q, v, a)`` (the arm carrying the
part while it is held) at (ṡ, s̈) = (0, 0), (0, 1), (±1, 0) on a dense grid of s (32 points per IK knot
interval). For limits |ṡ| ≤ V, |s̈| ≤ A the worst case over that box is
``|a| A + max over ṡ ∈ [0, V] of |g + c ṡ + b ṡ²|`` per sample and joint (conservative: a profile's peak ṡ
and peak |s̈| do not coincide), and the profile stays within the torque budget (:data:`PLANNING_MARGIN` ×
``effort_fraction`` × effort limit, never scaled by speed) when that is at most the budget everywhere. If
the kinematic profile (at the velocity it actually reaches) passes, it is used unchanged, so durations scale
exactly 1/s until the torque bound binds. Otherwise the kinematic jerk limit is kept and ṡ_max is chosen
(grid, then golden-section search) to minimise the Ruckig duration, with s̈_max the largest acceleration the
torque bound allows at that ṡ_max (capped by the kinematic limits; lowering ṡ_max and s̈_max only lowers the
joint accelerations and jerks, so the joint limits still hold). Raising the speed only loosens the kinematic
limits, so durations never increase with speed. A line along which holding the arm still already needs
more than the budget is infeasible.

Lower bound: ``bound_duration_s`` is the same timing with the velocity, acceleration and jerk limits lifted:
only the torque bound, at the full torque limit (``effort_fraction`` × effort, no planning margin), limits ṡ
and s̈, and without a jerk limit the profile is a trapezoid. It is the duration the fine timing approaches as
the speed factor grows, depends on the line and the torque model only (not on the speed), and is no true
time-optimal bound (the box is conservative). Every limit, torque included, is verified by sampling at the
control rate (see :mod:`csm_pipeline.planning.plan`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from ruckig import InputParameter, Result, Ruckig, RuckigError, Trajectory

from csm_pipeline.errors import InfeasibleMotionError
from csm_pipeline.planning.dynamics import InverseDynamics
from csm_pipeline.planning.limits import ScaledLimits
from csm_pipeline.planning.line import LinePath

# Plan against this fraction of each limit; verification is against the full limit.
PLANNING_MARGIN = 0.99
_SAMPLES_PER_INTERVAL = 32
_TINY = 1e-12
# The ṡ_max search: a geometric grid over (1e-4, 1] × the largest usable ṡ_max, then golden-section search
# between the best grid point's neighbours.
_SEARCH_GRID = 49
_SEARCH_SPAN = 1e-4
_GOLDEN_ITERATIONS = 60
_BISECTIONS = 60
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


@dataclass(frozen=True)
class PathLimits:
    """Limits on the arc-length parameter: ṡ (m/s), s̈ (m/s²), s⃛ (m/s³)."""

    velocity: float
    acceleration: float
    jerk: float


@dataclass(frozen=True)
class PathTorque:
    """τ(s; ṡ, s̈) = a s̈ + b ṡ² + c ṡ + g along the line: one row per sampled s, one column per joint."""

    s: np.ndarray
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    g: np.ndarray

    @classmethod
    def sample(cls, line: LinePath, inverse_dynamics: InverseDynamics, s: np.ndarray) -> PathTorque:
        """The coefficients at ``s``, from ``inverse_dynamics(q, q' ṡ, q'' ṡ² + q' s̈)`` at four (ṡ, s̈)."""
        q, dq, ddq = line.q(s), line.dq(s), line.ddq(s)
        zero = np.zeros(q.shape[1])
        g = np.array([inverse_dynamics(qk, zero, zero) for qk in q])
        unit_acc = np.array([inverse_dynamics(qk, zero, d1) for qk, d1 in zip(q, dq, strict=True)])
        forward = np.array([inverse_dynamics(qk, d1, d2) for qk, d1, d2 in zip(q, dq, ddq, strict=True)])
        backward = np.array([inverse_dynamics(qk, -d1, d2) for qk, d1, d2 in zip(q, dq, ddq, strict=True)])
        return cls(s=s, a=unit_acc - g, b=0.5 * (forward + backward) - g, c=0.5 * (forward - backward), g=g)

    def at_speed(self, velocity: float) -> np.ndarray:
        """max over ṡ ∈ [0, velocity] of |g + c ṡ + b ṡ²| (the ends and the parabola's vertex)."""
        v = float(velocity)
        worst = np.maximum(np.abs(self.g), np.abs(self.g + self.c * v + self.b * v * v))
        with np.errstate(divide="ignore", invalid="ignore"):
            vertex = np.where(np.abs(self.b) > 0.0, -self.c / (2.0 * self.b), 0.0)
        inside = (vertex > 0.0) & (vertex < v)
        if inside.any():
            at_vertex = np.abs(self.g + self.c * vertex + self.b * vertex * vertex)
            worst = np.where(inside, np.maximum(worst, at_vertex), worst)
        return worst

    def box_peak(self, velocity: float, acceleration: float) -> np.ndarray:
        """The largest |τ| anywhere with |ṡ| ≤ velocity and |s̈| ≤ acceleration, per sample and joint."""
        return np.abs(self.a) * acceleration + self.at_speed(velocity)

    def max_acceleration(self, velocity: float, budget: np.ndarray) -> float:
        """The largest s̈ limit keeping the box within ``budget`` at this ṡ limit (≤ 0: none)."""
        slack = budget - self.at_speed(velocity)
        if (slack <= 0.0).any():
            return 0.0
        scale = np.abs(self.a)
        ratios = np.divide(slack, scale, out=np.full_like(slack, np.inf), where=scale > 0.0)
        return float(ratios.min())

    def max_velocity(self, budget: np.ndarray, upper: float) -> float:
        """The largest ṡ limit ≤ ``upper`` at which the velocity and gravity terms alone stay below ``budget``."""
        if (self.at_speed(upper) < budget).all():
            return float(upper)
        lo, hi = 0.0, float(upper)
        for _ in range(_BISECTIONS):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if (self.at_speed(mid) < budget).all() else (lo, mid)
        return lo


@dataclass(frozen=True)
class JerkProfile:
    """s(t) of a Ruckig profile, copied out of Ruckig: phase k starts at ``t_start[k]`` with position, velocity
    and acceleration ``p[k], v[k], a[k]`` and holds jerk ``j[k]`` (piecewise cubic in t). Keeping plain arrays
    lets plans outlive the Ruckig objects and evaluates many times at once."""

    t_start: np.ndarray
    p: np.ndarray
    v: np.ndarray
    a: np.ndarray
    j: np.ndarray
    duration_s: float

    @classmethod
    def from_ruckig(cls, trajectory: Trajectory) -> JerkProfile:
        phases = [section[0] for section in trajectory.profiles]
        if any(phase.brake.duration > 0.0 for phase in phases):
            raise InfeasibleMotionError("Ruckig needed a brake phase, which a rest-to-rest move never should")
        durations = np.concatenate([np.asarray(phase.t, dtype=float) for phase in phases])

        def column(name: str) -> np.ndarray:
            return np.concatenate([np.asarray(getattr(phase, name), dtype=float)[:-1] for phase in phases])

        return cls(
            t_start=np.concatenate([[0.0], np.cumsum(durations)[:-1]]),
            p=column("p"),
            v=column("v"),
            a=column("a"),
            j=np.concatenate([np.asarray(phase.j, dtype=float) for phase in phases]),
            duration_s=float(trajectory.duration),
        )

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """s, ṡ, s̈ at local times t (clamped to [0, duration])."""
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration_s)
        k = np.clip(np.searchsorted(self.t_start, t, side="right") - 1, 0, self.t_start.size - 1)
        dt = t - self.t_start[k]
        p, v, a, j = self.p[k], self.v[k], self.a[k], self.j[k]
        return (p + dt * (v + dt * (a / 2 + dt * j / 6)), v + dt * (a + dt * j / 2), a + dt * j)

    def peak_speed(self) -> float:
        """The largest |ṡ|: at phase ends, or inside a phase where s̈ crosses zero."""
        ends = np.r_[self.t_start[1:], self.duration_s]
        candidates = [self.t_start, ends]
        with np.errstate(divide="ignore", invalid="ignore"):
            crossing = self.t_start - self.a / self.j
        inside = (self.j != 0.0) & (crossing > self.t_start) & (crossing < ends)
        candidates.append(crossing[inside])
        return float(np.max(np.abs(self.at(np.concatenate(candidates))[1])))


@dataclass(frozen=True)
class FineTrajectory:
    """q(t), q̇(t), q̈(t) for t ∈ [0, duration_s] (local time), vectorised over t.

    ``path_limits`` are the limits Ruckig was given; ``kinematic_limits`` those the joint limits alone allow
    (equal unless the torque bound binds); ``bound_duration_s`` is the torque-limited duration (module
    docstring)."""

    line: LinePath
    path_limits: PathLimits
    kinematic_limits: PathLimits
    profile: JerkProfile
    duration_s: float
    bound_duration_s: float

    @property
    def torque_limited(self) -> bool:
        return self.path_limits != self.kinematic_limits

    def path_state(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """s, ṡ, s̈ at each local time."""
        return self.profile.at(t)

    def q(self, t: np.ndarray) -> np.ndarray:
        s, _, _ = self.path_state(np.atleast_1d(t))
        return self.line.q(np.clip(s, 0.0, self.line.length_m))

    def qd(self, t: np.ndarray) -> np.ndarray:
        s, sd, _ = self.path_state(np.atleast_1d(t))
        return self.line.dq(np.clip(s, 0.0, self.line.length_m)) * sd[:, None]

    def qdd(self, t: np.ndarray) -> np.ndarray:
        s, sd, sdd = self.path_state(np.atleast_1d(t))
        s = np.clip(s, 0.0, self.line.length_m)
        return self.line.ddq(s) * (sd**2)[:, None] + self.line.dq(s) * sdd[:, None]


def dense_s(line: LinePath) -> np.ndarray:
    """The path parameters the limits are evaluated at: :data:`_SAMPLES_PER_INTERVAL` per knot interval."""
    fractions = np.arange(_SAMPLES_PER_INTERVAL + 1) / _SAMPLES_PER_INTERVAL
    return np.unique((line.s_knots[:-1, None] + np.diff(line.s_knots)[:, None] * fractions[None, :]).ravel())


def path_limits(line: LinePath, limits: ScaledLimits, tool_speed_m_s: float | None = None) -> PathLimits:
    """The largest ṡ, s̈, s⃛ limits that keep every joint within its velocity, acceleration and jerk limits,
    and ṡ within ``tool_speed_m_s`` (the move's tool speed cap at this speed factor; None: none)."""
    s = dense_s(line)
    q1 = np.abs(line.dq(s)).max(axis=0)
    q2 = np.abs(line.ddq(s)).max(axis=0)
    q3 = line.dddq_max()
    v = PLANNING_MARGIN * limits.velocity
    a = PLANNING_MARGIN * limits.acceleration
    j = PLANNING_MARGIN * limits.jerk
    moving = q1 > _TINY
    velocity = float(np.min(v[moving] / q1[moving]))
    if tool_speed_m_s is not None:
        velocity = min(velocity, PLANNING_MARGIN * tool_speed_m_s)
    acceleration = float(np.min(a[moving] / q1[moving]))
    jerk = float(np.min(j[moving] / q1[moving]))
    acc_need = (q2 * velocity**2 + q1 * acceleration)[moving]
    jerk_need = (q3 * velocity**3 + 3.0 * q2 * velocity * acceleration + q1 * jerk)[moving]
    shrink = min(1.0, float(np.min(np.sqrt(a[moving] / acc_need))), float(np.min(np.cbrt(j[moving] / jerk_need))))
    return PathLimits(velocity=shrink * velocity, acceleration=shrink**2 * acceleration, jerk=shrink**3 * jerk)


def time_fine_move(
    line: LinePath,
    limits: ScaledLimits,
    inverse_dynamics: InverseDynamics,
    joint_names: tuple[str, ...],
    tool_speed_m_s: float | None = None,
) -> FineTrajectory:
    """Rest-to-rest, jerk-limited profile of s from 0 to the line's length (Ruckig), time-optimal under the
    kinematic path limits (the tool speed cap included) and the torque bound (module docstring)."""
    length = line.length_m
    kinematic = path_limits(line, limits, tool_speed_m_s)
    torque = PathTorque.sample(line, inverse_dynamics, dense_s(line))
    budget = PLANNING_MARGIN * limits.effort
    _check_static(torque, budget, limits, joint_names)
    bounds = kinematic
    profile = _ruckig(length, kinematic)
    reached = min(kinematic.velocity, profile.peak_speed())
    if (torque.box_peak(reached, kinematic.acceleration) > budget).any():
        bounds = _torque_limited(length, kinematic, torque, budget)
        profile = _ruckig(length, bounds)
    return FineTrajectory(
        line=line,
        path_limits=bounds,
        kinematic_limits=kinematic,
        profile=profile,
        duration_s=profile.duration_s,
        bound_duration_s=_bound_duration(length, torque, limits.effort),
    )


def _check_static(torque: PathTorque, budget: np.ndarray, limits: ScaledLimits, joint_names: tuple[str, ...]) -> None:
    ratio = np.abs(torque.g) / budget
    sample, joint = np.unravel_index(np.argmax(ratio), ratio.shape)
    if ratio[sample, joint] >= 1.0:
        raise InfeasibleMotionError(
            f"no torque-feasible timing along the line: holding the arm still {torque.s[sample] * 1e3:.2f} mm "
            f"along it needs {abs(torque.g[sample, joint]):.4g} on {joint_names[joint]}, beyond "
            f"{PLANNING_MARGIN:g} of its torque limit {limits.effort[joint]:.4g} (effort_fraction "
            f"{limits.effort_fraction:g} of the actuator's)"
        )


def _torque_limited(length: float, kinematic: PathLimits, torque: PathTorque, budget: np.ndarray) -> PathLimits:
    """The jerk limit kept, ṡ_max minimising the Ruckig duration, s̈_max the most the torque bound allows."""

    def acceleration(velocity: float) -> float:
        return min(kinematic.acceleration, torque.max_acceleration(velocity, budget))

    def duration(velocity: float) -> float:
        a = acceleration(velocity)
        if a <= 0.0:
            return math.inf
        return _ruckig(length, PathLimits(velocity, a, kinematic.jerk)).duration_s

    velocity = _minimise(duration, torque.max_velocity(budget, kinematic.velocity))
    return PathLimits(velocity=velocity, acceleration=acceleration(velocity), jerk=kinematic.jerk)


def _bound_duration(length: float, torque: PathTorque, effort: np.ndarray) -> float:
    """The trapezoidal (unlimited-jerk) time-optimal duration under the torque bound alone at full effort."""

    def duration(velocity: float) -> float:
        a = torque.max_acceleration(velocity, effort)
        if a <= 0.0 or velocity <= 0.0:
            return math.inf
        if velocity * velocity <= length * a:
            return length / velocity + velocity / a
        return 2.0 * math.sqrt(length / a)

    # No velocity above sqrt(L · s̈_max(0)) can be reached on the line, so none beyond it helps.
    reachable = math.sqrt(length * torque.max_acceleration(0.0, effort))
    return duration(_minimise(duration, torque.max_velocity(effort, reachable)))


def _minimise(duration: Callable[[float], float], upper: float) -> float:
    """The ṡ_max in (0, upper] with the shortest ``duration``: a geometric grid, then golden-section search
    between the best grid point's neighbours."""
    grid = upper * np.geomspace(_SEARCH_SPAN, 1.0, _SEARCH_GRID)
    values = [duration(float(v)) for v in grid]
    k = int(np.argmin(values))
    best, best_value = float(grid[k]), values[k]
    lo, hi = float(grid[max(k - 1, 0)]), float(grid[min(k + 1, len(grid) - 1)])
    x1, x2 = hi - _GOLDEN * (hi - lo), lo + _GOLDEN * (hi - lo)
    f1, f2 = duration(x1), duration(x2)
    for _ in range(_GOLDEN_ITERATIONS):
        if f1 <= f2:
            hi, x2, f2 = x2, x1, f1
            x1 = hi - _GOLDEN * (hi - lo)
            f1 = duration(x1)
        else:
            lo, x1, f1 = x1, x2, f2
            x2 = lo + _GOLDEN * (hi - lo)
            f2 = duration(x2)
    for x, f in ((x1, f1), (x2, f2)):
        if f < best_value:
            best, best_value = x, f
    if not math.isfinite(best_value):
        raise InfeasibleMotionError(
            "no torque-feasible timing along the line: the torque limit leaves no margin for acceleration"
        )
    return best


def _ruckig(length: float, bounds: PathLimits) -> JerkProfile:
    request = InputParameter(1)
    request.current_position = [0.0]
    request.current_velocity = [0.0]
    request.current_acceleration = [0.0]
    request.target_position = [length]
    request.target_velocity = [0.0]
    request.target_acceleration = [0.0]
    request.max_velocity = [bounds.velocity]
    request.max_acceleration = [bounds.acceleration]
    request.max_jerk = [bounds.jerk]
    profile = Trajectory(1)
    try:
        result = Ruckig(1).calculate(request, profile)
    except RuckigError as exc:
        raise InfeasibleMotionError(f"Ruckig rejected the {length * 1e3:.1f} mm line: {str(exc).strip()}") from None
    if result not in (Result.Working, Result.Finished):
        raise InfeasibleMotionError(
            f"Ruckig found no profile along the {length * 1e3:.1f} mm line ({result.name}; path limits "
            f"ds/dt {bounds.velocity:.4g} m/s, d2s/dt2 {bounds.acceleration:.4g} m/s^2, "
            f"d3s/dt3 {bounds.jerk:.4g} m/s^3)"
        )
    return JerkProfile.from_ruckig(profile)
