"""The Stanford arm model (robots/stanford_arm) against its source tables, in Drake and Pinocchio.

The tables live in ``robots/stanford_arm/generate_urdf.py`` (imported here from its path); the URDF is
generated from them. Kinematics and dynamics are recomputed here independently, with numpy, from the
standard Denavit-Hartenberg product, and compared with what Drake's parser makes of the URDF.
"""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

MODEL_DIR = Path(__file__).resolve().parents[1] / "robots" / "stanford_arm"
URDF = MODEL_DIR / "stanford_arm.urdf"
ROBOT_YAML = MODEL_DIR / "robot.yaml"

SEEDS = tuple(range(6))
CONFIGS_PER_SEED = 10  # 60 random configurations in all
FK_TOL = 1e-10  # m and rad
LINKS = tuple(f"link{i}" for i in range(1, 7))


def _load_generator():
    """Import generate_urdf.py from its path (without leaving a __pycache__ in the robot folder)."""
    spec = importlib.util.spec_from_file_location("stanford_arm_generate_urdf", MODEL_DIR / "generate_urdf.py")
    module = importlib.util.module_from_spec(spec)
    previous, sys.dont_write_bytecode = sys.dont_write_bytecode, True
    try:
        spec.loader.exec_module(module)
    finally:
        sys.dont_write_bytecode = previous
    return module


gen = _load_generator()


# ------------------------------------------------------------------------------------------ numpy model
def dh_transform(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    """Standard DH: Rz(theta) Tz(d) Tx(a) Rx(alpha)."""
    ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def dh_frames(q: np.ndarray) -> list[np.ndarray]:
    """World poses of DH frames 0..6 (frame 0 = base = world)."""
    frames = [np.eye(4)]
    for i, (theta, d, a, alpha) in enumerate(gen.DH):
        if gen.JOINT_TYPES[i] == "prismatic":
            d = q[i]
        else:
            theta = theta + q[i]
        frames.append(frames[-1] @ dh_transform(theta, d, a, alpha))
    return frames


def joint_motion(i: int, q: np.ndarray) -> np.ndarray:
    """Rz(q_i) or Tz(q_i) for joint i (1-based): URDF link frame i = DH frame i-1 times this."""
    if gen.JOINT_TYPES[i - 1] == "prismatic":
        return dh_transform(0.0, q[i - 1], 0.0, 0.0)
    return dh_transform(q[i - 1], 0.0, 0.0, 0.0)


def numpy_dynamics(q: np.ndarray, payload_kg: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Mass matrix (with armature) and generalised gravity force from the tables, by link Jacobians."""
    frames = dh_frames(q)
    gravity = np.array(gen.GRAVITY)
    bodies = [(i, gen.MASS[i], gen.COM[i], np.diag(gen.INERTIA[i])) for i in range(6)]
    if payload_kg:
        bodies.append((5, payload_kg, np.array([0.0, 0.0, gen.TOOL_OFFSET]), np.zeros((3, 3))))
    mass_matrix = np.diag(gen.ARMATURE * gen.GEAR_RATIO**2).astype(float)
    tau_gravity = np.zeros(6)
    for i, mass, com, inertia in bodies:
        rotation, origin = frames[i + 1][:3, :3], frames[i + 1][:3, 3]
        p_com = rotation @ com + origin
        jv, jw = np.zeros((3, 6)), np.zeros((3, 6))
        for j in range(i + 1):
            axis, point = frames[j][:3, 2], frames[j][:3, 3]
            if gen.JOINT_TYPES[j] == "prismatic":
                jv[:, j] = axis
            else:
                jv[:, j] = np.cross(axis, p_com - point)
                jw[:, j] = axis
        mass_matrix += mass * jv.T @ jv + jw.T @ rotation @ inertia @ rotation.T @ jw
        tau_gravity += mass * jv.T @ gravity
    return mass_matrix, tau_gravity


def random_configurations(seed: int, count: int = CONFIGS_PER_SEED) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(gen.POSITION_LOWER, gen.POSITION_UPPER, size=(count, 6))


# ------------------------------------------------------------------------------------------ Drake model
class Arm:
    def __init__(self) -> None:
        self.plant = MultibodyPlant(time_step=0.0)
        (self.instance,) = Parser(self.plant).AddModels(str(URDF))
        self.plant.Finalize()
        self.context = self.plant.CreateDefaultContext()
        self.joints = [self.plant.GetJointByName(name) for name in gen.JOINT_NAMES]
        self.actuators = {
            self.plant.get_joint_actuator(k).joint().name(): self.plant.get_joint_actuator(k)
            for k in self.plant.GetJointActuatorIndices()
        }

    def set_q(self, q: np.ndarray, context=None) -> None:
        context = context or self.context
        positions = np.zeros(self.plant.num_positions())
        for joint, value in zip(self.joints, q, strict=True):
            positions[joint.position_start()] = value
        self.plant.SetPositions(context, positions)

    def to_table_order(self, vector: np.ndarray) -> np.ndarray:
        return np.array([vector[j.velocity_start()] for j in self.joints])

    def pose(self, frame_name: str) -> np.ndarray:
        return self.plant.GetFrameByName(frame_name).CalcPoseInWorld(self.context).GetAsMatrix4()

    def mass_matrix(self, context=None) -> np.ndarray:
        full = self.plant.CalcMassMatrix(context or self.context)
        order = [j.velocity_start() for j in self.joints]
        return full[np.ix_(order, order)]


@pytest.fixture(scope="module")
def arm() -> Arm:
    return Arm()


@pytest.fixture(scope="module")
def robot_yaml() -> dict:
    return yaml.safe_load(ROBOT_YAML.read_text())


def assert_pose_close(actual: np.ndarray, expected: np.ndarray, what: str) -> None:
    position_error = np.linalg.norm(actual[:3, 3] - expected[:3, 3])
    relative = actual[:3, :3].T @ expected[:3, :3]
    angle_error = math.acos(max(-1.0, min(1.0, (np.trace(relative) - 1.0) / 2.0)))
    assert position_error < FK_TOL, f"{what}: position off by {position_error:.3e} m"
    # acos loses precision near 0; the matrix difference bounds the angle too
    assert np.max(np.abs(actual[:3, :3] - expected[:3, :3])) < FK_TOL, f"{what}: rotation off"
    assert angle_error < 1e-7, f"{what}: rotation off by {angle_error:.3e} rad"


# ------------------------------------------------------------------------------------------ the files
def test_committed_files_are_what_the_generator_writes() -> None:
    assert URDF.read_text() == gen.render_urdf(), "stanford_arm.urdf is stale: run generate_urdf.py"
    assert ROBOT_YAML.read_text() == gen.render_robot_yaml(), "robot.yaml is stale: run generate_urdf.py"


def test_source_tables_are_the_published_ones() -> None:
    """The tables hold Paul's numbers (via Corke); only the documented corrections differ."""
    pi = math.pi
    np.testing.assert_array_equal(
        gen.DH,
        [
            [0, 0.412, 0, -pi / 2],
            [0, 0.154, 0, pi / 2],
            [-pi / 2, 0, 0, 0],
            [0, 0, 0, -pi / 2],
            [0, 0, 0, pi / 2],
            [0, 0.263, 0, 0],
        ],
    )
    assert gen.JOINT_TYPES == ("revolute", "revolute", "prismatic", "revolute", "revolute", "revolute")
    np.testing.assert_array_equal(gen.MASS, [9.29, 5.01, 4.25, 1.08, 0.63, 0.51])
    np.testing.assert_array_equal(gen.ARMATURE, [0.953, 2.193, 0.782, 0.106, 0.097, 0.020])
    printed_com = [
        [0, 0.0175, -0.1105],
        [0, -1.054, 0],
        [0, 0, -6.447],
        [0, 0.092, -0.054],
        [0, 0, 0.566],
        [0, 0, 1.554],
    ]
    printed_inertia = [
        [0.276, 0.255, 0.071],
        [0.108, 0.018, 0.100],
        [2.51, 2.51, 0.006],
        [0.002, 0.001, 0.001],
        [0.003, 0.003, 0.0004],
        [0.013, 0.013, 0.0003],
    ]
    np.testing.assert_array_equal(gen.COM_AS_PRINTED, printed_com)
    np.testing.assert_array_equal(gen.INERTIA_AS_PRINTED, printed_inertia)
    # C1: r2, r3, r5, r6 are centimetres
    np.testing.assert_allclose(gen.COM, np.array(printed_com) * np.array([1, 0.01, 0.01, 1, 0.01, 0.01])[:, None])
    # C2: only link 4's Ixx changed
    changed = np.argwhere(gen.INERTIA != np.array(printed_inertia))
    assert changed.tolist() == [[3, 0]]
    assert gen.INERTIA[3, 0] < gen.INERTIA[3, 1] + gen.INERTIA[3, 2]


def test_robot_yaml_schema_and_values(robot_yaml: dict, arm: Arm) -> None:
    assert list(robot_yaml) == [
        "name",
        "title",
        "model",
        "source",
        "tool_frame",
        "gravity_mps2",
        "acceleration_limits",
        "jerk_limits",
        "armature",
        "home_q",
        "drive",
    ]
    assert robot_yaml["name"] == "stanford_arm"
    assert (MODEL_DIR / robot_yaml["model"]).resolve() == URDF.resolve()
    assert arm.plant.HasFrameNamed(robot_yaml["tool_frame"])
    assert robot_yaml["gravity_mps2"] == [0.0, 0.0, -9.81]
    np.testing.assert_array_equal(robot_yaml["acceleration_limits"], gen.ACCELERATION)
    np.testing.assert_array_equal(robot_yaml["jerk_limits"], gen.JERK)
    np.testing.assert_array_equal(robot_yaml["armature"], gen.ARMATURE)
    drive = robot_yaml["drive"]
    np.testing.assert_array_equal(drive["motor_inertia"], gen.ARMATURE)
    np.testing.assert_array_equal(drive["stiffness"], gen.DRIVE_STIFFNESS)
    np.testing.assert_array_equal(drive["gear_ratio"], gen.DRIVE_GEAR_RATIO)
    np.testing.assert_allclose(drive["coulomb_friction"], gen.COULOMB_FRACTION * gen.PUMA_COULOMB, rtol=1e-12)
    home = np.array(robot_yaml["home_q"])
    assert home.shape == (6,)
    assert np.all(home >= gen.POSITION_LOWER) and np.all(home <= gen.POSITION_UPPER)
    assert all(len(robot_yaml[k]) == 6 and min(robot_yaml[k]) > 0 for k in ("acceleration_limits", "jerk_limits"))


# ------------------------------------------------------------------------------------------ structure
def test_joints_names_types_and_limits(arm: Arm) -> None:
    plant = arm.plant
    assert plant.num_positions() == 6 and plant.num_velocities() == 6, "base must be welded, six joints"
    assert [j.type_name() for j in arm.joints] == list(gen.JOINT_TYPES)
    for k, joint in enumerate(arm.joints):
        assert joint.child_body().name() == gen.LINK_NAMES[k + 1]
        assert joint.parent_body().name() == gen.LINK_NAMES[k]
        assert joint.position_lower_limits()[0] == pytest.approx(gen.POSITION_LOWER[k], abs=1e-14)
        assert joint.position_upper_limits()[0] == pytest.approx(gen.POSITION_UPPER[k], abs=1e-14)
        assert joint.velocity_upper_limits()[0] == pytest.approx(gen.VELOCITY[k])
        assert arm.actuators[joint.name()].effort_limit() == pytest.approx(gen.EFFORT[k])
    world_joint = plant.GetJointByName("world_joint")
    assert world_joint.type_name() == "weld" and world_joint.parent_body().index() == plant.world_body().index()
    assert plant.GetBodyByName("tool").default_mass() == 0.0
    # boom stroke: 12 in minimum, 75 cm of travel
    assert gen.POSITION_LOWER[2] == pytest.approx(0.3048) and gen.POSITION_UPPER[2] == pytest.approx(1.0548)


# ------------------------------------------------------------------------------------------ (a) kinematics
@pytest.mark.parametrize("seed", SEEDS)
def test_forward_kinematics_matches_dh_product(arm: Arm, seed: int) -> None:
    tool_offset = dh_transform(0.0, gen.TOOL_OFFSET, 0.0, 0.0)
    for q in random_configurations(seed):
        arm.set_q(q)
        frames = dh_frames(q)
        link6 = arm.pose("link6")
        for i, name in enumerate(LINKS, start=1):  # URDF link frame i = DH frame i-1 moved by joint i
            assert_pose_close(arm.pose(name), frames[i - 1] @ joint_motion(i, q), f"{name} at q={q}")
        # DH frame 6 is fixed in link 6 at d6 along its axis
        assert_pose_close(link6 @ dh_transform(0.0, gen.DH[5, 1], 0.0, 0.0), frames[6], f"DH frame 6 at q={q}")
        assert_pose_close(arm.pose("tool"), frames[6] @ tool_offset, f"tool at q={q}")


def test_forward_kinematics_at_zero_is_the_l_shape(arm: Arm) -> None:
    """A hand-worked pose: q = 0 except q3 = 0.5 m puts the boom straight up from the shoulder."""
    q = np.array([0.0, 0.0, 0.5, 0.0, 0.0, 0.0])
    arm.set_q(q)
    # shoulder at (0, 0, d1), offset d2 along +y0 (z1 = +y0), boom along +z0, hand d6 further up
    expected = np.array([0.0, 0.154, 0.412 + 0.5 + 0.263 + gen.TOOL_OFFSET])
    np.testing.assert_allclose(arm.pose("tool")[:3, 3], expected, atol=1e-12)
    np.testing.assert_allclose(arm.pose("tool")[:3, 2], [0.0, 0.0, 1.0], atol=1e-12)


# ------------------------------------------------------------------------------------------ (b), (c) mass data
def _mass_data_in_dh_frame(arm: Arm, link: int) -> tuple[float, np.ndarray, np.ndarray]:
    """Drake's mass, COM and central inertia of link i, expressed in DH frame i."""
    q = np.array(gen.HOME_Q)
    arm.set_q(q)
    body = arm.plant.GetBodyByName(f"link{link}")
    spatial = body.default_spatial_inertia()  # about the body origin, in the body (URDF link) frame
    com_b = spatial.get_com()
    inertia_b = spatial.Shift(com_b).CalcRotationalInertia().CopyToFullMatrix3()
    # X_BF from the independent DH product, not from the generator's transforms
    x_bf = np.linalg.inv(arm.pose(f"link{link}")) @ dh_frames(q)[link]
    r_bf, p_bf = x_bf[:3, :3], x_bf[:3, 3]
    return spatial.get_mass(), r_bf.T @ (com_b - p_bf), r_bf.T @ inertia_b @ r_bf


@pytest.mark.parametrize("link", range(1, 7))
def test_mass_com_inertia_in_dh_frame_match_table(arm: Arm, link: int) -> None:
    mass, com, inertia = _mass_data_in_dh_frame(arm, link)
    assert mass == pytest.approx(gen.MASS[link - 1], rel=1e-15)
    np.testing.assert_allclose(com, gen.COM[link - 1], atol=1e-12)
    np.testing.assert_allclose(inertia, np.diag(gen.INERTIA[link - 1]), atol=1e-12)


@pytest.mark.parametrize("link", range(1, 7))
def test_spatial_inertia_is_physically_valid(arm: Arm, link: int) -> None:
    spatial = arm.plant.GetBodyByName(f"link{link}").default_spatial_inertia()
    assert spatial.IsPhysicallyValid()
    central = spatial.Shift(spatial.get_com()).CalcRotationalInertia().CopyToFullMatrix3()
    moments = np.linalg.eigvalsh(central)
    assert np.all(moments > 0)
    # strict triangle inequality: not a degenerate (zero-thickness) body
    for k in range(3):
        assert moments[(k + 1) % 3] + moments[(k + 2) % 3] - moments[k] > 1e-6, (link, moments)


# ---------------------------------------------------------------------------- (d), (e) the paper's assumptions
@pytest.mark.parametrize("seed", SEEDS)
def test_joint1_axis_is_parallel_to_gravity(arm: Arm, robot_yaml: dict, seed: int) -> None:
    gravity = np.array(robot_yaml["gravity_mps2"])
    arm.plant.mutable_gravity_field().set_gravity_vector(gravity)
    g_hat = gravity / np.linalg.norm(gravity)
    joint1 = arm.joints[0]
    for q in random_configurations(seed):
        arm.set_q(q)
        frame = joint1.frame_on_parent().CalcPoseInWorld(arm.context).rotation().matrix()
        axis_world = frame @ joint1.revolute_axis()
        assert np.linalg.norm(np.cross(axis_world, g_hat)) < 1e-12
        np.testing.assert_allclose(arm.plant.gravity_field().gravity_vector(), [0.0, 0.0, -9.81])


@pytest.mark.parametrize("seed", SEEDS)
def test_hand_is_axially_symmetric_about_joint6(arm: Arm, seed: int) -> None:
    joint6 = arm.joints[5]
    assert joint6.frame_on_child().body().name() == "link6"
    np.testing.assert_allclose(joint6.revolute_axis(), [0.0, 0.0, 1.0], atol=1e-15)
    spatial = joint6.child_body().default_spatial_inertia()
    com = spatial.get_com()
    central = spatial.Shift(com).CalcRotationalInertia().CopyToFullMatrix3()
    assert abs(com[0]) < 1e-15 and abs(com[1]) < 1e-15, "hand COM off the joint-6 axis"
    assert central[0, 0] == pytest.approx(central[1, 1], rel=1e-15)
    np.testing.assert_allclose([central[0, 1], central[0, 2], central[1, 2]], 0.0, atol=1e-15)
    # consequence: turning joint 6 does not move the hand's centre of mass
    rng = np.random.default_rng(100 + seed)
    hand = joint6.child_body()
    for q in random_configurations(seed, 4):
        com_world = []
        for q6 in rng.uniform(gen.POSITION_LOWER[5], gen.POSITION_UPPER[5], size=3):
            arm.set_q(np.r_[q[:5], q6])
            com_world.append(hand.EvalPoseInWorld(arm.context).multiply(com))
        np.testing.assert_allclose(com_world[1], com_world[0], atol=1e-12)
        np.testing.assert_allclose(com_world[2], com_world[0], atol=1e-12)


# ------------------------------------------------------------------------------------------ (f) armature
def test_rotor_inertia_is_the_armature_table(arm: Arm, robot_yaml: dict) -> None:
    for k, joint in enumerate(arm.joints):
        actuator = arm.actuators[joint.name()]
        reflected = actuator.default_rotor_inertia() * actuator.default_gear_ratio() ** 2
        assert actuator.default_gear_ratio() == gen.GEAR_RATIO == 1.0
        assert reflected == pytest.approx(gen.ARMATURE[k], rel=1e-15)
        assert reflected == pytest.approx(robot_yaml["armature"][k], rel=1e-15)


@pytest.mark.parametrize("seed", SEEDS)
def test_mass_matrix_includes_armature_and_matches_numpy(arm: Arm, seed: int) -> None:
    bare = arm.plant.CreateDefaultContext()
    for actuator in arm.actuators.values():
        actuator.SetRotorInertia(bare, 0.0)
    armature = np.diag(gen.ARMATURE * gen.GEAR_RATIO**2)
    for q in random_configurations(seed):
        arm.set_q(q)
        arm.set_q(q, bare)
        with_rotors = arm.mass_matrix()
        np.testing.assert_allclose(with_rotors - arm.mass_matrix(bare), armature, atol=1e-12)
        expected_m, expected_g = numpy_dynamics(q)
        np.testing.assert_allclose(with_rotors, expected_m, atol=1e-10)
        gravity = arm.to_table_order(arm.plant.CalcGravityGeneralizedForces(arm.context))
        np.testing.assert_allclose(gravity, expected_g, atol=1e-9)


# ------------------------------------------------------------------------------------------ Pinocchio, limits
def test_pinocchio_parses_and_agrees_with_drake(arm: Arm, robot_yaml: dict) -> None:
    pin = pytest.importorskip("pinocchio")
    model = pin.buildModelFromUrdf(str(URDF))
    assert model.nq == 6 and [model.names[k] for k in range(1, model.njoints)] == list(gen.JOINT_NAMES)
    model.armature = np.array(robot_yaml["armature"], dtype=float)
    data = model.createData()
    for q in random_configurations(1234, 8):
        arm.set_q(q)
        upper = pin.crba(model, data, q)
        m_pin = np.triu(upper) + np.triu(upper, 1).T
        np.testing.assert_allclose(m_pin, arm.mass_matrix(), atol=1e-10)
        g_pin = pin.computeGeneralizedGravity(model, data, q)
        drake_g = arm.to_table_order(arm.plant.CalcGravityGeneralizedForces(arm.context))
        np.testing.assert_allclose(g_pin, -drake_g, atol=1e-9)


@pytest.mark.parametrize("seed", SEEDS)
def test_effort_limits_cover_acceleration_against_gravity_with_payload(seed: int) -> None:
    """The derived efforts: margin x (M_ii a_i + |g_i|) with the spec's 2.2 kg payload stays within the limit."""
    for q in random_configurations(seed, 50):
        mass_matrix, gravity = numpy_dynamics(q, payload_kg=gen.EFFORT_PAYLOAD_KG)
        demand = np.diag(mass_matrix) * gen.ACCELERATION + np.abs(gravity)
        assert np.all(gen.EFFORT_MARGIN * demand <= gen.EFFORT), (q, demand)


def test_drive_stiffness_gives_the_stated_lowest_resonances_over_the_task() -> None:
    """The generator's K gives its DRIVE_RESONANCE_HZ (about 19, 20, 15, 25, 25, 25 Hz) over assembly_task."""
    from csm_pipeline.planning.planner import plan_task
    from csm_pipeline.robots import load_robot
    from csm_pipeline.tasks import load_task
    from csm_pipeline.world import WorldConfig
    from csm_pipeline.world.task_analysis import analyse_task_world

    task = load_task("assembly_task")
    robot = load_robot(task.robot)
    world = analyse_task_world(robot, WorldConfig("realistic", 0.0, 0), plan_task(task, 1.0), task, 1e-3)
    np.testing.assert_allclose(world.lowest_resonance_hz, gen.DRIVE_RESONANCE_HZ, rtol=0.03)
