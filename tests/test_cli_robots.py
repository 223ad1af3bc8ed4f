"""The CLI as a user runs it: a subprocess of the installed console script."""

from __future__ import annotations

import json

import pytest
from conftest import assert_usage_error, run_cli

from csm_pipeline import __version__
from csm_pipeline.robots import shipped_robot_names


def test_help_lists_commands():
    result = run_cli("--help")
    assert result.returncode == 0
    assert "robots" in result.stdout


def test_version():
    result = run_cli("--version")
    assert result.returncode == 0
    assert __version__ in result.stdout


def test_robots_table_lists_every_shipped_robot():
    result = run_cli("robots")
    assert result.returncode == 0, result.stderr
    for name in shipped_robot_names():
        assert name in result.stdout
    assert "stanford_arm" in shipped_robot_names() and "RRPRRR" in result.stdout


def test_robots_json_parses():
    result = run_cli("robots", "--json")
    assert result.returncode == 0, result.stderr
    robots = json.loads(result.stdout)
    assert [r["name"] for r in robots] == shipped_robot_names()
    stanford = next(r for r in robots if r["name"] == "stanford_arm")
    assert stanford["dof"] == 6 and stanford["joint_types"] == "RRPRRR"
    assert all(len(r["joints"]) == r["dof"] for r in robots)


def test_robots_accepts_a_urdf_path():
    from csm_pipeline.robots import load_robot

    path = load_robot("stanford_arm").spec.model_path
    result = run_cli("robots", str(path), "--json")
    assert result.returncode == 0, result.stderr
    bare = json.loads(result.stdout)[0]
    assert bare["dof"] == 6
    assert bare["drive"] is None and bare["lowest_resonance_hz"] is None  # a bare URDF states no drives


def test_robots_json_shows_the_drives_and_their_resonances_at_home():
    result = run_cli("robots", "stanford_arm", "--json")
    assert result.returncode == 0, result.stderr
    stanford = json.loads(result.stdout)[0]
    joints = [j["name"] for j in stanford["joints"]]
    assert set(stanford["drive"]) == {
        "motor_inertia",
        "stiffness",
        "damping",
        "viscous_friction",
        "coulomb_friction",
        "gear_ratio",
        "encoder_counts_per_rev",
        "current_loop_bandwidth_hz",
    }
    assert all(list(values) == joints for values in stanford["drive"].values())
    assert stanford["drive"]["stiffness"]["joint2"] == 85000.0
    resonance = stanford["lowest_resonance_hz"]
    assert list(resonance) == joints and all(f > 5.0 for f in resonance.values())


@pytest.mark.parametrize("args", [("frobnicate",), ("robots", "--frobnicate")])
def test_unknown_subcommand_or_option_is_a_usage_error(args):
    result = run_cli(*args)
    assert result.returncode == 2
    assert "Traceback" not in result.stderr


def test_unknown_robot_names_it_and_lists_available():
    result = run_cli("robots", "nosuch_arm")
    assert_usage_error(result, "nosuch_arm", *shipped_robot_names())


@pytest.mark.parametrize(
    "content", ["<robot name='x'><link name='a'>", "not xml at all", "<robot name='x'><joint/></robot>"]
)
def test_malformed_urdf_names_the_file(tmp_path, content):
    path = tmp_path / "broken.urdf"
    path.write_text(content)
    assert_usage_error(run_cli("robots", str(path)), str(path))


def test_missing_urdf_names_the_file(tmp_path):
    path = tmp_path / "missing.urdf"
    assert_usage_error(run_cli("robots", str(path)), str(path))


@pytest.mark.parametrize(
    "yaml_text, fragment",
    [
        ("name: x\ntitle: x\nmodel: m.urdf\nsource: s\ntool_frame: t\ncolour: red\n", "colour"),
        ("name: x\ntitle: x\nsource: s\ntool_frame: t\n", "model"),
        ("name: x\ntitle: x\nmodel: [1\n", "YAML syntax error"),
        ("name: x\ntitle: x\nmodel: m.urdf\nsource: s\ntool_frame: t\ndrive: {stiffness: [1.0]}\n", "drive"),
    ],
)
def test_bad_robot_yaml_names_file_and_field(tmp_path, yaml_text, fragment):
    path = tmp_path / "robot.yaml"
    path.write_text(yaml_text)
    assert_usage_error(run_cli("robots", str(path)), str(path), fragment)


def test_debug_shows_the_traceback():
    result = run_cli("--debug", "robots", "nosuch_arm")
    assert result.returncode != 0
    assert "Traceback" in result.stderr


_ARM = """<?xml version="1.0"?><robot name="r"><link name="base"/>
<link name="l1"><inertial><mass value="{mass}"/>
<inertia ixx="{ixx}" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
{extra}<joint name="j1" type="revolute"><parent link="{parent}"/><child link="l1"/><axis xyz="0 0 1"/>
<limit lower="{lower}" upper="{upper}" velocity="{velocity}" effort="{effort}"/></joint>
<transmission name="t"><type>transmission_interface/SimpleTransmission</type><joint name="j1">
<hardwareInterface>EffortJointInterface</hardwareInterface></joint><actuator name="m"/></transmission></robot>"""
_FLOATING = (
    '<link name="mid"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" '
    'iyz="0"/></inertial></link><joint name="jf" type="floating"><parent link="base"/><child link="mid"/></joint>'
)


@pytest.mark.parametrize(
    "change, fragments",
    [
        ({"extra": _FLOATING, "parent": "mid"}, ("'jf'", "floating")),
        ({"lower": 1, "upper": -1}, ("'j1'", "lower <= upper")),
        ({"velocity": -2}, ("velocity", "> 0")),
        ({"effort": 0}, ("effort", "> 0")),
        ({"mass": -1}, ("'l1'", "mass")),
        ({"ixx": 1.0}, ("'l1'", "triangle")),
        ({"mass": 0, "ixx": 0}, ("'l1'", "massless")),
        ({"velocity": "fast"}, ("velocity", "a number")),
    ],
)
def test_semantically_malformed_urdf_is_one_line_error(tmp_path, change, fragments):
    values = {
        "mass": 1,
        "ixx": 0.01,
        "extra": "",
        "parent": "base",
        "lower": -1,
        "upper": 1,
        "velocity": 2,
        "effort": 10,
    } | change
    path = tmp_path / "bad.urdf"
    path.write_text(_ARM.format(**values))
    assert_usage_error(run_cli("robots", str(path)), str(path), *fragments)


def test_the_well_formed_variant_loads(tmp_path):
    path = tmp_path / "good.urdf"
    path.write_text(_ARM.format(mass=1, ixx=0.01, extra="", parent="base", lower=-1, upper=1, velocity=2, effort=10))
    result = run_cli("robots", str(path), "--json")
    assert result.returncode == 0 and result.stderr == "", result.stderr


@pytest.mark.parametrize(
    "args",
    [
        ("run", "assembly_task", "--speed", "abc"),
        ("table", "info", "ur5", "--dtype", "int8"),
        ("frobnicate",),
        ("robots", "--bad"),
    ],
)
def test_click_usage_errors_are_one_line(args):
    assert_usage_error(run_cli(*args), "--help")
