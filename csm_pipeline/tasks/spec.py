"""Typed task configuration: the robot, its tool point, the part, task limits and the sequence of steps.

Units and names follow Drake's monogram notation: ``p_WT`` is the position of the tool point T measured and
expressed in the world W (metres); ``p_FT`` is the tool point T from the robot's tool frame F (the flange
named by ``robot.yaml``'s ``tool_frame``); ``p_TP`` is the part's centre of mass P from the tool point, in
tool axes. Orientations are roll-pitch-yaw in degrees (``rpy_deg``, Drake's ``RollPitchYaw`` convention:
R_WT = Rz(yaw) Ry(pitch) Rx(roll)). Joint values ``q`` are in rad (revolute) or m (prismatic).
"""

from __future__ import annotations

from dataclasses import dataclass

MOVE_KINDS = ("gross", "fine")
DEFAULT_EFFORT_FRACTION = 0.8


def _fmt(values: tuple[float, ...]) -> str:
    return "[" + ", ".join(f"{v:g}" for v in values) + "]"


@dataclass(frozen=True)
class PoseTarget:
    """A tool-point pose in the world, X_WT: position ``p_WT`` (m), orientation ``rpy_deg``."""

    p_WT: tuple[float, float, float]
    rpy_deg: tuple[float, float, float]

    def describe(self) -> str:
        return f"p_WT={_fmt(self.p_WT)} m rpy_deg={_fmt(self.rpy_deg)}"


@dataclass(frozen=True)
class JointTarget:
    """Joint values, one per joint (rad or m)."""

    q: tuple[float, ...]

    def describe(self) -> str:
        return f"q={_fmt(self.q)}"


@dataclass(frozen=True)
class HomeTarget:
    """The robot's home configuration (``home_q`` of its ``robot.yaml``)."""

    def describe(self) -> str:
        return "home"


Target = PoseTarget | JointTarget | HomeTarget


@dataclass(frozen=True)
class MoveStep:
    """A motion to ``target``: ``gross`` (TOPP-RA through ``via`` points) or ``fine`` (straight tool-point line,
    Ruckig). ``tolerance_mm`` is the settle tolerance of the tool point at the target; ``speed_limit_mm_s``
    (fine moves only, None: none) caps the tool point's speed along the line at speed factor 1 (a guarded
    approach, an insertion), scaled by the fine speed factor like the joint velocity limits."""

    kind: str
    target: Target
    tolerance_mm: float
    via: tuple[Target, ...] = ()
    name: str = ""
    speed_limit_mm_s: float | None = None


@dataclass(frozen=True)
class GraspStep:
    """Close the gripper on the part: from here on the arm carries it."""

    name: str = ""


@dataclass(frozen=True)
class ReleaseStep:
    """Open the gripper: the part stays where it is."""

    name: str = ""


@dataclass(frozen=True)
class DwellStep:
    """Hold still for ``duration_s``."""

    duration_s: float
    name: str = ""


Step = MoveStep | GraspStep | ReleaseStep | DwellStep


@dataclass(frozen=True)
class ToolPoint:
    """The tool point T: fixed at ``p_FT`` in the robot's tool frame F (``frame``; None = the robot's)."""

    frame: str | None = None
    p_FT: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Part:
    """The workpiece: mass, rotational inertia about its centre of mass P (Ixx, Iyy, Izz, Ixy, Ixz, Iyz in tool
    axes while grasped) and the grasp offset ``p_TP`` (P from the tool point, in tool axes)."""

    name: str
    mass_kg: float
    inertia_kgm2: tuple[float, float, float, float, float, float]
    p_TP: tuple[float, float, float]


@dataclass(frozen=True)
class TaskLimits:
    """Nominal limits for this task where they differ from the robot's (None = the robot's), per joint, before
    speed scaling; and the fraction of each actuator's effort limit the planner may use (the rest is headroom
    for feedback)."""

    velocity_limits: tuple[float, ...] | None = None
    acceleration_limits: tuple[float, ...] | None = None
    jerk_limits: tuple[float, ...] | None = None
    effort_fraction: float = DEFAULT_EFFORT_FRACTION


@dataclass(frozen=True)
class Task:
    """A task file: ``name`` is its file stem, ``source`` its path (named in every error about it)."""

    name: str
    title: str
    source: str
    robot: str
    tool: ToolPoint
    part: Part | None
    limits: TaskLimits
    start: Target
    steps: tuple[Step, ...]

    def to_dict(self) -> dict:
        """A JSON-ready summary (used by ``csm-pipeline tasks --json``)."""
        counts = {kind: 0 for kind in (*MOVE_KINDS, "grasp", "release", "dwell")}
        for step in self.steps:
            counts[step.kind if isinstance(step, MoveStep) else step_type(step)] += 1
        return {
            "name": self.name,
            "title": self.title,
            "robot": self.robot,
            "source": self.source,
            "steps": len(self.steps),
            "step_counts": counts,
            "part": None if self.part is None else {"name": self.part.name, "mass_kg": self.part.mass_kg},
        }


def step_type(step: Step) -> str:
    """The YAML ``type`` of a step: move, grasp, release or dwell."""
    return {MoveStep: "move", GraspStep: "grasp", ReleaseStep: "release", DwellStep: "dwell"}[type(step)]
