"""The servo each controller runs: ``--bandwidth`` as written, ``max`` from what the controller knows (never the
world's drawn values), the world's drives drawn around the datasheet's, and the warning for an unstable loop."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import run_cli

from csm_pipeline.errors import ConfigError
from csm_pipeline.execution.max_servo import nominal_inertia
from csm_pipeline.execution.servo import PAPER_BANDWIDTH, BandwidthChoice
from csm_pipeline.io.records import to_record
from csm_pipeline.io.table_store import load_or_build
from csm_pipeline.planning.planner import plan_task
from csm_pipeline.robots import load_robot
from csm_pipeline.study.requests import RunRequest
from csm_pipeline.study.setup import servo_settings, table_request
from csm_pipeline.tasks import load_task
from csm_pipeline.world.model_error import DRIVE_FACTORS, draw_drive_perturbation
from csm_pipeline.world.task_analysis import analyse_task_world
from csm_pipeline.world.truth import WorldConfig, truth_plant


@pytest.mark.parametrize(
    "text, fixed, fraction",
    [
        ("max", None, 1.0),
        ("MAX", None, 1.0),
        ("0.5max", None, 0.5),
        (" 0.25 max", None, 0.25),
        ("20", (20.0,), None),
        ("20,30,40,50,60,70", (20.0, 30.0, 40.0, 50.0, 60.0, 70.0), None),
    ],
)
def test_bandwidth_choices_parse_as_written(text, fixed, fraction):
    choice = BandwidthChoice.parse(text)
    assert (choice.per_joint_rad_s, choice.fraction_of_max) == (fixed, fraction)
    assert BandwidthChoice.parse(choice.text) == choice  # the text reads back as the same choice


@pytest.mark.parametrize("text", ["", "fast", "0max", "1.5max", "-2", "0", "nan", "inf", "20,,30", "max,20"])
def test_bad_bandwidths_are_refused_with_what_is_allowed(text):
    with pytest.raises(ConfigError, match="bandwidth"):
        BandwidthChoice.parse(text)


def test_a_choice_resolves_per_joint_and_at_most_max_when_asked():
    top = np.array([10.0, 50.0, 100.0])
    assert BandwidthChoice.parse("0.5max").resolve(top, 3).tolist() == [5.0, 25.0, 50.0]
    assert BandwidthChoice.parse("20").resolve(top, 3).tolist() == [20.0, 20.0, 20.0]
    assert replace(BandwidthChoice.parse("20"), at_most_max=True).resolve(top, 3).tolist() == [10.0, 20.0, 20.0]
    with pytest.raises(ConfigError, match=r"one per joint \(3\)"):
        BandwidthChoice.parse("1,2").resolve(top, 3)


def test_the_worlds_drives_are_drawn_around_the_datasheet_and_seeded():
    robot = load_robot("stanford_arm")
    draw = draw_drive_perturbation(6, 0.1, 0.3, seed=4)
    assert draw.factors.keys() == set(DRIVE_FACTORS)
    for name, factors in draw.factors.items():
        spread = 0.3 if "friction" in name else 0.1
        assert np.all(np.abs(factors - 1.0) <= spread) and np.ptp(factors) > 0, name
        np.testing.assert_array_equal(factors, draw_drive_perturbation(6, 0.1, 0.3, seed=4).factors[name])
    assert not np.array_equal(draw.factors["stiffness"], draw_drive_perturbation(6, 0.1, 0.3, 5).factors["stiffness"])
    truth = truth_plant(robot, WorldConfig("realistic", 0.1, 4, friction_error=0.3))
    np.testing.assert_allclose(
        truth.drive.coulomb_friction, robot.spec.drive.coulomb_friction * draw.factors["coulomb_friction"], rtol=1e-15
    )
    # the links' draw is its own stream: the same whatever the friction error
    same_links = truth_plant(robot, WorldConfig("realistic", 0.1, 4, friction_error=0.0))
    assert to_record(same_links.perturbations) == to_record(truth.perturbations)
    assert truth_plant(robot, WorldConfig("ideal", 0.1, 4)).drive is None  # the rigid world has no drives


def test_max_comes_from_the_datasheet_not_from_the_world():
    """Two worlds whose drives and links were drawn differently give every controller the same servo."""
    task = load_task("assembly_task")
    robot = load_robot(task.robot)
    plan = plan_task(task, 2.0)
    settings = []
    for seed in (0, 7):
        request = RunRequest(task.name, 2.0, seed=seed, controllers=("pd", "stanford")).validated().for_robot(robot)
        table = load_or_build(robot, table_request(request, robot))
        world = analyse_task_world(robot, request.world_config(robot), plan, task, request.period_s)
        settings.append(servo_settings(request, robot, table, nominal_inertia(robot), world, task))
    assert to_record(settings[0]) == to_record(settings[1])


def test_csm_1978_keeps_the_papers_servo_and_pd_max_is_pd_at_max():
    request = RunRequest.from_options(
        task="assembly_task", controllers="csm-1978,pd-max", levels=None, bandwidth="0.5max"
    )
    assert request.controllers == ("csm-1978", "pd") and request.bandwidth == BandwidthChoice(None, 0.5)
    assert PAPER_BANDWIDTH.per_joint_rad_s == (20.0,)


def test_an_unstable_servo_is_warned_of_before_the_run_naming_its_joints(tmp_path):
    result = run_cli(
        "run",
        "assembly_task",
        "--controller",
        "pd",
        "--bandwidth",
        "1e6",
        "--world",
        "ideal",
        "--levels",
        "3",
        "--no-record",
        "--out",
        str(tmp_path / "r"),
    )
    warnings = [line for line in result.stderr.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1, result.stderr
    assert "pd at --bandwidth 1e+06: its sampled loop is unstable on" in warnings[0]
    assert all(name in warnings[0] for name in load_robot("stanford_arm").spec.joint_names)
    calm = run_cli(
        "run",
        "assembly_task",
        "--controller",
        "pd",
        "--world",
        "ideal",
        "--levels",
        "3",
        "--no-record",
        "--out",
        str(tmp_path / "calm"),
    )
    assert calm.returncode == 0 and "warning:" not in calm.stderr


def test_an_old_controller_name_still_runs_with_a_note(tmp_path):
    result = run_cli(
        "run",
        "assembly_task",
        "--controller",
        "pd-max",
        "--world",
        "ideal",
        "--levels",
        "3",
        "--no-record",
        "--out",
        str(tmp_path / "r"),
    )
    assert result.returncode == 0, result.stderr
    assert "note: pd-max is pd at --bandwidth max" in result.stderr
    assert "verdict:" in result.stdout and "\npd " in result.stdout


def test_a_sweep_warns_of_an_unstable_servo_before_its_jobs(tmp_path):
    result = run_cli(
        "sweep",
        "assembly_task",
        "--speeds",
        "2",
        "--controller",
        "pd",
        "--bandwidth",
        "1e6",
        "--world",
        "ideal",
        "--levels",
        "3",
        "--jobs",
        "1",
        "--no-record",
        "--out",
        str(tmp_path / "s"),
    )
    warnings = [line for line in result.stderr.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and "pd at --bandwidth 1e+06: its sampled loop is unstable on" in warnings[0], (
        result.stderr
    )
