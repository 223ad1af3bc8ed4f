"""``csm-pipeline plan`` as a user runs it: JSON that rebuilds the path, the text table, bad speeds (its wall time
is benchmarks/bench_plan.py's)."""

from __future__ import annotations

import json
from itertools import pairwise

import numpy as np
import pytest
from conftest import assert_usage_error, run_cli

from csm_pipeline.robots import load_robot
from csm_pipeline.tasks import load_task


@pytest.fixture(scope="module")
def plan_json():
    result = run_cli("plan", "assembly_task", "--speed", "2.0", "--json")
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


def test_plan_json_has_the_documented_fields(plan_json):
    data = plan_json
    assert (data["task"], data["robot"], data["speed"]) == ("assembly_task", "stanford_arm", 2.0)
    task = load_task("assembly_task")
    moves = [i for i, s in enumerate(task.steps) if type(s).__name__ == "MoveStep"]
    assert [s["step"] for s in data["segments"]] == moves
    spec = load_robot("stanford_arm").spec
    clock = 0.0
    for segment in data["segments"]:
        assert segment["method"] == {"gross": "toppra", "fine": "ruckig"}[segment["kind"]]
        assert 0 < segment["bound_duration_s"] <= segment["duration_s"]
        assert ("line_deviation_mm" in segment) == (segment["kind"] == "fine")
        assert segment["t_start_s"] >= clock - 1e-12
        clock = segment["t_start_s"] + segment["duration_s"]
        limits = segment["limits"]
        np.testing.assert_allclose(limits["velocity"], spec.velocity_limits * 2.0)
        np.testing.assert_allclose(limits["acceleration"], spec.acceleration_limits * 4.0)
        np.testing.assert_allclose(limits["jerk"], spec.jerk_limits * 8.0)
        np.testing.assert_allclose(limits["effort"], spec.effort_limits * 0.8)
    assert data["motion_time_s"] == pytest.approx(
        clock + sum(e["duration_s"] for e in data["events"] if e["t_start_s"] >= clock - 1e-12)
    )


def test_plan_json_samples_rebuild_the_path(plan_json):
    data = plan_json
    for segment in data["segments"]:
        t = np.array(segment["samples"]["t_s"])
        q = np.array(segment["samples"]["q"])
        assert q.shape == (len(t), 6)
        assert t[0] == pytest.approx(segment["t_start_s"])
        assert t[-1] == pytest.approx(segment["t_start_s"] + segment["duration_s"])
        assert np.diff(t).max() <= 0.01 + 1e-12, "at least 100 Hz"
        np.testing.assert_allclose(q[-1], segment["target"]["q"], atol=1e-9)
    for before, after in pairwise(data["segments"]):
        np.testing.assert_allclose(before["samples"]["q"][-1], after["samples"]["q"][0], atol=1e-9)


def test_plan_text_table_lists_every_step():
    result = run_cli("plan", "ur5_assembly_task", "--speed", "0.5")
    assert result.returncode == 0, result.stderr
    assert "ur5_assembly_task on ur5 at speed 0.5" in result.stdout
    for step in load_task("ur5_assembly_task").steps:
        assert step.name in result.stdout
    for header in ("duration_s", "bound_s", "|qd|/lim", "|qdd|/lim", "|tau|/lim", "toppra", "ruckig"):
        assert header in result.stdout


@pytest.mark.parametrize("speed", ["0", "-1", "nan", "inf"])
def test_bad_speed_is_a_one_line_error(speed):
    assert_usage_error(run_cli("plan", "assembly_task", "--speed", speed), "--speed", speed, "finite number > 0")


def test_plan_with_the_table_as_torque_model_is_verified_and_differs_from_exact():
    exact = run_cli("plan", "assembly_task", "--speed", "4", "--json")
    table = run_cli("plan", "assembly_task", "--speed", "4", "--json", "--torque-model", "table")
    assert exact.returncode == 0 and table.returncode == 0, table.stderr
    durations = [[s["duration_s"] for s in json.loads(r.stdout)["segments"]] for r in (exact, table)]
    assert durations[0] != durations[1]  # at speed 4 the torque bound binds, so the model shows
