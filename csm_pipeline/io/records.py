"""Typed results to and from JSON: the one place a result becomes plain data, and plain data a result again.

:func:`to_record` turns a dataclass (and what it holds: arrays, tuples, mappings, nested dataclasses) into
JSON-ready values, field by field; :func:`from_record` reads them back into the class its type hints name.
JSON has no infinity: a non-finite float is written ``null`` and read back as ``+inf`` where the field is a
float (or an array of floats), and as None where it is optional. A field a record lacks takes its default,
so a file written before the field existed still reads.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from functools import cache

import numpy as np

from csm_pipeline.errors import OutputPathError, excerpt
from csm_pipeline.execution.servo import BandwidthChoice
from csm_pipeline.io.run_store import read_record, write_json

# Values stored as their text: the class, how to write one, how to read one back.
TEXT_CODECS = {BandwidthChoice: (lambda choice: choice.text, BandwidthChoice.parse)}


class RecordError(ValueError):
    """Plain data that is not a record of the class asked for (the caller names the file)."""


def to_record(value: object) -> object:
    """``value`` as JSON-ready values (dicts with str keys, lists, str, int, float, bool, None)."""
    for kind, (write, _) in TEXT_CODECS.items():
        if isinstance(value, kind):
            return write(value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {field.name: to_record(getattr(value, field.name)) for field in dataclasses.fields(value)}
    if isinstance(value, np.ndarray):
        return [to_record(item) for item in value.tolist()]
    if isinstance(value, (list, tuple)):
        return [to_record(item) for item in value]
    if isinstance(value, Mapping):
        return {str(key): to_record(item) for key, item in value.items()}
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


def from_record(kind: type, data: object):
    """The ``kind`` (a dataclass) that :func:`to_record` wrote as ``data``."""
    return _read(kind, data, kind.__name__)


@cache
def _hints(kind: type) -> dict[str, object]:
    return typing.get_type_hints(kind)


def _read(hint, data, where: str):
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is object or hint is typing.Any:
        return data
    if origin in (typing.Union, types.UnionType):
        if data is None and type(None) in args:
            return None
        options = [a for a in args if a is not type(None)]
        for option in options[:-1]:  # the first that reads it (e.g. ``int | tuple[int, ...]``)
            try:
                return _read(option, data, where)
            except RecordError:
                continue
        return _read(options[-1], data, where)
    if hint in TEXT_CODECS:
        return TEXT_CODECS[hint][1](data)
    if dataclasses.is_dataclass(hint):
        if not isinstance(data, Mapping):
            raise RecordError(f"{where}: expected an object, got {type(data).__name__}")
        values = {}
        for field in dataclasses.fields(hint):
            if field.name in data:
                values[field.name] = _read(_hints(hint)[field.name], data[field.name], f"{where}.{field.name}")
            elif field.default is dataclasses.MISSING and field.default_factory is dataclasses.MISSING:
                raise RecordError(f"{where}: lacks {field.name!r}")
        return hint(**values)
    if hint is np.ndarray:
        return np.array([math.inf if item is None else item for item in _list(data, where)], dtype=float)
    if origin is tuple:
        items = _list(data, where)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_read(args[0], item, where) for item in items)
        return tuple(_read(a, item, where) for a, item in zip(args, items, strict=True))
    if origin is list:
        return [_read(args[0], item, where) for item in _list(data, where)]
    if origin in (dict, Mapping) or hint is dict:
        if not isinstance(data, Mapping):
            raise RecordError(f"{where}: expected an object, got {type(data).__name__}")
        key, item = args or (str, object)
        return {
            (key(k) if key in (int, float) else k): _read(item, v, f"{where}[{k}]")  # JSON keys are text
            for k, v in data.items()
        }
    if hint is float:
        if data is None:
            return math.inf
        if isinstance(data, bool) or not isinstance(data, (int, float)):
            raise RecordError(f"{where}: expected a number, got {type(data).__name__}")
        return float(data)
    if hint in (int, str, bool):
        if not isinstance(data, hint) or (hint is int and isinstance(data, bool)):
            raise RecordError(f"{where}: expected {hint.__name__}, got {type(data).__name__}")
        return data
    raise RecordError(f"{where}: cannot read a {hint!r}")


def _list(data, where: str) -> list:
    if not isinstance(data, list):
        raise RecordError(f"{where}: expected a list, got {type(data).__name__}")
    return data


def write_result(path, result) -> None:
    """``result`` (a dataclass) as the JSON file ``path``, atomically."""
    write_json(path, to_record(result))


def read_result(path, kind: type):
    """The ``kind`` saved at ``path`` by :func:`write_result` (of this :data:`FORMAT_VERSION`); a file that does
    not hold one is an :class:`~csm_pipeline.errors.OutputPathError` naming it."""
    return result_of(path, read_record(path), kind)


def result_of(path, record: dict, kind: type):
    """The ``kind`` in ``record``, read from ``path`` (the file an error names)."""
    try:
        return from_record(kind, record)
    except (RecordError, TypeError) as exc:
        raise OutputPathError(
            path,
            f"not a csm-pipeline results file: its {kind.__name__} is not what this "
            f"csm-pipeline writes ({excerpt(str(exc))})",
        ) from None
