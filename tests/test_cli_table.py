"""``csm-pipeline table build`` and ``table info`` as a user runs them."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from conftest import assert_usage_error, run_cli

from csm_pipeline.io.table_store import cache_path
from csm_pipeline.reports.table_info import TableChoice
from csm_pipeline.robots import load_robot
from csm_pipeline.study.requests import RunRequest
from csm_pipeline.study.setup import table_request
from csm_pipeline.table import TableRequest
from csm_pipeline.tasks import load_task

REQUIRED_KEYS = {
    "table_dims",
    "levels",
    "cells",
    "coefficients_per_cell",
    "paper_formula_coefficients",
    "words",
    "bytes",
    "ops_per_eval",
    "paper_ops_per_eval",
    "accuracy",
    "payload",
    "payload_table_dims",
    "payload_coefficients_per_cell",
    "payload_words",
    "payload_bytes",
}


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = tmp_path_factory.mktemp("tables") / "stanford.npz"
    result = run_cli("table", "build", "stanford_arm", "--levels", "3", "--out", str(out), "--json", "--jobs", "1")
    assert result.returncode == 0, result.stderr
    return out, json.loads(result.stdout)


def test_build_json_has_the_documented_keys(built):
    _, info = built
    assert REQUIRED_KEYS <= info.keys()
    assert info["table_dims"] == ["joint2", "joint3", "joint4", "joint5"]
    assert info["levels"] == 3 and info["cells"] == 81
    assert set(info["accuracy"]) == {"nearest", "multilinear"}
    assert all({"rel_rms", "rel_max"} <= set(v) for v in info["accuracy"].values())
    assert info["paper_ops_per_eval"] == 6**3 + 3 * 6**2
    # the payload terms: the same four dimensions (θ6 is carried by the parameters), ten parameter sets
    assert info["payload"] is True and info["payload_table_dims"] == ["joint2", "joint3", "joint4", "joint5"]
    assert info["payload_coefficients_per_cell"]["after_symmetry"] == 10 * 153
    assert info["payload_words"] == 81 * info["payload_coefficients_per_cell"]["after_pruning"]
    assert info["payload_bytes"] == 8 * info["payload_words"]


def test_info_on_the_file_agrees_with_build(built):
    out, info = built
    result = run_cli("table", "info", str(out), "--json")
    assert result.returncode == 0, result.stderr
    again = json.loads(result.stdout)
    for key in REQUIRED_KEYS:
        assert again[key] == info[key], key


def test_info_text_on_a_robot_uses_the_cache(built):
    first = run_cli("table", "info", "ur5", "--levels", "3")
    assert first.returncode == 0, first.stderr
    assert "coefficients per cell" in first.stdout and "multilinear" in first.stdout
    assert "payload terms (m, hx" in first.stdout and "wrist_3_joint's parent side" in first.stdout
    cached = Path(next(line.split("file: ", 1)[1] for line in first.stdout.splitlines() if line.startswith("file: ")))
    stamp = cached.stat().st_mtime_ns
    second = run_cli("table", "info", "ur5", "--levels", "3")
    assert second.stdout == first.stdout
    assert cached.stat().st_mtime_ns == stamp  # read from the cache, not rebuilt and rewritten


@pytest.mark.parametrize("task, held", [("assembly_task", ()), ("ur5_assembly_task", ("wrist_3_joint",))])
def test_without_levels_the_table_commands_name_the_table_a_run_uses(task, held):
    robot = load_robot(load_task(task).robot)
    ran = table_request(RunRequest(task, 1.0).validated(), robot)
    chosen = TableChoice(None, "float64", None).request(robot)
    assert chosen == ran.validated(robot.spec.joint_names)
    assert (chosen.levels, chosen.held_joints) == (16, held)
    assert TableChoice("3", "float32", 0.5).request(robot) == TableRequest(
        levels=3, dtype="float32", prune_threshold=0.5
    )


def test_info_without_levels_describes_the_run_table_and_its_held_joints():
    robot = load_robot("stanford_arm")
    result = run_cli("table", "info", "stanford_arm", "--json", "--jobs", "2")
    assert result.returncode == 0, result.stderr
    info = json.loads(result.stdout)
    assert (info["levels"], info["held_joints"]) == (16, [])
    assert info["file"] == str(cache_path(robot, table_request(RunRequest("assembly_task", 2.0).validated(), robot)))


@pytest.mark.parametrize(
    "args, fragment",
    [
        (("table", "build", "stanford_arm", "--levels", "1"), "levels"),
        (("table", "build", "stanford_arm", "--levels", "8,joint9=4"), "joint9"),
        (("table", "build", "stanford_arm", "--levels", "eight"), "eight"),
        (("table", "build", "stanford_arm", "--prune", "-1"), "prune"),
        (("table", "build", "nosuch_arm"), "nosuch_arm"),
    ],
)
def test_bad_options_are_one_line_errors(args, fragment):
    assert_usage_error(run_cli(*args), fragment)


def test_unknown_dtype_is_a_usage_error():
    result = run_cli("table", "build", "stanford_arm", "--dtype", "int8")
    assert result.returncode == 2 and "Traceback" not in result.stderr


def test_corrupted_file_is_a_one_line_error(tmp_path, built):
    out, _ = built
    broken = tmp_path / "broken.npz"
    broken.write_bytes(out.read_bytes()[:200])
    assert_usage_error(run_cli("table", "info", str(broken)), str(broken))


def test_unwritable_out_is_a_one_line_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    target = blocker / "table.npz"
    assert_usage_error(run_cli("table", "build", "stanford_arm", "--levels", "3", "--out", str(target)), str(target))


def test_a_file_with_bad_contents_is_a_one_line_error(tmp_path, built):
    import numpy as np

    out, _ = built
    with np.load(out) as data:
        arrays = {name: data[name] for name in data.files}
    arrays["t0_values"] = arrays["t0_values"].copy()
    arrays["t0_values"][0, 0] = np.nan
    bad = tmp_path / "bad.npz"
    np.savez(bad, **arrays)
    assert_usage_error(run_cli("table", "info", str(bad)), str(bad), "t0_values", "nan", "must be finite")


LEVELS_COMMANDS = {
    "run": ("run", "assembly_task", "--no-record"),
    "sweep": ("sweep", "assembly_task", "--no-record", "--jobs", "1"),
    "tune": ("tune", "assembly_task", "--precision", "1", "--jobs", "1"),
    "table build": ("table", "build", "stanford_arm", "--no-cache", "--jobs", "1"),
}


@pytest.mark.parametrize("command", LEVELS_COMMANDS)
@pytest.mark.parametrize(
    "levels, fragments",
    [
        ("65", ("levels = 65", "[2, 64]")),
        ("99999999999999999999", ("levels = 99999999999999999999", "[2, 64]")),
        ("30", ("levels = 30", "GiB", "4 GiB allowed", "levels in [2, 23] fit")),  # the Stanford arm's 4-D tables
    ],
)
def test_levels_beyond_the_bounds_are_one_line_errors_before_anything_is_written(tmp_path, command, levels, fragments):
    out = tmp_path / ("table.npz" if command == "table build" else "out")
    result = run_cli(*LEVELS_COMMANDS[command], "--levels", levels, "--out", str(out), cwd=tmp_path)
    assert_usage_error(result, *fragments)
    assert not out.exists() or list(out.iterdir()) == []  # no table, no results, no claimed directory


def test_build_refuses_an_existing_out_file_and_leaves_it_as_it_was(tmp_path):
    existing = tmp_path / "mine.npz"
    existing.write_bytes(b"someone's file")
    result = run_cli("table", "build", "stanford_arm", "--levels", "3", "--no-cache", "--out", str(existing))
    assert_usage_error(result, str(existing), "already exists", "another name")
    assert existing.read_bytes() == b"someone's file"


@pytest.mark.parametrize("name", ["mytable", "mytable.NPZ", "mytable.npz.bak"])
def test_build_refuses_an_out_name_info_would_not_read_as_a_file(tmp_path, name):
    out = tmp_path / name
    result = run_cli("table", "build", "stanford_arm", "--levels", "3", "--no-cache", "--out", str(out))
    assert_usage_error(result, str(out), "must end in .npz", f"{name}.npz")
    assert list(tmp_path.iterdir()) == []


def _leftovers(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir() if p.name.endswith(".tmp"))


def test_a_write_failing_on_a_directory_in_the_way_is_a_one_line_error(isolated_cache):
    from csm_pipeline.io.table_store import cache_path
    from csm_pipeline.robots import load_robot
    from csm_pipeline.table import TableRequest

    in_the_way = cache_path(load_robot("stanford_arm"), TableRequest(levels=3, dtype="float32"))
    in_the_way.mkdir(parents=True)  # where this build's cache file goes (no other test uses float32)
    try:
        result = run_cli("table", "build", "stanford_arm", "--levels", "3", "--dtype", "float32", "--jobs", "1")
        assert_usage_error(result, str(in_the_way), "cannot write")
        assert in_the_way.is_dir() and list(in_the_way.iterdir()) == []
        assert _leftovers(in_the_way.parent) == []
    finally:
        in_the_way.rmdir()


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only directories")
def test_a_write_into_a_read_only_directory_is_a_one_line_error(tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        out = locked / "table.npz"
        result = run_cli(
            "table", "build", "stanford_arm", "--levels", "3", "--no-cache", "--jobs", "1", "--out", str(out)
        )
        assert_usage_error(result, str(out))
        assert list(locked.iterdir()) == []
    finally:
        locked.chmod(0o755)
