"""Tool-point kinematics over many rows agrees with Drake's one-configuration CalcPointsPositions."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import BallRpyJoint, FixedOffsetFrame, RevoluteJoint, SpatialInertia, UnitInertia

from csm_pipeline.errors import ModelFileError
from csm_pipeline.robots import load_robot, shipped_robot_names
from csm_pipeline.robots.kinematics import ToolPointKinematics

NUM_ROWS = 60


@pytest.fixture(scope="module", params=shipped_robot_names())
def robot(request):
    return load_robot(request.param)


def _rows(robot, seed: int) -> np.ndarray:
    lower, upper = robot.spec.position_lower, robot.spec.position_upper
    rng = np.random.default_rng(seed)
    return rng.uniform(np.maximum(lower, -np.pi), np.minimum(upper, np.pi), size=(NUM_ROWS, robot.spec.num_joints))


@pytest.mark.parametrize("p_FT", [(0.0, 0.0, 0.0), (0.03, -0.02, 0.11)])
@pytest.mark.parametrize("seed", [0, 1])
def test_tool_points_match_drake(robot, p_FT, seed):
    plant, frame = robot.plant, robot.tool_frame
    q = _rows(robot, seed)
    points = ToolPointKinematics(plant, robot.model_instance, frame, np.array(p_FT)).points(q)
    context = plant.CreateDefaultContext()
    for row, point in zip(q, points, strict=True):
        plant.SetPositions(context, row)
        expected = plant.CalcPointsPositions(context, frame, np.array(p_FT).reshape(3, 1), plant.world_frame())[:, 0]
        np.testing.assert_allclose(point, expected, rtol=0.0, atol=1e-12)


def test_every_body_of_the_chain(robot):
    """The tool on each body of the arm in turn (every joint of the chain as the last one)."""
    plant = robot.plant
    q = _rows(robot, 2)
    context = plant.CreateDefaultContext()
    for index in plant.GetBodyIndices(robot.model_instance):
        frame = plant.get_body(index).body_frame()
        points = ToolPointKinematics(plant, robot.model_instance, frame, np.array([0.01, 0.02, 0.03])).points(q)
        for row, point in zip(q[:5], points[:5], strict=True):
            plant.SetPositions(context, row)
            expected = plant.CalcPointsPositions(
                context, frame, np.array([[0.01], [0.02], [0.03]]), plant.world_frame()
            )[:, 0]
            np.testing.assert_allclose(point, expected, rtol=0.0, atol=1e-12)


def _two_link_plant(second_joint: str) -> tuple[MultibodyPlant, object]:
    plant = MultibodyPlant(time_step=0.0)
    instance = plant.AddModelInstance("arm")
    inertia = SpatialInertia(1.0, np.zeros(3), UnitInertia.SolidSphere(0.1))
    upper = plant.AddRigidBody("upper", instance, inertia)
    lower = plant.AddRigidBody("lower", instance, inertia)
    plant.AddJoint(RevoluteJoint("shoulder", plant.world_frame(), upper.body_frame(), [0.0, 0.0, 1.0]))
    F = plant.AddFrame(
        FixedOffsetFrame("F", upper.body_frame(), RigidTransform(RollPitchYaw(0.1, 0.2, 0.3), [0, 0, 0.5]))
    )
    M = plant.AddFrame(
        FixedOffsetFrame("M", lower.body_frame(), RigidTransform(RollPitchYaw(-0.4, 0.0, 0.7), [0.1, 0, 0]))
    )
    if second_joint == "ball":
        plant.AddJoint(BallRpyJoint("elbow", F, M))
    else:
        plant.AddJoint(RevoluteJoint("elbow", F, M, [0.0, 1.0, 0.0]))
    plant.Finalize()
    return plant, instance


def test_offset_frames_on_both_sides_of_a_joint():
    plant, instance = _two_link_plant("revolute")
    frame = plant.GetBodyByName("lower").body_frame()
    q = np.random.default_rng(3).uniform(-3, 3, size=(20, 2))
    points = ToolPointKinematics(plant, instance, frame, np.array([0.2, 0.0, 0.1])).points(q)
    context = plant.CreateDefaultContext()
    for row, point in zip(q, points, strict=True):
        plant.SetPositions(context, row)
        expected = plant.CalcPointsPositions(context, frame, np.array([[0.2], [0.0], [0.1]]), plant.world_frame())[:, 0]
        np.testing.assert_allclose(point, expected, rtol=0.0, atol=1e-12)


def test_refuses_a_joint_it_does_not_model():
    plant, instance = _two_link_plant("ball")
    with pytest.raises(ModelFileError, match="joint elbow is ball_rpy"):
        ToolPointKinematics(plant, instance, plant.GetBodyByName("lower").body_frame(), np.zeros(3))


def test_refuses_rows_of_the_wrong_width(robot):
    kinematics = ToolPointKinematics(robot.plant, robot.model_instance, robot.tool_frame, np.zeros(3))
    with pytest.raises(ValueError, match=f"q must be \\(rows, {robot.spec.num_joints}\\)"):
        kinematics.points(np.zeros((3, robot.spec.num_joints + 1)))
