"""The plan cache: a timed plan kept as numbers, so a later command at the same speeds reads it instead of
planning again (and never imports the planners).

A plan file (.npz) holds every array of the plan and a JSON ``plan`` entry, the plan's structure: its
dataclasses by name with their scalar fields, arrays by reference. A plan's curves are plain numbers
(:mod:`csm_pipeline.planning.curves`), so the plan read back is the plan that was written, to the bit. The
torque models the moves were planned with are not numbers; they are attached again on reading, as the planner
attaches them (the arm with the part while it is held).

The cache lives beside the tables (``$XDG_CACHE_HOME/csm-pipeline/plans`` on Linux), one file per plan, named
by a digest of everything the plan depends on: the task's content, the robot model's, the speeds, the torque
model (and the table, when it is the model), this package's source and the planning libraries' versions, so an
edited task, robot or program plans again. A file that cannot be read as a plan is planned again and replaced.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import zipfile
from collections.abc import Callable
from importlib import metadata, resources
from pathlib import Path

import numpy as np
import platformdirs
from pydrake.math import RigidTransform

from csm_pipeline.errors import CsmPipelineError, FileProblemError, OutputPathError
from csm_pipeline.io.atomic import write_atomically
from csm_pipeline.planning.curves import ConstantAccelerationTiming, PiecewiseCubic
from csm_pipeline.planning.fine import FineTrajectory, JerkProfile, PathLimits
from csm_pipeline.planning.gross import GrossTrajectory
from csm_pipeline.planning.limits import ScaledLimits
from csm_pipeline.planning.line import LinePath
from csm_pipeline.planning.plan import Event, FineSegment, GrossSegment, Plan, ReachedTarget, Segment

PLAN_FORMAT = 1
PLAN_SUFFIX = ".npz"
PLANNING_LIBRARIES = ("drake", "numpy", "ruckig", "scipy", "toppra")
# The dataclasses a plan is made of: what a plan file may name.
_TYPES = {
    cls.__name__: cls
    for cls in (
        Plan,
        GrossSegment,
        FineSegment,
        Event,
        ReachedTarget,
        ScaledLimits,
        GrossTrajectory,
        FineTrajectory,
        PiecewiseCubic,
        ConstantAccelerationTiming,
        LinePath,
        PathLimits,
        JerkProfile,
    )
}
_ATTACHED = "inverse_dynamics"  # the one field of a segment that is attached on reading, not stored


class PlanFileError(FileProblemError):
    """A plan file that is missing, truncated, corrupted or of another format."""


def default_cache_dir() -> Path:
    return Path(platformdirs.user_cache_dir("csm-pipeline")) / "plans"


def source_digest() -> str:
    """SHA-256 of this package's Python source and the versions of the libraries planning uses: a changed
    planner (or loader, or limit rule) never reads an older one's plans."""
    digest = hashlib.sha256()
    for library in PLANNING_LIBRARIES:
        digest.update(f"{library}={metadata.version(library)}\0".encode())
    root = resources.files("csm_pipeline")
    for source in sorted(Path(str(root)).rglob("*.py")):
        digest.update(str(source.relative_to(Path(str(root)))).encode() + b"\0" + source.read_bytes() + b"\0")
    return digest.hexdigest()


def plan_key(**depends_on: object) -> str:
    """The cache key of a plan: a digest of what it depends on (strings and numbers), the source and the plan
    format."""
    text = json.dumps({"format": PLAN_FORMAT, "source": source_digest(), **depends_on}, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def save_plan(plan: Plan, path: Path) -> None:
    """Write ``plan`` to ``path`` atomically (a reader sees the old file or the whole new one); raises
    :class:`~csm_pipeline.errors.OutputPathError` where it cannot be written."""
    arrays: dict[str, np.ndarray] = {}
    structure = _encode(plan, arrays)
    arrays["plan"] = np.array(json.dumps({"format": PLAN_FORMAT, "plan": structure}))
    write_atomically(path, lambda stream: np.savez(stream, **arrays))


def load_plan(path: Path, models: Callable[[bool], Callable]) -> Plan:
    """The plan in ``path``; ``models(holding_part)`` gives each move's torque model back. Raises
    :class:`PlanFileError` when the file is not a complete plan file of this format."""
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {name: data[name] for name in data.files}
        header = json.loads(str(arrays.pop("plan")))
    except FileNotFoundError:
        raise PlanFileError(path, "file not found") from None
    except (zipfile.BadZipFile, zipfile.LargeZipFile, ValueError, OSError, EOFError, KeyError) as exc:
        raise PlanFileError(path, f"not a readable plan file (truncated or corrupted: {exc})") from None
    if not isinstance(header, dict) or header.get("format") != PLAN_FORMAT:
        raise PlanFileError(path, f"not a plan file of format {PLAN_FORMAT}")
    try:
        plan = _decode(header["plan"], arrays, models)
    except (KeyError, TypeError, ValueError) as exc:
        raise PlanFileError(path, f"an inconsistent plan ({type(exc).__name__}: {exc})") from None
    if not isinstance(plan, Plan):
        raise PlanFileError(path, "holds no plan")
    return plan


def load_or_plan(
    path: Path, make: Callable[[], Plan], models: Callable[[bool], Callable], *, use_cache: bool = True
) -> Plan:
    """The plan cached at ``path``, or ``make()`` saved there (unless ``use_cache`` is off); a cached file that
    cannot be read is planned again and replaced. A cache that cannot be written (a cluster worker's read-only
    home, a full disk) only costs the next command its planning: the plan is returned all the same."""
    if use_cache and path.exists():
        try:
            return load_plan(path, models)
        except PlanFileError:
            pass
    plan = make()
    if use_cache:
        try:
            save_plan(plan, path)
        except OutputPathError:
            pass
    return plan


def _encode(value: object, arrays: dict[str, np.ndarray]) -> object:
    if isinstance(value, np.ndarray):
        name = f"a{len(arrays)}"
        arrays[name] = value
        return {"array": name}
    if isinstance(value, RigidTransform):
        return {"transform": _encode(value.GetAsMatrix4(), arrays)}
    if dataclasses.is_dataclass(value) and type(value).__name__ in _TYPES:
        fields = {
            f.name: _encode(getattr(value, f.name), arrays) for f in dataclasses.fields(value) if f.name != _ATTACHED
        }
        return {"type": type(value).__name__, "fields": fields}
    if isinstance(value, (tuple, list)):
        return {"tuple": [_encode(item, arrays) for item in value]}
    if isinstance(value, (bool, int, float, str)) or value is None:
        return value
    if isinstance(value, np.generic):
        return value.item()
    raise CsmPipelineError(f"a plan holds a {type(value).__name__}, which a plan file cannot keep")


def _decode(value: object, arrays: dict[str, np.ndarray], models: Callable[[bool], Callable]) -> object:
    if not isinstance(value, dict):
        return value
    if "array" in value:
        return arrays[value["array"]]
    if "transform" in value:
        return RigidTransform(_decode(value["transform"], arrays, models))
    if "tuple" in value:
        return tuple(_decode(item, arrays, models) for item in value["tuple"])
    cls = _TYPES[value["type"]]
    fields = {name: _decode(item, arrays, models) for name, item in value["fields"].items()}
    if issubclass(cls, Segment):
        fields[_ATTACHED] = models(bool(fields["holding_part"]))
    return cls(**fields)
