"""One joint's servo on a flexible drive, as a sampled linear loop (numpy): stability, margins, ``max``.

The plant is the realistic world's drive, linearised (Coulomb friction left out, viscous kept): the
two-mass model with the current loop,

    θ̇_m = ω_m,  J_m ω̇_m = τ_m − K (θ_m − q) − D (ω_m − ω_l) − b ω_m,
    q̇ = ω_l,    J_l ω̇_l = K (θ_m − q) + D (ω_m − ω_l),      τ̇_m = ω_c (u − τ_m),

with u held over each control period T (exact zero-order-hold discretisation). The controller runs the
shared servo rule (:mod:`~csm_pipeline.execution.servo`) on the motor encoder, with the world's sensing
and timing: the velocity is the filtered backward difference of the measured motor position
(v̂_k = α v̂_{k−1} + (1 − α)(θ_k − θ_{k−1})/T), and the torque computed at tick k is applied from tick
k + 1. State of the loop: [θ_m, ω_m, q, ω_l, τ_m, ∫e, u_{k−1}, θ_{k−1}, v̂_{k−1}].

* :func:`loop_radius`: spectral radius of that loop for a bandwidth and a gain multiplier (< 1: stable);
* :func:`gain_margin`: the factor by which the gains can grow before the loop goes unstable;
* :func:`max_bandwidth`: ``max``, per joint: the highest bandwidth at which the sampled loop keeps a 3 dB gain
  margin (gains × √2) at the joint's smallest and largest link inertia. A model term is feedforward and leaves
  the loop as it is; the Stanford scheme's gain schedule (``scheduled``) scales the gains by J_ii(θ) / J_ii(home),
  so at each link inertia its gains are the rule's at that inertia (link plus rotor) instead of at home.

The classic rule for a servo on a flexible joint (closed-loop natural frequency at most half the lowest
locked-motor resonance) is not used: it ignores that the encoder sits on the motor, so the transmission mode
is inside a colocated loop, and on the shipped robots it is too cautious — the assembly task at 1.5 × that
bandwidth runs faster and tracks better. The loop's own stability limit is what bounds a PD here: at 1.5 ×
the 3 dB bandwidth every joint's loop is unstable.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from csm_pipeline.errors import ConfigError
from csm_pipeline.execution.servo import GAIN_MARGIN, INTEGRAL_RATIO, gain_margin_of

MAX_MARGIN = 2.0**0.5  # 3 dB
MAX_RULE = (
    "per joint: the highest bandwidth at which the controller's sampled two-mass loop (motor encoder, "
    "filtered-difference velocity, one period of delay, current loop, linear friction, its gain schedule) keeps "
    "a 3 dB gain margin at the joint's smallest and largest link inertia over the task on the nominal model"
)


@dataclass(frozen=True)
class JointDrive:
    """One joint's linear drive model (SI at the joint: kg·m², N·m/rad, N·m·s/rad, rad/s)."""

    motor_inertia: float
    link_inertia: float
    stiffness: float
    damping: float
    viscous_friction: float
    current_corner_rad_s: float

    def gain_inertia(self, nominal_inertia: float, scheduled: bool) -> float:
        """The inertia the gain rule is applied at: the home one, or (scheduled) this variant's link plus rotor."""
        return self.link_inertia + self.motor_inertia if scheduled else nominal_inertia


def datasheet_drives(drive, link_inertia_min: np.ndarray, link_inertia_max: np.ndarray) -> list[list[JointDrive]]:
    """Per joint, its linear drive model at its smallest and its largest link inertia, with the datasheet's
    ``drive`` (:class:`~csm_pipeline.robots.drive.DriveParameters`)."""
    return [
        [
            JointDrive(
                float(drive.motor_inertia[i]),
                float(J),
                float(drive.stiffness[i]),
                float(drive.damping[i]),
                float(drive.viscous_friction[i]),
                float(2.0 * np.pi * drive.current_loop_bandwidth_hz[i]),
            )
            for J in (link_inertia_min[i], link_inertia_max[i])
        ]
        for i in range(len(link_inertia_min))
    ]


def _expm(matrix: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a Taylor series (small matrices)."""
    norm = np.linalg.norm(matrix, ord=np.inf)
    squarings = max(0, int(np.ceil(np.log2(norm))) + 1) if norm > 0.5 else 0
    scaled = matrix / 2.0**squarings
    result = np.eye(matrix.shape[0])
    term = np.eye(matrix.shape[0])
    for k in range(1, 20):
        term = term @ scaled / k
        result = result + term
    for _ in range(squarings):
        result = result @ result
    return result


@lru_cache(maxsize=256)
def _plant(joint: JointDrive, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretisation (A, B) of the continuous plant, state [θ_m, ω_m, q, ω_l, τ_m]."""
    Jm, Jl, K, D, b, wc = (
        joint.motor_inertia,
        joint.link_inertia,
        joint.stiffness,
        joint.damping,
        joint.viscous_friction,
        joint.current_corner_rad_s,
    )
    A = np.array(
        [
            [0.0, 1.0, 0.0, 0.0, 0.0],
            [-K / Jm, -(D + b) / Jm, K / Jm, D / Jm, 1.0 / Jm],
            [0.0, 0.0, 0.0, 1.0, 0.0],
            [K / Jl, D / Jl, -K / Jl, -D / Jl, 0.0],
            [0.0, 0.0, 0.0, 0.0, -wc],
        ]
    )
    B = np.array([0.0, 0.0, 0.0, 0.0, wc])
    augmented = np.zeros((6, 6))
    augmented[:5, :5] = A * period_s
    augmented[:5, 5] = B * period_s
    exponential = _expm(augmented)
    return exponential[:5, :5], exponential[:5, 5]


def loop_matrix(
    bandwidth_rad_s: float,
    damping: float,
    nominal_inertia: float,
    joint: JointDrive,
    period_s: float,
    alpha: float,
    gain: float = 1.0,
) -> np.ndarray:
    """The loop's one-period transition matrix (9 × 9), gains from the rule at ``nominal_inertia`` × ``gain``."""
    w, T = bandwidth_rad_s, period_s
    kp = gain * nominal_inertia * w**2
    kd = gain * nominal_inertia * 2.0 * damping * w
    ki = kp * w / INTEGRAL_RATIO
    Ad, Bd = _plant(joint, T)
    M = np.zeros((9, 9))
    for column in range(9):
        s = np.zeros(9)
        s[column] = 1.0
        c, integral, u_previous, theta_previous, v_previous = s[:5], s[5], s[6], s[7], s[8]
        theta = c[0]
        error = -theta  # setpoint 0
        v_hat = alpha * v_previous + (1.0 - alpha) * (theta - theta_previous) / T
        integral_next = integral + T * error
        u = kp * error - kd * v_hat + ki * integral_next
        M[:5, column] = Ad @ c + Bd * u_previous
        M[5:, column] = (integral_next, u, theta, v_hat)
    return M


def loop_radius(bandwidth_rad_s, damping, nominal_inertia, joint, period_s, alpha, gain=1.0) -> float:
    matrix = loop_matrix(bandwidth_rad_s, damping, nominal_inertia, joint, period_s, alpha, gain)
    return float(np.max(np.abs(np.linalg.eigvals(matrix))))


def gain_margin(
    bandwidth_rad_s, damping, nominal_inertia, joints: list[JointDrive], period_s, alpha, scheduled: bool = False
) -> float:
    """Smallest over ``joints`` (the same joint at several link inertias) of the factor g at which the loop
    turns unstable (inf if none below 1e4; 0 if it is unstable as it is)."""
    return gain_margin_of(
        lambda g: all(
            loop_radius(bandwidth_rad_s, damping, j.gain_inertia(nominal_inertia, scheduled), j, period_s, alpha, g)
            < 1.0
            for j in joints
        )
    )


def sampled_limit(
    damping,
    nominal_inertia,
    joints: list[JointDrive],
    period_s,
    alpha,
    margin: float = GAIN_MARGIN,
    scheduled: bool = False,
) -> float:
    """Highest bandwidth (rad/s) at which every one of ``joints`` keeps the gain margin ``margin``."""

    def stable(w):
        return all(
            loop_radius(w, damping, j.gain_inertia(nominal_inertia, scheduled), j, period_s, alpha, margin) < 1.0
            for j in joints
        )

    low, high = 0.0, 1.0
    while stable(high):
        low, high = high, high * 2.0
        if high > 1e6:
            return low  # stable beyond any bandwidth of interest: capped
    for _ in range(50):
        middle = 0.5 * (low + high)
        low, high = (middle, high) if stable(middle) else (low, middle)
    return low


def max_bandwidth(
    damping: float,
    nominal_inertia: np.ndarray,
    joints: list[list[JointDrive]],
    period_s: float,
    alpha: float,
    scheduled: bool = False,
) -> np.ndarray:
    """Per joint (rad/s): :func:`sampled_limit` with the margin ``MAX_MARGIN``."""
    out = np.array(
        [
            sampled_limit(damping, float(nominal_inertia[i]), variants, period_s, alpha, MAX_MARGIN, scheduled)
            for i, variants in enumerate(joints)
        ]
    )
    if np.any(out <= 0.0):
        k = int(np.flatnonzero(out <= 0.0)[0])
        raise ConfigError(
            "servo",
            f"max (joint {k})",
            0.0,
            "no bandwidth keeps this joint's sampled loop stable with a 3 dB margin: check its drive "
            "section (motor inertia, stiffness, damping) against the control period",
        )
    return out
