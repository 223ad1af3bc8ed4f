"""Payload terms: inertial parameters, the table's per-parameter coefficients against Drake with the part welded
to the hand and against Pinocchio, their dependence, accounting and storage, and the controllers that use a
declared part."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.tree import RotationalInertia, SpatialInertia

from csm_pipeline.errors import ConfigError
from csm_pipeline.execution.control_laws import (
    ComputedTorque,
    ConfigurationSpaceMethod,
    PaperConfigurationSpaceMethod,
    StanfordScheme,
)
from csm_pipeline.execution.controller_system import TorqueController
from csm_pipeline.execution.max_servo import nominal_inertia
from csm_pipeline.execution.payload_knowledge import PayloadKnowledge
from csm_pipeline.execution.servo import ServoGains
from csm_pipeline.io.table_store import cache_path, load_table, save_table
from csm_pipeline.planning.dynamics import held_part_inverse_dynamics
from csm_pipeline.robots import ExactInverseDynamics, load_robot, shipped_robot_names
from csm_pipeline.robots.dynamics import spatial_inertia
from csm_pipeline.robots.inertial_parameters import from_central, transform, unpack
from csm_pipeline.robots.pinocchio_reference import pinocchio_model
from csm_pipeline.table import TableRequest, build_table
from csm_pipeline.table.accounting import accounting, accuracy, random_states, torque_error
from csm_pipeline.tasks import Part, load_task
from csm_pipeline.world.payload import part_parameters

ROBOTS = shipped_robot_names()


def _random_part(rng) -> Part:
    """A physically valid part: principal moments that satisfy the triangle inequality, a random orientation
    of the principal axes, a centre of mass off every axis."""
    principal = rng.uniform(1.0, 2.0, size=3) * 1e-3
    R = RotationMatrix(RollPitchYaw(rng.uniform(-np.pi, np.pi, size=3))).matrix()
    central = R @ np.diag(principal) @ R.T
    return Part(
        "probe",
        float(rng.uniform(0.3, 2.0)),
        (central[0, 0], central[1, 1], central[2, 2], central[0, 1], central[0, 2], central[1, 2]),
        tuple(rng.uniform(-0.05, 0.05, size=3)),
    )


@pytest.fixture(scope="module", params=ROBOTS)
def robot(request):
    return load_robot(request.param)


@pytest.fixture(scope="module")
def table(robot):
    return build_table(robot, TableRequest(levels=4), jobs=1)


def _node_q(table, rng):
    """A joint vector on a node of every payload grid (and anywhere in the other joints, θn included)."""
    spec_q = rng.uniform(-1.0, 1.0, size=table.n)
    for part in table.payload.tables:
        nodes = part.grid.node_positions()
        spec_q[list(part.grid.joints)] = nodes[rng.integers(nodes.shape[0])]
    return spec_q


def _within_limits(robot, q):
    return np.clip(q, robot.spec.position_lower, robot.spec.position_upper)


# ---- inertial parameters --------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_parameter_transform_matches_drakes_shift_and_reexpress(seed):
    rng = np.random.default_rng(seed)
    part = _random_part(rng)
    pi_B = from_central(part.mass_kg, np.asarray(part.p_TP), _central_matrix(part))
    X_AB = RigidTransform(RollPitchYaw(rng.uniform(-np.pi, np.pi, size=3)), rng.uniform(-0.5, 0.5, size=3))
    M_B = spatial_inertia(pi_B)
    # about A's origin in A: re-express in A, then shift from B's origin to A's origin (p_BoAo_A = -p_AB)
    M_A = M_B.ReExpress(X_AB.rotation()).Shift(-X_AB.translation())
    mine = transform(pi_B, X_AB.rotation().matrix(), X_AB.translation())
    m, h, inertia = unpack(mine)
    assert m == pytest.approx(M_A.get_mass())
    np.testing.assert_allclose(h, M_A.get_mass() * M_A.get_com(), atol=1e-14)
    np.testing.assert_allclose(inertia, M_A.CalcRotationalInertia().CopyToFullMatrix3(), atol=1e-14)


def test_part_parameters_are_the_welded_parts_spatial_inertia(robot):
    rng = np.random.default_rng(3)
    part = _random_part(rng)
    tool = robot.tool_frame
    pi_B = part_parameters(tool, np.zeros(3), part)
    X_BF = tool.GetFixedPoseInBodyFrame()
    expected = SpatialInertia.MakeFromCentralInertia(
        part.mass_kg,
        X_BF.multiply(np.asarray(part.p_TP)),
        RotationalInertia(*part.inertia_kgm2).ReExpress(X_BF.rotation()),
    )
    np.testing.assert_allclose(spatial_inertia(pi_B).CopyToFullMatrix6(), expected.CopyToFullMatrix6(), atol=1e-14)


def _central_matrix(part: Part) -> np.ndarray:
    ixx, iyy, izz, ixy, ixz, iyz = part.inertia_kgm2
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


# ---- the table's payload terms against independent references --------------------------------------


@pytest.mark.parametrize("mode", ["nearest", "multilinear"])
@pytest.mark.parametrize("seed", [4, 5])
def test_payload_torque_at_nodes_equals_drake_with_the_part_welded(robot, table, mode, seed):
    """τ(arm + part) − τ(arm) from a plant with the part welded to the tool frame, at grid nodes (any θn)."""
    rng = np.random.default_rng(seed)
    part = _random_part(rng)
    tool = robot.tool_frame
    welded = held_part_inverse_dynamics(robot, tool.name(), np.zeros(3), part)
    bare = ExactInverseDynamics(robot.plant)
    pi_B = part_parameters(tool, np.zeros(3), part)
    lookup = table.lookup(mode)
    for _ in range(4):
        q = _within_limits(robot, _node_q(table, rng))
        v = rng.uniform(-1, 1, size=q.size) * robot.spec.velocity_limits
        a = rng.uniform(-1, 1, size=q.size) * robot.spec.acceleration_limits
        expected = welded(q, v, a) - bare(q, v, a)
        got = lookup.payload_torque(q, v, a, pi_B)
        np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-9 * np.max(np.abs(expected)))
        assert np.max(np.abs(expected)) > 1e-2  # the part matters at this state


def _pinocchio_with_part(robot, part: Part):
    """Pinocchio's model from the URDF, and the same model with the part added to the last joint's body."""
    model, order = pinocchio_model(pin, robot)
    held = model.copy()
    frame = held.frames[held.getFrameId(robot.spec.tool_frame)]
    X_JT = frame.placement  # tool frame in the frame of its parent joint
    part_inertia = pin.Inertia(
        part.mass_kg, X_JT.act(np.asarray(part.p_TP)), X_JT.rotation @ _central_matrix(part) @ X_JT.rotation.T
    )
    held.inertias[frame.parentJoint] = held.inertias[frame.parentJoint] + part_inertia
    return model, held, order


@pytest.mark.parametrize("seed", [6, 7])
def test_payload_torque_at_nodes_equals_pinocchios_rnea_with_the_part(robot, table, seed):
    rng = np.random.default_rng(seed)
    part = _random_part(rng)
    model, held, order = _pinocchio_with_part(robot, part)
    data, held_data = model.createData(), held.createData()
    pi_B = part_parameters(robot.tool_frame, np.zeros(3), part)
    lookup = table.lookup("multilinear")
    for _ in range(4):
        q = _within_limits(robot, _node_q(table, rng))
        v = rng.uniform(-1, 1, size=q.size) * robot.spec.velocity_limits
        a = rng.uniform(-1, 1, size=q.size) * robot.spec.acceleration_limits
        q_p, v_p, a_p = (np.empty(model.nq) for _ in range(3))
        q_p[order], v_p[order], a_p[order] = q, v, a
        expected = (pin.rnea(held, held_data, q_p, v_p, a_p) - pin.rnea(model, data, q_p, v_p, a_p))[order]
        np.testing.assert_allclose(
            lookup.payload_torque(q, v, a, pi_B), expected, rtol=1e-8, atol=1e-8 * np.max(np.abs(expected))
        )


def test_payload_error_off_the_grid_falls_with_the_levels_and_multilinear_beats_nearest():
    """Between nodes the payload torque is interpolated: its error against Drake falls as the grid is refined,
    and is of the bare arm's order."""
    robot = load_robot("stanford_arm")
    rng = np.random.default_rng(8)
    part = _random_part(rng)
    pi_B = part_parameters(robot.tool_frame, np.zeros(3), part)
    welded = held_part_inverse_dynamics(robot, robot.tool_frame.name(), np.zeros(3), part)
    bare = ExactInverseDynamics(robot.plant)
    q, v, a = random_states(robot, 60, seed=9)
    exact = welded.batch(q, v, a) - bare.batch(q, v, a)
    errors, bare_error = {}, None
    for levels in (3, 5, 8):
        table = build_table(robot, TableRequest(levels=levels), jobs=1)
        bare_error = accuracy(table, robot, samples=60, seed=9)["multilinear"]["rel_rms"]  # the same states
        for mode in ("nearest", "multilinear"):
            lookup = table.lookup(mode)
            got = np.array([lookup.payload_torque(*state, pi_B) for state in zip(q, v, a, strict=True)])
            errors[levels, mode] = torque_error(got, exact)["rel_rms"]
    assert errors[8, "multilinear"] < errors[5, "multilinear"] < errors[3, "multilinear"]
    assert errors[8, "multilinear"] < errors[8, "nearest"]
    # as accurate as the bare arm's own terms on the same grid (8 levels: about 8 % RMS for both)
    assert errors[8, "multilinear"] < 2.0 * bare_error, (errors, bare_error)


def test_payload_terms_do_not_depend_on_the_last_joint_in_its_parent_frame(robot, table):
    """The payload frame turns the hand's rotation into the parameters: the tables span the arm's joints
    without θn (detected, not assumed), and the looked-up torque still follows θn through the parameters."""
    n = robot.spec.num_joints
    frame = table.payload.frame
    assert frame.joint == n - 1
    dims = {j for part in table.payload.tables for j in part.grid.joints}
    assert n - 1 not in dims and 0 not in dims  # θ1 vertical, θn carried by the parameters
    rng = np.random.default_rng(10)
    part = _random_part(rng)
    pi_B = part_parameters(robot.tool_frame, np.zeros(3), part)
    welded = held_part_inverse_dynamics(robot, robot.tool_frame.name(), np.zeros(3), part)
    bare = ExactInverseDynamics(robot.plant)
    q = _within_limits(robot, _node_q(table, rng))
    lookup = table.lookup("nearest")
    zero = np.zeros(n)
    gravity = []
    for angle in (-1.0, 0.3, 2.0):
        q[n - 1] = angle
        got = lookup.payload_torque(q, zero, zero, pi_B)
        np.testing.assert_allclose(got, welded(q, zero, zero) - bare(q, zero, zero), atol=1e-9)
        gravity.append(got)
    assert np.ptp(np.array(gravity), axis=0).max() > 1e-4  # an off-axis part's gravity turns with θn


# ---- accounting and storage ---------------------------------------------------------------------


def test_bare_arm_accounting_is_unchanged_by_the_payload_terms(robot):
    with_payload = accounting(build_table(robot, TableRequest(levels=3), jobs=1))
    bare = accounting(build_table(robot, TableRequest(levels=3, payload=False), jobs=1))
    assert bare["payload"] is False and with_payload["payload"] is True
    for key in ("table_dims", "levels", "cells", "coefficients_per_cell", "words", "bytes", "ops_per_eval", "tables"):
        assert with_payload[key] == bare[key], key
    held = with_payload["payload_coefficients_per_cell"]
    n = robot.spec.num_joints
    assert held["nominal"] == 10 * (n + n**2 + n**3)
    assert held["after_symmetry"] == 10 * (n + n * (n + 1) // 2 * (1 + n))
    assert held["after_symmetry"] >= held["after_zeros"] >= held["after_duplicates"] >= held["after_pruning"] > 0
    assert with_payload["payload_words"] == sum(t["words"] for t in with_payload["payload_tables"])
    assert with_payload["payload_bytes"] == 8 * with_payload["payload_words"]


def test_payload_terms_survive_a_file_round_trip_and_have_their_own_cache_key(robot, table, tmp_path):
    path = tmp_path / "t.npz"
    save_table(table, path, str(robot.spec.model_path))
    loaded = load_table(path, robot)
    assert loaded.payload.frame.joint == table.payload.frame.joint
    rng = np.random.default_rng(11)
    pi_B = part_parameters(robot.tool_frame, np.zeros(3), _random_part(rng))
    q = rng.uniform(robot.spec.position_lower, robot.spec.position_upper)
    v, a = rng.normal(size=q.size), rng.normal(size=q.size)
    np.testing.assert_array_equal(
        loaded.lookup("multilinear").payload_torque(q, v, a, pi_B),
        table.lookup("multilinear").payload_torque(q, v, a, pi_B),
    )
    assert cache_path(robot, TableRequest(levels=4)) != cache_path(robot, TableRequest(levels=4, payload=False))
    bare = build_table(robot, TableRequest(levels=2, payload=False), jobs=1)
    save_table(bare, tmp_path / "b.npz", str(robot.spec.model_path))
    assert load_table(tmp_path / "b.npz", robot).payload is None
    with pytest.raises(ConfigError, match="no payload terms"):
        bare.lookup("nearest").payload_torque(q, v, a, pi_B)


# ---- the controllers and a declared part ---------------------------------------------------------


@pytest.fixture(scope="module")
def stanford():
    return load_robot("stanford_arm")


@pytest.fixture(scope="module")
def stanford_table(stanford):
    return build_table(stanford, TableRequest(levels=4), jobs=1)


@pytest.mark.parametrize("seed", [12, 13])
def test_laws_with_a_declared_part_at_a_node(stanford, stanford_table, seed):
    """csm's model term is the held arm's inverse dynamics at a node; computed torque's everywhere; stanford
    adds the part's G and J_ii; csm-1978 ignores it (its table has none)."""
    rng = np.random.default_rng(seed)
    part = _random_part(rng)
    pi_B = part_parameters(stanford.tool_frame, np.zeros(3), part)
    welded = held_part_inverse_dynamics(stanford, stanford.tool_frame.name(), np.zeros(3), part)
    bare = ExactInverseDynamics(stanford.plant)
    q = _within_limits(stanford, _node_q(stanford_table, rng))
    v, a = rng.normal(size=6), rng.normal(size=6)
    csm = ConfigurationSpaceMethod(stanford_table, "nearest")
    tau_csm = csm.evaluate(csm.make_scratch(), q, v, a, pi_B)[0]
    np.testing.assert_allclose(tau_csm, welded(q, v, a), rtol=1e-9, atol=1e-9)
    ct = ComputedTorque(stanford.plant, stanford.tool_frame.body().name())
    scratch = ct.make_scratch()
    q_off = rng.uniform(stanford.spec.position_lower, stanford.spec.position_upper)
    np.testing.assert_allclose(ct.evaluate(scratch, q_off, v, a, pi_B)[0], welded(q_off, v, a), rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(ct.evaluate(scratch, q_off, v, a, None)[0], bare(q_off, v, a), rtol=1e-10, atol=1e-10)
    paper = PaperConfigurationSpaceMethod(stanford_table)
    np.testing.assert_array_equal(
        paper.evaluate(paper.make_scratch(), q, v, a, pi_B)[0], paper.evaluate(paper.make_scratch(), q, v, a, None)[0]
    )
    stanford_law = StanfordScheme(stanford_table, "nearest", np.ones(6))
    tau_held, schedule_held, cell_held, _ = stanford_law.evaluate(stanford_law.make_scratch(), q, v, a, pi_B)
    tau_bare, schedule_bare, cell_bare, _ = stanford_law.evaluate(stanford_law.make_scratch(), q, v, a, None)
    assert cell_held == cell_bare == stanford_table.lookup("nearest").locate(q)[0] >= 0
    zero = np.zeros(6)
    held_gravity = welded(q, zero, zero) - bare(q, zero, zero)
    held_diagonal = np.array([(welded(q, zero, e) - bare(q, zero, e))[i] for i, e in enumerate(np.eye(6))])
    held_diagonal -= held_gravity
    np.testing.assert_allclose(tau_held - tau_bare, held_gravity + held_diagonal * a, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(schedule_held - schedule_bare, held_diagonal, rtol=1e-9, atol=1e-12)


def test_controller_reads_the_declared_part_from_its_payload_port(stanford, stanford_table):
    """At zero servo error the torque is the model term: the bare arm without a declared part (port unconnected
    or zero mass), the held arm with one."""
    gains = ServoGains.from_rule(20.0, 1.0, nominal_inertia(stanford), stanford.spec.effort_limits)
    controller = TorqueController(ConfigurationSpaceMethod(stanford_table, "nearest"), gains, np.full(6, 1e6), 1e-3)
    rng = np.random.default_rng(14)
    pi_B = part_parameters(stanford.tool_frame, np.zeros(3), _random_part(rng))
    q = _within_limits(stanford, _node_q(stanford_table, rng))
    welded_bare = ExactInverseDynamics(stanford.plant)
    torques = []
    for payload in (None, np.zeros(10), pi_B):
        context = controller.CreateDefaultContext()
        controller.get_estimated_state_input_port().FixValue(context, np.concatenate([q, np.zeros(6)]))
        controller.get_desired_input_port().FixValue(context, np.concatenate([q, np.zeros(12)]))
        if payload is not None:
            controller.get_payload_input_port().FixValue(context, payload)
        values = controller.EvalUniquePeriodicDiscreteUpdate(context)
        torques.append(values.get_vector(0).get_value().copy())
    zero = np.zeros(6)
    np.testing.assert_allclose(torques[0], welded_bare(q, zero, zero), atol=1e-9)
    np.testing.assert_array_equal(torques[0], torques[1])  # zero mass: no part
    held = ExactInverseDynamics(stanford.plant)
    held.set_payload(stanford.tool_frame.body().name(), pi_B)
    np.testing.assert_allclose(torques[2], held(q, zero, zero), atol=1e-9)


@pytest.mark.parametrize(
    "knowledge, error",
    [("known", 0.0), ("declared", -0.5), ("declared", 1.0), ("declared", float("nan")), ("declared", True)],
)
def test_payload_knowledge_refuses_bad_values(knowledge, error):
    with pytest.raises(ConfigError):
        PayloadKnowledge(knowledge, error).checked()


def test_declared_parameters_scale_with_the_error():
    robot = load_robot("stanford_arm")
    task = load_task("assembly_task")
    exact = PayloadKnowledge("declared", 0.0).declared(robot, task)
    assert exact[0] == pytest.approx(task.part.mass_kg)
    np.testing.assert_allclose(PayloadKnowledge("declared", 0.25).declared(robot, task), 1.25 * exact)
    assert PayloadKnowledge("none", 0.25).declared(robot, task) is None


@pytest.mark.parametrize("seed", [8, 9])
def test_turning_polynomial_is_the_rotation_of_the_parameters(robot, table, seed):
    """PayloadFrame.turning (the control loop's π_F) against rotating π_M by the joint angle directly."""
    rng = np.random.default_rng(seed)
    frame = table.payload.frame
    if frame.joint < 0:
        pytest.skip("the payload frame is the hand body's: nothing turns")
    pi_M = frame.in_joint_frame(part_parameters(robot.tool_frame, np.zeros(3), _random_part(rng)))
    turning = frame.turning(pi_M)
    for angle in rng.uniform(-np.pi, np.pi, size=5):
        q = np.zeros(table.n)
        q[frame.joint] = angle
        s, c = np.sin(angle), np.cos(angle)
        np.testing.assert_allclose(
            np.array([1.0, s, c, s * s, s * c, c * c]) @ turning, frame.turn(pi_M, q), rtol=1e-12, atol=1e-15
        )


@pytest.mark.parametrize("mode", ["nearest", "multilinear"])
def test_fused_single_sample_torque_with_a_part_is_the_sum_of_the_coefficient_terms(robot, table, mode):
    """torque_with_payload (one pass over the bare and payload terms) and payload_torque against G + J a +
    [vᵀ C_i v] assembled from the unpacked coefficients (a path that shares no term plan with it), off the grid."""
    rng = np.random.default_rng(10)
    pi_B = part_parameters(robot.tool_frame, np.zeros(3), _random_part(rng))
    q, v, a = random_states(robot, 12, seed=11)
    lookup, reference = table.lookup(mode), table.lookup(mode)
    for k in range(q.shape[0]):
        bare, held = reference.coefficients(q[k]), reference.payload_coefficients(q[k], pi_B)
        terms = [c.G + c.J @ a[k] + np.einsum("ijk,j,k->i", c.C, v[k], v[k]) for c in (bare, held)]
        scale = np.max(np.abs(terms[0]))
        np.testing.assert_allclose(
            lookup.torque_with_payload(q[k], v[k], a[k], pi_B), terms[0] + terms[1], rtol=1e-10, atol=1e-12 * scale
        )
        np.testing.assert_allclose(
            lookup.payload_torque(q[k], v[k], a[k], pi_B), terms[1], rtol=1e-10, atol=1e-12 * scale
        )
        gravity, diagonal = lookup.payload_gravity_and_diagonal(q[k], pi_B)
        np.testing.assert_allclose(gravity, held.G, rtol=1e-10, atol=1e-12 * scale)
        np.testing.assert_allclose(diagonal, np.diagonal(held.J), rtol=1e-10, atol=1e-12 * scale)
