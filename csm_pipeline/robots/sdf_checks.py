"""Checks of an SDF (SDFormat) model file before Drake parses it.

Drake replaces a negative mass or a non-physical inertia of an SDF link by one of its own (and only warns),
and reads a velocity or effort limit of ``-1`` as "no limit". Each of those is a
:class:`~csm_pipeline.errors.ModelFileError` here, naming the link or joint, the value and what is allowed.
SDFormat states mass properties as child elements (``<mass>1</mass>``, ``<inertia><ixx>...</ixx>``); absent
ones take SDFormat's defaults. The kinematic tree is checked on the parsed plant (the loader's
``_check_bodies``), where SDF's scoped names and frames are resolved.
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
    excerpt,
    number,
    parse_xml,
)

DEFAULT_MASS_KG = 1.0  # SDFormat's defaults where <inertial> leaves a value out
DEFAULT_INERTIA = {"ixx": 1.0, "iyy": 1.0, "izz": 1.0, "ixy": 0.0, "ixz": 0.0, "iyz": 0.0}
_AXES = ("axis", "axis2")


def check_sdf(path: Path, text: str, package_map: PackageMap) -> None:
    """Every link's mass properties and mesh files (URIs resolved through ``package_map``), and every joint
    axis's limits."""
    root = parse_xml(path, text)
    for link in root.iter("link"):
        _check_inertial(path, link)
        check_mesh_files(
            path,
            link.get("name", "?"),
            [mesh.findtext("uri") for where in MESH_PATHS for mesh in link.findall(where)],
            package_map,
        )
    for joint in root.iter("joint"):
        for axis in _AXES:
            limit = joint.find(f"{axis}/limit")
            if limit is not None:
                _check_limit(path, f"joint {excerpt(joint.get('name', '?'))} <{axis}><limit>", limit)


def _check_inertial(path: Path, link: ElementTree.Element) -> None:
    inertial = link.find("inertial")
    if inertial is None or inertial.get("auto", "false").strip().lower() in ("true", "1"):
        return  # no inertial: SDFormat's unit defaults; auto: computed from the collision geometry
    name = link.get("name", "?")
    mass = number(path, f"link {excerpt(name)} <inertial><mass>", inertial.findtext("mass"))
    moments = [
        number(path, f"link {excerpt(name)} <inertia><{key}>", inertial.findtext(f"inertia/{key}"))
        for key in DEFAULT_INERTIA
    ]
    check_mass_properties(
        path,
        name,
        DEFAULT_MASS_KG if mass is None else mass,
        [default if m is None else m for m, default in zip(moments, DEFAULT_INERTIA.values(), strict=True)],
    )


def _check_limit(path: Path, where: str, limit: ElementTree.Element) -> None:
    values = {
        key: number(path, f"{where}<{key}>", limit.findtext(key)) for key in ("lower", "upper", "velocity", "effort")
    }
    for key in ("velocity", "effort"):
        if values[key] is not None and not values[key] > 0:
            raise ModelFileError(
                path,
                f"{where}<{key}> = {values[key]:g}: allowed: a finite number > 0 "
                "(SDFormat's -1, no limit, is not accepted)",
            )
    lower, upper = values["lower"], values["upper"]
    if lower is not None and upper is not None and lower > upper:
        raise ModelFileError(path, f"{where} lower {lower:g} > upper {upper:g}: allowed: lower <= upper")
