"""The drive feedforward of ``csm`` and ``computed-torque``: friction and the transmission, from the datasheet.

A cell that knows its arm's rigid-body model also knows its drives' datasheet (the robot.yaml ``drive:``
section): the motor-side friction and the transmission stiffness. Two terms use it (the world's own values,
drawn around the datasheet's, are never seen):

* **friction**: τ_f = b̂ θ̇_d + τ̂_c tanh(θ̇_d / v_s) per joint, added to the model torque. The velocity is the
  plan's θ̇_d, exact and noise-free, not the measured one (a measured sign flickers at rest). The smooth sign's
  scale is v_s = ``COULOMB_SPEED_FRACTION`` × the joint's velocity limit: a joint moving at 1 % of its limit gets
  the whole Coulomb torque to within 1e-8 (tanh 10), so the friction is compensated in full along a move; at a
  reversal (the lift and retract reverse the moves before them) the feedforward changes sign over 2 v_s / |θ̈_d|
  instead of stepping by 2 τ̂_c within one tick. **At rest**
  (θ̇_d = 0: the settle waits, the dwells) the Coulomb term is zero: which way the motor sticks is not known,
  and a guessed sign would drive the stuck motor into a stick-slip cycle; the servo's integral holds it.
* **transmission**: the encoders read the motors, and a link under load τ sits K⁻¹τ behind its motor. The motor
  setpoint becomes θ_m,d = θ_d + K̂⁻¹ (τ_model − Ĵ_m θ̈_d) and its rate θ̇_d + the backward difference of that
  offset over one tick, so that the link, not the motor, lands on θ_d (the static compensation of De Luca 2000;
  Spong 1987's flexible-joint feedforward to first order in K⁻¹). The transmission carries the rigid model's
  torque less what spins the rotor itself (Ĵ_m θ̈_d, the armature part of J) and less the friction, both of
  which act on the motor side of it. (Leaving the rotor's part in would jump the setpoint wherever a gross
  move's acceleration jumps: on the Stanford arm's soft wrist roll, K = 9.3 N·m/rad, by 0.06 rad in a tick.)
  The offset reaches the servo through a first-order filter at the joint's servo bandwidth ω: where the link
  torque does jump (a gross move's acceleration steps, the part's weight at grasp) a setpoint faster than the
  loop only kicks the motor (its rate term, K_d Δδ / T, commanded 7.8 × joint 1's torque limit for one tick on
  the default run), while through the filter it moves at ω Δδ at most; at rest the offset is exact.

The compiled tick applies both (:mod:`csm_pipeline.execution._servo`); zeros switch a term off.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from csm_pipeline.errors import ConfigError
from csm_pipeline.robots.drive import DriveParameters

FRICTION = "friction"
TRANSMISSION = "transmission"
DRIVE_TERMS = (FRICTION, TRANSMISSION)
COULOMB_SPEED_FRACTION = 1e-3


@dataclass(frozen=True)
class DriveFeedforward:
    """Per joint: viscous b̂ (N·m·s/rad), Coulomb τ̂_c (N·m), smooth-sign scale v_s (rad/s), compliance 1/K̂
    (rad/(N·m)) and motor inertia Ĵ_m (kg·m²); zeros: the term is off (N, m, kg for a prismatic joint)."""

    viscous: np.ndarray
    coulomb: np.ndarray
    coulomb_speed: np.ndarray
    compliance: np.ndarray
    motor_inertia: np.ndarray

    @classmethod
    def none(cls, n: int) -> DriveFeedforward:
        zeros = np.zeros(n)
        return cls(zeros, zeros, zeros, zeros, zeros)

    @classmethod
    def from_datasheet(
        cls, drive: DriveParameters, velocity_limits: np.ndarray, terms: tuple[str, ...]
    ) -> DriveFeedforward:
        check_drive_terms(terms)
        n = drive.num_joints
        off = np.zeros(n)
        friction = FRICTION in terms
        return cls(
            viscous=np.array(drive.viscous_friction, dtype=float) if friction else off,
            coulomb=np.array(drive.coulomb_friction, dtype=float) if friction else off,
            coulomb_speed=COULOMB_SPEED_FRACTION * np.asarray(velocity_limits, dtype=float) if friction else off,
            compliance=1.0 / np.asarray(drive.stiffness, dtype=float) if TRANSMISSION in terms else off,
            motor_inertia=np.array(drive.motor_inertia, dtype=float),
        )

    def offset_pole(self, bandwidth_rad_s: np.ndarray, period_s: float) -> np.ndarray:
        """Per joint, the pole β = exp(−ω T) of the offset's filter (0 where the transmission term is off)."""
        return np.where(self.compliance != 0.0, np.exp(-np.asarray(bandwidth_rad_s, dtype=float) * period_s), 0.0)

    @property
    def terms(self) -> tuple[str, ...]:
        """The terms that are on."""
        on = {FRICTION: bool(np.any(self.viscous) or np.any(self.coulomb)), TRANSMISSION: bool(np.any(self.compliance))}
        return tuple(term for term in DRIVE_TERMS if on[term])

    def friction(self, v_d: np.ndarray) -> np.ndarray:
        """τ_f at the desired velocity (the compiled tick's formula, for checks)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            sign = np.where(self.coulomb != 0.0, np.tanh(np.asarray(v_d) / self.coulomb_speed), 0.0)
        return self.viscous * v_d + self.coulomb * sign


def check_drive_terms(terms: tuple[str, ...]) -> tuple[str, ...]:
    unknown = [t for t in terms if t not in DRIVE_TERMS]
    if unknown or len(set(terms)) != len(terms):
        raise ConfigError(
            "--drive-feedforward",
            "drive_feedforward",
            ",".join(terms),
            f"allowed: a comma list of {', '.join(DRIVE_TERMS)} (each once), or none",
        )
    return terms
