"""Typed description of a loaded robot: joints, limits, tool frame, gravity.

Units: positions in rad (revolute) or m (prismatic); velocities rad/s or m/s; accelerations rad/s² or m/s²;
jerks rad/s³ or m/s³; efforts N·m or N; armature (reflected rotor inertia) kg·m² or kg; gravity m/s².
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from csm_pipeline.robots.drive import DriveParameters

JOINT_KINDS = ("revolute", "prismatic")


@dataclass(frozen=True)
class JointSpec:
    """One actuated single-degree-of-freedom joint, in the plant's velocity order."""

    name: str
    kind: str
    position_lower: float
    position_upper: float
    velocity_limit: float
    acceleration_limit: float
    jerk_limit: float
    effort_limit: float
    armature: float

    @property
    def letter(self) -> str:
        """'R' for revolute, 'P' for prismatic (the robotics shorthand, e.g. RRPRRR)."""
        return "R" if self.kind == "revolute" else "P"


@dataclass(frozen=True)
class RobotSpec:
    """What the rest of the pipeline needs to know about a robot, independent of Drake objects.

    ``limit_sources`` says, per limit kind, where the values came from (``model``, ``robot.yaml`` or
    ``derived: <rule>``) so reports can be honest about assumed numbers.
    """

    name: str
    title: str
    source: str
    model_path: Path
    joints: tuple[JointSpec, ...]
    tool_frame: str
    gravity_mps2: tuple[float, float, float]
    home_q: tuple[float, ...]
    limit_sources: dict[str, str]
    content_sha256: str
    drive: DriveParameters | None = None
    home_resonance_hz: tuple[float, ...] | None = None  # per joint, locked-motor, at home_q (None: no drive)

    @property
    def num_joints(self) -> int:
        return len(self.joints)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def joint_types(self) -> str:
        return "".join(j.letter for j in self.joints)

    def _column(self, attribute: str) -> np.ndarray:
        return np.array([getattr(j, attribute) for j in self.joints], dtype=float)

    @property
    def position_lower(self) -> np.ndarray:
        return self._column("position_lower")

    @property
    def position_upper(self) -> np.ndarray:
        return self._column("position_upper")

    @property
    def velocity_limits(self) -> np.ndarray:
        return self._column("velocity_limit")

    @property
    def acceleration_limits(self) -> np.ndarray:
        return self._column("acceleration_limit")

    @property
    def jerk_limits(self) -> np.ndarray:
        return self._column("jerk_limit")

    @property
    def effort_limits(self) -> np.ndarray:
        return self._column("effort_limit")

    @property
    def armature(self) -> np.ndarray:
        return self._column("armature")

    def to_dict(self) -> dict:
        """A JSON-ready summary (used by ``csm-pipeline robots --json``)."""
        return {
            "name": self.name,
            "title": self.title,
            "dof": self.num_joints,
            "joint_types": self.joint_types,
            "source": self.source,
            "model_path": str(self.model_path),
            "tool_frame": self.tool_frame,
            "gravity_mps2": list(self.gravity_mps2),
            "home_q": list(self.home_q),
            "limit_sources": dict(self.limit_sources),
            "drive": None if self.drive is None else self.drive.to_dict(self.joint_names),
            "lowest_resonance_hz": None
            if self.home_resonance_hz is None
            else dict(zip(self.joint_names, self.home_resonance_hz, strict=True)),
            "joints": [
                {
                    "name": j.name,
                    "kind": j.kind,
                    "position_lower": j.position_lower,
                    "position_upper": j.position_upper,
                    "velocity_limit": j.velocity_limit,
                    "acceleration_limit": j.acceleration_limit,
                    "jerk_limit": j.jerk_limit,
                    "effort_limit": j.effort_limit,
                    "armature": j.armature,
                }
                for j in self.joints
            ],
        }
