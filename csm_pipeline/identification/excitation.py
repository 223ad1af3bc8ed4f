"""The excitation: a periodic joint trajectory that makes every base parameter show in the torque.

Per joint i a finite Fourier series of H harmonics of the base frequency ω = 2π / T (Swevers, Ganseman, Tükel, De
Schutter & Van Brussel 1997, "Optimal robot excitation and identification", IEEE Trans. Robot. Autom. 13(5)),

    q_i(t) = q0_i + s(t) Σ_l [a_il sin(l ω t) + b_il cos(l ω t)],

about the robot's home pose q0, with a smooth ramp s(t) (quintic, 0 → 1 over the first period, then 1) so the arm
starts at rest and the first period is discarded. Periodic excitation lets the measurements be averaged over
periods and filtered without phase error. The coefficients minimise the condition number of the base regressor
with unit-norm columns (scale-free: the parameters' units differ) at samples over one period; every candidate is
scaled per joint to reach exactly the tightest of its position, velocity and acceleration limits (with margins),
and the datasheet model's torque must stay within a fraction of the effort limits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from csm_pipeline.errors import InfeasibleMotionError
from csm_pipeline.identification.estimation import BaseParameters
from csm_pipeline.identification.regressor import Regressor
from csm_pipeline.robots.spec import RobotSpec

POSITION_MARGIN = 0.1  # of each joint's range, kept clear at both ends (the servo's tracking error lives there)
RATE_FRACTION = 0.8  # of the velocity and acceleration limits the design reaches
EFFORT_FRACTION = 0.6  # of the effort limits the datasheet torque may reach (the servo adds its own)
CRITERION_SAMPLES = 60  # per period, for the condition number
LIMIT_SAMPLES = 600  # per period, for the limits
RANDOM_STARTS = 12
OPTIMISER_EVALUATIONS = 600  # of the criterion, by L-BFGS-B with finite differences: a few seconds


@dataclass(frozen=True)
class FourierExcitation:
    """``q0`` (n), ``a``, ``b`` (n, H) in rad or m; the base period ``period_s``; ramp over the first period."""

    q0: np.ndarray
    a: np.ndarray
    b: np.ndarray
    period_s: float

    @property
    def harmonics(self) -> int:
        return self.a.shape[1]

    def periodic(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The series f and its first two derivatives at times t (K), each (K, n), without q0 or the ramp."""
        t = np.asarray(t, dtype=float)
        w = 2.0 * np.pi / self.period_s * np.arange(1, self.harmonics + 1)
        s, c = np.sin(np.outer(t, w)), np.cos(np.outer(t, w))
        f = s @ self.a.T + c @ self.b.T
        fd = (c * w) @ self.a.T - (s * w) @ self.b.T
        fdd = -(s * w**2) @ self.a.T - (c * w**2) @ self.b.T
        return f, fd, fdd

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, q̇, q̈ at times t (K), each (K, n), the ramp included."""
        t = np.asarray(t, dtype=float)
        f, fd, fdd = self.periodic(t)
        x = np.clip(t / self.period_s, 0.0, 1.0)[:, None]
        inside = (t < self.period_s)[:, None]
        ramp = x**3 * (10 - 15 * x + 6 * x**2)
        ramp_d = np.where(inside, 30 * x**2 * (1 - x) ** 2 / self.period_s, 0.0)
        ramp_dd = np.where(inside, 60 * x * (1 - x) * (1 - 2 * x) / self.period_s**2, 0.0)
        return (self.q0 + ramp * f, ramp_d * f + ramp * fd, ramp_dd * f + 2 * ramp_d * fd + ramp * fdd)

    def to_dict(self) -> dict:
        return {
            "period_s": self.period_s,
            "harmonics": self.harmonics,
            "q0": self.q0.tolist(),
            "a": self.a.tolist(),
            "b": self.b.tolist(),
        }


@dataclass(frozen=True)
class ExcitationDesign:
    """The chosen excitation, its criterion (condition number of the column-normalised base regressor over one
    period) and the peak ratios it reaches: |q̇|/limit, |q̈|/limit and the datasheet |τ|/limit, per joint."""

    excitation: FourierExcitation
    condition_number: float
    velocity_ratio: np.ndarray
    acceleration_ratio: np.ndarray
    effort_ratio: np.ndarray


def normalised_condition(Y_base: np.ndarray) -> float:
    """cond of the stacked base regressor (N, n, r) with unit-norm columns."""
    W = Y_base.reshape(-1, Y_base.shape[-1])
    norms = np.linalg.norm(W, axis=0)
    W = W / np.where(norms > 0, norms, 1.0)
    eigenvalues = np.linalg.eigvalsh(W.T @ W)  # σ² of W: a small symmetric eigenproblem instead of an SVD
    return float(np.sqrt(eigenvalues[-1] / eigenvalues[0])) if eigenvalues[0] > 0 else float("inf")


class _Problem:
    def __init__(
        self,
        spec: RobotSpec,
        regressor: Regressor,
        base: BaseParameters,
        datasheet: np.ndarray,
        harmonics: int,
        period_s: float,
    ):
        self.n, self.H, self.T = spec.num_joints, harmonics, period_s
        self.q0 = np.asarray(spec.home_q, dtype=float)
        span = spec.position_upper - spec.position_lower
        self.upper = spec.position_upper - POSITION_MARGIN * span - self.q0
        self.lower = spec.position_lower + POSITION_MARGIN * span - self.q0
        if np.any(self.upper <= 0) or np.any(self.lower >= 0):
            k = int(np.flatnonzero((self.upper <= 0) | (self.lower >= 0))[0])
            raise InfeasibleMotionError(
                f"the home pose of joint {spec.joint_names[k]} lies within "
                f"{POSITION_MARGIN:g} of its range from a limit: no room to excite it"
            )
        self.velocity = RATE_FRACTION * spec.velocity_limits
        self.acceleration = RATE_FRACTION * spec.acceleration_limits
        self.effort = EFFORT_FRACTION * spec.effort_limits
        self.regressor, self.base, self.datasheet = regressor, base, datasheet
        self.t_criterion = np.arange(CRITERION_SAMPLES) * period_s / CRITERION_SAMPLES
        self.t_limits = np.arange(LIMIT_SAMPLES) * period_s / LIMIT_SAMPLES

    def excitation(self, x: np.ndarray) -> FourierExcitation:
        """The candidate of coefficients x, scaled per joint onto its tightest kinematic limit."""
        a, b = x[: self.n * self.H].reshape(self.n, self.H), x[self.n * self.H :].reshape(self.n, self.H)
        f, fd, fdd = FourierExcitation(self.q0, a, b, self.T).periodic(self.t_limits)
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.nanmin(
                np.array(
                    [
                        self.upper / np.max(f, axis=0),
                        self.lower / np.min(f, axis=0),
                        self.velocity / np.max(np.abs(fd), axis=0),
                        self.acceleration / np.max(np.abs(fdd), axis=0),
                    ]
                ),
                axis=0,
            )
        scale = np.where(np.isfinite(scale) & (scale > 0), scale, 0.0)[:, None]
        return FourierExcitation(self.q0, a * scale, b * scale, self.T)

    def effort_ratio(self, excitation: FourierExcitation, t: np.ndarray) -> np.ndarray:
        q, v, a = excitation.sample(t)
        tau = self.regressor(q, v, a) @ self.datasheet
        return np.max(np.abs(tau), axis=0) / self.effort

    def cost(self, x: np.ndarray) -> float:
        q, v, a = self.excitation(x).sample(self.T + self.t_criterion)
        Y = self.regressor(q, v, a)
        overload = np.max(np.max(np.abs(Y @ self.datasheet), axis=0) / self.effort) - 1.0
        return float(np.log(normalised_condition(self.base.regressor(Y))) + 100.0 * max(overload, 0.0) ** 2)


def design_excitation(
    spec: RobotSpec,
    regressor: Regressor,
    base: BaseParameters,
    datasheet: np.ndarray,
    harmonics: int,
    period_s: float,
    seed: int = 0,
    optimise: bool = True,
) -> ExcitationDesign:
    """The excitation of ``harmonics`` harmonics and period ``period_s`` (s) about the home pose: the best of
    ``RANDOM_STARTS`` seeded random coefficient sets, then refined by L-BFGS-B (``optimise``) on the log of the
    criterion. ``datasheet``: π of the nominal model (its torque is held within ``EFFORT_FRACTION`` of the
    limits: the amplitude is shrunk until it is)."""
    problem = _Problem(spec, regressor, base, datasheet, harmonics, period_s)
    rng = np.random.default_rng([seed, 0x657863])
    decay = np.tile(1.0 / np.arange(1, harmonics + 1), 2 * spec.num_joints)  # lower harmonics carry more amplitude
    starts = [rng.normal(size=2 * spec.num_joints * harmonics) * decay for _ in range(RANDOM_STARTS)]
    x = min(starts, key=problem.cost)
    if optimise:
        x = minimize(problem.cost, x, method="L-BFGS-B", options={"maxfun": OPTIMISER_EVALUATIONS}).x
    excitation = problem.excitation(x)
    t_all = np.arange(2 * LIMIT_SAMPLES) * period_s / LIMIT_SAMPLES  # the ramp's period and a whole one
    for _ in range(40):  # shrink until the datasheet torque fits
        if np.max(problem.effort_ratio(excitation, t_all)) <= 1.0:
            break
        excitation = FourierExcitation(excitation.q0, 0.95 * excitation.a, 0.95 * excitation.b, period_s)
    else:
        raise InfeasibleMotionError(
            f"no excitation of {harmonics} harmonics over {period_s:g} s keeps the datasheet "
            f"torque within {EFFORT_FRACTION:g} of the effort limits (gravity alone "
            "exceeds it)"
        )
    _, v, a = excitation.sample(t_all)
    condition = normalised_condition(base.regressor(regressor(*excitation.sample(period_s + problem.t_criterion))))
    return ExcitationDesign(
        excitation,
        condition,
        np.max(np.abs(v), axis=0) / spec.velocity_limits,
        np.max(np.abs(a), axis=0) / spec.acceleration_limits,
        EFFORT_FRACTION * problem.effort_ratio(excitation, t_all),
    )
