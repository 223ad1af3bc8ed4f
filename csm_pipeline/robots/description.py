"""Where a robot's model file is and what its ``robot.yaml`` adds to it.

A shipped robot is a folder ``robots/<name>/`` with a ``robot.yaml`` naming its model file (a path relative
to the folder, or ``package://<pip-package>/<path>`` for a model shipped by an installed package such as
``example-robot-data``). A user may instead name a ``robot.yaml`` of their own, or a bare ``.urdf``/``.sdf``
file, in which case the limits URDF cannot hold are derived (see :mod:`csm_pipeline.robots.loader`).
"""

from __future__ import annotations

import importlib.metadata
import math
from dataclasses import dataclass, field
from pathlib import Path

from csm_pipeline.config import as_float_list, as_path_text, as_str, check_fields, read_yaml_mapping
from csm_pipeline.errors import ConfigError, ModelFileError, RobotNotFoundError
from csm_pipeline.robots.drive import DriveParameters, read_drive
from csm_pipeline.shipped import shipped_dir

MODEL_SUFFIXES = (".urdf", ".sdf")
DEFAULT_GRAVITY_MPS2 = (0.0, 0.0, -9.81)
MAX_GRAVITY_MPS2 = 100.0  # about 10 g: any cell on a planet is well within; beyond it is a unit slip

_REQUIRED = {"name", "title", "model", "source", "tool_frame"}
_OPTIONAL = {"gravity_mps2", "acceleration_limits", "jerk_limits", "home_q", "armature", "collision_geometry", "drive"}


@dataclass(frozen=True)
class RobotDescription:
    """The model file plus the metadata a URDF/SDF cannot carry. ``None`` means "derive it"."""

    name: str
    title: str
    source: str
    model_path: Path
    tool_frame: str | None = None
    gravity_mps2: tuple[float, float, float] = DEFAULT_GRAVITY_MPS2
    acceleration_limits: tuple[float, ...] | None = None
    jerk_limits: tuple[float, ...] | None = None
    home_q: tuple[float, ...] | None = None
    armature: tuple[float, ...] | None = None  # stated for cross-checking the model's rotor inertia
    collision_geometry: bool = True  # False: drop the URDF's <collision> elements (e.g. meshes Drake can't read)
    drive: DriveParameters | None = None  # the drives (robot.yaml ``drive:``); None: a rigid robot, ideal world only
    description_path: Path | None = None
    package_paths: dict[str, Path] = field(default_factory=dict)


def shipped_robot_names() -> list[str]:
    return sorted(p.parent.name for p in shipped_dir("robots").glob("*/robot.yaml"))


def resolve_robot(name_or_path: str | Path) -> RobotDescription:
    """A shipped robot name, a ``robot.yaml`` path, or a ``.urdf``/``.sdf`` path → its description."""
    text = str(name_or_path)
    if text in shipped_robot_names():
        return read_robot_yaml(shipped_dir("robots") / text / "robot.yaml")
    path = Path(text).expanduser()
    if path.suffix.lower() in (".yaml", ".yml"):
        return read_robot_yaml(path)
    if path.suffix.lower() in MODEL_SUFFIXES:
        require_file(path, "model file not found")
        return RobotDescription(
            name=path.stem, title=path.stem, source=f"user model file {path}", model_path=path.resolve()
        )
    raise RobotNotFoundError(text, shipped_robot_names())


def require_file(path: Path, missing: str) -> None:
    """Refuse a path that is not an existing file: ``missing`` if absent, the OS's reason if it cannot be
    looked at (a name too long, a permission)."""
    try:
        found = path.is_file()
    except OSError as exc:
        raise ModelFileError(path, f"cannot access: {exc.strerror}") from None
    if not found:
        raise ModelFileError(path, missing)


def read_robot_yaml(path: Path) -> RobotDescription:
    source = str(path)
    data = read_yaml_mapping(path)
    check_fields(data, source, "", _REQUIRED, _OPTIONAL)
    drive = read_drive(data["drive"], source) if "drive" in data else None
    package_paths: dict[str, Path] = {}
    model = as_path_text(data["model"], source, "model")
    if model.startswith("package://"):
        package, _, relative = model.removeprefix("package://").partition("/")
        root = package_root(package, source)
        package_paths[package] = root
        model_path = root / relative
    else:
        model_path = (path.parent / model).resolve()
    if model_path.suffix.lower() not in MODEL_SUFFIXES:
        raise ConfigError(source, "model", model, "must name a .urdf or .sdf file")
    require_file(model_path, f"model file named by {source} not found")
    gravity = DEFAULT_GRAVITY_MPS2
    if "gravity_mps2" in data:
        gravity = as_float_list(data["gravity_mps2"], source, "gravity_mps2", length=3)
        if math.hypot(*gravity) > MAX_GRAVITY_MPS2:
            raise ConfigError(
                source,
                "gravity_mps2",
                list(gravity),
                f"must have magnitude at most {MAX_GRAVITY_MPS2:g} m/s² (about 10 g; mm/s² by mistake?)",
            )
    optional_lists = {
        key: as_float_list(data[key], source, key, positive=key in ("acceleration_limits", "jerk_limits"))
        if key in data
        else None
        for key in ("acceleration_limits", "jerk_limits", "home_q", "armature")
    }
    collision = data.get("collision_geometry", True)
    if not isinstance(collision, bool):
        raise ConfigError(source, "collision_geometry", collision, "must be true or false")
    return RobotDescription(
        collision_geometry=collision,
        drive=drive,
        name=as_str(data["name"], source, "name"),
        title=as_str(data["title"], source, "title"),
        source=as_str(data["source"], source, "source"),
        model_path=model_path,
        tool_frame=as_str(data["tool_frame"], source, "tool_frame"),
        gravity_mps2=gravity,
        description_path=path.resolve(),
        package_paths=package_paths,
        **optional_lists,
    )


def package_root(package: str, source: str) -> Path:
    """The data folder of an installed pip package that ships robot files (cmeel layout: share/<name>)."""
    try:
        distribution = importlib.metadata.distribution(package)
    except importlib.metadata.PackageNotFoundError:
        raise ConfigError(source, "model", f"package://{package}", "that pip package is not installed") from None
    root = Path(str(distribution.locate_file(f"cmeel.prefix/share/{package}"))).resolve()
    if not root.is_dir():
        raise ConfigError(source, "model", f"package://{package}", f"the package ships no folder {root}")
    return root
