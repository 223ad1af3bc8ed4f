"""Task files: the shipped ones load, ``csm-pipeline tasks`` lists them, and every kind of bad task file is
refused with one line naming the file, the field or step and the value (exit code 2, no traceback)."""

from __future__ import annotations

import json

import pytest
from conftest import assert_usage_error, run_cli

from csm_pipeline.errors import ConfigError, CsmPipelineError, TaskNotFoundError
from csm_pipeline.planning import plan_task
from csm_pipeline.tasks import GraspStep, HomeTarget, JointTarget, MoveStep, PoseTarget, load_task, shipped_task_names

GOOD = """\
robot: ur5
tool: {frame: tool0, p_FT: [0.0, 0.0, 0.15]}
part: {name: peg, mass_kg: 0.5, inertia_kgm2: [1.0e-4, 1.0e-4, 5.0e-5, 0, 0, 0], p_TP: [0, 0, 0.03]}
steps:
  - {type: move, kind: gross, tolerance_mm: 2.0, target: {p_WT: [0.45, 0.25, 0.15], rpy_deg: [180, 0, -90]}}
  - {type: move, kind: fine, tolerance_mm: 1.0, target: {p_WT: [0.45, 0.25, 0.12], rpy_deg: [180, 0, -90]}}
  - {type: grasp}
  - {type: move, kind: gross, tolerance_mm: 2.0, target: home}
"""


def write(tmp_path, text: str, name: str = "task.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_shipped_tasks_load_with_the_documented_steps():
    assert {"assembly_task", "ur5_assembly_task"} <= set(shipped_task_names())
    task = load_task("assembly_task")
    assert task.robot == "stanford_arm" and task.part is not None and 0.5 <= task.part.mass_kg <= 1.0
    kinds = [s.kind if isinstance(s, MoveStep) else type(s).__name__ for s in task.steps]
    assert kinds == [
        "gross",
        "fine",
        "fine",
        "GraspStep",
        "DwellStep",
        "fine",
        "gross",
        "fine",
        "fine",
        "ReleaseStep",
        "DwellStep",
        "fine",
        "gross",
    ]
    transfer, insert = task.steps[6], task.steps[8]
    assert len(transfer.via) == 1 and insert.tolerance_mm < 1.0 and insert.name == "insert"
    # guarded fine moves: every fine move is speed-capped, contact and insertion the slowest
    fine = [s for s in task.steps if isinstance(s, MoveStep) and s.kind == "fine"]
    assert all(s.speed_limit_mm_s for s in fine) and insert.speed_limit_mm_s == min(s.speed_limit_mm_s for s in fine)
    assert isinstance(task.steps[-1].target, HomeTarget)
    assert all(isinstance(s.target, PoseTarget) for s in task.steps[:-1] if isinstance(s, MoveStep))


def test_a_task_is_named_by_stem_or_path(tmp_path):
    path = write(tmp_path, GOOD, "mine.yaml")
    task = load_task(path)
    assert task.name == "mine" and task.source == str(path)
    assert isinstance(task.steps[2], GraspStep)
    joints = load_task(write(tmp_path, GOOD.replace("target: home", "target: {q: [0, -1.5, 1.5, -1.5, -1.5, 0]}")))
    assert isinstance(joints.steps[-1].target, JointTarget)
    with pytest.raises(TaskNotFoundError) as info:
        load_task("no_such_task")
    assert "assembly_task" in info.value.available


def test_tasks_command_lists_shipped_tasks():
    result = run_cli("tasks")
    assert result.returncode == 0, result.stderr
    for name in shipped_task_names():
        assert name in result.stdout
    listed = json.loads(run_cli("tasks", "--json").stdout)
    assert [t["name"] for t in listed] == shipped_task_names()
    stanford = next(t for t in listed if t["name"] == "assembly_task")
    assert stanford["robot"] == "stanford_arm" and stanford["step_counts"] == {
        "gross": 3,
        "fine": 6,
        "grasp": 1,
        "release": 1,
        "dwell": 2,
    }


BAD_FILES = [
    # (what is wrong, replace this, with this, fragments the one-line error must contain)
    ("yaml syntax", "steps:\n", "steps: [\n", ("YAML syntax error", "line")),
    ("missing field", "robot: ur5\n", "", ("robot", "missing required field")),
    ("unknown field", "robot: ur5\n", "robot: ur5\nspeed: 3\n", ("speed", "unknown field")),
    ("wrong type", "tolerance_mm: 1.0", "tolerance_mm: fast", ("steps[1].tolerance_mm", "'fast'", "finite number")),
    ("bad list length", "p_WT: [0.45, 0.25, 0.12]", "p_WT: [0.45, 0.25]", ("steps[1].target.p_WT", "3 entries")),
    ("unknown step type", "{type: grasp}", "{type: jump}", ("steps[2].type", "'jump'", "move, grasp")),
    ("unknown move kind", "kind: fine", "kind: medium", ("steps[1].kind", "'medium'", "gross, fine")),
    ("unknown step field", "{type: grasp}", "{type: grasp, force_n: 20}", ("steps[2].force_n", "unknown field")),
    ("via on a fine move", "kind: fine,", "kind: fine, via: [home],", ("steps[1].via", "gross moves only")),
    (
        "speed cap on a gross move",
        "kind: gross,",
        "kind: gross, speed_limit_mm_s: 20,",
        ("steps[0].speed_limit_mm_s", "fine moves only"),
    ),
    (
        "speed cap out of range",
        "kind: fine,",
        "kind: fine, speed_limit_mm_s: 1.0e+5,",
        ("steps[1].speed_limit_mm_s", "100000.0", "(0, 5000] mm/s"),
    ),
    ("speed cap not positive", "kind: fine,", "kind: fine, speed_limit_mm_s: 0,", ("steps[1].speed_limit_mm_s", "0")),
    ("target not a mapping", "target: home", "target: 42", ("steps[3].target", "42")),
    ("release without grasp", "{type: grasp}", "{type: release}", ("steps[2].type", "'release'", "no part")),
    ("negative mass", "mass_kg: 0.5", "mass_kg: -0.5", ("part.mass_kg", "-0.5", "> 0")),
    (
        "endless dwell",
        "{type: grasp}",
        "{type: grasp}\n  - {type: dwell, duration_s: 1.0e+9}",
        ("steps[3].duration_s", "1000000000.0", "at most 60 s"),
    ),
    (
        "tolerance out of range",
        "tolerance_mm: 1.0",
        "tolerance_mm: 5.0e+4",
        ("steps[1].tolerance_mm", "[0.001, 100] mm"),
    ),
    ("impossible inertia", "[1.0e-4, 1.0e-4, 5.0e-5", "[1.0e-4, 1.0e-4, 5.0e-3", ("part.inertia_kgm2", "physically")),
    ("unknown robot", "robot: ur5", "robot: ur99", ("robot", "'ur99'", "stanford_arm")),
    ("effort fraction", "steps:\n", "limits: {effort_fraction: 1.5}\nsteps:\n", ("limits.effort_fraction", "1.5")),
    (
        "limit above robot",
        "steps:\n",
        "limits: {velocity_limits: [9, 1, 1, 1, 1, 1]}\nsteps:\n",
        ("limits.velocity_limits[0]", "9", "must not exceed"),
    ),
    (
        "effort too small",
        "steps:\n",
        "limits: {effort_fraction: 0.1}\nsteps:\n",
        ("steps[0]", "TOPP-RA found no feasible timing", "holding the arm still", "shoulder_lift_joint"),
    ),
    ("q of wrong length", "target: home", "target: {q: [0, 1]}", ("steps[3].target.q", "one entry per joint (6)")),
    (
        "q outside limits",
        "target: home",
        "target: {q: [0, -1.5, 4.0, -1.5, -1.5, 0]}",
        ("steps[3]", "q=[0, -1.5, 4, -1.5, -1.5, 0]", "elbow_joint = 4", "outside its limits"),
    ),
    (
        "unreachable target",
        "p_WT: [0.45, 0.25, 0.15]",
        "p_WT: [1.45, 0.25, 0.15]",
        ("steps[0]", "p_WT=[1.45, 0.25, 0.15]", "no configuration within the joint limits reaches it"),
    ),
    (
        "unreachable fine line",
        "p_WT: [0.45, 0.25, 0.12]",
        "p_WT: [0.45, 0.25, -0.9]",
        ("steps[1]", "p_WT=[0.45, 0.25, -0.9]", "along the line"),
    ),
]


# The kinds the command line is exercised with (a subprocess each); the rest are checked in-process.
THROUGH_CLI = {"yaml syntax", "missing field", "unknown field", "wrong type", "unreachable target"}


@pytest.mark.parametrize("what, old, new, fragments", BAD_FILES, ids=[b[0] for b in BAD_FILES])
def test_bad_task_file_is_one_line_naming_file_field_and_value(tmp_path, what, old, new, fragments):
    assert old in GOOD
    path = write(tmp_path, GOOD.replace(old, new, 1))
    if what in THROUGH_CLI:
        assert_usage_error(run_cli("plan", str(path)), str(path), *fragments)
        return
    with pytest.raises(CsmPipelineError) as info:
        plan_task(path, 1.0)
    message = str(info.value)
    assert "\n" not in message
    for fragment in (str(path), *fragments):
        assert fragment in message, (fragment, message)


def test_bad_task_errors_carry_the_data(tmp_path):
    path = write(tmp_path, GOOD.replace("tolerance_mm: 1.0", "tolerance_mm: -1"))
    with pytest.raises(ConfigError) as info:
        load_task(path)
    assert (info.value.source, info.value.field, info.value.value) == (str(path), "steps[1].tolerance_mm", -1)


def test_unknown_task_name_lists_the_shipped_ones():
    assert_usage_error(run_cli("plan", "no_such_task"), "no_such_task", *shipped_task_names())


def test_missing_task_file_is_named(tmp_path):
    path = tmp_path / "absent.yaml"
    assert_usage_error(run_cli("plan", str(path)), str(path), "file not found")
