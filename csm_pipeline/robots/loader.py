"""Load a robot into a Drake MultibodyPlant and derive its :class:`RobotSpec`.

Limits come from the model file where it holds them (position, velocity, effort; rotor inertia and gear
ratio through Drake's URDF ``drake:rotor_inertia``/``drake:gear_ratio``), from ``robot.yaml`` for what a
URDF cannot hold (acceleration, jerk), and otherwise are derived by stated rules:

* acceleration limit = effort limit / M_ii(home): what the actuator alone gives the joint at the home pose;
* jerk limit = 20 s⁻¹ × acceleration limit: full acceleration reached in 50 ms.
"""

from __future__ import annotations

import hashlib
import logging
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Frame, ModelInstanceIndex

from csm_pipeline.config import read_utf8_text
from csm_pipeline.errors import ConfigError, ModelFileError
from csm_pipeline.robots.description import RobotDescription, resolve_robot
from csm_pipeline.robots.drive import check_drive_joints, locked_motor_resonance_hz
from csm_pipeline.robots.model_checks import REASON_CHARS, WORLD, check_tree, excerpt
from csm_pipeline.robots.sdf_checks import check_sdf
from csm_pipeline.robots.spec import JOINT_KINDS, JointSpec, RobotSpec
from csm_pipeline.robots.urdf_checks import check_urdf

DERIVED_JERK_PER_S = 20.0


@dataclass(frozen=True)
class Robot:
    """A finalised plant holding one welded-base robot, with its spec and tool frame."""

    spec: RobotSpec
    plant: MultibodyPlant
    model_instance: ModelInstanceIndex
    description: RobotDescription

    @property
    def tool_frame(self) -> Frame:
        return self.plant.GetFrameByName(self.spec.tool_frame, self.model_instance)


def load_robot(name_or_path: str | Path) -> Robot:
    """A shipped robot name, or a path to a ``robot.yaml``/``.urdf``/``.sdf`` → a finalised :class:`Robot`.

    The plant is continuous-time (``time_step = 0``) and has no SceneGraph: it is the model the numerical
    layers (tables, timing, controllers) evaluate. Simulation diagrams add their own plant with
    :func:`add_robot_model`.
    """
    description = resolve_robot(name_or_path)
    plant = MultibodyPlant(time_step=0.0)
    instance = add_robot_model(plant, description)
    plant.Finalize()
    applied = apply_drive_armature(plant, instance, description)
    spec = derive_spec(plant, instance, description, armature_from_drive=applied)
    return Robot(spec=spec, plant=plant, model_instance=instance, description=description)


def add_robot_model(plant: MultibodyPlant, description: RobotDescription) -> ModelInstanceIndex:
    """Parse the model into ``plant`` (not yet finalised), weld its base to the world, set gravity."""
    parser = Parser(plant)
    for package, root in description.package_paths.items():
        parser.package_map().Add(package, str(root))
    path = description.model_path
    is_urdf = path.suffix.lower() == ".urdf"
    text = read_utf8_text(path)
    (check_urdf if is_urdf else check_sdf)(path, text, parser.package_map())
    drake_log = logging.getLogger("drake")
    level = drake_log.level
    drake_log.setLevel(logging.ERROR)  # what Drake would only warn about is checked below, as one error
    try:
        if description.collision_geometry or not is_urdf:
            instances = parser.AddModels(str(path))
        else:
            instances = parser.AddModelsFromString(re.sub(r"<collision\b.*?</collision>", "", text, flags=re.S), "urdf")
    except RuntimeError as exc:
        raise ModelFileError(path, _first_line(str(exc), path)) from None
    finally:
        drake_log.setLevel(level)
    if len(instances) != 1:
        raise ModelFileError(description.model_path, f"holds {len(instances)} models; allowed: exactly one")
    instance = instances[0]
    _check_bodies(plant, instance, path)
    _weld_floating_roots(plant, instance)
    plant.mutable_gravity_field().set_gravity_vector(np.asarray(description.gravity_mps2, dtype=float))
    return instance


def actuated_joints(plant: MultibodyPlant, instance: ModelInstanceIndex) -> list:
    """The instance's moving joints in the plant's velocity order (the order of every per-joint list)."""
    joints = sorted(
        (plant.get_joint(index) for index in plant.GetJointIndices(instance)), key=lambda joint: joint.velocity_start()
    )
    return [j for j in joints if j.num_velocities() > 0]


def joint_actuators(plant: MultibodyPlant, instance: ModelInstanceIndex) -> dict:
    """Joint index → its actuator."""
    return {
        plant.get_joint_actuator(i).joint().index(): plant.get_joint_actuator(i)
        for i in plant.GetJointActuatorIndices(instance)
    }


def apply_drive_armature(plant: MultibodyPlant, instance: ModelInstanceIndex, description: RobotDescription) -> bool:
    """A finalised plant whose model states no rotor inertia gets the drives' reflected motor inertia as
    its armature (rotor inertia, gear ratio 1): the rigid model of a geared arm includes its rotors. A model
    that states rotor inertia keeps it (:func:`derive_spec` checks it agrees with the drives). True if
    applied."""
    if description.drive is None:
        return False
    joints = actuated_joints(plant, instance)
    actuators = joint_actuators(plant, instance)
    if len(joints) != description.drive.num_joints:
        return False  # derive_spec reports the length mismatch
    present = [actuators[j.index()] for j in joints if j.index() in actuators]
    if len(present) != len(joints) or any(a.default_rotor_inertia() != 0.0 for a in present):
        return False
    for actuator, inertia in zip(present, description.drive.motor_inertia, strict=True):
        actuator.set_default_gear_ratio(1.0)
        actuator.set_default_rotor_inertia(float(inertia))
    return True


def derive_spec(
    plant: MultibodyPlant,
    instance: ModelInstanceIndex,
    description: RobotDescription,
    *,
    armature_from_drive: bool = False,
) -> RobotSpec:
    """Read joints and limits from the finalised plant and complete them from the description
    (``armature_from_drive``: the plant's rotor inertia was set from the drives, not read from the model)."""
    path = description.model_path
    joints = actuated_joints(plant, instance)
    for joint in joints:
        if joint.type_name() not in JOINT_KINDS or joint.num_velocities() != 1:
            raise ModelFileError(
                path, f"joint {excerpt(joint.name())} is {joint.type_name()}; allowed: {', '.join(JOINT_KINDS)}"
            )
    if not joints:
        raise ModelFileError(path, "has no revolute or prismatic joints")
    n = len(joints)
    actuators = joint_actuators(plant, instance)
    names = [j.name() for j in joints]

    lower = np.array([j.position_lower_limits()[0] for j in joints])
    upper = np.array([j.position_upper_limits()[0] for j in joints])
    velocity = np.array([j.velocity_upper_limits()[0] for j in joints])
    for name, lo, hi, v in zip(names, lower, upper, velocity, strict=True):
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ModelFileError(
                path, f"joint {excerpt(name)} position limits [{lo}, {hi}]; allowed: finite, lower < upper"
            )
        if not (math.isfinite(v) and v > 0):
            raise ModelFileError(path, f"joint {excerpt(name)} velocity limit {v}; allowed: finite and > 0")
    effort = np.empty(n)
    armature = np.empty(n)
    for k, joint in enumerate(joints):
        actuator = actuators.get(joint.index())
        if actuator is None:
            raise ModelFileError(
                path, f"joint {excerpt(joint.name())} has no actuator (URDF <transmission>); one is required"
            )
        effort[k] = actuator.effort_limit()
        if not (math.isfinite(effort[k]) and effort[k] > 0):
            raise ModelFileError(
                path, f"joint {excerpt(joint.name())} effort limit {effort[k]}; allowed: finite and > 0"
            )
        armature[k] = actuator.default_rotor_inertia() * actuator.default_gear_ratio() ** 2

    stated = _per_joint(description.armature, n, str(description.description_path), "armature")
    if stated is not None and not np.allclose(stated, armature, rtol=1e-12, atol=0.0):
        raise ConfigError(
            str(description.description_path),
            "armature",
            stated.tolist(),
            f"disagrees with the model's rotor inertia x gear ratio^2 {armature.tolist()}",
        )
    source_of = {"position": "model", "velocity": "model", "effort": "model", "armature": "model"}
    where = str(description.description_path or path)
    drive = description.drive
    if drive is not None:
        check_drive_joints(drive, n, where)
        if not np.allclose(drive.motor_inertia, armature, rtol=1e-12, atol=0.0):
            raise ConfigError(
                where,
                "drive.motor_inertia",
                drive.motor_inertia.tolist(),
                f"disagrees with the model's rotor inertia x gear ratio^2 {armature.tolist()}",
            )
        if armature_from_drive:
            source_of["armature"] = "robot.yaml drive.motor_inertia"
    home = _home(description, lower, upper, where)
    acceleration = _per_joint(description.acceleration_limits, n, where, "acceleration_limits")
    if acceleration is not None:
        source_of["acceleration"] = "robot.yaml"
    else:
        context = plant.CreateDefaultContext()
        plant.SetPositions(context, instance, home)
        diagonal = np.diag(plant.CalcMassMatrix(context))
        if np.any(diagonal <= 0):
            k = int(np.flatnonzero(diagonal <= 0)[0])
            raise ModelFileError(
                path,
                f"joint {names[k]!r} moves no mass (M_ii = {diagonal[k]:g} at home); "
                "allowed: every joint carries inertia",
            )
        acceleration = effort / diagonal
        source_of["acceleration"] = "derived: effort limit / M_ii(home)"
    jerk = _per_joint(description.jerk_limits, n, where, "jerk_limits")
    if jerk is not None:
        source_of["jerk"] = "robot.yaml"
    else:
        jerk = DERIVED_JERK_PER_S * acceleration
        source_of["jerk"] = f"derived: {DERIVED_JERK_PER_S:g}/s x acceleration limit"

    resonance = None
    if drive is not None:
        context = plant.CreateDefaultContext()
        plant.SetPositions(context, instance, home)
        link_side = np.diag(plant.CalcMassMatrix(context)) - armature
        resonance = tuple(float(f) for f in locked_motor_resonance_hz(drive.stiffness, link_side))

    tool_frame = description.tool_frame or joints[-1].child_body().body_frame().name()
    if not plant.HasFrameNamed(tool_frame, instance):
        raise ConfigError(where, "tool_frame", tool_frame, "no frame of that name in the model")

    return RobotSpec(
        name=description.name,
        title=description.title,
        source=description.source,
        model_path=path,
        joints=tuple(
            JointSpec(
                name=names[k],
                kind=joints[k].type_name(),
                position_lower=float(lower[k]),
                position_upper=float(upper[k]),
                velocity_limit=float(velocity[k]),
                acceleration_limit=float(acceleration[k]),
                jerk_limit=float(jerk[k]),
                effort_limit=float(effort[k]),
                armature=float(armature[k]),
            )
            for k in range(n)
        ),
        tool_frame=tool_frame,
        gravity_mps2=tuple(float(g) for g in description.gravity_mps2),
        home_q=tuple(float(q) for q in home),
        limit_sources=source_of,
        drive=drive,
        home_resonance_hz=resonance,
        content_sha256=_content_hash(description),
    )


def _check_bodies(plant: MultibodyPlant, instance: ModelInstanceIndex, path: Path) -> None:
    """One kinematic tree with one base (as parsed, so also for SDF), and physically valid mass properties
    on every link."""
    bodies = [plant.get_body(b) for b in plant.GetBodyIndices(instance)]
    own = {body.index() for body in bodies}
    joints = [plant.get_joint(i) for i in plant.GetJointIndices(instance)]
    check_tree(
        path,
        [body.name() for body in bodies],
        [
            (
                joint.name(),
                joint.parent_body().name() if joint.parent_body().index() in own else WORLD,
                joint.child_body().name(),
            )
            for joint in joints
        ],
    )
    for body in bodies:
        inertia = body.default_spatial_inertia()
        if inertia.get_mass() < 0 or not inertia.IsPhysicallyValid():
            raise ModelFileError(
                path,
                f"link {excerpt(body.name())} has mass {inertia.get_mass():g} kg and an inertia that "
                "is not physically valid; allowed: mass >= 0, principal moments >= 0 obeying "
                "the triangle inequality",
            )


def _weld_floating_roots(plant: MultibodyPlant, instance: ModelInstanceIndex) -> None:
    """Weld the instance's base to the world if no joint holds it (after :func:`_check_bodies`, the only
    body without a parent joint)."""
    children = {plant.get_joint(i).child_body().index() for i in plant.GetJointIndices(instance)}
    for body_index in plant.GetBodyIndices(instance):
        if body_index not in children:
            plant.WeldFrames(plant.world_frame(), plant.get_body(body_index).body_frame())


def _home(description: RobotDescription, lower: np.ndarray, upper: np.ndarray, where: str) -> np.ndarray:
    if description.home_q is None:
        return np.clip(0.0, lower, upper)
    home = _per_joint(description.home_q, len(lower), where, "home_q")
    outside = np.flatnonzero((home < lower) | (home > upper))
    if outside.size:
        k = int(outside[0])
        raise ConfigError(where, f"home_q[{k}]", float(home[k]), f"must lie within [{lower[k]}, {upper[k]}]")
    return home


def _per_joint(values: tuple[float, ...] | None, n: int, where: str, field: str) -> np.ndarray | None:
    if values is None:
        return None
    if len(values) != n:
        raise ConfigError(where, field, list(values), f"must have one entry per joint ({n})")
    return np.asarray(values, dtype=float)


def _content_hash(description: RobotDescription) -> str:
    digest = hashlib.sha256(description.model_path.read_bytes())
    if description.description_path is not None:
        digest.update(description.description_path.read_bytes())
    return digest.hexdigest()


def _first_line(message: str, path: Path) -> str:
    """Drake's parser message, first line, without its own ``<file>:<line>: error:`` prefix, at most
    ``REASON_CHARS`` long (it may quote names from the file)."""
    line = next((s.strip() for s in message.splitlines() if s.strip()), "")
    line = re.sub(rf"^(/*{re.escape(str(path).lstrip('/'))}:(\d+:)?)?\s*(error:)?\s*", "", line)
    line = line if len(line) <= REASON_CHARS else line[: REASON_CHARS - 3] + "..."
    return line or "could not be parsed"
