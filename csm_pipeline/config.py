"""Validation helpers for typed configurations read from YAML.

Each helper checks one value and raises :class:`~csm_pipeline.errors.ConfigError` naming the source file,
the dotted field path and the offending value, so a bad file gets a one-line message.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from csm_pipeline.errors import ConfigError, ModelFileError

MAX_INPUT_BYTES = 50 * 2**20  # model and configuration files above this are refused unread


def is_existing_file(path: Path) -> bool:
    """``path.is_file()``, False also where the operating system refuses the name (e.g. too long)."""
    try:
        return path.is_file()
    except OSError:
        return False


def read_utf8_text(path: Path, max_bytes: int = MAX_INPUT_BYTES) -> str:
    """The text of a UTF-8 input file of at most ``max_bytes`` bytes (a leading byte-order mark dropped).

    A missing, unreadable, oversized or non-UTF-8 file is a one-line :class:`ModelFileError`. At most
    ``max_bytes + 1`` bytes are read, so neither a huge file nor a device behind a symlink is read whole.
    """
    try:
        with path.open("rb") as stream:
            data = stream.read(max_bytes + 1)
    except FileNotFoundError:
        raise ModelFileError(path, "file not found") from None
    except OSError as exc:
        raise ModelFileError(path, f"cannot read: {exc.strerror}") from None
    if len(data) > max_bytes:
        raise ModelFileError(path, f"is larger than {max_bytes / 2**20:g} MiB; allowed: at most {max_bytes / 2**20:g} MiB")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ModelFileError(path, f"is not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start}); "
                                   "allowed: a UTF-8 encoded file") from None


def read_yaml_mapping(path: Path) -> dict[str, Any]:
    """Read a YAML file whose top level must be a mapping."""
    text = read_utf8_text(path)
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ModelFileError(path, f"YAML syntax error{where}: {problem}") from None
    if not isinstance(data, dict):
        raise ConfigError(str(path), "<top level>", type(data).__name__, "must be a mapping of fields")
    return data


def check_fields(
    data: Mapping[str, Any], source: str, prefix: str, required: set[str], optional: set[str]
) -> None:
    """Every required field present, no field outside ``required | optional``."""
    for key in sorted(required - data.keys()):
        raise ConfigError(source, _join(prefix, key), None, "missing required field")
    unknown = sorted(set(data) - required - optional)
    if unknown:
        allowed = ", ".join(sorted(required | optional))
        raise ConfigError(source, _join(prefix, unknown[0]), data[unknown[0]], f"unknown field; allowed: {allowed}")


def as_str(value: Any, source: str, field: str) -> str:
    if not isinstance(value, str) or not value:
        raise ConfigError(source, field, value, "must be a non-empty string")
    return value


def as_float(
    value: Any, source: str, field: str, *, positive: bool = False, nonnegative: bool = False
) -> float:
    """A finite real number (YAML ints accepted, booleans refused)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(source, field, value, "must be a finite number")
    if positive and value <= 0:
        raise ConfigError(source, field, value, "must be > 0")
    if nonnegative and value < 0:
        raise ConfigError(source, field, value, "must be >= 0")
    return float(value)


def as_float_list(
    value: Any, source: str, field: str, *, length: int | None = None, positive: bool = False
) -> tuple[float, ...]:
    if not isinstance(value, list):
        raise ConfigError(source, field, value, "must be a list of numbers")
    if length is not None and len(value) != length:
        raise ConfigError(source, field, value, f"must have {length} entries, has {len(value)}")
    return tuple(as_float(v, source, f"{field}[{i}]", positive=positive) for i, v in enumerate(value))


def _join(prefix: str, key: str) -> str:
    return f"{prefix}.{key}" if prefix else key
