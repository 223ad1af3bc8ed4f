"""The robot as Pinocchio models it: the independent reference the tests and benchmarks check Drake and the
table against, and the kinematics of the identification's regressor. Only its callers import Pinocchio (``pin``):
the caller passes the imported module, so importing this one costs nothing without it."""

from __future__ import annotations

from types import ModuleType

import numpy as np

from csm_pipeline.robots.loader import Robot


def pinocchio_model(pin: ModuleType, robot: Robot):
    """Pinocchio's model of ``robot``'s URDF, with its gravity and the reflected rotor inertia (armature) the
    robot states (``robot.yaml``'s ``armature``, else its drives' motor inertia), and the index of each of our
    joints in Pinocchio's ``q`` (all joints 1-DOF): ``(model, order)``."""
    model = pin.buildModelFromUrdf(str(robot.spec.model_path))
    model.gravity.linear = np.asarray(robot.spec.gravity_mps2)
    order = np.array([model.joints[model.getJointId(name)].idx_q for name in robot.spec.joint_names])
    stated = robot.description.armature
    if stated is None and robot.description.drive is not None:
        stated = robot.description.drive.motor_inertia
    if stated is not None:
        model.armature[order] = np.asarray(stated)
    return model, order
