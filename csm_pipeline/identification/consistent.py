"""A full, physically consistent parameter set that reproduces the identified base parameters.

The base parameters fix only combinations of π; a model Drake can build needs every link's mass, centre of mass
and inertia, and they must be physically consistent (a mass distribution exists with them). Each link's π is
written through the log-Cholesky factor of its 4×4 pseudo-inertia (Rucker & Wensing 2022, "Smooth
parameterization of rigid-body inertia", IEEE RA-L 7(2)),

    J = U Uᵀ,   U = e^α [[e^d1, s12, s13, t1], [0, e^d2, s23, t2], [0, 0, e^d3, t3], [0, 0, 0, 1]],
    J = [[Σ, h], [hᵀ, m]],  Σ = ½ tr(I) 1 − I,

so any of the ten real numbers (α, d, s, t) gives a positive definite J, a physically consistent body; armature and
friction are written as logarithms (positive). :func:`consistent_parameters` fits them by
``scipy.optimize.least_squares``: the base parameters K π(θ) against the estimate, each residual over its standard
deviation, plus a small pull of θ towards the datasheet's (the prior, which fixes what the data cannot see).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from csm_pipeline.identification.estimation import BaseParameters, Estimate
from csm_pipeline.robots.inertial_parameters import NUM_PARAMETERS, unpack

PRIOR_WEIGHT = 1e-2  # per unit of θ (dimensionless): far below one standard deviation of the data
POSITIVE_FLOOR = 1e-9  # a datasheet armature or friction of zero starts from this (its logarithm must exist)
COMPLEX_STEP = 1e-30  # exact derivatives: a complex step has no cancellation, so it can be this small
SIGMA_FLOOR = 1e-9  # relative: an exact estimate's zero deviation would weigh infinitely
MAX_EVALUATIONS = 1000  # about a second; the data's residuals are within a standard deviation well before


@dataclass(frozen=True)
class ConsistentFit:
    """The full π (13 n) of the fit, its β = K π, and the largest deviation from the estimate in its standard
    deviations and relative to |β̂|."""

    pi: np.ndarray
    beta: np.ndarray
    max_deviation_sigma: float
    max_relative_deviation: float


def pseudo_inertia(pi: np.ndarray) -> np.ndarray:
    m, h, inertia = unpack(pi)
    J = np.empty((4, 4))
    J[:3, :3] = 0.5 * np.trace(inertia) * np.eye(3) - inertia
    J[:3, 3] = J[3, :3] = h
    J[3, 3] = m
    return J


def from_log_cholesky(theta: np.ndarray) -> np.ndarray:
    """π (..., 10) of bodies' θ (..., 10); written out elementwise so that a complex step passes through it."""
    theta = np.asarray(theta)
    alpha, d1, d2, d3, s12, s23, s13, t1, t2, t3 = np.moveaxis(theta, -1, 0)
    U = np.zeros((*theta.shape[:-1], 4, 4), dtype=theta.dtype)
    U[..., 0, 0], U[..., 0, 1], U[..., 0, 2], U[..., 0, 3] = np.exp(d1), s12, s13, t1
    U[..., 1, 1], U[..., 1, 2], U[..., 1, 3] = np.exp(d2), s23, t2
    U[..., 2, 2], U[..., 2, 3] = np.exp(d3), t3
    U[..., 3, 3] = 1.0
    U = U * np.exp(alpha)[..., None, None]
    J = U @ np.swapaxes(U, -1, -2)
    sigma = J[..., :3, :3]
    trace = sigma[..., 0, 0] + sigma[..., 1, 1] + sigma[..., 2, 2]
    return np.stack(
        [
            J[..., 3, 3],
            J[..., 0, 3],
            J[..., 1, 3],
            J[..., 2, 3],
            trace - sigma[..., 0, 0],
            trace - sigma[..., 1, 1],
            trace - sigma[..., 2, 2],
            -sigma[..., 0, 1],
            -sigma[..., 0, 2],
            -sigma[..., 1, 2],
        ],
        axis=-1,
    )


def to_log_cholesky(pi: np.ndarray) -> np.ndarray:
    """θ of one body's π (J made positive definite by a tiny multiple of its scale if it is only semidefinite)."""
    J = pseudo_inertia(pi)
    exchange = np.eye(4)[::-1]
    try:
        L = np.linalg.cholesky(exchange @ J @ exchange)
    except np.linalg.LinAlgError:  # a massless or flat body: the nearest definite one
        L = np.linalg.cholesky(exchange @ (J + 1e-9 * max(np.trace(J), 1e-12) * np.eye(4)) @ exchange)
    U = exchange @ L @ exchange  # upper triangular, J = U Uᵀ
    scale = U[3, 3]
    V = U / scale
    return np.array(
        [
            np.log(scale),
            np.log(V[0, 0]),
            np.log(V[1, 1]),
            np.log(V[2, 2]),
            V[0, 1],
            V[1, 2],
            V[0, 2],
            V[0, 3],
            V[1, 3],
            V[2, 3],
        ]
    )


def full_parameters(theta: np.ndarray, num_joints: int) -> np.ndarray:
    """π (13 n) of θ: the bodies' log-Cholesky factors, then the logarithms of armature, viscous and Coulomb."""
    size = NUM_PARAMETERS * num_joints
    bodies = theta[:size].reshape(num_joints, NUM_PARAMETERS)
    return np.concatenate((from_log_cholesky(bodies).ravel(), np.exp(theta[size:])))


def full_jacobian(theta: np.ndarray, num_joints: int) -> np.ndarray:
    """dπ/dθ (13 n, 13 n), exact by complex steps (every map of θ here is analytic), block diagonal per body."""
    size = NUM_PARAMETERS * num_joints
    bodies = theta[:size].reshape(num_joints, 1, NUM_PARAMETERS).astype(complex)
    stepped = bodies + COMPLEX_STEP * 1j * np.eye(NUM_PARAMETERS)  # (n, 10 steps, 10)
    blocks = from_log_cholesky(stepped).imag / COMPLEX_STEP  # (n, step k, π entry)
    out = np.zeros((len(theta), len(theta)))
    for b in range(num_joints):
        out[NUM_PARAMETERS * b : NUM_PARAMETERS * (b + 1), NUM_PARAMETERS * b : NUM_PARAMETERS * (b + 1)] = blocks[b].T
    rest = np.arange(size, len(theta))
    out[rest, rest] = np.exp(theta[size:])
    return out


def to_theta(pi: np.ndarray, num_joints: int) -> np.ndarray:
    bodies = pi[: NUM_PARAMETERS * num_joints].reshape(num_joints, NUM_PARAMETERS)
    positive = np.maximum(pi[NUM_PARAMETERS * num_joints :], POSITIVE_FLOOR)
    return np.concatenate([*(to_log_cholesky(b) for b in bodies), np.log(positive)])


def consistent_parameters(
    base: BaseParameters, estimate: Estimate, prior: np.ndarray, num_joints: int
) -> ConsistentFit:
    """The physically consistent π nearest (in the sense above) to the estimate, starting from the ``prior`` π."""
    theta0 = to_theta(prior, num_joints)
    sigma = np.maximum(estimate.standard_deviation, SIGMA_FLOOR * np.maximum(np.abs(estimate.beta), 1.0))

    def residual(theta: np.ndarray) -> np.ndarray:
        return np.concatenate(
            ((base.of(full_parameters(theta, num_joints)) - estimate.beta) / sigma, PRIOR_WEIGHT * (theta - theta0))
        )

    def jacobian(theta: np.ndarray) -> np.ndarray:
        return np.vstack(
            (base.K @ full_jacobian(theta, num_joints) / sigma[:, None], PRIOR_WEIGHT * np.eye(len(theta)))
        )

    # Levenberg–Marquardt: the residuals outnumber θ, no bounds; per iteration far cheaper than trf here
    theta = least_squares(
        residual, theta0, jac=jacobian, method="lm", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=MAX_EVALUATIONS
    ).x
    pi = full_parameters(theta, num_joints)
    beta = base.of(pi)
    deviation = np.abs(beta - estimate.beta)
    return ConsistentFit(
        pi, beta, float(np.max(deviation / sigma)), float(np.max(deviation / np.maximum(np.abs(estimate.beta), 1e-12)))
    )
