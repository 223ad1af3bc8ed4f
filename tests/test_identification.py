"""Identification's model and estimate, checked against independent references on exact data: the regressor
against Drake's inverse dynamics, the base parameters against those of the true model (Pinocchio's inverse dynamics
of the true arm at other random states, fitted on the base columns), the written robot folder against the
identified base parameters."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from pydrake.multibody.tree import MultibodyForces

from csm_pipeline.identification.consistent import (
    consistent_parameters,
    from_log_cholesky,
    to_log_cholesky,
)
from csm_pipeline.identification.description import (
    identified_description,
    identified_urdf,
)
from csm_pipeline.identification.estimation import (
    base_parameters,
    random_states,
    weighted_least_squares,
)
from csm_pipeline.identification.excitation import design_excitation
from csm_pipeline.identification.regressor import Regressor, drake_parameters
from csm_pipeline.robots import ExactInverseDynamics, load_robot
from csm_pipeline.robots.pinocchio_reference import pinocchio_model
from csm_pipeline.world import WorldConfig
from csm_pipeline.world.truth import truth_plant


def drake_torques(plant, context, q, v, a) -> np.ndarray:
    """Drake's inverse dynamics, gravity included, with the inertias ``context`` holds."""
    forces = MultibodyForces(plant)
    out = []
    for qk, vk, ak in zip(q, v, a, strict=True):
        plant.SetPositionsAndVelocities(context, np.concatenate((qk, vk)))
        plant.CalcForceElementsContribution(context, forces)
        out.append(plant.CalcInverseDynamics(context, ak, forces))
    return np.array(out)


@pytest.fixture(scope="module")
def stanford():
    robot = load_robot("stanford_arm")
    regressor = Regressor(robot)
    q, v, a = random_states(robot.spec.position_lower, robot.spec.position_upper)
    base = base_parameters(regressor(q, v, a).reshape(-1, regressor.num_parameters), regressor.parameter_names)
    return robot, regressor, base


@pytest.fixture(scope="module")
def true_world(stanford):
    """The ideal world with 10 % link error (seed 3): its plant, a context holding its inertias, its π."""
    robot, _, _ = stanford
    truth = truth_plant(robot, WorldConfig("ideal", 0.1, 3))
    context = truth.plant.CreateDefaultContext()
    truth.set_inertias(context)
    pi = drake_parameters(truth.plant, context, truth.instance, robot.spec.armature)
    return truth.plant, context, pi


@pytest.mark.parametrize("name", ["stanford_arm", "ur5"])
def test_regressor_times_parameters_is_drakes_inverse_dynamics(name):
    robot = load_robot(name)
    regressor = Regressor(robot)
    pi = drake_parameters(robot.plant, robot.plant.CreateDefaultContext(), robot.model_instance, robot.spec.armature)
    q, v, a = random_states(robot.spec.position_lower, robot.spec.position_upper, count=30, seed=7)
    tau = ExactInverseDynamics(robot.plant).batch(q, v, a)
    np.testing.assert_allclose(regressor(q, v, a) @ pi, tau, rtol=0, atol=1e-10 * np.max(np.abs(tau)))


def test_regressor_holds_for_a_perturbed_world(stanford, true_world):
    robot, regressor, _ = stanford
    plant, context, pi = true_world
    q, v, a = random_states(robot.spec.position_lower, robot.spec.position_upper, count=30, seed=8)
    tau = drake_torques(plant, context, q, v, a)
    np.testing.assert_allclose(regressor(q, v, a) @ pi, tau, rtol=0, atol=1e-10 * np.max(np.abs(tau)))


def test_base_parameters_reproduce_the_torque(stanford, true_world):
    robot, regressor, base = stanford
    _, _, pi = true_world
    q, v, a = random_states(robot.spec.position_lower, robot.spec.position_upper, count=50, seed=9)
    Y = regressor(q, v, a)
    np.testing.assert_allclose(base.regressor(Y) @ base.of(pi), Y @ pi, rtol=0, atol=1e-9 * np.max(np.abs(Y @ pi)))
    assert base.count == np.linalg.matrix_rank(Y.reshape(-1, regressor.num_parameters))


def exact_measurement(robot, regressor, base, plant, context, periods_samples=400):
    """The excitation's exact states over one period and the true world's exact torque (no noise)."""
    datasheet = drake_parameters(
        robot.plant, robot.plant.CreateDefaultContext(), robot.model_instance, robot.spec.armature
    )
    design = design_excitation(robot.spec, regressor, base, datasheet, 5, 10.0, optimise=False)
    t = 10.0 + np.arange(periods_samples) * 10.0 / periods_samples
    q, v, a = design.excitation.sample(t)
    return q, v, a, drake_torques(plant, context, q, v, a), datasheet


def pinocchio_truth(robot, plant, context):
    """Pinocchio's model of the true arm, assembled from the truth plant's own spatial inertias (each joint's child
    link and the links welded to it, in the joint's frame) by Pinocchio's algebra, not by this project's parameter
    packing; the armature is the datasheet's, which the ideal world keeps."""
    model, _ = pinocchio_model(pin, robot)
    for name in robot.spec.joint_names:
        child = plant.GetJointByName(name).child_body()
        total = pin.Inertia.Zero()
        for body in plant.GetBodiesWeldedTo(child):
            if body.index() == plant.world_body().index():
                continue
            M_Bo = body.CalcSpatialInertiaInBodyFrame(context)
            com = M_Bo.get_com()
            I_Bcm = M_Bo.Shift(com).CalcRotationalInertia().CopyToFullMatrix3()
            X_CB = plant.CalcRelativeTransform(context, child.body_frame(), body.body_frame())
            total += pin.SE3(X_CB.rotation().matrix(), X_CB.translation()).act(pin.Inertia(M_Bo.get_mass(), com, I_Bcm))
        model.inertias[model.getJointId(name)] = total
    return model


def test_ideal_world_base_parameters_recovered_exactly(stanford, true_world):
    """Exact data of the true (perturbed) arm (Drake's torque on the excitation): β̂ equals the true model's base
    parameters, computed independently: Pinocchio's inverse dynamics of the true arm at other random states, fitted
    on the base columns."""
    robot, regressor, base = stanford
    plant, context, _ = true_world
    q, v, a, tau, _ = exact_measurement(robot, regressor, base, plant, context)
    estimate = weighted_least_squares(base.regressor(regressor(q, v, a)), tau)
    model = pinocchio_truth(robot, plant, context)
    data = model.createData()
    _, order = pinocchio_model(pin, robot)
    qr, vr, ar = random_states(robot.spec.position_lower, robot.spec.position_upper, count=300, seed=11)
    pin_torques = []
    for qk, vk, ak in zip(qr, vr, ar, strict=True):
        qp, vp, ap = np.zeros(model.nq), np.zeros(model.nv), np.zeros(model.nv)
        qp[order], vp[order], ap[order] = qk, vk, ak
        pin_torques.append(pin.rnea(model, data, qp, vp, ap)[order])
    pin_torques = np.array(pin_torques)
    # the two references of the true arm agree: a wrong truth model would not pass by accident
    np.testing.assert_allclose(pin_torques, drake_torques(plant, context, qr, vr, ar), rtol=0, atol=1e-9)
    Yr = base.regressor(regressor(qr, vr, ar)).reshape(-1, base.count)
    reference, *_ = np.linalg.lstsq(Yr, pin_torques.reshape(-1), rcond=None)
    scale = np.abs(reference) + 1e-6 * np.max(np.abs(reference))  # a parameter that is zero: absolute at the scale
    assert np.max(np.abs(estimate.beta - reference) / scale) < 1e-6


def test_log_cholesky_round_trip():
    rng = np.random.default_rng(0)
    theta = rng.normal(size=10)
    np.testing.assert_allclose(to_log_cholesky(from_log_cholesky(theta)), theta, atol=1e-8)


def test_written_description_loads_and_reproduces_the_base_parameters(stanford, true_world, tmp_path):
    robot, regressor, base = stanford
    plant, context, _ = true_world
    q, v, a, tau, datasheet = exact_measurement(robot, regressor, base, plant, context)
    estimate = weighted_least_squares(base.regressor(regressor(q, v, a)), tau)
    fit = consistent_parameters(base, estimate, datasheet, robot.spec.num_joints)
    (tmp_path / "arm.urdf").write_text(identified_urdf(robot, fit.pi))
    world = {"profile": "ideal", "model_error": 0.1, "seed": 3}
    (tmp_path / "robot.yaml").write_text(identified_description(robot, fit.pi, "arm.urdf", world, "test"))
    identified = load_robot(tmp_path / "robot.yaml")
    assert identified.spec.name == "stanford_arm_identified"
    np.testing.assert_allclose(identified.spec.armature, fit.pi[60:66], rtol=1e-12)
    qr, vr, ar = random_states(robot.spec.position_lower, robot.spec.position_upper, count=40, seed=12)
    expected = base.regressor(regressor(qr, vr, ar)) @ estimate.beta
    loaded = ExactInverseDynamics(identified.plant).batch(qr, vr, ar)
    np.testing.assert_allclose(loaded, expected, rtol=0, atol=1e-6 * np.max(np.abs(expected)))
