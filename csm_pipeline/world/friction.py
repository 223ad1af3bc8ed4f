"""Motor-side friction of a drive (numpy): viscous plus Coulomb with stiction, stepped implicitly.

    J θ̈ = τ − b θ̇ − τ_c s,   s = sign(θ̇) when moving, any s ∈ [−1, 1] at rest,

with θ̇ the motor speed expressed at the joint (rad/s or m/s), b the viscous coefficient (N·m·s/rad, N·s/m)
and τ_c the Coulomb level (N·m, N). One backward-Euler step of this set-valued law (the classic
time-stepping treatment of dry friction) sticks exactly when the friction impulse h τ_c can stop the motor,
and otherwise slides against it: no regularisation velocity, no creep under a torque below τ_c, and no
stiffness limit on the step. Drake ignores URDF friction, so the world's drive applies it itself.
"""

from __future__ import annotations

import numpy as np


class FrictionStep:
    """One implicit step of ``step_s`` for motors of the given inertia and friction, its constant factors
    computed once (the drives take one per world step)."""

    def __init__(self, inertia: np.ndarray, step_s: float, viscous: np.ndarray, coulomb: np.ndarray):
        self._inertia = np.asarray(inertia, dtype=float)
        self._step_s = float(step_s)
        self._impulse = step_s * np.asarray(coulomb, dtype=float) / self._inertia
        self._damping = 1.0 + step_s * np.asarray(viscous, dtype=float) / self._inertia

    def __call__(self, velocity: np.ndarray, net_torque: np.ndarray) -> np.ndarray:
        """The motor speed after the step under ``net_torque`` (every torque but friction, held over it)."""
        free = velocity + self._step_s * net_torque / self._inertia
        sliding = (free - np.sign(free) * self._impulse) / self._damping
        return np.where(np.abs(free) <= self._impulse, 0.0, sliding)


def friction_step(velocity: np.ndarray, net_torque: np.ndarray, inertia: np.ndarray, step_s: float,
                  viscous: np.ndarray, coulomb: np.ndarray) -> np.ndarray:
    """The motor speed after one implicit step of ``step_s`` under ``net_torque`` (every torque but friction,
    held over the step)."""
    return FrictionStep(inertia, step_s, viscous, coulomb)(velocity, net_torque)
