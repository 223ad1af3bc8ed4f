"""A timed task: contiguous segments (gross and fine moves) and events (grasp, release, dwell), verified.

Times are plan times in seconds from the start of the task. Each segment is rest to rest, so it joins its
neighbours with equal q and q̇ = 0; events hold the arm still. :meth:`Plan.verify` samples every segment
at the control rate and raises :class:`~csm_pipeline.errors.LimitViolationError` on the first sample outside
the position, velocity, acceleration or torque limits (gross and fine moves alike, torques from the
segment's ``inverse_dynamics``), beyond a relative numerical tolerance of 1e-6;
:class:`~csm_pipeline.errors.DiscontinuityError` if segments do not join.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from csm_pipeline.errors import DiscontinuityError, LimitViolationError
from csm_pipeline.planning.dynamics import InverseDynamics
from csm_pipeline.planning.fine import FineTrajectory
from csm_pipeline.planning.gross import GrossTrajectory
from csm_pipeline.planning.limits import ScaledLimits

CONTROL_RATE_HZ = 1000.0
OUTPUT_RATE_HZ = 100.0
RELATIVE_TOLERANCE = 1e-6
JOIN_POSITION_TOLERANCE = 1e-9
JOIN_VELOCITY_TOLERANCE = 1e-9
JOIN_TIME_TOLERANCE_S = 1e-9


@dataclass(frozen=True)
class ReachedTarget:
    """Where a move ends: joint values and the tool-point pose they give (forward kinematics)."""

    q: np.ndarray
    X_WT: RigidTransform

    def to_dict(self) -> dict:
        return {
            "q": self.q.tolist(),
            "p_WT": self.X_WT.translation().tolist(),
            "rpy_deg": np.degrees(RollPitchYaw(self.X_WT.rotation()).vector()).tolist(),
        }


@dataclass(frozen=True)
class Segment:
    """One move, timed. ``q``, ``qd``, ``qdd`` take plan times (arrays) and return one row per time.

    ``inverse_dynamics`` is the torque model the move was planned with (the arm carrying the part while it
    is held, ``holding_part``).
    """

    kind: ClassVar[str]
    method: ClassVar[str]

    step_index: int
    name: str
    t_start_s: float
    duration_s: float
    target: ReachedTarget
    tolerance_mm: float
    limits: ScaledLimits
    holding_part: bool
    inverse_dynamics: InverseDynamics
    trajectory: GrossTrajectory | FineTrajectory

    @property
    def t_end_s(self) -> float:
        return self.t_start_s + self.duration_s

    def q(self, t: np.ndarray) -> np.ndarray:
        return self.trajectory.q(np.atleast_1d(t) - self.t_start_s)

    def qd(self, t: np.ndarray) -> np.ndarray:
        return self.trajectory.qd(np.atleast_1d(t) - self.t_start_s)

    def qdd(self, t: np.ndarray) -> np.ndarray:
        return self.trajectory.qdd(np.atleast_1d(t) - self.t_start_s)

    def sample_times(self, rate_hz: float) -> np.ndarray:
        """Plan times at ``rate_hz`` from the start, plus the end time."""
        local = np.arange(0.0, self.duration_s, 1.0 / rate_hz)
        return self.t_start_s + np.append(local, self.duration_s)

    def torques(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        return np.array([self.inverse_dynamics(*sample) for sample in zip(q, qd, qdd, strict=True)])


@dataclass(frozen=True)
class GrossSegment(Segment):
    """A TOPP-RA move; ``bound_duration_s`` is its torque-limited time-optimal duration (the lower bound)."""

    kind: ClassVar[str] = "gross"
    method: ClassVar[str] = "toppra"

    bound_duration_s: float


@dataclass(frozen=True)
class FineSegment(Segment):
    """A Ruckig move along a straight tool-point line, torque-limited (:mod:`csm_pipeline.planning.fine`).

    ``bound_duration_s`` is its torque-limited duration: the same path-parameter timing with only the torque
    bound at the full limit (no velocity, acceleration or jerk limits), which it approaches at high speed;
    ``line_deviation_mm`` is the joint path's measured largest distance of the tool point from the line."""

    kind: ClassVar[str] = "fine"
    method: ClassVar[str] = "ruckig"

    bound_duration_s: float
    line_deviation_mm: float


@dataclass(frozen=True)
class Event:
    """A step that does not move the arm: ``grasp`` (carry the part from here), ``release`` or ``dwell``."""

    step_index: int
    kind: str
    name: str
    t_start_s: float
    duration_s: float
    q: np.ndarray

    @property
    def t_end_s(self) -> float:
        return self.t_start_s + self.duration_s

    def to_dict(self) -> dict:
        return {
            "step": self.step_index,
            "kind": self.kind,
            "name": self.name,
            "t_start_s": self.t_start_s,
            "duration_s": self.duration_s,
        }


@dataclass(frozen=True)
class SegmentPeaks:
    """The largest |value| / limit over a segment's samples, and the joint where it occurs."""

    step_index: int
    velocity: tuple[float, str]
    acceleration: tuple[float, str]
    torque: tuple[float, str]

    def to_dict(self) -> dict:
        return {
            quantity: {"ratio": ratio, "joint": joint}
            for quantity, (ratio, joint) in (
                ("velocity", self.velocity),
                ("acceleration", self.acceleration),
                ("torque", self.torque),
            )
        }


@dataclass(frozen=True)
class Plan:
    """The timed task. ``segments`` and ``events`` are each in time order; together they tile
    [0, motion_time_s] without gaps."""

    task: str
    source: str
    robot: str
    joint_names: tuple[str, ...]
    speed: float  # the gross moves' speed factor
    fine_speed: float  # the fine moves' speed factor
    limits: ScaledLimits  # the gross moves' limits (each segment holds its own)
    q_start: np.ndarray
    segments: tuple[Segment, ...]
    events: tuple[Event, ...]

    @property
    def items(self) -> tuple[Segment | Event, ...]:
        return tuple(sorted((*self.segments, *self.events), key=lambda item: (item.t_start_s, item.step_index)))

    @property
    def motion_time_s(self) -> float:
        items = self.items
        return items[-1].t_end_s if items else 0.0

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, q̇, q̈ at plan times ``t`` (held still during events, before the start and after the end)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        n = len(self.joint_names)
        q = np.tile(self.q_start, (len(t), 1))
        qd = np.zeros((len(t), n))
        qdd = np.zeros((len(t), n))
        for item in self.items:
            inside = t >= item.t_start_s
            if not inside.any():
                continue
            if isinstance(item, Event):
                q[inside] = item.q
                qd[inside] = 0.0
                qdd[inside] = 0.0
                continue
            during = inside & (t <= item.t_end_s)
            after = t > item.t_end_s
            if during.any():
                q[during], qd[during], qdd[during] = item.q(t[during]), item.qd(t[during]), item.qdd(t[during])
            q[after] = item.target.q
            qd[after] = 0.0
            qdd[after] = 0.0
        return q, qd, qdd

    def verify(self, rate_hz: float = CONTROL_RATE_HZ) -> tuple[SegmentPeaks, ...]:
        """Check joins and every sample at ``rate_hz``; return each segment's peak ratios to its limits."""
        self._verify_joins()
        return tuple(self._verify_segment(segment, rate_hz) for segment in self.segments)

    def _verify_joins(self) -> None:
        clock = 0.0
        q_end = self.q_start
        for item in self.items:
            if abs(item.t_start_s - clock) > JOIN_TIME_TOLERANCE_S:
                raise DiscontinuityError(
                    self.source, item.step_index, "start time", "the plan", clock, item.t_start_s - clock
                )
            if isinstance(item, Segment):
                q0, qd0 = item.q(item.t_start_s)[0], item.qd(item.t_start_s)[0]
                self._check_jump(item, "position", q0 - q_end, JOIN_POSITION_TOLERANCE)
                self._check_jump(item, "velocity", qd0, JOIN_VELOCITY_TOLERANCE)
                self._check_jump(item, "velocity at the end", item.qd(item.t_end_s)[0], JOIN_VELOCITY_TOLERANCE)
                q_end = item.q(item.t_end_s)[0]
            else:
                self._check_jump(item, "position", item.q - q_end, JOIN_POSITION_TOLERANCE)
            clock = item.t_end_s

    def _check_jump(self, item: Segment | Event, quantity: str, jump: np.ndarray, tolerance: float) -> None:
        k = int(np.argmax(np.abs(jump)))
        if abs(jump[k]) > tolerance:
            raise DiscontinuityError(
                self.source, item.step_index, quantity, self.joint_names[k], item.t_start_s, float(jump[k])
            )

    def _verify_segment(self, segment: Segment, rate_hz: float) -> SegmentPeaks:
        t = segment.sample_times(rate_hz)
        q, qd, qdd = segment.q(t), segment.qd(t), segment.qdd(t)
        tau = segment.torques(q, qd, qdd)
        lim = segment.limits
        span = lim.position_upper - lim.position_lower
        checks = [
            ("position", q, lim.position_lower - RELATIVE_TOLERANCE * span, lim.position_lower, -1.0),
            ("position", q, lim.position_upper + RELATIVE_TOLERANCE * span, lim.position_upper, 1.0),
            ("velocity", np.abs(qd), lim.velocity * (1 + RELATIVE_TOLERANCE), lim.velocity, 1.0),
            ("acceleration", np.abs(qdd), lim.acceleration * (1 + RELATIVE_TOLERANCE), lim.acceleration, 1.0),
            ("torque", np.abs(tau), lim.effort * (1 + RELATIVE_TOLERANCE), lim.effort, 1.0),
        ]
        for quantity, values, allowed, limit, sign in checks:
            outside = sign * (values - allowed) > 0
            if outside.any():
                sample, joint = np.argwhere(outside)[0]
                raise LimitViolationError(
                    self.source,
                    segment.step_index,
                    quantity,
                    self.joint_names[joint],
                    float(t[sample]),
                    float(values[sample, joint]),
                    float(limit[joint]),
                )
        return SegmentPeaks(
            step_index=segment.step_index,
            velocity=self._peak(np.abs(qd) / lim.velocity),
            acceleration=self._peak(np.abs(qdd) / lim.acceleration),
            torque=self._peak(np.abs(tau) / lim.effort),
        )

    def _peak(self, ratios: np.ndarray) -> tuple[float, str]:
        sample, joint = np.unravel_index(np.argmax(ratios), ratios.shape)
        return float(ratios[sample, joint]), self.joint_names[joint]

    def to_dict(self, rate_hz: float = OUTPUT_RATE_HZ) -> dict:
        """JSON-ready: per segment its timing, the scaled limits used, its verified peak ratios to the limits
        (at the control rate) and q sampled at ``rate_hz`` (plan times)."""
        segments = []
        for segment, peaks in zip(self.segments, self.verify(), strict=True):
            t = segment.sample_times(rate_hz)
            entry = {
                "step": segment.step_index,
                "name": segment.name,
                "kind": segment.kind,
                "method": segment.method,
                "t_start_s": segment.t_start_s,
                "duration_s": segment.duration_s,
                "bound_duration_s": segment.bound_duration_s,
            }
            if isinstance(segment, FineSegment):
                entry["line_deviation_mm"] = segment.line_deviation_mm
            entry |= {
                "holding_part": segment.holding_part,
                "tolerance_mm": segment.tolerance_mm,
                "target": segment.target.to_dict(),
                "limits": segment.limits.to_dict(),
                "peaks": peaks.to_dict(),
                "samples": {"t_s": t.tolist(), "q": segment.q(t).tolist()},
            }
            segments.append(entry)
        return {
            "task": self.task,
            "robot": self.robot,
            "speed": self.speed,
            "gross_speed": self.speed,
            "fine_speed": self.fine_speed,
            "motion_time_s": self.motion_time_s,
            "joint_names": list(self.joint_names),
            "segments": segments,
            "events": [event.to_dict() for event in self.events],
        }
