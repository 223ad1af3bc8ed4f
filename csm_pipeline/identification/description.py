"""The identified model as a robot folder: a URDF and a ``robot.yaml`` that ``load_robot(folder/robot.yaml)``
loads like a shipped robot.

The URDF is the original with every moving link's ``<inertial>`` replaced by its joint's identified group (the
links welded to it get zero mass: their share is in the group), the rotor inertia elements removed where there is a
drive (the ``drive.motor_inertia`` of ``robot.yaml`` is the identified armature, which the loader applies; a robot
without drives keeps its model's rotor inertia) and mesh files named
by absolute path (the folder may be anywhere). ``robot.yaml`` keeps the original's limits, home pose and drives
(stiffness, damping, gears, encoders: what an excitation under a stiff servo does not see) with the identified
friction and motor inertia, and says in ``source`` and its header on which world it was identified.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml

from csm_pipeline.io.run_store import ROBOT_DESCRIPTION_FILE
from csm_pipeline.robots import Robot
from csm_pipeline.robots.inertial_parameters import NUM_PARAMETERS, unpack
from csm_pipeline.robots.loader import actuated_joints

DRAKE_NAMESPACE = "http://drake.mit.edu"
DESCRIPTION_FILE = ROBOT_DESCRIPTION_FILE
_ROTOR_TAGS = {f"{{{DRAKE_NAMESPACE}}}rotor_inertia", f"{{{DRAKE_NAMESPACE}}}gear_ratio"}


def _number(x: float) -> str:
    return repr(float(x))


def _inertial(pi: np.ndarray) -> ET.Element:
    """A URDF ``<inertial>`` of π about the link frame: the centre of mass, and the central inertia in link axes."""
    m, h, inertia = unpack(pi)
    c = h / m if m > 0 else np.zeros(3)
    central = inertia - m * (np.dot(c, c) * np.eye(3) - np.outer(c, c))
    element = ET.Element("inertial")
    ET.SubElement(element, "origin", xyz=" ".join(map(_number, c)), rpy="0 0 0")
    ET.SubElement(element, "mass", value=_number(m))
    ET.SubElement(
        element,
        "inertia",
        ixx=_number(central[0, 0]),
        iyy=_number(central[1, 1]),
        izz=_number(central[2, 2]),
        ixy=_number(central[0, 1]),
        ixz=_number(central[0, 2]),
        iyz=_number(central[1, 2]),
    )
    return element


def identified_urdf(robot: Robot, pi: np.ndarray) -> str:
    """The robot's URDF with the links of π (13 n, :mod:`.regressor`'s layout; the rigid part is used)."""
    ET.register_namespace("drake", DRAKE_NAMESPACE)
    tree = ET.parse(robot.spec.model_path)
    root = tree.getroot()
    links = {link.get("name"): link for link in root.iter("link")}
    plant = robot.plant
    for k, joint in enumerate(actuated_joints(plant, robot.model_instance)):
        child = joint.child_body()
        for body in plant.GetBodiesWeldedTo(child):
            if body.index() == plant.world_body().index():
                continue
            link = links[body.name()]
            for old in link.findall("inertial"):
                link.remove(old)
            group = (
                pi[NUM_PARAMETERS * k : NUM_PARAMETERS * (k + 1)]
                if body.index() == child.index()
                else np.zeros(NUM_PARAMETERS)
            )
            link.insert(0, _inertial(group))
    if robot.spec.drive is not None:  # the loader applies drive.motor_inertia as the armature
        for parent in root.iter():
            for element in list(parent):
                if element.tag in _ROTOR_TAGS:
                    parent.remove(element)
    folder = robot.spec.model_path.parent
    for mesh in root.iter("mesh"):
        name = mesh.get("filename", "")
        if name.startswith("package://"):
            package, _, relative = name.removeprefix("package://").partition("/")
            if package in robot.description.package_paths:
                mesh.set("filename", str(robot.description.package_paths[package] / relative))
        elif not name.startswith("file://") and not Path(name).is_absolute():
            mesh.set("filename", str((folder / name).resolve()))
    ET.indent(tree)
    return ET.tostring(root, encoding="unicode", xml_declaration=True) + "\n"


def identified_description(robot: Robot, pi: np.ndarray, model_file: str, world: dict, source: str) -> str:
    """``robot.yaml`` of the identified robot: ``model_file`` beside it, the drives' friction and motor inertia
    from π, ``world`` (profile, model error, friction error, seed) in its header and ``source``."""
    n = robot.spec.num_joints
    drive_part = pi[NUM_PARAMETERS * n :]
    spec = robot.spec
    data = {
        "name": f"{spec.name}_identified",
        "title": f"{spec.title}, identified",
        "model": model_file,
        "source": source,
        "tool_frame": spec.tool_frame,
        "gravity_mps2": list(spec.gravity_mps2),
        "acceleration_limits": spec.acceleration_limits.tolist(),
        "jerk_limits": spec.jerk_limits.tolist(),
        "home_q": list(spec.home_q),
        "collision_geometry": robot.description.collision_geometry,
    }
    if spec.drive is not None:
        drive = replace(
            spec.drive,
            motor_inertia=drive_part[:n],
            viscous_friction=drive_part[n : 2 * n],
            coulomb_friction=drive_part[2 * n :],
        )
        data["drive"] = {name: np.asarray(getattr(drive, name), dtype=float).tolist() for name in drive.field_names()}
    header = (
        f"# Identified by `csm-pipeline identify {spec.name}` from its own motion on the world: "
        + ", ".join(f"{key} {value}" for key, value in world.items())
        + ".\n# Links: the identified groups (see the URDF); drive: the datasheet's, with the identified "
        "friction and motor inertia.\n"
    )
    return header + yaml.safe_dump(data, sort_keys=False, width=120)
