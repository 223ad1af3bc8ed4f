"""The controllers' model (``--model``): the robot every controller is built from — its table, servo settings,
control law, drive feedforward and the planner's torque model — while the world stays the truth (the task's
robot with the seeded model error).

- the datasheet (default): the task's robot itself;
- a folder written by ``identify`` (its ``robot/`` folder, or the ``robot.yaml``): checked to be a model of the
  task's robot (the same joints, of the same types, and the same tool frame);
- ``identified``: the arm identified (:func:`~csm_pipeline.identification.identify_robot`, its defaults) on each
  run's own world — its profile, model error, friction error and seed — kept in the model cache
  (:mod:`csm_pipeline.io.model_store`), so a sweep or tune that meets the same seed again reads it.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from csm_pipeline.errors import ConfigError
from csm_pipeline.io import model_store
from csm_pipeline.io.run_store import IDENTIFY_FILE, ROBOT_DESCRIPTION_FILE, ROBOT_FOLDER
from csm_pipeline.robots import Robot, load_robot
from csm_pipeline.robots.loader import actuated_joints
from csm_pipeline.study.requests import IDENTIFIED, RunRequest
from csm_pipeline.world.truth import WorldConfig

DATASHEET = "datasheet"


@dataclass(frozen=True)
class ModelSummary:
    """The model the controllers were built from (``results.json`` ``model``): ``datasheet`` or the path of its
    robot.yaml, its name and content digest, the world it was identified on (identify.json's ``world``, where
    known) and, for ``--model identified``, its key in the model cache."""

    model: str
    robot: str
    content_sha256: str
    identified_on: dict | None = None
    cache_key: str | None = None


def description_path(text: str) -> Path:
    """The robot.yaml of ``--model`` ``text``: an identify folder, its ``robot/`` folder or the file itself."""
    path = Path(text).expanduser()
    for candidate in (path / ROBOT_FOLDER / ROBOT_DESCRIPTION_FILE, path / ROBOT_DESCRIPTION_FILE, path):
        if candidate.is_file():
            return candidate.resolve()
    raise ConfigError(
        "--model",
        "model",
        text,
        f"not found: give a folder written by identify (holding {ROBOT_FOLDER}/{ROBOT_DESCRIPTION_FILE}), its "
        f"{ROBOT_FOLDER}/ folder or the {ROBOT_DESCRIPTION_FILE}, or {IDENTIFIED}",
    )


def check_model(model: Robot, truth: Robot, path: Path) -> None:
    """``model`` must describe ``truth``'s arm: its joints (names, count, types) and its tool frame."""

    def joints(robot: Robot) -> list[tuple[str, str]]:
        return [(j.name(), j.type_name()) for j in actuated_joints(robot.plant, robot.model_instance)]

    mine, theirs = joints(model), joints(truth)
    if mine != theirs:
        raise ConfigError(
            str(path),
            "joints",
            ", ".join(f"{n} ({t})" for n, t in mine),
            f"not a model of {truth.spec.name}, whose joints are " + ", ".join(f"{n} ({t})" for n, t in theirs),
        )
    if model.spec.tool_frame != truth.spec.tool_frame:
        raise ConfigError(
            str(path), "tool_frame", model.spec.tool_frame, f"{truth.spec.name}'s tool frame is {truth.spec.tool_frame}"
        )


def check_model_option(request: RunRequest, truth: Robot) -> Robot:
    """Refuse a ``--model`` folder that is missing or not a model of ``truth``, before a command claims its
    directory; the robot the controllers' table is built from, as far as it is known before any identification:
    the folder's model, else ``truth`` (the datasheet; an identified arm is known once it is identified)."""
    if request.model in (None, IDENTIFIED):
        return truth
    path = description_path(request.model)
    model = load_robot(path)
    check_model(model, truth, path)
    return model


def table_robot(robot: str, model: str | None) -> str:
    """What ``table build|info ROBOT --model`` builds: ROBOT, or the model folder's robot.yaml (checked to be a
    model of ROBOT); ``identified`` needs a run's world, which a table command has not."""
    if model is None:
        return robot
    if model == IDENTIFIED:
        raise ConfigError(
            "table", "--model", model, "needs a run's world (its seed): give the folder identify wrote, or use run"
        )
    path = description_path(model)
    check_model(load_robot(path), load_robot(robot), path)
    return str(path)


def _identified_on(description: Path) -> dict | None:
    """identify.json's ``world`` beside the model's ``robot/`` folder, if it is there."""
    record = description.parent.parent / IDENTIFY_FILE
    if description.parent.name != ROBOT_FOLDER or not record.is_file():
        return None
    return json.loads(record.read_text()).get("world")


def identification_request(robot_source: str, world: WorldConfig):
    """The identification (an :class:`~csm_pipeline.identification.IdentifyRequest`) ``--model identified``
    makes on ``world``: ``identify``'s defaults."""
    from csm_pipeline.identification import IdentifyRequest  # Pinocchio and SciPy: only where a model is identified

    return IdentifyRequest(robot_source, world.profile, world.model_error, world.friction_error, world.seed)


def identify_robot(request, directory: Path) -> None:
    """:func:`csm_pipeline.identification.identify_robot` of ``request`` into ``directory``."""
    from csm_pipeline.identification import identify_robot as identify

    identify(request, directory)


def identified_model(
    robot_source: str,
    truth: Robot,
    world: WorldConfig,
    *,
    cache_dir: Path | None = None,
    progress: Callable[[str], None] | None = None,
) -> tuple[Path, str]:
    """The robot.yaml of ``truth`` identified on ``world`` (from the model cache, or identified now and kept
    there) and its cache key."""
    request = identification_request(robot_source, world)
    settings = {k: v for k, v in asdict(request).items() if k != "robot"}
    key = model_store.model_key(robot=truth.spec.content_sha256, world=asdict(world), identify=settings)
    folder = (cache_dir or model_store.default_cache_dir()) / f"{truth.spec.name}-{key}"
    say = progress or (lambda message: None)

    def identify(directory: Path) -> None:
        say(f"identify: {truth.spec.name} on the {world.profile} world, seed {world.seed} (into the model cache)")
        identify_robot(request, directory)

    if not model_store.load_or_identify(folder, f"{ROBOT_FOLDER}/{ROBOT_DESCRIPTION_FILE}", identify):
        say(f"identify: {truth.spec.name} seed {world.seed}: read from the model cache")
    return (folder / ROBOT_FOLDER / ROBOT_DESCRIPTION_FILE).resolve(), key


def controller_models(
    request: RunRequest,
    truth: Robot,
    robot_source: str,
    seeds: tuple[int, ...],
    *,
    progress: Callable[[str], None] | None = None,
) -> dict[int | None, tuple[Robot, ModelSummary]]:
    """The controllers' model robot and summary by seed (None: one model for every seed): the datasheet
    (``truth``), the ``--model`` folder, or per seed the arm identified on that seed's world."""
    if request.model is None:
        return {None: (truth, ModelSummary(DATASHEET, truth.spec.name, truth.spec.content_sha256))}
    if request.model != IDENTIFIED:
        path = description_path(request.model)
        model = load_robot(path)
        check_model(model, truth, path)
        return {
            None: (model, ModelSummary(str(path), model.spec.name, model.spec.content_sha256, _identified_on(path)))
        }
    models = {}
    for seed in seeds:
        world = replace(request, seed=seed).world_config(truth)  # the seed's own world
        path, key = identified_model(robot_source, truth, world, progress=progress)
        model = load_robot(path)
        check_model(model, truth, path)
        summary = ModelSummary(str(path), model.spec.name, model.spec.content_sha256, _identified_on(path), key)
        models[seed] = (model, summary)
    return models
