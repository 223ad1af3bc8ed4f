"""``--model``: the controllers built from a chosen model while the world stays the datasheet arm with its model
error; the check that a model is one of the task's robot; the identified-model cache (hit the second time)."""

from __future__ import annotations

import re
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_usage_error, run_cli

from csm_pipeline.errors import ConfigError
from csm_pipeline.execution.max_servo import nominal_inertia
from csm_pipeline.identification import IdentifyRequest
from csm_pipeline.io import model_store
from csm_pipeline.robots import load_robot
from csm_pipeline.shipped import shipped_dir
from csm_pipeline.study import jobs, models
from csm_pipeline.study.requests import RunRequest, SweepRequest
from csm_pipeline.study.setup import servo_settings
from csm_pipeline.world import WorldConfig
from csm_pipeline.world.task_analysis import analyse_task_world

PENDULUM = Path(__file__).parent / "data" / "pendulum" / "robot.yaml"
MASS_FACTOR = 1.5


def heavier_stanford_arm(folder: Path) -> Path:
    """A model folder of the Stanford arm whose links are ``MASS_FACTOR`` heavier (its datasheet otherwise)."""
    shipped = shipped_dir("robots") / "stanford_arm"
    robot = folder / "robot"
    robot.mkdir(parents=True)
    shutil.copy(shipped / "robot.yaml", robot / "robot.yaml")
    urdf = (shipped / "stanford_arm.urdf").read_text()
    heavier = re.sub(r'<mass value="([0-9.]+)"/>', lambda m: f'<mass value="{float(m[1]) * MASS_FACTOR!r}"/>', urdf)
    assert heavier != urdf
    (robot / "stanford_arm.urdf").write_text(heavier)
    return folder


def test_the_default_is_the_datasheet_and_old_sweeps_keep_their_identity():
    request = RunRequest("assembly_task")
    assert request.model is None
    assert "model" not in SweepRequest(request).identity()["run"]  # a sweep started before --model resumes
    assert SweepRequest(replace(request, model="identified")).identity()["run"]["model"] == "identified"
    truth = load_robot("stanford_arm")
    ((seed, (model, summary)),) = models.controller_models(request, truth, "stanford_arm", (0,)).items()
    assert seed is None and model is truth and summary.model == models.DATASHEET


def test_a_model_folder_builds_the_controllers_and_leaves_the_world(tmp_path):
    """The context's table is the heavier model's, the servo's ``max`` is set on its (larger) nominal inertias,
    and the world a run meets is the datasheet arm's with the same seeded error as without the model."""
    folder = heavier_stanford_arm(tmp_path / "heavy")
    truth = load_robot("stanford_arm")
    request = RunRequest(
        "assembly_task", 2.0, controllers=("pd", "computed-torque"), levels=2, model=str(folder), use_cache=False
    ).for_robot(truth)
    job_request, context = jobs.prepare_context(request, use_cache=False)
    model = context.model(request.seed)
    heavy = load_robot(folder / "robot" / "robot.yaml")
    assert model.summary.model == str((folder / "robot" / "robot.yaml").resolve())
    assert model.table.metadata.model_sha256 == heavy.spec.content_sha256 != truth.spec.content_sha256
    plan, world, servo = jobs.job_plan(context, job_request)

    config = request.world_config(truth)
    datasheet_world = analyse_task_world(truth, config, plan, context.task, request.period_s)
    np.testing.assert_array_equal(world.link_inertia_min, datasheet_world.link_inertia_min)
    np.testing.assert_array_equal(world.link_inertia_max, datasheet_world.link_inertia_max)
    assert repr(world.summary(truth)) == repr(datasheet_world.summary(truth))  # the same seeded draw and drives
    assert np.all(world.nominal_link_inertia_max > datasheet_world.nominal_link_inertia_max)

    np.testing.assert_allclose(servo.nominal_inertia, nominal_inertia(heavy))
    datasheet_servo = servo_settings(
        job_request, truth, model.table, nominal_inertia(truth), datasheet_world, context.task
    )
    heavy_max = servo.controllers["pd"].max_bandwidth_rad_s
    assert not np.allclose(heavy_max, datasheet_servo.controllers["pd"].max_bandwidth_rad_s)


def test_a_model_of_another_robot_is_refused_in_one_line(tmp_path):
    (tmp_path / "ur5").mkdir()
    shutil.copy(shipped_dir("robots") / "ur5" / "robot.yaml", tmp_path / "ur5" / "robot.yaml")
    result = run_cli("run", "assembly_task", "--model", str(tmp_path / "ur5"), "--out", str(tmp_path / "out"))
    assert_usage_error(result, str(tmp_path / "ur5" / "robot.yaml"), "joints", "not a model of stanford_arm")
    assert not (tmp_path / "out").exists()  # refused before the directory was claimed
    missing = run_cli("sweep", "assembly_task", "--model", str(tmp_path / "none"), "--out", str(tmp_path / "s"))
    assert_usage_error(missing, "--model", "not found")


def test_a_different_tool_frame_is_refused(tmp_path):
    folder = heavier_stanford_arm(tmp_path / "heavy")
    description = folder / "robot" / "robot.yaml"
    description.write_text(description.read_text().replace("tool_frame: tool", "tool_frame: link6"))
    truth = load_robot("stanford_arm")
    with pytest.raises(ConfigError, match="tool_frame"):
        models.check_model_option(RunRequest("assembly_task", model=str(folder)), truth)


def test_the_identified_model_is_cached_and_read_back(tmp_path, monkeypatch):
    """``--model identified`` identifies once per world: the second call reads the cache (identify calls
    counted), and another world (seed) is identified afresh."""
    calls = []
    identify = models.identify_robot

    def counted(request: IdentifyRequest, out_dir: Path):
        calls.append(request.seed)
        return identify(request, out_dir)

    def quick(robot_source: str, world: WorldConfig) -> IdentifyRequest:  # a short excitation, as a test can afford
        return IdentifyRequest(
            robot_source,
            world.profile,
            world.model_error,
            world.friction_error,
            world.seed,
            harmonics=2,
            period_s=1.0,
            periods=1,
            validation_periods=1,
            optimise=False,
        )

    monkeypatch.setattr(models, "identify_robot", counted)
    monkeypatch.setattr(models, "identification_request", quick)
    truth = load_robot(PENDULUM)
    world = WorldConfig("realistic", 0.0, 4, 0.3)
    first, key = models.identified_model(str(PENDULUM), truth, world, cache_dir=tmp_path)
    again, same = models.identified_model(str(PENDULUM), truth, world, cache_dir=tmp_path)
    assert (again, same) == (first, key) and calls == [4]
    identified = load_robot(first)
    assert "seed 4" in identified.spec.source
    assert identified.spec.drive.viscous_friction[0] != truth.spec.drive.viscous_friction[0]
    assert [p.name for p in tmp_path.iterdir()] == [first.parent.parent.name]  # no staging folder left
    other, other_key = models.identified_model(str(PENDULUM), truth, replace(world, seed=5), cache_dir=tmp_path)
    assert other_key != key and other != first and calls == [4, 5]


def test_a_model_another_process_put_in_place_first_is_kept(tmp_path):
    """Two identifications of one model at once: the second rename finds the first's folder and keeps it."""
    target = tmp_path / "model"

    def write(folder: Path, text: str) -> None:
        (folder / "robot").mkdir(parents=True)
        (folder / "robot" / "robot.yaml").write_text(text)

    def raced(folder: Path) -> None:
        write(target, "first")  # the other process finished while this one identified
        write(folder, "second")

    assert model_store.load_or_identify(target, "robot/robot.yaml", raced) is False
    assert (target / "robot" / "robot.yaml").read_text() == "first"
    assert [p.name for p in tmp_path.iterdir()] == ["model"]
    assert model_store.load_or_identify(target, "robot/robot.yaml", lambda folder: pytest.fail("identified")) is False


def test_table_commands_build_a_model_folders_table(tmp_path):
    folder = heavier_stanford_arm(tmp_path / "heavy")
    assert models.table_robot("stanford_arm", None) == "stanford_arm"
    assert models.table_robot("stanford_arm", str(folder)) == str((folder / "robot" / "robot.yaml").resolve())
    with pytest.raises(ConfigError, match="needs a run's world"):
        models.table_robot("stanford_arm", "identified")
    with pytest.raises(ConfigError, match="not a model of ur5"):
        models.table_robot("ur5", str(folder))
