"""The project's exception hierarchy.

Every error a user can cause derives from :class:`CsmPipelineError`. Each carries the offending data as
attributes so callers (and tests) can inspect it, and its ``str`` is one line naming the file, field or
value and what is allowed. The CLI turns these into ``error: <message>`` on stderr with exit code 2.
"""

from __future__ import annotations

import reprlib
from collections.abc import Sequence
from pathlib import Path

MAX_EXCERPT_CHARS = 80  # a value quoted in a message: at most this many characters

_EXCERPT = reprlib.Repr()
_EXCERPT.maxlevel = 3  # containers nested deeper print as [...]: shared or cyclic structures stay cheap
_EXCERPT.maxlist = _EXCERPT.maxtuple = _EXCERPT.maxset = _EXCERPT.maxdict = 6
_EXCERPT.maxstring = _EXCERPT.maxother = _EXCERPT.maxlong = MAX_EXCERPT_CHARS


def shorten(text: str, limit: int = MAX_EXCERPT_CHARS) -> str:
    """``text`` if it has at most ``limit`` characters, else its start and ``...`` (``limit`` in all)."""
    return text if len(text) <= limit else f"{text[: limit - 3]}..."


def one_line(text: str) -> str:
    """``text`` with any non-printable character (a newline, a control character) escaped as in a repr."""
    return text if text.isprintable() else repr(text)[1:-1]


def excerpt(value: object) -> str:
    """A repr of ``value`` for a one-line message, at most :data:`MAX_EXCERPT_CHARS` characters.

    Built with :mod:`reprlib`: at most three levels of nesting, six entries per container and the start of
    long strings are shown, so a huge value (a YAML alias bomb, a long string) costs no more than a small one.
    """
    return shorten(_EXCERPT.repr(value))


class CsmPipelineError(Exception):
    """Base class of every error this package raises on purpose."""


class RobotNotFoundError(CsmPipelineError):
    """A robot name that is neither shipped nor a path to a model file."""

    def __init__(self, name: str, available: Sequence[str]):
        self.name = name
        self.available = tuple(available)
        super().__init__(
            f"unknown robot {name!r}: not a shipped robot and not a .urdf/.sdf file; "
            f"available: {', '.join(self.available)}"
        )


class FileProblemError(CsmPipelineError):
    """Something wrong with one file or directory: ``path`` and the ``reason``, as ``<path>: <reason>``."""

    def __init__(self, path: Path | str, reason: str):
        self.path = Path(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")


class ModelFileError(FileProblemError):
    """A robot model file (URDF/SDF/robot.yaml) that is missing, malformed or unusable."""


class ConfigError(CsmPipelineError):
    """A value in a typed configuration (YAML file or option) outside what is allowed.

    The message quotes the field and the value in bounded, one-line form (:func:`one_line`, :func:`shorten`,
    :func:`excerpt`); the attributes keep them whole.
    """

    def __init__(self, source: str, field: str, value: object, allowed: str):
        self.source = source
        self.field = field
        self.value = value
        self.allowed = allowed
        super().__init__(f"{source}: {shorten(one_line(field))} = {excerpt(value)}: {allowed}")


class TaskNotFoundError(CsmPipelineError):
    """A task name that is neither a shipped task nor a path to a task YAML file."""

    def __init__(self, name: str, available: Sequence[str]):
        self.name = name
        self.available = tuple(available)
        super().__init__(
            f"unknown task {name!r}: not a shipped task and not a .yaml file; available: {', '.join(self.available)}"
        )


class InfeasibleMotionError(CsmPipelineError):
    """A motion the geometry or timing layer cannot produce (no IK solution, path outside joint limits,
    no feasible time parameterisation). The task planner re-raises it as :class:`PlanningError`."""

    def __init__(self, reason: str):
        self.reason = reason
        super().__init__(reason)


class PlanningError(CsmPipelineError):
    """A task step the planner cannot turn into a motion; names the task file, the step and its target."""

    def __init__(self, source: str, step_index: int, target: str, reason: str):
        self.source = source
        self.step_index = step_index
        self.target = target
        self.reason = reason
        super().__init__(f"{source}: steps[{step_index}] (target {target}): {reason}")


class LimitViolationError(CsmPipelineError):
    """A sampled plan value outside its limit: which step, quantity, joint, when, the value and the limit."""

    def __init__(
        self, source: str, step_index: int, quantity: str, joint: str, time_s: float, value: float, limit: float
    ):
        self.source = source
        self.step_index = step_index
        self.quantity = quantity
        self.joint = joint
        self.time_s = time_s
        self.value = value
        self.limit = limit
        super().__init__(
            f"{source}: steps[{step_index}]: {quantity} of {joint} = {value:.6g} at t = {time_s:.4f} s "
            f"is outside its limit {limit:.6g}"
        )


class DiscontinuityError(CsmPipelineError):
    """Consecutive plan segments that do not join: a jump in position or velocity at a step boundary."""

    def __init__(self, source: str, step_index: int, quantity: str, joint: str, time_s: float, jump: float):
        self.source = source
        self.step_index = step_index
        self.quantity = quantity
        self.joint = joint
        self.time_s = time_s
        self.jump = jump
        super().__init__(
            f"{source}: steps[{step_index}]: {quantity} of {joint} jumps by {jump:.3g} at t = {time_s:.4f} s; "
            "segments must join continuously"
        )


class TableFileError(FileProblemError):
    """A configuration-space table file that is missing, truncated, corrupted or of another format."""


class TableModelMismatchError(CsmPipelineError):
    """A table file built from a different model than the one it is loaded against."""

    def __init__(self, path: Path | str, robot: str, file_sha256: str, model_sha256: str):
        self.path = Path(path)
        self.robot = robot
        self.file_sha256 = file_sha256
        self.model_sha256 = model_sha256
        super().__init__(
            f"{self.path}: table was built for model {file_sha256[:16]}, but {robot!r} is now model "
            f"{model_sha256[:16]}; rebuild it (csm-pipeline table build {robot})"
        )


class OutputPathError(FileProblemError):
    """An output file or directory that cannot be written (or a saved result that cannot be read back)."""


class ClusterError(CsmPipelineError):
    """A Dask scheduler that cannot be reached or used (``address``, ``reason``), or a job the cluster lost."""

    def __init__(self, address: str, reason: str):
        self.address = address
        self.reason = reason
        super().__init__(f"scheduler {shorten(one_line(address), 200)}: {reason}")

    def __reduce__(self):
        return type(self), (self.address, self.reason)


class JobError(CsmPipelineError):
    """One job of a sweep or tune that failed where it ran (a worker process or a cluster's worker): the job's
    name and the one-line message of the error it raised. Picklable, so it crosses back from any worker."""

    def __init__(self, job: str, message: str):
        self.job = job
        self.message = message
        super().__init__(f"{job}: {message}")

    def __reduce__(self):
        return type(self), (self.job, self.message)
