"""Hostile robot model files: each is refused before Drake parses or simulates it, with one line naming the
file, the link or joint, the value and what is allowed (and no traceback through the CLI)."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import assert_usage_error, run_cli

from csm_pipeline.config import MAX_INPUT_BYTES
from csm_pipeline.errors import ModelFileError
from csm_pipeline.robots import load_robot

MAX_MESSAGE_CHARS = 600  # the file's path, plus bounded excerpts of its values


def _refused(path: Path, *fragments: str) -> ModelFileError:
    """``load_robot(path)`` raises a one-line, bounded ModelFileError naming the file and every fragment."""
    with pytest.raises(ModelFileError) as caught:
        load_robot(path)
    message = str(caught.value)
    assert "\n" not in message and len(message) < MAX_MESSAGE_CHARS, message
    for fragment in (str(path), *fragments):
        assert fragment in message, (fragment, message)
    return caught.value


# --- unreadable files -------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".urdf", ".sdf", ".yaml"])
def test_a_file_that_is_not_utf8_is_refused(tmp_path, suffix):
    path = tmp_path / f"latin1{suffix}"
    path.write_bytes('<?xml version="1.0"?><robot name="Gelenkarm für Säulen"/>'.encode("latin-1"))
    _refused(path, "not UTF-8", "0xfc")


def test_an_oversized_model_file_is_refused_unparsed(tmp_path):
    path = tmp_path / "huge.urdf"
    with path.open("wb") as stream:
        stream.truncate(MAX_INPUT_BYTES + 1)  # sparse: no disk, and parsing it would take long
    _refused(path, "larger than 50 MiB")


@pytest.mark.parametrize("suffix, root", [(".urdf", '<robot name="&e9;"/>'), (".sdf", '<sdf version="1.9">&e9;</sdf>')])
def test_an_entity_bomb_is_refused(tmp_path, suffix, root):
    entities = "".join(f'<!ENTITY e{k + 1} "{f"&e{k};" * 10}">' for k in range(9))
    path = tmp_path / f"bomb{suffix}"
    path.write_text(f'<?xml version="1.0"?><!DOCTYPE r [<!ENTITY e0 "lol">{entities}]>{root}')
    _refused(path, "not well-formed XML")


# --- URDF building blocks -----------------------------------------------------------------------------

_INERTIAL = '<inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>'


def _link(name: str, inner: str = _INERTIAL) -> str:
    return f'<link name="{name}">{inner}</link>'


def _joint(name: str, parent: str, child: str, kind: str = "revolute") -> str:
    """A joint, and for a moving one the limits and transmission the loader requires."""
    if kind == "fixed":
        return f'<joint name="{name}" type="fixed"><parent link="{parent}"/><child link="{child}"/></joint>'
    return (
        f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/><axis xyz="0 0 1"/>'
        '<limit lower="-1" upper="1" velocity="2" effort="10"/></joint>'
        f'<transmission name="t_{name}"><type>transmission_interface/SimpleTransmission</type><joint name="{name}">'
        f'<hardwareInterface>EffortJointInterface</hardwareInterface></joint><actuator name="m_{name}"/></transmission>'
    )


def _urdf(tmp_path: Path, *parts: str, name: str = "model.urdf") -> Path:
    path = tmp_path / name
    path.write_text('<?xml version="1.0"?><robot name="r">' + "".join(parts) + "</robot>")
    return path


_ARM = (_link("base"), _link("a"), _joint("j1", "base", "a"))


# --- one kinematic tree -------------------------------------------------------------------------------

_NOT_A_TREE = {
    "link child of two joints": (
        (_link("b"), _joint("j2", "a", "b"), _joint("j3", "base", "b")),
        ("'b'", "'j2'", "'j3'", "kinematic loop"),
    ),
    "two joints between the same links": ((_joint("j2", "base", "a"),), ("'a'", "'j1'", "'j2'", "kinematic loop")),
    "a joint back to the base": ((_joint("j2", "a", "base"),), ("closed chain", "'j1'", "'j2'", "'base'")),
    "closed chain off the tree": (
        (_link("b"), _link("c"), _link("d"), _joint("j2", "b", "c"), _joint("j3", "c", "d"), _joint("j4", "d", "b")),
        ("closed chain", "'j2'", "'j3'", "'j4'", "'b'"),
    ),
    "joint to a missing link": ((_joint("j2", "a", "nosuch"),), ("'j2'", "'nosuch'", "does not exist")),
    "joint from a missing link": ((_link("b"), _joint("j2", "ghost", "b")), ("'j2'", "'ghost'", "does not exist")),
    "joint without a child": (('<joint name="j2" type="fixed"><parent link="a"/></joint>',), ("'j2'", "no child")),
    "a link defined twice": ((_link("a"),), ("'a'", "defined twice")),
    "second root link": ((_link("other"),), ("2 kinematic trees", "'base'", "'other'")),
    "second root beside a tree on the world": (
        (_link("world", ""), _joint("jw", "world", "base", "fixed"), _link("other")),
        ("'base' (joined to the world)", "'other' (no parent joint)"),
    ),
    "two trees on the world": (
        (
            _link("world", ""),
            _joint("jw", "world", "base", "fixed"),
            _link("other"),
            _joint("jo", "world", "other", "fixed"),
        ),
        ("'base'", "'other'", "one root link"),
    ),
}


@pytest.mark.parametrize("extra, fragments", list(_NOT_A_TREE.values()), ids=list(_NOT_A_TREE))
def test_a_urdf_that_is_not_one_tree_is_refused(tmp_path, extra, fragments):
    _refused(_urdf(tmp_path, *_ARM, *extra), *fragments)


def test_a_urdf_kinematic_loop_is_one_line_through_the_cli(tmp_path):
    path = _urdf(tmp_path, *_ARM, _link("b"), _joint("j2", "a", "b"), _joint("j3", "base", "b"))
    assert_usage_error(run_cli("robots", str(path)), str(path), "'b'", "kinematic loop")


def test_many_root_links_are_named_in_a_bounded_message(tmp_path):
    long_name = "x" * 5000
    _refused(
        _urdf(tmp_path, *_ARM, *(_link(f"{long_name}{k}") for k in range(50))), "51 kinematic trees", "and 48 more"
    )


@pytest.mark.parametrize("on_world", [False, True], ids=["free base", "base joined to the world"])
def test_a_single_tree_loads_with_its_base_welded(tmp_path, on_world):
    world = (_link("world", ""), _joint("jw", "world", "base", "fixed")) if on_world else ()
    robot = load_robot(_urdf(tmp_path, *_ARM, *world))
    assert [j.name for j in robot.spec.joints] == ["j1"]
    assert robot.plant.num_positions() == 1  # the base is welded, not floating


def test_an_sdf_that_is_not_one_tree_is_refused_as_parsed(tmp_path):
    links = "".join(f'<link name="{n}"><inertial><mass>1</mass></inertial></link>' for n in ("base", "a", "b", "c"))
    joints = "".join(
        f'<joint name="{n}" type="fixed"><parent>{p}</parent><child>{c}</child></joint>'
        for n, p, c in (("j1", "base", "a"), ("j2", "a", "b"), ("j3", "b", "c"), ("j4", "base", "c"))
    )
    path = tmp_path / "loop.sdf"
    path.write_text(f'<?xml version="1.0"?><sdf version="1.9"><model name="r">{links}{joints}</model></sdf>')
    _refused(path, "'c'", "'j3'", "'j4'", "kinematic loop")


# --- SDF mass properties and limits -------------------------------------------------------------------


def _sdf(tmp_path: Path, *, inertial: str = "<mass>1</mass>", limit: str = "", visual: str = "") -> Path:
    """A one-joint SDF arm: ``base`` and ``l1`` (with ``inertial``, ``visual``), revolute ``j1`` with ``limit``."""
    limits = "<lower>-1</lower><upper>1</upper><velocity>2</velocity><effort>10</effort>"
    path = tmp_path / "arm.sdf"
    path.write_text(
        f'<?xml version="1.0"?><sdf version="1.9"><model name="r"><link name="base"/>'
        f'<link name="l1"><inertial>{inertial}</inertial>{visual}</link>'
        f'<joint name="j1" type="revolute"><parent>base</parent><child>l1</child>'
        f"<axis><xyz>0 0 1</xyz><limit>{limit or limits}</limit></axis></joint></model></sdf>"
    )
    return path


def _inertia(ixx: float = 0.01, iyy: float = 0.01, izz: float = 0.01) -> str:
    return f"<inertia><ixx>{ixx}</ixx><iyy>{iyy}</iyy><izz>{izz}</izz><ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia>"


_BAD_SDF = {
    "negative mass": ({"inertial": f"<mass>-1</mass>{_inertia()}"}, ("'l1'", "mass -1 kg", "mass >= 0")),
    "triangle inequality": ({"inertial": f"<mass>1</mass>{_inertia(ixx=1.0)}"}, ("'l1'", "ixx 1", "triangle")),
    "negative moment": ({"inertial": f"<mass>1</mass>{_inertia(-0.01, 0.01, 0.0)}"}, ("'l1'", "ixx -0.01", "triangle")),
    "default inertia, massless": ({"inertial": "<mass>0</mass>"}, ("'l1'", "massless")),
    "mass not a number": ({"inertial": "<mass>heavy</mass>"}, ("'l1'", "'heavy'", "a number")),
    "lower above upper": (
        {"limit": "<lower>1</lower><upper>-1</upper><velocity>2</velocity><effort>10</effort>"},
        ("'j1'", "lower 1 > upper -1", "lower <= upper"),
    ),
    "negative velocity": ({"limit": "<velocity>-2</velocity><effort>10</effort>"}, ("'j1'", "<velocity> = -2", "> 0")),
    "unlimited effort": ({"limit": "<velocity>2</velocity><effort>-1</effort>"}, ("'j1'", "<effort> = -1", "no limit")),
}


@pytest.mark.parametrize("change, fragments", list(_BAD_SDF.values()), ids=list(_BAD_SDF))
def test_an_sdf_with_unphysical_mass_or_limits_is_refused(tmp_path, change, fragments):
    _refused(_sdf(tmp_path, **change), *fragments)


def test_a_valid_sdf_loads(tmp_path):
    robot = load_robot(_sdf(tmp_path, inertial=f"<mass>1</mass>{_inertia()}"))
    assert [j.name for j in robot.spec.joints] == ["j1"] and robot.spec.joints[0].velocity_limit == 2.0


def test_drake_s_own_parse_error_is_one_bounded_line(tmp_path):
    path = tmp_path / "bad.sdf"
    path.write_text(
        '<?xml version="1.0"?><sdf version="1.9"><model name="r"><link name="a"/>'
        f'<joint name="j" type="fixed"><parent>a</parent><child>{"q" * 5000}</child></joint></model></sdf>'
    )
    _refused(path, "...")


def test_an_sdf_negative_mass_is_one_line_through_the_cli(tmp_path):
    path = _sdf(tmp_path, inertial=f"<mass>-1</mass>{_inertia()}")
    assert_usage_error(run_cli("robots", str(path)), str(path), "'l1'", "mass -1 kg")


# --- mesh files ---------------------------------------------------------------------------------------


def _with_mesh(filename: str, element: str = "visual") -> str:
    return _link("a", f'{_INERTIAL}<{element}><geometry><mesh filename="{filename}"/></geometry></{element}>')


_MISSING_MESH = {
    "relative visual": ("meshes/nosuch.obj", "visual", ("'a'", "'meshes/nosuch.obj'", "no file at")),
    "relative collision": ("nosuch.stl", "collision", ("'a'", "'nosuch.stl'", "no file at")),
    "unknown package": ("package://nopkg/x.obj", "visual", ("'a'", "unknown package 'nopkg'")),
    "absolute file URI": ("file:///nonexistent/x.obj", "visual", ("'a'", "'file:///nonexistent/x.obj'")),
    "a folder, not a file": ("meshes", "visual", ("'a'", "no file at")),
    "no file name": ("", "visual", ("'a'", "naming no file")),
}


@pytest.mark.parametrize("filename, element, fragments", list(_MISSING_MESH.values()), ids=list(_MISSING_MESH))
def test_a_urdf_mesh_that_does_not_resolve_to_a_file_is_refused(tmp_path, filename, element, fragments):
    (tmp_path / "meshes").mkdir()
    _refused(_urdf(tmp_path, _link("base"), _with_mesh(filename, element), _joint("j1", "base", "a")), *fragments)


def test_a_huge_missing_mesh_name_is_cut_short(tmp_path):
    _refused(
        _urdf(tmp_path, _link("base"), _with_mesh("m" * 100_000 + ".obj"), _joint("j1", "base", "a")), "'a'", "..."
    )


def test_a_missing_sdf_mesh_is_refused(tmp_path):
    visual = '<visual name="v"><geometry><mesh><uri>nosuch.obj</uri></mesh></geometry></visual>'
    _refused(_sdf(tmp_path, visual=visual), "'l1'", "'nosuch.obj'", "no file at")


def test_a_missing_mesh_is_one_line_through_the_cli(tmp_path):
    path = _urdf(tmp_path, _link("base"), _with_mesh("nosuch.obj"), _joint("j1", "base", "a"))
    assert_usage_error(run_cli("robots", str(path)), str(path), "'a'", "nosuch.obj")


def test_meshes_that_exist_load_by_relative_path_and_file_uri(tmp_path):
    mesh = tmp_path / "meshes" / "a.obj"
    mesh.parent.mkdir()
    mesh.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    robot = load_robot(_urdf(tmp_path, _link("base"), _with_mesh("meshes/a.obj"), _joint("j1", "base", "a")))
    assert robot.spec.num_joints == 1
    visual = f'<visual name="v"><geometry><mesh><uri>file://{mesh}</uri></mesh></geometry></visual>'
    assert load_robot(_sdf(tmp_path, visual=visual)).spec.num_joints == 1


# --- the shipped robots -------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["stanford_arm", "ur5"])
def test_the_shipped_robots_load_with_every_mesh_resolved(name):
    robot = load_robot(name)
    assert robot.spec.num_joints == 6 and robot.plant.num_positions() == 6


def test_a_joint_with_a_huge_name_and_no_actuator_is_named_in_a_bounded_line(tmp_path):
    name = "j" * 5000
    joint = (
        f'<joint name="{name}" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>'
        '<limit lower="-1" upper="1" velocity="2" effort="10"/></joint>'
    )
    _refused(_urdf(tmp_path, *_ARM, _link("b"), joint), "'jjjj", "...", "has no actuator")
