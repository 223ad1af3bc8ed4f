"""A rigid body's ten inertial parameters, the quantities the equations of motion are linear in.

π = [m, hx, hy, hz, Ixx, Iyy, Izz, Ixy, Ixz, Iyz] about a frame's origin O, in that frame's axes:
the mass m (kg), the first moment h = m·p_OC (kg·m, C the centre of mass) and the rotational inertia about O
(kg·m², not about C). Every term of τ = G + J θ̈ + [θ̇ᵀ C_i θ̇] that a body adds is a linear function of π, so a
payload's torques are Σ_k π_k·(coefficients of parameter k). Plain numpy.
"""

from __future__ import annotations

import math

import numpy as np

PARAMETER_NAMES = ("m", "hx", "hy", "hz", "Ixx", "Iyy", "Izz", "Ixy", "Ixz", "Iyz")
NUM_PARAMETERS = len(PARAMETER_NAMES)
_INERTIA_INDEX = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
_FULL_INERTIA = np.array([4, 7, 8, 7, 5, 9, 8, 9, 6])  # π entries of the row-major 3×3 inertia
_PACKED_INERTIA = np.array([0, 4, 8, 1, 2, 5])  # row-major 3×3 entries of (Ixx, Iyy, Izz, Ixy, Ixz, Iyz)


def skew(x: np.ndarray) -> np.ndarray:
    """[x]× with [x]× y = x × y, for one vector (3,) or a stack (..., 3) → (..., 3, 3)."""
    x = np.asarray(x, dtype=float)
    out = np.zeros((*x.shape[:-1], 3, 3))
    out[..., 0, 1], out[..., 0, 2], out[..., 1, 2] = -x[..., 2], x[..., 1], -x[..., 0]
    out[..., 1, 0], out[..., 2, 0], out[..., 2, 1] = x[..., 2], -x[..., 1], x[..., 0]
    return out


def inertia_matrix(entries: np.ndarray) -> np.ndarray:
    """The symmetric 3×3 matrix of (Ixx, Iyy, Izz, Ixy, Ixz, Iyz)."""
    out = np.empty((3, 3))
    for value, (r, c) in zip(entries, _INERTIA_INDEX, strict=True):
        out[r, c] = out[c, r] = value
    return out


def pack(mass_kg: float, h_kgm: np.ndarray, inertia_kgm2: np.ndarray) -> np.ndarray:
    """π from m, h = m·p_OC (3,) and the rotational inertia about O (3×3)."""
    inertia = np.asarray(inertia_kgm2, dtype=float)
    return np.array([mass_kg, *np.asarray(h_kgm, dtype=float), *(inertia[r, c] for r, c in _INERTIA_INDEX)])


def unpack(pi: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """(m, h, I_O 3×3) of π."""
    return float(pi[0]), np.asarray(pi[1:4], dtype=float), inertia_matrix(pi[4:])


def from_central(mass_kg: float, p_OC: np.ndarray, central_kgm2: np.ndarray) -> np.ndarray:
    """π about O of a body of mass m with centre of mass at p_OC and rotational inertia ``central_kgm2``
    (3×3) about its centre of mass, all in O's axes (parallel-axis theorem)."""
    c = np.asarray(p_OC, dtype=float)
    shift = mass_kg * (np.dot(c, c) * np.eye(3) - np.outer(c, c))
    return pack(mass_kg, mass_kg * c, np.asarray(central_kgm2, dtype=float) + shift)


def transform(pi_B: np.ndarray, R_AB: np.ndarray, p_AB: np.ndarray) -> np.ndarray:
    """π given about B's origin in B's axes → about A's origin in A's axes, for the rigid pose X_AB = (R_AB,
    p_AB). Linear in π, and written without the centre of mass so that it holds for any π, massless or not."""
    m, h_B, I_B = unpack(pi_B)
    p = np.asarray(p_AB, dtype=float)
    h_rotated = R_AB @ h_B
    # I about A of a body whose inertia about B is I_B: I_A = I_B' + m(|p|²1 − ppᵀ) + 2(p·h)1 − p hᵀ − h pᵀ,
    # with I_B' and h the rotated inertia and first moment (h about B).
    I_A = (
        R_AB @ I_B @ R_AB.T
        + m * (np.dot(p, p) * np.eye(3) - np.outer(p, p))
        + 2.0 * np.dot(p, h_rotated) * np.eye(3)
        - np.outer(p, h_rotated)
        - np.outer(h_rotated, p)
    )
    return pack(m, h_rotated + m * p, I_A)


def rotate(pi: np.ndarray, R_AB: np.ndarray) -> np.ndarray:
    """:func:`transform` for frames that share their origin (p_AB = 0), the control-loop path."""
    rotated = R_AB @ pi[_FULL_INERTIA].reshape(3, 3) @ R_AB.T
    return np.concatenate((pi[:1], R_AB @ pi[1:4], rotated.ravel()[_PACKED_INERTIA]))


def rotation_about(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """The rotation by ``angle_rad`` about the unit vector ``axis`` (Rodrigues)."""
    x, y, z = axis
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    t = 1.0 - c
    return np.array(
        [
            [c + t * x * x, t * x * y - s * z, t * x * z + s * y],
            [t * x * y + s * z, c + t * y * y, t * y * z - s * x],
            [t * x * z - s * y, t * y * z + s * x, c + t * z * z],
        ]
    )


def spatial_inertia_matrix(pi: np.ndarray) -> np.ndarray:
    """The 6×6 matrix Φ(π) with [angular; linear] momentum = Φ [ω; v_O] (v_O: the velocity of O)."""
    m, h, inertia = unpack(pi)
    out = np.zeros((6, 6))
    out[:3, :3] = inertia
    out[:3, 3:] = skew(h)
    out[3:, :3] = -skew(h)
    out[3:, 3:] = m * np.eye(3)
    return out


def spatial_inertia_basis() -> np.ndarray:
    """(10, 6, 6): Φ of each unit parameter vector e_k (Φ is linear in π)."""
    return np.array([spatial_inertia_matrix(e) for e in np.eye(NUM_PARAMETERS)])


def wrench_regressor(alpha: np.ndarray, a_O: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """(..., 6, 10) Y with Y π = the wrench [moment about O; force] that gives a body of parameters π (about
    the body-fixed point O) the angular acceleration α, the acceleration a_O of O and the angular velocity ω
    (each (..., 3)): moment = I α + ω × (I ω) + h × a_O, force = m a_O + α × h + ω × (ω × h) (Newton–Euler
    about O)."""
    alpha, a_O, omega = (np.asarray(x, dtype=float) for x in (alpha, a_O, omega))
    out = np.zeros((*alpha.shape[:-1], 6, NUM_PARAMETERS))
    out[..., 3:, 0] = a_O
    out[..., 3:, 1:4] = skew(alpha) + skew(omega) @ skew(omega)
    out[..., :3, 1:4] = -skew(a_O)
    # moment of the unit inertia E_k (k: Ixx … Iyz): E_k α + ω × (E_k ω), i.e. [α]_E + [ω]× [ω]_E with the
    # (3, 6) matrix [x]_E = [E_1 x, …, E_6 x] (the columns of the symmetric unit inertias applied to x).
    out[..., :3, 4:] = _unit_inertia_columns(alpha) + skew(omega) @ _unit_inertia_columns(omega)
    return out


def _unit_inertia_columns(x: np.ndarray) -> np.ndarray:
    """(..., 3, 6): column k is E_k x for the symmetric unit inertia E_k of (Ixx, Iyy, Izz, Ixy, Ixz, Iyz)."""
    out = np.zeros((*x.shape[:-1], 3, 6))
    for k, (r, c) in enumerate(_INERTIA_INDEX):
        out[..., r, k] = x[..., c]
        out[..., c, k] = x[..., r]
    return out


def gravity_wrench_regressor(g: np.ndarray) -> np.ndarray:
    """(6, 10) Y with Y π = gravity's wrench on the body about O: moment h × g, force m g."""
    out = np.zeros((6, NUM_PARAMETERS))
    out[3:, 0] = g
    out[:3, 1:4] = -skew(g)
    return out
