"""Base parameters and their weighted least-squares estimate.

Not every parameter of π moves the torque: some never do (a link's mass along a joint axis it cannot move),
others only in fixed combinations. The base parameters β = K π are the identifiable combinations (Gautier 1990,
"Numerical calculation of the base inertial parameters of robots"): the regressor stacked at random states is
factorised by QR with column pivoting, W P = Q R; the first r pivoted columns (r, its numerical rank) are the base
columns, and β = π_B + R₁₁⁻¹ R₁₂ π_D, so that Y π = Y_B β for every state.

The estimate is Gautier's IDIM-WLS (Gautier 1997, "Dynamic identification of robots with power model"; Gautier &
Poignet 2001): an ordinary least-squares fit first, each joint's rows then weighted by the inverse of that joint's
residual standard deviation (its torque noise), and the covariance of β̂ from the weighted fit; the relative
standard deviation %σ_k = 100 σ_k / |β̂_k| says how well each base parameter is identified.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import qr, solve_triangular

RANK_TOLERANCE = 1e-8  # of |R_00|: a pivot below it is a combination of the columns before it, not a parameter
RANDOM_STATES = 400


@dataclass(frozen=True)
class BaseParameters:
    """``columns``: the indices of π that are base columns (r); ``K`` (r, p): β = K π; ``names`` of β, each its
    base column's parameter with the others grouped into it."""

    columns: np.ndarray
    K: np.ndarray
    names: tuple[str, ...]
    groupings: tuple[str, ...]

    @property
    def count(self) -> int:
        return len(self.columns)

    def of(self, pi: np.ndarray) -> np.ndarray:
        """β of a full parameter vector π."""
        return self.K @ pi

    def regressor(self, Y: np.ndarray) -> np.ndarray:
        """Y_B of the full regressor Y (..., p)."""
        return Y[..., self.columns]


@dataclass(frozen=True)
class Estimate:
    """β̂ (r), its covariance (r, r), per joint the residual standard deviation of its torque (N·m or N) and the
    condition number of the weighted base regressor."""

    beta: np.ndarray
    covariance: np.ndarray
    joint_sigma: np.ndarray
    condition_number: float

    @property
    def standard_deviation(self) -> np.ndarray:
        return np.sqrt(np.diag(self.covariance))

    @property
    def relative_standard_deviation_percent(self) -> np.ndarray:
        """100 σ_k / |β̂_k| (inf where β̂_k is exactly zero)."""
        with np.errstate(divide="ignore"):
            return 100.0 * self.standard_deviation / np.abs(self.beta)


def random_states(lower: np.ndarray, upper: np.ndarray, count: int = RANDOM_STATES, seed: int = 0):
    """(q, v, a), each (count, n): positions uniform within the limits, velocities and accelerations standard
    normal (every combination of the parameters is reached at generic states)."""
    rng = np.random.default_rng([seed, 0x62617365])
    n = len(lower)
    return rng.uniform(lower, upper, (count, n)), rng.normal(size=(count, n)), rng.normal(size=(count, n))


def base_parameters(W: np.ndarray, names: tuple[str, ...]) -> BaseParameters:
    """The base parameters of a stacked regressor W (N n, p) taken at generic states (:func:`random_states`)."""
    _, R, pivot = qr(W, mode="economic", pivoting=True)
    diagonal = np.abs(np.diag(R))
    rank = int(np.sum(diagonal > RANK_TOLERANCE * diagonal[0]))
    base, dependent = pivot[:rank], pivot[rank:]
    grouping = solve_triangular(R[:rank, :rank], R[:rank, rank:])
    grouping[np.abs(grouping) < 1e-10] = 0.0  # round-off, not a combination
    K = np.zeros((rank, W.shape[1]))
    K[np.arange(rank), base] = 1.0
    K[:, dependent] = grouping
    order = np.argsort(base)  # β in π's order: joint by joint, as the parameters are listed
    K = K[order]
    base = base[order]
    groupings = tuple(
        " + ".join(
            f"{c:.4g} {names[j]}" if j != b else names[j]
            for j, c in zip(np.flatnonzero(row), row[row != 0], strict=True)
        )
        for b, row in zip(base, K, strict=True)
    )
    return BaseParameters(base, K, tuple(names[b] for b in base), groupings)


def weighted_least_squares(Y_base: np.ndarray, tau: np.ndarray) -> Estimate:
    """IDIM-WLS of β from Y_B (N, n, r) and the torques (N, n)."""
    N, n, r = Y_base.shape
    W = Y_base.transpose(1, 0, 2).reshape(n * N, r)  # joint by joint
    y = tau.T.reshape(n * N)
    beta, *_ = np.linalg.lstsq(W, y, rcond=None)
    residual = (y - W @ beta).reshape(n, N)
    sigma = np.sqrt(np.sum(residual**2, axis=1) / max(N - r / n, 1.0))  # r spread over n joints' rows
    sigma = np.maximum(sigma, 1e-12 * max(float(np.max(np.abs(tau))), 1e-300))  # exact data: no zero weight
    weights = np.repeat(1.0 / sigma, N)
    Ww, yw = W * weights[:, None], y * weights
    beta, *_ = np.linalg.lstsq(Ww, yw, rcond=None)
    residual_w = yw - Ww @ beta
    variance = float(residual_w @ residual_w) / max(n * N - r, 1)
    covariance = variance * np.linalg.pinv(Ww.T @ Ww)
    return Estimate(beta, covariance, sigma, float(np.linalg.cond(Ww)))
