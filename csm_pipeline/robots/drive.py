"""The drives of a robot as its ``robot.yaml`` states them (section ``drive:``, one value per joint).

Every quantity is expressed at the joint (reflected through the gear), in the joint's units: rad or m for
positions, so inertias are kg·m² (kg for a prismatic joint), stiffnesses N·m/rad (N/m), damping and
viscous friction N·m·s/rad (N·s/m), Coulomb friction N·m (N).

* ``motor_inertia``: reflected rotor inertia J_m (the model's armature when the model states one);
* ``stiffness`` K and ``damping`` D: the transmission between motor and link (the two-mass model of
  Spong 1987): τ_transmitted = K (θ_m − q) + D (θ̇_m − q̇);
* ``viscous_friction`` b and ``coulomb_friction`` τ_c: on the motor side;
* ``gear_ratio``: motor radians per joint radian (per metre for a prismatic joint);
* ``encoder_counts_per_rev``: motor encoder counts per motor revolution, so the joint-side resolution is
  2π / (counts × gear_ratio) rad (m);
* ``current_loop_bandwidth_hz``: the torque (current) loop, a first-order lag of this corner frequency.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from csm_pipeline.config import as_float_list, check_fields
from csm_pipeline.errors import ConfigError


@dataclass(frozen=True)
class DriveParameters:
    """Per-joint drive parameters (arrays of length n, units in the module docstring)."""

    motor_inertia: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    viscous_friction: np.ndarray
    coulomb_friction: np.ndarray
    gear_ratio: np.ndarray
    encoder_counts_per_rev: np.ndarray
    current_loop_bandwidth_hz: np.ndarray

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    @property
    def num_joints(self) -> int:
        return len(self.stiffness)

    @property
    def encoder_resolution(self) -> np.ndarray:
        """Joint-side position per encoder count, rad (m)."""
        return 2.0 * np.pi / (self.encoder_counts_per_rev * self.gear_ratio)

    def to_dict(self, joint_names: tuple[str, ...]) -> dict[str, dict[str, float]]:
        """``{parameter: {joint name: value}}``, JSON-ready."""
        return {
            name: {joint: float(value) for joint, value in zip(joint_names, getattr(self, name), strict=True)}
            for name in self.field_names()
        }


_POSITIVE = {"motor_inertia", "stiffness", "gear_ratio", "encoder_counts_per_rev", "current_loop_bandwidth_hz"}


def read_drive(data: Any, source: str) -> DriveParameters:
    """Parse the ``drive:`` mapping of a robot.yaml (lengths are checked against the joints by the loader)."""
    if not isinstance(data, dict):
        raise ConfigError(source, "drive", data, "must be a mapping of per-joint lists")
    names = set(DriveParameters.field_names())
    check_fields(data, source, "drive", names, set())
    values = {}
    for name in DriveParameters.field_names():
        field = f"drive.{name}"
        listed = np.asarray(as_float_list(data[name], source, field, positive=name in _POSITIVE), dtype=float)
        if name not in _POSITIVE and np.any(listed < 0):
            k = int(np.flatnonzero(listed < 0)[0])
            raise ConfigError(source, f"{field}[{k}]", float(listed[k]), "must be >= 0")
        values[name] = listed
    lengths = {len(v) for v in values.values()}
    if len(lengths) != 1:
        raise ConfigError(
            source, "drive", {k: len(v) for k, v in values.items()}, "every list needs one entry per joint"
        )
    return DriveParameters(**values)


def check_drive_joints(drive: DriveParameters, n: int, source: str) -> None:
    if drive.num_joints != n:
        raise ConfigError(
            source, "drive", f"{drive.num_joints} entries per list", f"must have one entry per joint ({n})"
        )


def locked_motor_resonance_hz(stiffness: np.ndarray, link_inertia: np.ndarray) -> np.ndarray:
    """Per joint, f = √(K / M_jj) / 2π (Hz): the link swinging on its transmission with the motor held, M_jj
    the link-side diagonal inertia (rotor excluded)."""
    return np.sqrt(np.asarray(stiffness, dtype=float) / np.asarray(link_inertia, dtype=float)) / (2.0 * math.pi)
