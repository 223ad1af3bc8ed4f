"""Table files (.npz) and the table cache.

A file holds the stored coefficient arrays of each table and a JSON ``metadata`` entry: format version,
robot name and source, the SHA-256 of the model content, joint names, storage dtype, pruning threshold, and
per table its grid and reduction bookkeeping; the payload terms' frame and tables, if any. Loading checks the
format, every entry and array (:mod:`.table_validation`) and the model hash; a truncated, corrupted or
inconsistent file raises :class:`TableFileError` (the cache then rebuilds it).

The cache lives in the user cache directory (``$XDG_CACHE_HOME/csm-pipeline/tables`` on Linux), one file
per (robot, model hash, levels, dtype, pruning, payload terms), so later commands reuse tables.
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import platformdirs

from csm_pipeline.errors import OutputPathError, TableFileError, TableModelMismatchError
from csm_pipeline.io.atomic import write_atomically
from csm_pipeline.io.table_validation import check_contents
from csm_pipeline.robots import Robot
from csm_pipeline.table import TableRequest, build_table
from csm_pipeline.table.grid import Grid
from csm_pipeline.table.payload_frame import PayloadFrame
from csm_pipeline.table.reduction import Reduction
from csm_pipeline.table.table import CoefficientTable, ConfigurationSpaceTable, PayloadTerms, TableMetadata

TABLE_SUFFIX = ".npz"  # what names a table file (not a robot) to ``table info``


def names_table_file(name: str | Path) -> bool:
    """Whether ``name`` is read as a table file (else as a robot): it ends in :data:`TABLE_SUFFIX`."""
    return Path(name).suffix == TABLE_SUFFIX


def check_new_table_file(path: Path) -> None:
    """Refuse, as :class:`OutputPathError`, an output path ``table info`` could not read back as a table file,
    or one that already exists (a table file is never overwritten)."""
    if not names_table_file(path):
        raise OutputPathError(
            path,
            f"a table file's name must end in {TABLE_SUFFIX} (what table info reads as a "
            f"file), e.g. {path.name}{TABLE_SUFFIX}",
        )
    if path.exists() or path.is_symlink():
        raise OutputPathError(
            path, "already exists; a table file is not overwritten: choose another name or remove it first"
        )


def default_cache_dir() -> Path:
    return Path(platformdirs.user_cache_dir("csm-pipeline")) / "tables"


def cache_path(robot: Robot, request: TableRequest, cache_dir: Path | None = None) -> Path:
    spec = robot.spec
    levels = f"M{request.levels}" + "".join(f"-{k}{m}" for k, m in sorted((request.per_joint_levels or {}).items()))
    prune = "" if request.prune_threshold is None else f"-prune{request.prune_threshold:g}"
    payload = "" if request.payload else "-nopayload"
    held = "".join(f"-held-{name}" for name in sorted(request.held_joints))
    name = f"{spec.name}-{spec.content_sha256[:12]}-{levels}-{request.dtype}{prune}{payload}{held}{TABLE_SUFFIX}"
    return (cache_dir or default_cache_dir()) / name


def save_table(table: ConfigurationSpaceTable, path: Path, robot_source: str, *, replace: bool = True) -> None:
    """Write ``table`` to ``path`` atomically; with ``replace=False`` an existing ``path`` is refused, never
    overwritten, even one that appears while the file is written."""
    meta = table.metadata
    header = {
        "format_version": meta.format_version,
        "robot_name": meta.robot_name,
        "robot_source": robot_source,
        "model_sha256": meta.model_sha256,
        "joint_names": list(meta.joint_names),
        "dtype": meta.dtype,
        "prune_threshold": meta.prune_threshold,
        "dtype_added_rel_rms": meta.dtype_added_rel_rms,
        "held_joints": list(meta.held_joints),
        "tables": [_part_header(part) for part in table.tables],
        "payload": None
        if table.payload is None
        else {
            "frame": table.payload.frame.to_dict(),
            "tables": [_part_header(part) for part in table.payload.tables],
        },
    }
    arrays = {
        "metadata": np.array(json.dumps(header)),
        "velocity_limits": table.velocity_limits,
        "acceleration_limits": table.acceleration_limits,
    }
    for prefix, parts in (("t", table.tables), ("p", () if table.payload is None else table.payload.tables)):
        for k, part in enumerate(parts):
            arrays[f"{prefix}{k}_values"] = part.values
            arrays[f"{prefix}{k}_stored_slots"] = part.reduction.stored_slots
            arrays[f"{prefix}{k}_slot_source"] = part.reduction.slot_source
            arrays[f"{prefix}{k}_slot_sign"] = part.reduction.slot_sign
    write_atomically(path, lambda stream: np.savez(stream, **arrays), replace=replace)


def _part_header(part: CoefficientTable) -> dict:
    return {
        "name": part.name,
        "joints": list(part.grid.joints),
        "lower": list(part.grid.lower),
        "upper": list(part.grid.upper),
        "levels": list(part.grid.levels),
        "slot_start": part.slot_start,
        "slot_stop": part.slot_stop,
        "nonzero": part.reduction.nonzero,
        "unique": part.reduction.unique,
        "pruned": part.reduction.pruned,
        "pruned_max_contribution": part.reduction.pruned_max_contribution,
    }


def read_table_header(path: Path) -> dict:
    """The metadata of a table file, without checking it against a model."""
    return _read(path)[0]


def load_table(path: Path, robot: Robot | None = None) -> ConfigurationSpaceTable:
    """Read a table file; with ``robot``, refuse a table built from different model content."""
    header, arrays = _read(path)
    if robot is not None and header["model_sha256"] != robot.spec.content_sha256:
        raise TableModelMismatchError(path, robot.spec.name, header["model_sha256"], robot.spec.content_sha256)
    parts = _read_parts(header["tables"], arrays, "t")
    payload = None
    if header["payload"] is not None:
        payload = PayloadTerms(
            PayloadFrame.from_dict(header["payload"]["frame"]), _read_parts(header["payload"]["tables"], arrays, "p")
        )
    metadata = TableMetadata(
        robot_name=header["robot_name"],
        model_sha256=header["model_sha256"],
        joint_names=tuple(header["joint_names"]),
        dtype=header["dtype"],
        prune_threshold=header["prune_threshold"],
        format_version=int(header["format_version"]),
        dtype_added_rel_rms={str(k): float(v) for k, v in header["dtype_added_rel_rms"].items()},
        held_joints=tuple(header.get("held_joints", ())),  # absent from files written before the table design
    )
    return ConfigurationSpaceTable(metadata, parts, arrays["velocity_limits"], arrays["acceleration_limits"], payload)


def _read_parts(headers: list[dict], arrays: dict[str, np.ndarray], prefix: str) -> tuple[CoefficientTable, ...]:
    """The tables of one family (``t``: the arm's, ``p``: the payload's) from checked contents."""
    parts = []
    for k, t in enumerate(headers):
        reduction = Reduction(
            stored_slots=arrays[f"{prefix}{k}_stored_slots"],
            slot_source=arrays[f"{prefix}{k}_slot_source"],
            slot_sign=arrays[f"{prefix}{k}_slot_sign"],
            nonzero=int(t["nonzero"]),
            unique=int(t["unique"]),
            pruned=int(t["pruned"]),
            pruned_max_contribution=float(t["pruned_max_contribution"]),
        )
        grid = Grid(
            tuple(t["joints"]),
            tuple(float(x) for x in t["lower"]),
            tuple(float(x) for x in t["upper"]),
            tuple(t["levels"]),
        )
        parts.append(
            CoefficientTable(
                t["name"], grid, int(t["slot_start"]), int(t["slot_stop"]), arrays[f"{prefix}{k}_values"], reduction
            )
        )
    return tuple(parts)


def _read(path: Path) -> tuple[dict, dict[str, np.ndarray]]:
    """The parsed metadata and the arrays of a table file, checked (:mod:`.table_validation`)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {name: data[name] for name in data.files}
    except FileNotFoundError:
        raise TableFileError(path, "file not found") from None
    except (zipfile.BadZipFile, zipfile.LargeZipFile, ValueError, OSError, EOFError) as exc:
        raise TableFileError(path, f"not a readable table file (truncated or corrupted: {exc})") from None
    try:
        header = json.loads(str(arrays["metadata"]))
    except (KeyError, json.JSONDecodeError):
        raise TableFileError(path, "no valid metadata entry: not a csm-pipeline table file") from None
    check_contents(path, header, arrays)
    return header, arrays


def load_or_build(
    robot: Robot,
    request: TableRequest,
    *,
    use_cache: bool = True,
    cache_dir: Path | None = None,
    jobs: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    on_rebuild: Callable[[TableFileError], None] | None = None,
) -> ConfigurationSpaceTable:
    """The cached table for ``request``, or a fresh build saved to the cache (unless ``use_cache`` is off).

    A cached file that cannot be read is rebuilt; ``on_rebuild`` hears why.
    """
    request = request.validated(robot.spec.joint_names)
    path = cache_path(robot, request, cache_dir)
    if use_cache and path.exists():
        try:
            return load_table(path, robot)
        except (TableFileError, TableModelMismatchError) as exc:
            if on_rebuild is not None:
                on_rebuild(exc)
    table = build_table(robot, request, jobs=jobs, progress=progress)
    if use_cache:
        save_table(table, path, robot_source(robot))
    return table


def robot_source(robot: Robot) -> str:
    """How to load the robot again: its shipped name, else the path of its description or model file."""
    from csm_pipeline.robots import shipped_robot_names
    from csm_pipeline.shipped import shipped_dir

    description = robot.description
    shipped = shipped_dir("robots") / robot.spec.name / "robot.yaml"
    if robot.spec.name in shipped_robot_names() and description.description_path == shipped.resolve():
        return robot.spec.name
    return str(description.description_path or description.model_path)
