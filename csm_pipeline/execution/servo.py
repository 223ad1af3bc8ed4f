"""The one servo gain rule every controller shares, and the highest stable bandwidth of a period.

Per joint i, with the diagonal inertia J_ii at a nominal pose (the robot's home), bandwidth ω (rad/s) and
damping ζ, the servo is a PID on the joint error e = θ_d − θ:

    τ_servo,i = K_p,i e_i + K_d,i ė_i + K_i,i ∫e_i dt,
    K_p = J_ii ω²,  K_d = 2 ζ J_ii ω,  K_i = K_p ω / INTEGRAL_RATIO.

With τ_servo alone on a joint of inertia J_ii this places the PD poles at ω with damping ζ; the integral
corner sits a decade below (INTEGRAL_RATIO = 10) so it removes steady errors without reshaping the loop.
The integral term is clamped to ±INTEGRAL_LIMIT_FRACTION of the effort limit (anti-windup).

:func:`max_stable_bandwidth` is the highest ω for which the sampled loop (zero-order hold at the control
period T, per joint, at the smallest diagonal inertia the joint has over the workspace) keeps every pole
inside the unit circle with the gains doubled — a 6 dB gain margin in this decoupled per-joint model (the
coupled arm, with off-diagonal inertia, has somewhat less). It is the fair best case of a model-free
independent-joint servo at that period.

:class:`BandwidthChoice` is the servo bandwidth a run asks for: rad/s (one for every joint, or one per joint),
or a fraction of ``max``, each controller's own highest bandwidth with the stated margin (a cell runs its servo
as stiff as its drives allow).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from csm_pipeline.errors import ConfigError

# The paper's low-gain servo (Raibert & Horn 1978): csm-1978's design, and what --bandwidth 20 compares at.
PAPER_BANDWIDTH_RAD_S = 20.0
MAX = "max"
DEFAULT_DAMPING = 1.0
INTEGRAL_RATIO = 10.0
INTEGRAL_LIMIT_FRACTION = 0.5
GAIN_MARGIN = 2.0


@dataclass(frozen=True)
class BandwidthChoice:
    """``per_joint_rad_s``: fixed bandwidths (one value: every joint); otherwise ``fraction_of_max`` of each
    joint's highest bandwidth for the controller's loop (:meth:`resolve`). ``at_most_max``: fixed values above a
    joint's max are taken at its max (``tune`` never tries gains above it)."""

    per_joint_rad_s: tuple[float, ...] | None = None
    fraction_of_max: float | None = 1.0
    at_most_max: bool = False

    @classmethod
    def parse(cls, text: str, option: str = "--bandwidth") -> BandwidthChoice:
        """``W`` (rad/s, every joint), ``W1,...,Wn`` (per joint), ``max`` or ``Fmax`` (0 < F <= 1, e.g. 0.5max)."""
        allowed = "allowed: W (rad/s), W1,...,Wn (one per joint), max, or Fmax with 0 < F <= 1 (e.g. 0.5max)"
        word = str(text).strip().lower()
        try:
            if word.endswith(MAX):
                prefix = word[: -len(MAX)].strip()
                choice = cls(None, float(prefix) if prefix else 1.0)
            else:
                choice = cls(tuple(float(item) for item in word.split(",")), None)
        except ValueError:
            raise ConfigError(option, "bandwidth", text, allowed) from None
        return choice.checked(option)

    def checked(self, option: str = "--bandwidth") -> BandwidthChoice:
        if self.per_joint_rad_s is None:
            f = self.fraction_of_max
            if isinstance(f, bool) or not isinstance(f, (int, float)) or not (np.isfinite(f) and 0.0 < f <= 1.0):
                raise ConfigError(
                    option,
                    "bandwidth",
                    self.text,
                    "a fraction of max must be in (0, 1]: gains above "
                    "max leave the loop less than its stated gain margin",
                )
        elif not self.per_joint_rad_s or not all(np.isfinite(w) and w > 0 for w in self.per_joint_rad_s):
            raise ConfigError(option, "bandwidth", self.text, "must be finite numbers > 0 (rad/s), or max")
        return self

    @property
    def text(self) -> str:
        if self.per_joint_rad_s is None:
            return MAX if self.fraction_of_max == 1.0 else f"{self.fraction_of_max:g}{MAX}"
        return ",".join(f"{w:g}" for w in self.per_joint_rad_s)

    @property
    def relative(self) -> bool:
        return self.per_joint_rad_s is None

    def resolve(self, max_rad_s: np.ndarray, num_joints: int) -> np.ndarray:
        """Per joint, rad/s: the fixed values, or the fraction of ``max_rad_s`` (per joint)."""
        if self.per_joint_rad_s is None:
            return self.fraction_of_max * np.broadcast_to(np.asarray(max_rad_s, dtype=float), (num_joints,)).copy()
        if len(self.per_joint_rad_s) not in (1, num_joints):
            raise ConfigError(
                "--bandwidth", "bandwidth", self.text, f"give one value for every joint or one per joint ({num_joints})"
            )
        fixed = np.broadcast_to(np.asarray(self.per_joint_rad_s, dtype=float), (num_joints,)).copy()
        return np.minimum(fixed, max_rad_s) if self.at_most_max else fixed


PAPER_BANDWIDTH = BandwidthChoice((PAPER_BANDWIDTH_RAD_S,), None)


@dataclass(frozen=True)
class ServoGains:
    """Per-joint PID gains (SI: N·m/rad, N·m·s/rad, N·m/(rad·s); N/m... on a prismatic joint)."""

    bandwidth_rad_s: np.ndarray  # per joint, rad/s
    damping: float
    nominal_inertia: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    ki: np.ndarray
    integral_limit: np.ndarray  # |K_i ∫e| clamp, N·m or N

    @classmethod
    def from_rule(
        cls,
        bandwidth_rad_s: float | np.ndarray,
        damping: float,
        nominal_inertia: np.ndarray,
        effort_limits: np.ndarray,
    ) -> ServoGains:
        """``bandwidth_rad_s``: one ω for every joint, or one per joint."""
        J = np.asarray(nominal_inertia, dtype=float)
        w = np.broadcast_to(np.asarray(bandwidth_rad_s, dtype=float), J.shape).copy()
        if not np.all(np.isfinite(w) & (w > 0)):
            raise ConfigError(
                "servo", "bandwidth", np.asarray(bandwidth_rad_s).tolist(), "must be finite numbers > 0 (rad/s)"
            )
        if not (np.isfinite(damping) and damping > 0):
            raise ConfigError("servo", "damping", damping, "must be a finite number > 0")
        kp = J * w**2
        return cls(
            bandwidth_rad_s=w,
            damping=float(damping),
            nominal_inertia=J,
            kp=kp,
            kd=2.0 * damping * J * w,
            ki=kp * w / INTEGRAL_RATIO,
            integral_limit=INTEGRAL_LIMIT_FRACTION * np.asarray(effort_limits, dtype=float),
        )


def sampled_loop_radius(bandwidth_rad_s: float, damping: float, inertia_ratio: float, period_s: float) -> float:
    """Spectral radius of one joint's sampled PID loop as the controller runs it: plant 1/(r s²) with
    r = J_actual / J_nominal, gains from the rule at J_nominal, torque held over the period; at tick k the
    controller accumulates I_{k+1} = I_k + T e_k and applies u_k = K_p e_k − K_d θ̇_k + K_i I_{k+1}
    (setpoint 0, so e = −θ). State [θ, θ̇, I]."""
    w, z, T, r = bandwidth_rad_s, damping, period_s, inertia_ratio
    kp, kd, ki = w**2, 2 * z * w, w**3 / INTEGRAL_RATIO  # per unit nominal inertia
    # u_k as a row on [θ_k, θ̇_k, I_k]:
    K = np.array([-(kp + ki * T), -kd, ki])
    # Exact discretisation of θ̈ = u / r over one period with u held; the integrator is the controller's.
    A = np.array([[1.0, T, 0.0], [0.0, 1.0, 0.0], [-T, 0.0, 1.0]])
    B = np.array([T**2 / (2 * r), T / r, 0.0])
    closed = A + np.outer(B, K)
    return float(np.max(np.abs(np.linalg.eigvals(closed))))


def max_stable_bandwidth(
    period_s: float, damping: float, smallest_inertia_ratio: np.ndarray, *, gain_margin: float = GAIN_MARGIN
) -> float:
    """Highest ω (rad/s) at which every joint's sampled loop stays stable with its gains × ``gain_margin``.

    ``smallest_inertia_ratio``: per joint, min over the workspace of J_ii(θ) / J_ii(nominal) (a smaller
    inertia than the gains assume raises the loop's effective bandwidth: the worst case).
    """
    worst = float(np.min(smallest_inertia_ratio)) / gain_margin

    def stable(w: float) -> bool:
        return sampled_loop_radius(w, damping, worst, period_s) < 1.0

    low, high = 1.0, 1.0
    while stable(high * 2.0) and high < 1e6:
        high *= 2.0
    high *= 2.0
    for _ in range(60):
        middle = 0.5 * (low + high)
        low, high = (middle, high) if stable(middle) else (low, middle)
    return low


def rigid_gain_margin(bandwidth_rad_s: float, damping: float, inertia_ratio: float, period_s: float) -> float:
    """The factor the gains of one joint's sampled rigid loop (:func:`sampled_loop_radius`, at its smallest
    ``inertia_ratio``) can grow by before it turns unstable: inf if none below 1e4, 0 if unstable as it is."""
    return gain_margin_of(lambda g: sampled_loop_radius(bandwidth_rad_s, damping, inertia_ratio / g, period_s) < 1.0)


def gain_margin_of(stable: Callable[[float], bool], cap: float = 1e4) -> float:
    """The largest gain factor g at which ``stable(g)`` (doubling from 1, then bisection): 0 if the loop is
    unstable as it is, inf if still stable beyond ``cap``."""
    if not stable(1.0):
        return 0.0
    low, high = 1.0, 2.0
    while stable(high):
        low, high = high, high * 2.0
        if high > cap:
            return float("inf")
    for _ in range(50):
        middle = 0.5 * (low + high)
        low, high = (middle, high) if stable(middle) else (low, middle)
    return low
