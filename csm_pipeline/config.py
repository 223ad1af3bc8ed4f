"""Validation helpers for typed configurations read from YAML.

Each helper checks one value and raises :class:`~csm_pipeline.errors.ConfigError` naming the source file,
the dotted field path and the offending value, so a bad file gets a one-line message. :func:`read_yaml_mapping`
is the one way a task file or ``robot.yaml`` is read: bounded in size, nesting and aliases, strict about keys.
"""

from __future__ import annotations

import math
import re
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from csm_pipeline.errors import ConfigError, ModelFileError, excerpt, shorten

MAX_INPUT_BYTES = 50 * 2**20  # model files above this are refused unread
MAX_YAML_BYTES = 1 << 20  # 1 MiB: the shipped task files are a few KiB
MAX_YAML_DEPTH = 32  # nested lists/mappings; a task needs five
MAX_YAML_ALIASES = 100  # alias uses (*name) in one file
MAX_ALIAS_NODES = 10_000  # the nodes all alias uses of one file stand for, expanded: no "billion laughs"
MAX_PATH_CHARS = 1024  # a file path given in a YAML field
MAX_NUMBER_CHARS = 1000  # an integer scalar's length (a float's magnitude is refused by as_float)
_MAX_PROBLEM_CHARS = 200  # PyYAML's description of a syntax error, which may quote the document

_MERGE_TAG = "tag:yaml.org,2002:merge"
# YAML 1.2 (core schema) floats that YAML 1.1 reads as strings: 1e3, 2e-1, 5. (ints stay ints: the int
# resolver is tried first).
_YAML12_FLOAT = re.compile(r"^[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?$")


class InputLimitError(yaml.MarkedYAMLError):
    """A document PyYAML would read that this project refuses: too deep, too many or too large aliases,
    a duplicate key, an over-long number or a scalar its tag cannot hold. ``problem_mark`` is where."""

    def __init__(self, mark: yaml.Mark, problem: str):
        super().__init__(problem=problem, problem_mark=mark)


class StrictLoader(yaml.SafeLoader):
    """:class:`yaml.SafeLoader` (plain data only: ``!!python/...`` tags are refused, never run) that also
    refuses duplicate keys and over-long integers, and reads the YAML 1.2 float forms as floats."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        """A mapping whose keys are all distinct (a merged ``<<: *base`` entry may still be overridden)."""
        first_lines: dict[Any, int] = {}
        for key_node, _ in node.value:
            if not isinstance(key_node, yaml.ScalarNode) or key_node.tag == _MERGE_TAG:
                continue
            key = self.construct_object(key_node, deep=True)
            if key in first_lines:
                raise InputLimitError(
                    key_node.start_mark,
                    f"duplicate key {excerpt(key)} (first at line {first_lines[key]}); each key may appear once",
                )
            first_lines[key] = key_node.start_mark.line + 1
        return super().construct_mapping(node, deep=deep)

    def construct_yaml_int(self, node: yaml.ScalarNode) -> int:
        """An integer of at most :data:`MAX_NUMBER_CHARS` characters."""
        if len(node.value) > MAX_NUMBER_CHARS:
            raise InputLimitError(
                node.start_mark, f"an integer of {len(node.value)} characters; at most {MAX_NUMBER_CHARS} allowed"
            )
        return super().construct_yaml_int(node)

    def construct_object(self, node: yaml.Node, deep: bool = False) -> Any:
        """The node's value; a scalar its tag cannot hold (``2001-13-45``, ``!!int abc``) is refused."""
        try:
            return super().construct_object(node, deep=deep)
        except ValueError as exc:
            tag = node.tag.rpartition(":")[2]
            problem = f"{excerpt(node.value)} is not a valid {tag} ({shorten(str(exc))})"
            raise InputLimitError(node.start_mark, problem) from None


StrictLoader.add_constructor("tag:yaml.org,2002:int", StrictLoader.construct_yaml_int)
StrictLoader.add_implicit_resolver("tag:yaml.org,2002:float", _YAML12_FLOAT, list("-+0123456789."))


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
        raise ModelFileError(path, f"larger than {max_bytes / 2**20:g} MiB; allowed: at most {max_bytes / 2**20:g} MiB")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ModelFileError(
            path, f"not UTF-8 text: byte 0x{data[exc.start]:02x} at offset {exc.start} ({exc.reason}); save it as UTF-8"
        ) from None


def read_yaml_mapping(path: Path) -> dict[str, Any]:
    """Read a YAML file whose top level must be a mapping.

    Allowed: UTF-8 text of at most :data:`MAX_YAML_BYTES` bytes, nesting at most :data:`MAX_YAML_DEPTH`
    deep, at most :data:`MAX_YAML_ALIASES` alias uses standing for :data:`MAX_ALIAS_NODES` nodes in all, no
    recursive alias, no duplicate key; read with :class:`StrictLoader`. Anything else is one
    :class:`~csm_pipeline.errors.ModelFileError` naming the file and where in it.
    """
    text = read_utf8_text(path, MAX_YAML_BYTES)
    try:
        check_yaml_structure(text)
        data = yaml.load(text, Loader=StrictLoader)  # noqa: S506 - StrictLoader is a SafeLoader
    except yaml.YAMLError as exc:
        raise ModelFileError(path, _describe(exc)) from None
    if not isinstance(data, dict):
        raise ConfigError(str(path), "<top level>", type(data).__name__, "must be a mapping of fields")
    return data


@dataclass
class _OpenCollection:
    """A list or mapping whose end event is still to come: its anchor and its nodes so far (itself included)."""

    anchor: str | None
    nodes: int = 1


def check_yaml_structure(text: str) -> None:
    """Refuse, from the parser's events and before any node is composed, nesting deeper than
    :data:`MAX_YAML_DEPTH`, more than :data:`MAX_YAML_ALIASES` alias uses, aliases standing for more than
    :data:`MAX_ALIAS_NODES` nodes together, and an alias inside the node it names (a cycle).

    One pass, no recursion: a stack of the open collections with their anchors and node counts, and the
    expanded node count of each finished anchored node.
    """
    open_nodes: list[_OpenCollection] = []
    anchor_nodes: dict[str, int] = {}
    aliases = alias_nodes = 0
    for event in yaml.parse(text, Loader=StrictLoader):
        if isinstance(event, yaml.CollectionStartEvent):
            if len(open_nodes) == MAX_YAML_DEPTH:
                raise InputLimitError(
                    event.start_mark,
                    f"nesting deeper than {MAX_YAML_DEPTH} levels; at most "
                    f"{MAX_YAML_DEPTH} nested lists/mappings allowed",
                )
            open_nodes.append(_OpenCollection(event.anchor))
            continue
        if isinstance(event, yaml.CollectionEndEvent):
            finished = open_nodes.pop()
            anchor, nodes = finished.anchor, finished.nodes
        elif isinstance(event, yaml.ScalarEvent):
            anchor, nodes = event.anchor, 1
        elif isinstance(event, yaml.AliasEvent):
            if any(event.anchor == collection.anchor for collection in open_nodes):
                raise InputLimitError(
                    event.start_mark,
                    f"alias *{shorten(event.anchor)} inside the node it names; recursive structures are not allowed",
                )
            anchor, nodes = None, anchor_nodes.get(event.anchor, 1)
            aliases, alias_nodes = aliases + 1, alias_nodes + nodes
            if aliases > MAX_YAML_ALIASES or alias_nodes > MAX_ALIAS_NODES:
                raise InputLimitError(
                    event.start_mark,
                    f"too many aliases: at most {MAX_YAML_ALIASES} alias uses "
                    f"standing for at most {MAX_ALIAS_NODES} nodes in all allowed",
                )
        else:
            continue
        if anchor is not None:
            anchor_nodes[anchor] = nodes
        if open_nodes:
            open_nodes[-1].nodes += nodes


def _describe(exc: yaml.YAMLError) -> str:
    """One line: where in the file (line and column, 1-based) and what is wrong."""
    mark = getattr(exc, "problem_mark", None)
    where = f"line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    if isinstance(exc, InputLimitError):
        return f"{where}: {problem}"
    return f"YAML syntax error{' at ' + where if where else ''}: {shorten(problem, _MAX_PROBLEM_CHARS)}"


def check_fields(data: Mapping[str, Any], source: str, prefix: str, required: set[str], optional: set[str]) -> None:
    """Every key a string, every required field present, no field outside ``required | optional``."""
    for key in data:
        if not isinstance(key, str):
            raise ConfigError(source, prefix or "<top level>", key, "field names must be strings")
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


def as_path_text(value: Any, source: str, field: str) -> str:
    """A file path (or name) given in a field: a non-empty, printable, one-line string of at most
    :data:`MAX_PATH_CHARS` characters."""
    text = as_str(value, source, field)
    if not text.isprintable() or len(text) > MAX_PATH_CHARS:
        allowed = f"must be a printable one-line path of at most {MAX_PATH_CHARS} characters"
        raise ConfigError(source, field, value, allowed)
    return text


def as_float(value: Any, source: str, field: str, *, positive: bool = False, nonnegative: bool = False) -> float:
    """A finite real number: a YAML float, or an int of magnitude at most ``sys.float_info.max``
    (booleans, strings, ``.inf`` and ``.nan`` refused)."""
    if isinstance(value, str):
        raise ConfigError(source, field, value, "must be a finite number, not a string (write the number unquoted)")
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(source, field, value, "must be a finite number")
    if isinstance(value, int) and abs(value) > sys.float_info.max:
        allowed = f"must be a finite number of magnitude at most {sys.float_info.max:.4g}"
        raise ConfigError(source, field, value, allowed)
    if not math.isfinite(value):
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
