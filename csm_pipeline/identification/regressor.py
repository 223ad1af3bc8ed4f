"""The arm's torque as a linear function of its parameters: τ = Y(q, q̇, q̈) π.

π holds, per joint k (the plant's velocity order), the ten inertial parameters of the rigid group its joint
moves (the joint's child link and every link welded to it, about the child link's frame origin, in its axes;
:mod:`csm_pipeline.robots.inertial_parameters`' order), then per joint the reflected rotor inertia (armature,
torque a_k q̈_k), the viscous friction b_k (b_k q̇_k) and the Coulomb friction τ_c,k (τ_c,k sign q̇_k). The rigid
part is Pinocchio's ``computeJointTorqueRegressor`` (Atkeson, An & Hollerbach 1986), its columns reordered to this
project's; :func:`drake_parameters` reads π off a Drake plant, so Y π can be checked against Drake's own inverse
dynamics.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Context

from csm_pipeline.robots import Robot
from csm_pipeline.robots.inertial_parameters import (
    NUM_PARAMETERS,
    PARAMETER_NAMES,
    pack,
    transform,
)
from csm_pipeline.robots.loader import actuated_joints
from csm_pipeline.robots.pinocchio_reference import pinocchio_model

# Pinocchio's dynamic parameters are [m, mc, Ixx, Ixy, Iyy, Ixz, Iyz, Izz]; ours [m, h, Ixx, Iyy, Izz, Ixy, Ixz, Iyz]
_FROM_PINOCCHIO = np.array([0, 1, 2, 3, 4, 6, 9, 5, 7, 8])
DRIVE_PARAMETERS = ("armature", "viscous", "coulomb")


class Regressor:
    """Y(q, q̇, q̈) of a robot's model file (its kinematics; the parameters are what Y multiplies)."""

    def __init__(self, robot: Robot):
        self.model, order = pinocchio_model(pin, robot)
        self.data = self.model.createData()
        self.num_joints = n = robot.spec.num_joints
        self.joint_names = robot.spec.joint_names
        self._q_index = order  # our joint k is Pinocchio's q[order[k]] (every joint has one coordinate)
        self._v_index = np.array([self.model.joints[self.model.getJointId(name)].idx_v for name in self.joint_names])
        ids = [self.model.getJointId(name) for name in self.joint_names]
        self._columns = np.concatenate([NUM_PARAMETERS * (i - 1) + _FROM_PINOCCHIO for i in ids])
        links = [f"{name}." for name in self.joint_names]
        self.parameter_names = tuple(f"{link}{p}" for link in links for p in PARAMETER_NAMES) + tuple(
            f"{name}.{kind}" for kind in DRIVE_PARAMETERS for name in self.joint_names
        )
        self.num_parameters = (NUM_PARAMETERS + len(DRIVE_PARAMETERS)) * n

    def rigid(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """(N, n, 10 n): the rigid-body columns at each row of q, v, a (N, n)."""
        n = self.num_joints
        out = np.empty((len(q), n, NUM_PARAMETERS * n))
        qp, vp, ap = (np.zeros(self.model.nq), np.zeros(self.model.nv), np.zeros(self.model.nv))
        for k, (qk, vk, ak) in enumerate(zip(q, v, a, strict=True)):
            qp[self._q_index], vp[self._v_index], ap[self._v_index] = qk, vk, ak
            Y = pin.computeJointTorqueRegressor(self.model, self.data, qp, vp, ap).reshape(self.model.nv, -1)
            out[k] = Y[self._v_index][:, self._columns]
        return out

    def __call__(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """(N, n, 13 n): the rigid columns, then armature, viscous and Coulomb per joint."""
        q, v, a = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (q, v, a))
        n = self.num_joints
        rows = np.arange(n)
        drive = np.zeros((len(q), n, len(DRIVE_PARAMETERS) * n))
        drive[:, rows, rows] = a
        drive[:, rows, n + rows] = v
        drive[:, rows, 2 * n + rows] = np.sign(v)
        return np.concatenate((self.rigid(q, v, a), drive), axis=2)


def drake_parameters(
    plant: MultibodyPlant,
    context: Context,
    instance,
    armature: np.ndarray,
    viscous: np.ndarray | None = None,
    coulomb: np.ndarray | None = None,
) -> np.ndarray:
    """π (13 n) of the plant's links as ``context`` holds them (a world's model error included), with the given
    armature and friction per joint (None: none)."""
    joints = actuated_joints(plant, instance)
    n = len(joints)
    rigid = []
    for joint in joints:
        child = joint.child_body()
        total = np.zeros(NUM_PARAMETERS)
        for body in plant.GetBodiesWeldedTo(child):
            if body.index() == plant.world_body().index():
                continue
            inertia = body.CalcSpatialInertiaInBodyFrame(context)
            mass = inertia.get_mass()
            pi_body = pack(mass, mass * inertia.get_com(), inertia.CalcRotationalInertia().CopyToFullMatrix3())
            X = plant.CalcRelativeTransform(context, child.body_frame(), body.body_frame())
            total += transform(pi_body, X.rotation().matrix(), X.translation())
        rigid.append(total)
    zeros = np.zeros(n)
    return np.concatenate(
        [
            *rigid,
            np.asarray(armature, dtype=float),
            zeros if viscous is None else np.asarray(viscous, dtype=float),
            zeros if coulomb is None else np.asarray(coulomb, dtype=float),
        ]
    )
