"""A tool point's forward kinematics over many joint vectors at once (numpy), read from a Drake plant.

The executive logs one joint vector per control tick, and every metric is a distance of the tool point, so
the tool point of each logged row is wanted: thousands of rows a run. Drake computes one configuration per
call (about 10 µs each); this walks the kinematic chain from the tool's body to the world once for all rows,
with the chain's fixed poses and joint axes read from the plant, so it is Drake's geometry, evaluated
column-wise. Per joint of the chain, with F its frame on the parent body P and M its frame on the child C,
a point p_C of C is at

    p_P = p_PF + R_PF (p_FM(q) + R_FM(q) (p_MC + R_MC p_C)),

R_FM(q) the rotation by q about a revolute joint's axis (Rodrigues), p_FM(q) = q · axis for a prismatic
joint, and X_FM fixed for a weld. Positions in m, angles in rad.
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Frame, ModelInstanceIndex

from csm_pipeline.errors import ModelFileError

CHAIN_JOINTS = ("revolute", "prismatic", "weld")


class ToolPointKinematics:
    """p_WT for rows of joint positions: ``points(q)`` with q (K, n) the instance's positions → (K, 3) m.

    ``plant`` must be finalised; its only positions are the instance's (the worlds and the robot's plant)."""

    def __init__(self, plant: MultibodyPlant, instance: ModelInstanceIndex, frame: Frame, p_FT: np.ndarray):
        self._n = plant.num_positions(instance)
        if plant.num_positions() != self._n:
            raise ModelFileError(
                plant.GetModelInstanceName(instance),
                f"the plant has {plant.num_positions()} positions beyond the robot's {self._n}; "
                "tool-point kinematics reads the robot's alone",
            )
        X_BF = frame.GetFixedPoseInBodyFrame()
        self._p_B = X_BF.rotation().matrix() @ np.asarray(p_FT, dtype=float).reshape(3) + X_BF.translation()
        parents = {
            plant.get_joint(index).child_body().index(): plant.get_joint(index) for index in plant.GetJointIndices()
        }
        self._chain = []  # from the tool's body up to the world: per joint its constant parts
        body = frame.body()
        while body.index() != plant.world_body().index():
            joint = parents[body.index()]
            kind = joint.type_name()
            if kind not in CHAIN_JOINTS:
                raise ModelFileError(
                    plant.GetModelInstanceName(instance),
                    f"joint {joint.name()} is {kind}; tool-point kinematics allows {', '.join(CHAIN_JOINTS)}",
                )
            X_PF = joint.frame_on_parent().GetFixedPoseInBodyFrame()
            X_MC = joint.frame_on_child().GetFixedPoseInBodyFrame().inverse()
            axis, X_FM = None, None
            if kind == "revolute":
                axis = np.asarray(joint.revolute_axis(), dtype=float)
            elif kind == "prismatic":
                axis = np.asarray(joint.translation_axis(), dtype=float)
            else:
                X_FM = joint.X_FM()
            column = joint.position_start() if kind != "weld" else -1
            self._chain.append(
                (
                    kind,
                    column,
                    axis,
                    X_FM,
                    X_PF.rotation().matrix(),
                    X_PF.translation(),
                    X_MC.rotation().matrix(),
                    X_MC.translation(),
                )
            )
            body = joint.parent_body()

    def points(self, q: np.ndarray) -> np.ndarray:
        """(K, 3) tool points in the world (m) for joint positions q (K, n) (rad for revolute, m for prismatic)."""
        q = np.asarray(q, dtype=float)
        if q.ndim != 2 or q.shape[1] != self._n:
            raise ValueError(f"q must be (rows, {self._n}), got {q.shape}")
        p = np.broadcast_to(self._p_B, (q.shape[0], 3))
        for kind, column, axis, X_FM, R_PF, p_PF, R_MC, p_MC in self._chain:
            p = p @ R_MC.T + p_MC  # in M
            if kind == "revolute":
                angle = q[:, column : column + 1]
                along = (p @ axis)[:, None] * axis
                p = along + (p - along) * np.cos(angle) + np.cross(axis, p) * np.sin(angle)
            elif kind == "prismatic":
                p = p + q[:, column : column + 1] * axis
            else:
                p = p @ X_FM.rotation().matrix().T + X_FM.translation()
            p = p @ R_PF.T + p_PF  # in P
        return np.ascontiguousarray(p)
