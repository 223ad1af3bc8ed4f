"""Checks shared by the URDF and SDF pre-parse checks and the loader's check of the parsed plant.

Each raises a one-line :class:`~csm_pipeline.errors.ModelFileError` naming the link or joint, the value and
what is allowed. Values taken from the file are quoted through :func:`excerpt`, so a hostile file cannot
make a message long.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ElementTree
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from pydrake.multibody.parsing import PackageMap

from csm_pipeline.config import is_existing_file
from csm_pipeline.errors import ModelFileError

WORLD = "world"  # the name URDF, SDF and Drake give the world body
EXCERPT_CHARS = 60
NAMES_SHOWN = 3
REASON_CHARS = 160
MESH_PATHS = ("visual/geometry/mesh", "collision/geometry/mesh")  # a link's meshes, in URDF and SDF alike
_URI = re.compile(r"[a-z0-9+.-]+://[^/]*/+.*")  # what Drake reads as a URI (file://, package://, model://)


def excerpt(value: object, limit: int = EXCERPT_CHARS) -> str:
    """``repr(value)``, cut to ``limit`` characters (ending in ``...``)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def name_list(names: Sequence[str]) -> str:
    """The first few names, quoted and bounded, with how many more there are."""
    return _first_few([excerpt(name) for name in names])


def _first_few(items: Sequence[str]) -> str:
    shown = ", ".join(items[:NAMES_SHOWN])
    return shown if len(items) <= NAMES_SHOWN else f"{shown} (and {len(items) - NAMES_SHOWN} more)"


def parse_xml(path: Path, text: str) -> ElementTree.Element:
    """The root element of a model file's XML (entity expansion beyond expat's amplification limit fails)."""
    try:
        return ElementTree.fromstring(text)
    except ElementTree.ParseError as exc:
        raise ModelFileError(path, f"not well-formed XML: {exc}") from None


def number(path: Path, where: str, text: str | None) -> float | None:
    """A finite number from the file (``None`` if absent); ``where`` names the element and attribute."""
    if text is None:
        return None
    try:
        value = float(text)
    except ValueError:
        raise ModelFileError(path, f"{where} = {excerpt(text)}: allowed: a number") from None
    if not math.isfinite(value):
        raise ModelFileError(path, f"{where} = {excerpt(text)}: allowed: a finite number")
    return value


def check_mass_properties(path: Path, link: str, mass: float, inertia: Sequence[float]) -> None:
    """A mass >= 0 and a rotational inertia ``(ixx, iyy, izz, ixy, ixz, iyz)`` a rigid body can have."""
    if mass < 0:
        raise ModelFileError(path, f"link {excerpt(link)} mass {mass:g} kg: allowed: a mass >= 0 kg")
    ixx, iyy, izz, ixy, ixz, iyz = inertia
    principal = np.linalg.eigvalsh(np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]))
    scale = max(float(np.max(np.abs(principal))), 1e-12)
    a, b, c = principal
    valid = a >= -1e-9 * scale and c <= a + b + 1e-9 * scale
    if mass == 0 and scale > 1e-12:
        valid = False
    if not valid:
        raise ModelFileError(
            path,
            f"link {excerpt(link)} inertia (ixx {ixx:g}, iyy {iyy:g}, izz {izz:g}, ixy {ixy:g}, "
            f"ixz {ixz:g}, iyz {iyz:g}) with mass {mass:g} kg is not physically valid; allowed: "
            "principal moments >= 0 obeying the triangle inequality (all zero for a massless link)",
        )


def check_mesh_files(path: Path, link: str, uris: Sequence[str | None], package_map: PackageMap) -> None:
    """Each mesh ``uris`` names for ``link`` resolves to an existing file, as Drake resolves it: a URI through
    ``package_map``, a bare file name relative to the model file's folder."""
    for uri in uris:
        if uri is None or not uri.strip():
            raise ModelFileError(
                path, f"link {excerpt(link)} has a <mesh> naming no file; allowed: a file path or a package:// URI"
            )
        uri = uri.strip()
        if _URI.fullmatch(uri):
            try:
                resolved = Path(package_map.ResolveUrl(uri))
            except RuntimeError as exc:
                raise ModelFileError(
                    path,
                    f"link {excerpt(link)} mesh {excerpt(uri)} does not resolve: {_reason(exc)}; "
                    "allowed: an existing mesh file",
                ) from None
        else:
            resolved = path.parent / uri
        if not is_existing_file(resolved):
            raise ModelFileError(
                path,
                f"link {excerpt(link)} mesh {excerpt(uri)}: no file at "
                f"{excerpt(str(resolved), REASON_CHARS)}; allowed: an existing mesh file (a path "
                "relative to the model file, or a package:// URI)",
            )


def _reason(exc: RuntimeError) -> str:
    """The first line of Drake's message, without its ``error:`` prefix, at most ``REASON_CHARS`` long."""
    line = next((s.strip() for s in str(exc).splitlines() if s.strip()), "unknown reason").removeprefix("error: ")
    return line if len(line) <= REASON_CHARS else line[: REASON_CHARS - 3] + "..."


def check_tree(path: Path, links: Sequence[str], joints: Sequence[tuple[str, str | None, str | None]]) -> None:
    """``links`` (without the world) and ``joints`` ``(name, parent, child)`` form one kinematic tree.

    Every joint names links that exist (the parent may be the world), each link is the child of at most one
    joint, there is one root link (attached to the world, or to nothing, which the loader welds to the
    world), and every link hangs from it (no closed chain of joints).
    """
    _check_unique(path, links)
    known = set(links)
    parent_joint: dict[str, str] = {}
    parent_of: dict[str, str] = {}
    for name, parent, child in joints:
        _check_joint_ends(path, name, parent, child, known)
        if child in parent_joint:
            raise ModelFileError(
                path,
                f"link {excerpt(child)} is the child of joints {excerpt(parent_joint[child])} and "
                f"{excerpt(name)} (a kinematic loop); allowed: each link the child of at most "
                "one joint (a tree)",
            )
        parent_joint[child], parent_of[child] = name, parent
    on_world = [child for child, parent in parent_of.items() if parent == WORLD]
    free = [link for link in links if link not in parent_joint]
    roots = on_world + free
    if len(roots) > 1:
        kinds = [f"{excerpt(r)} ({'joined to the world' if r in parent_of else 'no parent joint'})" for r in roots]
        raise ModelFileError(
            path,
            f"{len(roots)} kinematic trees, rooted at links {_first_few(kinds)}; allowed: one kinematic "
            "tree with one root link",
        )
    _check_no_cycle(path, links, parent_of, parent_joint)


def _check_unique(path: Path, links: Sequence[str]) -> None:
    seen: set[str] = set()
    for link in links:
        if link in seen:
            raise ModelFileError(path, f"link {excerpt(link)} is defined twice; allowed: unique link names")
        seen.add(link)


def _check_joint_ends(path: Path, name: str, parent: str | None, child: str | None, known: set[str]) -> None:
    for role, link, allowed in (("parent", parent, known | {WORLD}), ("child", child, known)):
        if link is None:
            raise ModelFileError(path, f"joint {excerpt(name)} names no {role} link; allowed: a link of the model")
        if link not in allowed:
            world = f" or {WORLD!r}" if role == "parent" else ""
            raise ModelFileError(
                path,
                f"joint {excerpt(name)} {role} link {excerpt(link)} does not exist; allowed: "
                f"a link of the model{world}",
            )


def _check_no_cycle(path: Path, links: Sequence[str], parent_of: dict[str, str], parent_joint: dict[str, str]) -> None:
    """Following parents from every link ends at the world or a link without parent, not in a closed chain
    (each link is walked once: a link already traced is known to end well)."""
    settled: set[str] = set()
    for start in links:
        trail: dict[str, None] = {}
        link = start
        while link in parent_of and link not in settled:
            if link in trail:
                cycle = list(trail)[list(trail).index(link) :]
                raise ModelFileError(
                    path,
                    f"joints {name_list([parent_joint[c] for c in cycle])} form a closed chain "
                    f"through links {name_list(cycle)}; allowed: one kinematic tree (no loops)",
                )
            trail[link] = None
            link = parent_of[link]
        settled.update(trail)
