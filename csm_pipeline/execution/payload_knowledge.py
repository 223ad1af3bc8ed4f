"""What the controllers are told of the part they carry: the tool/payload data a robot program declares at
grasp and clears at release.

``none``: nothing (the controllers model the bare arm). ``declared``: the part's ten inertial parameters in
the hand body's frame, with the declared mass and inertia scaled by 1 + ``error`` (a heavier or lighter
declaration than the truth; the centre of mass stays where it is, so every parameter scales by 1 + error).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from csm_pipeline.errors import ConfigError
from csm_pipeline.robots import Robot
from csm_pipeline.robots.inertial_parameters import transform
from csm_pipeline.tasks import Task
from csm_pipeline.world.payload import part_parameters

PAYLOAD_KNOWLEDGE = ("none", "declared")
ERROR_RANGE = (-0.5, 1.0)  # exclusive: a declared mass of at least half and below twice the truth


@dataclass(frozen=True)
class PayloadKnowledge:
    knowledge: str = "declared"
    error: float = 0.0  # relative error of the declared mass and inertia

    def checked(self) -> PayloadKnowledge:
        if self.knowledge not in PAYLOAD_KNOWLEDGE:
            raise ConfigError("run", "payload_knowledge", self.knowledge, f"allowed: {', '.join(PAYLOAD_KNOWLEDGE)}")
        low, high = ERROR_RANGE
        if isinstance(self.error, bool) or not (np.isfinite(self.error) and low < self.error < high):
            raise ConfigError("run", "payload_error", self.error, f"must be a number with {low:g} < F < {high:g}")
        return self

    def declared(self, robot: Robot, task: Task) -> np.ndarray | None:
        """The parameters the controllers are given at grasp, about the origin of the robot's hand body (the
        body of its tool frame) in its axes (None: they are given nothing). The task's tool frame may sit on
        another body welded to the hand."""
        if self.knowledge == "none" or task.part is None:
            return None
        plant = robot.plant
        tool = plant.GetFrameByName(task.tool.frame or robot.spec.tool_frame, robot.model_instance)
        pi_T = part_parameters(tool, np.asarray(task.tool.p_FT, dtype=float), task.part)  # in the tool's body
        hand = robot.tool_frame.body()
        if tool.body().index() != hand.index():
            X_HT = _fixed_pose(robot, hand.body_frame(), tool.body().body_frame(), task.source)
            pi_T = transform(pi_T, X_HT.rotation().matrix(), X_HT.translation())
        return (1.0 + self.error) * pi_T


def _fixed_pose(robot: Robot, hand_frame, body_frame, where: str):
    """The pose of ``body_frame`` in ``hand_frame``; an error unless the two are welded together."""
    plant = robot.plant
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(0)
    poses = []
    for q in (robot.spec.home_q, rng.uniform(robot.spec.position_lower, robot.spec.position_upper)):
        plant.SetPositions(context, np.asarray(q, dtype=float))
        poses.append(body_frame.CalcPose(context, hand_frame))
    if not poses[0].IsNearlyEqualTo(poses[1], 1e-9):
        raise ConfigError(
            where,
            "tool.frame",
            body_frame.body().name(),
            f"a declared part must be held by {robot.spec.name}'s hand body "
            f"{hand_frame.body().name()!r} or a body welded to it",
        )
    return poses[0]
