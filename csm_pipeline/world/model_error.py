"""Model error: the world's links and drives differ from the nominal model's by a seeded, valid perturbation.

For a fraction F (0 ≤ F < 0.5) and a seed, every link with mass gets independent factors drawn uniformly:
its mass scaled by a ∈ [1 − F, 1 + F], its rotational inertia about its centre of mass by b ∈ [1 − F, 1 + F],
and its centre of mass moved by a vector drawn uniformly in a ball of radius F × the link's extent. The
extent of a link is the largest of: the distance from its frame origin to its centre of mass, to the
origin of each joint it carries, and its radius of gyration √(tr I_cm / m). Positive factors keep every
inertia physically valid (a central inertia scaled by b > 0 obeys the triangle inequality as before).

Links are drawn in the model's body order, so one seed always gives the same world. The controllers and the
configuration-space table never see these values.

The drives (realistic world) differ from the datasheet too (:func:`draw_drive_perturbation`): per joint, the
transmission stiffness, its damping and the motor inertia by factors in [1 − F, 1 + F], and the Coulomb and
viscous friction by factors in [1 − F_f, 1 + F_f] with the friction error F_f (default
``DEFAULT_FRICTION_ERROR``, 0.3). Dry friction drifts in service: Bittencourt & Gunnarsson (2012, "Static
friction in a robot joint", ASME J. Dyn. Syst. Meas. Control 134(5)) measured an industrial robot joint's
friction changing with its temperature and load torque by amounts of this order, and wear moves it further; the
figure is an assumption of that order, not theirs. A stream of its own per seed, so the links' draw is the same
with or without drives.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex, SpatialInertia

from csm_pipeline.errors import ConfigError
from csm_pipeline.robots.drive import DriveParameters

MAX_MODEL_ERROR = 0.5
DEFAULT_FRICTION_ERROR = 0.3
MAX_FRICTION_ERROR = 1.0  # a factor in [0, 2]: friction may vanish, never turn negative
DRIVE_FACTORS = ("stiffness", "damping", "motor_inertia", "coulomb_friction", "viscous_friction")


@dataclass(frozen=True)
class LinkPerturbation:
    """One link's draw: ``mass_factor`` a, ``inertia_factor`` b, ``com_shift_m`` (3,) in the link frame."""

    body: str
    mass_factor: float
    inertia_factor: float
    com_shift_m: np.ndarray


def check_model_error(fraction: float) -> float:
    if isinstance(fraction, bool) or not isinstance(fraction, (int, float)) or not (0.0 <= fraction < MAX_MODEL_ERROR):
        raise ConfigError("--model-error", "model_error", fraction, f"must be a number in [0, {MAX_MODEL_ERROR:g})")
    return float(fraction)


def check_friction_error(fraction: float) -> float:
    if (
        isinstance(fraction, bool)
        or not isinstance(fraction, (int, float))
        or not (0.0 <= fraction < MAX_FRICTION_ERROR)
    ):
        raise ConfigError(
            "--friction-error", "friction_error", fraction, f"must be a number in [0, {MAX_FRICTION_ERROR:g})"
        )
    return float(fraction)


@dataclass(frozen=True)
class DrivePerturbation:
    """Per joint, the factor each drive parameter of :data:`DRIVE_FACTORS` is scaled by (arrays of n)."""

    factors: dict[str, np.ndarray]

    def apply(self, drive: DriveParameters) -> DriveParameters:
        return replace(drive, **{name: getattr(drive, name) * factor for name, factor in self.factors.items()})

    def to_dict(self, joint_names: tuple[str, ...]) -> dict[str, dict[str, float]]:
        return {name: dict(zip(joint_names, factor.tolist(), strict=True)) for name, factor in self.factors.items()}


def draw_drive_perturbation(num_joints: int, fraction: float, friction_fraction: float, seed: int) -> DrivePerturbation:
    """Factors in [1 − F, 1 + F] for stiffness, damping and motor inertia, in [1 − F_f, 1 + F_f] for friction."""
    fraction, friction_fraction = check_model_error(fraction), check_friction_error(friction_fraction)
    rng = np.random.default_rng([int(seed), 0x647276])  # its own stream: the links' draw does not depend on it
    spread = {"coulomb_friction": friction_fraction, "viscous_friction": friction_fraction}
    return DrivePerturbation(
        {
            name: rng.uniform(1.0 - spread.get(name, fraction), 1.0 + spread.get(name, fraction), size=num_joints)
            for name in DRIVE_FACTORS
        }
    )


def draw_perturbations(extents_m: dict[str, float], fraction: float, seed: int) -> tuple[LinkPerturbation, ...]:
    """One :class:`LinkPerturbation` per link of ``extents_m`` (name → extent, in that order)."""
    fraction = check_model_error(fraction)
    rng = np.random.default_rng([int(seed), 0x6D6F64])  # a stream of its own: other seeded draws stay independent
    draws = []
    for name, extent in extents_m.items():
        mass, inertia = rng.uniform(1.0 - fraction, 1.0 + fraction, size=2)
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        radius = fraction * extent * rng.uniform() ** (1.0 / 3.0)  # uniform in the ball
        draws.append(LinkPerturbation(name, float(mass), float(inertia), radius * direction))
    return tuple(draws)


def perturbed(inertia: SpatialInertia, draw: LinkPerturbation) -> SpatialInertia:
    """The link's spatial inertia (about its frame origin, in its frame) with the draw applied."""
    mass = inertia.get_mass()
    p_com = inertia.get_com()
    central = inertia.Shift(p_com).CalcRotationalInertia()
    return SpatialInertia.MakeFromCentralInertia(
        mass * draw.mass_factor, p_com + draw.com_shift_m, central * draw.inertia_factor
    )


def link_extents(plant: MultibodyPlant, instance: ModelInstanceIndex) -> dict[str, float]:
    """Extent (m) of every link of ``instance`` that has mass, in body order (see the module docstring)."""
    carried: dict[int, list[np.ndarray]] = {}
    for index in plant.GetJointIndices(instance):
        joint = plant.get_joint(index)
        frame = joint.frame_on_parent()
        carried.setdefault(int(frame.body().index()), []).append(frame.GetFixedPoseInBodyFrame().translation())
    extents = {}
    for index in plant.GetBodyIndices(instance):
        body = plant.get_body(index)
        inertia = body.default_spatial_inertia()
        mass = inertia.get_mass()
        if not mass > 0.0:
            continue
        p_com = inertia.get_com()
        central = inertia.Shift(p_com).CalcRotationalInertia()
        gyration = float(np.sqrt(np.trace(central.CopyToFullMatrix3()) / mass))
        lengths = [float(np.linalg.norm(p_com)), gyration]
        lengths += [float(np.linalg.norm(p)) for p in carried.get(int(index), [])]
        extents[body.name()] = max(lengths)
    return extents
