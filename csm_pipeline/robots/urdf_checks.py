"""Checks of a URDF before Drake parses it.

Drake aborts on some malformed values (a lower limit above the upper one, a negative velocity limit) and
merely warns about others (a floating joint inside the chain becomes a free body, a zero effort limit drops
the actuator, an invalid inertia is replaced, a second root link is welded to the world) or fails late (a
kinematic loop only when the plant is finalised). Each of those is a
:class:`~csm_pipeline.errors.ModelFileError` here, naming the link or joint, the attribute, the value and
what is allowed.
"""

from __future__ import annotations

import xml.etree.ElementTree as ElementTree
from pathlib import Path

from pydrake.multibody.parsing import PackageMap

from csm_pipeline.errors import ModelFileError
from csm_pipeline.robots.model_checks import (
    MESH_PATHS,
    check_mass_properties,
    check_mesh_files,
    check_tree,
    excerpt,
    number,
    parse_xml,
)

ALLOWED_JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")
_MOVING = ("revolute", "continuous", "prismatic")
_INERTIA_KEYS = ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")


def check_urdf(path: Path, text: str, package_map: PackageMap) -> None:
    """Joint types and limits, every link's mass properties and mesh files (``package://`` resolved through
    ``package_map``), and one kinematic tree of links."""
    root = parse_xml(path, text)
    for link in root.iter("link"):
        _check_inertial(path, link)
    for link in root.findall("link"):
        check_mesh_files(
            path,
            link.get("name", "?"),
            [mesh.get("filename") for where in MESH_PATHS for mesh in link.findall(where)],
            package_map,
        )
    _check_joints(path, root)
    check_tree(
        path,
        [link.get("name", "?") for link in root.findall("link") if link.get("name") != "world"],
        [(joint.get("name", "?"), _end(joint, "parent"), _end(joint, "child")) for joint in root.findall("joint")],
    )


def _end(joint: ElementTree.Element, role: str) -> str | None:
    """The link a joint's ``<parent>`` or ``<child>`` names (None if it names none)."""
    element = joint.find(role)
    return None if element is None else element.get("link")


def _check_inertial(path: Path, link: ElementTree.Element) -> None:
    inertial = link.find("inertial")
    if inertial is None:
        return
    name = link.get("name", "?")
    mass_element, inertia_element = inertial.find("mass"), inertial.find("inertia")
    mass = number(
        path, f"link {excerpt(name)} <mass value>", None if mass_element is None else mass_element.get("value", "0")
    )
    moments = [
        number(
            path,
            f"link {excerpt(name)} <inertia {key}>",
            None if inertia_element is None else inertia_element.get(key, "0"),
        )
        for key in _INERTIA_KEYS
    ]
    check_mass_properties(path, name, 0.0 if mass is None else mass, [0.0 if m is None else m for m in moments])


def _check_joints(path: Path, root: ElementTree.Element) -> None:
    for joint in root.iter("joint"):
        if joint.get("type") is None and joint.find("parent") is None:
            continue  # a <transmission>'s <joint name=...> reference, not a joint
        name, kind = excerpt(joint.get("name", "?")), joint.get("type", "")
        if kind not in ALLOWED_JOINT_TYPES:
            raise ModelFileError(
                path, f"joint {name} has type {excerpt(kind)}; allowed: {', '.join(ALLOWED_JOINT_TYPES)}"
            )
        if kind not in _MOVING:
            continue
        limit = joint.find("limit")
        if limit is None:
            raise ModelFileError(path, f"joint {name} has no <limit>; its effort and velocity limits are required")
        values = {
            key: number(path, f"joint {name} <limit {key}>", limit.get(key))
            for key in ("lower", "upper", "velocity", "effort")
        }
        for key in ("velocity", "effort"):
            if values[key] is None or not values[key] > 0:
                raise ModelFileError(
                    path, f"joint {name} <limit {key}={excerpt(limit.get(key))}>: allowed: a number > 0"
                )
        lower, upper = values["lower"], values["upper"]
        if kind != "continuous" and lower is not None and upper is not None and lower > upper:
            raise ModelFileError(path, f"joint {name} <limit lower={lower:g} upper={upper:g}>: allowed: lower <= upper")
