"""The checks a table file's contents pass before they become a table.

:func:`check_contents` looks at the parsed JSON metadata and at every array the loader reads: metadata types,
grid bounds (finite, lower < upper), levels (integers in the range a build accepts), slot ranges tiling the
layout, arrays of the expected dtype and of the shape the metadata implies, every index within the array it
points into, finite coefficients and limits. The first problem raises :class:`TableFileError` naming the file
and the field or array, so a damaged file fails at load time, not later inside a lookup or a solver.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from csm_pipeline.errors import TableFileError, excerpt
from csm_pipeline.robots.inertial_parameters import NUM_PARAMETERS
from csm_pipeline.table.build import FORMAT_VERSION, MAX_LEVELS, MIN_LEVELS
from csm_pipeline.table.table import STORAGE_DTYPES

PART_ARRAYS = ("values", "stored_slots", "slot_source", "slot_sign")
LIMIT_ARRAYS = ("velocity_limits", "acceleration_limits")
HEADER_KEYS = (
    "format_version",
    "robot_name",
    "robot_source",
    "model_sha256",
    "joint_names",
    "dtype",
    "prune_threshold",
    "dtype_added_rel_rms",
    "tables",
    "payload",
)
_LAYOUTS = (("GJC",), ("G", "JC"))  # the tables of one family: one, or gravity and inertia/velocity apart


class _Problem(Exception):
    """One thing wrong with the contents, as ``<field or array>: <what is wrong and what is allowed>``."""


def check_contents(path: Path, header: object, arrays: dict[str, np.ndarray]) -> None:
    """Raise :class:`TableFileError` on the first problem in the metadata ``header`` or the ``arrays``."""
    try:
        _check_header(header)
        _check_arrays(header, arrays)
    except _Problem as problem:
        raise TableFileError(path, str(problem)) from None


# ---- metadata --------------------------------------------------------------------------------------------


def _check_header(header: object) -> None:
    if not isinstance(header, dict):
        raise _Problem("metadata is not a mapping: not a csm-pipeline table file")
    if header.get("format_version") != FORMAT_VERSION:
        raise _Problem(f"format version {excerpt(header.get('format_version'))}; this build reads {FORMAT_VERSION}")
    absent = [key for key in HEADER_KEYS if key not in header]
    if absent:
        raise _Problem(f"metadata lacks {excerpt(absent[0])}")
    for key in ("robot_name", "robot_source", "model_sha256"):
        if not isinstance(header[key], str) or not header[key]:
            raise _Problem(f"metadata {key} = {excerpt(header[key])}: must be a non-empty string")
    if header["dtype"] not in STORAGE_DTYPES:
        raise _Problem(f"metadata dtype = {excerpt(header['dtype'])}: allowed: {', '.join(STORAGE_DTYPES)}")
    names = header["joint_names"]
    if not (
        isinstance(names, list)
        and names
        and all(isinstance(name, str) for name in names)
        and len(set(names)) == len(names)
    ):
        raise _Problem(f"metadata joint_names = {excerpt(names)}: must be a non-empty list of distinct names")
    if header["prune_threshold"] is not None:
        _number(header["prune_threshold"], "metadata prune_threshold", positive=True)
    errors = header["dtype_added_rel_rms"]
    if not isinstance(errors, dict):
        raise _Problem(f"metadata dtype_added_rel_rms = {excerpt(errors)}: must be a mapping of dtype to error")
    for dtype, error in errors.items():
        _number(error, f"metadata dtype_added_rel_rms[{dtype}]")
    n = len(names)
    _check_family(header["tables"], "tables", "", n, _num_slots(n))
    payload = header["payload"]
    if payload is not None:
        if not isinstance(payload, dict) or "tables" not in payload or "frame" not in payload:
            raise _Problem("metadata 'payload' is not a payload section (frame and tables)")
        _check_frame(payload["frame"], n)
        _check_family(payload["tables"], "payload tables", "P", n, NUM_PARAMETERS * _num_slots(n))


def _num_slots(n: int) -> int:
    """Global slots of an n-joint arm: G (n), the upper triangle of J (p) and of each C_i (n p)."""
    pairs = n * (n + 1) // 2
    return n + pairs * (1 + n)


def _check_family(tables: object, where: str, prefix: str, n: int, total_slots: int) -> None:
    """The tables of one family: a known layout whose slot ranges tile ``[0, total_slots)``."""
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise _Problem(f"metadata '{where}' is not a list of tables")
    if not tables:
        raise _Problem(f"metadata '{where}' holds no tables")
    names = tuple(t.get("name") for t in tables)
    allowed = [tuple(prefix + name for name in layout) for layout in _LAYOUTS]
    if names not in allowed:
        raise _Problem(
            f"metadata {where} names {list(names)}: allowed: " + " or ".join(str(list(layout)) for layout in allowed)
        )
    stop = 0
    for k, table in enumerate(tables):
        _check_part(table, f"{where}[{k}]", n)
        if table["slot_start"] != stop:
            raise _Problem(
                f"metadata {where}[{k}].slot_start = {excerpt(table['slot_start'])}: must be {stop} "
                "(the tables' slot ranges follow one another)"
            )
        stop = table["slot_stop"]
        if stop <= table["slot_start"]:
            raise _Problem(f"metadata {where}[{k}].slot_stop = {excerpt(stop)}: must exceed slot_start")
    if stop != total_slots:
        raise _Problem(
            f"metadata {where}[{len(tables) - 1}].slot_stop = {excerpt(stop)}: must be {total_slots} "
            f"(all slots of {n} joints)"
        )


def _check_part(table: dict, where: str, n: int) -> None:
    """One table's grid and bookkeeping entries."""
    absent = [
        key
        for key in (
            "joints",
            "lower",
            "upper",
            "levels",
            "slot_start",
            "slot_stop",
            "nonzero",
            "unique",
            "pruned",
            "pruned_max_contribution",
        )
        if key not in table
    ]
    if absent:
        raise _Problem(f"metadata {where} lacks {excerpt(absent[0])}")
    joints = table["joints"]
    if not isinstance(joints, list):
        raise _Problem(f"metadata {where}.joints = {excerpt(joints)}: must be a list of joint indices")
    for i, joint in enumerate(joints):
        _integer(joint, f"metadata {where}.joints[{i}]", 0, n - 1)
    if len(set(joints)) != len(joints):
        raise _Problem(f"metadata {where}.joints = {excerpt(joints)}: must be distinct joint indices")
    for key in ("lower", "upper", "levels"):
        if not isinstance(table[key], list) or len(table[key]) != len(joints):
            raise _Problem(
                f"metadata {where}.{key} = {excerpt(table[key])}: must be a list of {len(joints)} "
                "(one per joint of the grid)"
            )
    for i, (lower, upper, levels) in enumerate(zip(table["lower"], table["upper"], table["levels"], strict=True)):
        _number(lower, f"metadata {where}.lower[{i}]", minimum=-math.inf)
        _number(upper, f"metadata {where}.upper[{i}]", minimum=-math.inf)
        if not lower < upper:
            raise _Problem(
                f"metadata {where}: lower[{i}] = {excerpt(lower)} >= upper[{i}] = {excerpt(upper)}: "
                "a grid's lower bound must be below its upper bound"
            )
        _integer(levels, f"metadata {where}.levels[{i}]", MIN_LEVELS, MAX_LEVELS)
    for key in ("slot_start", "slot_stop", "nonzero", "unique", "pruned"):
        _integer(table[key], f"metadata {where}.{key}", 0, None)
    _number(table["pruned_max_contribution"], f"metadata {where}.pruned_max_contribution")


def _check_frame(frame: object, n: int) -> None:
    """The payload frame: hand body name, joint index (-1: the hand body's frame), axis and fixed pose."""
    if not isinstance(frame, dict):
        raise _Problem(f"metadata payload.frame = {excerpt(frame)}: must be a mapping")
    absent = [key for key in ("body", "joint", "axis", "R_MB", "p_MB") if key not in frame]
    if absent:
        raise _Problem(f"metadata payload.frame lacks {excerpt(absent[0])}")
    if not isinstance(frame["body"], str) or not frame["body"]:
        raise _Problem(f"metadata payload.frame.body = {excerpt(frame['body'])}: must be a body name")
    _integer(frame["joint"], "metadata payload.frame.joint", -1, n - 1)
    for key, shape in (("axis", (3,)), ("R_MB", (3, 3)), ("p_MB", (3,))):
        try:
            value = np.asarray(frame[key], dtype=float)
        except (TypeError, ValueError):
            raise _Problem(f"metadata payload.frame.{key} = {excerpt(frame[key])}: must be numbers") from None
        if value.shape != shape or not np.all(np.isfinite(value)):
            raise _Problem(
                f"metadata payload.frame.{key} = {excerpt(frame[key])}: must be finite numbers of shape {shape}"
            )


def _integer(value: object, where: str, low: int, high: int | None) -> None:
    """A JSON integer (not a bool) in ``[low, high]`` (no upper bound when ``high`` is None)."""
    if isinstance(value, bool) or not isinstance(value, int) or value < low or (high is not None and value > high):
        allowed = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise _Problem(f"{where} = {excerpt(value)}: must be an integer {allowed}")


def _number(value: object, where: str, *, minimum: float = 0.0, positive: bool = False) -> None:
    """A finite JSON number (not a bool), ``>= minimum`` (``> 0`` when ``positive``)."""
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    ok = ok and (value > 0 if positive else value >= minimum)
    if not ok:
        bound = "> 0" if positive else "" if minimum == -math.inf else f">= {minimum:g}"
        raise _Problem(f"{where} = {excerpt(value)}: must be a finite number {bound}".rstrip())


# ---- arrays ----------------------------------------------------------------------------------------------


def _check_arrays(header: dict, arrays: dict[str, np.ndarray]) -> None:
    n = len(header["joint_names"])
    families = [("t", header["tables"])]
    if header["payload"] is not None:
        families.append(("p", header["payload"]["tables"]))
    names = [
        *LIMIT_ARRAYS,
        *(f"{prefix}{k}_{a}" for prefix, tables in families for k in range(len(tables)) for a in PART_ARRAYS),
    ]
    missing = [name for name in names if name not in arrays]
    if missing:
        raise _Problem(f"missing array {missing[0]}")
    for name in LIMIT_ARRAYS:
        limits = _array(arrays, name, "f", (n,))
        if not np.all(np.isfinite(limits) & (limits > 0)):
            raise _Problem(
                f"array {name}: value {_first_bad(limits, ~(np.isfinite(limits) & (limits > 0)))}: "
                "limits must be finite numbers > 0"
            )
    for prefix, tables in families:
        for k, table in enumerate(tables):
            _check_part_arrays(arrays, f"{prefix}{k}", table, header["dtype"])


def _check_part_arrays(arrays: dict[str, np.ndarray], name: str, table: dict, dtype: str) -> None:
    """One table's coefficient array and slot maps against its metadata entry."""
    num_slots = table["slot_stop"] - table["slot_start"]
    stored_slots = _array(arrays, f"{name}_stored_slots", "i", None)
    num_stored = stored_slots.size
    values = arrays[f"{name}_values"]
    expected = (math.prod(table["levels"]), num_stored)
    if values.shape != expected or str(values.dtype) != dtype:
        raise _Problem(
            f"array {name}_values has shape {values.shape} {values.dtype}; the metadata says "
            f"{expected} {dtype} (grid nodes x stored coefficients)"
        )
    finite = np.isfinite(values)
    if not finite.all():
        raise _Problem(f"array {name}_values: value {_first_bad(values, ~finite)}: coefficients must be finite")
    if num_stored and not (
        np.all(stored_slots >= 0) and np.all(stored_slots < num_slots) and np.all(np.diff(stored_slots) > 0)
    ):
        raise _Problem(f"array {name}_stored_slots: must be increasing slot indices in [0, {num_slots})")
    slot_source = _array(arrays, f"{name}_slot_source", "i", (num_slots,))
    outside = (slot_source < -1) | (slot_source >= num_stored)
    if outside.any():
        raise _Problem(
            f"array {name}_slot_source: index {_first_bad(slot_source, outside)} is outside "
            f"[-1, {num_stored}) (-1 for a zero slot, else a stored column)"
        )
    if not np.array_equal(slot_source[stored_slots], np.arange(num_stored)):
        raise _Problem(
            f"array {name}_slot_source: disagrees with {name}_stored_slots "
            "(each stored column must be read by the slot it holds)"
        )
    slot_sign = _array(arrays, f"{name}_slot_sign", "f", (num_slots,))
    unsigned = (slot_sign != 1.0) & (slot_sign != -1.0)
    if unsigned.any():
        raise _Problem(f"array {name}_slot_sign: value {_first_bad(slot_sign, unsigned)}: signs must be 1 or -1")
    if num_stored != table["unique"] - table["pruned"] or not table["unique"] <= table["nonzero"] <= num_slots:
        raise _Problem(
            f"metadata of {name}: nonzero {table['nonzero']}, unique {table['unique']}, pruned "
            f"{table['pruned']} disagree with {num_stored} stored of {num_slots} slots"
        )


def _array(arrays: dict[str, np.ndarray], name: str, kind: str, shape: tuple[int, ...] | None) -> np.ndarray:
    """``arrays[name]``, refused unless of dtype kind ``kind`` (``i`` integer, ``f`` floating) and ``shape``
    (any 1-D shape when None)."""
    array = arrays[name]
    kinds = {"i": "integer", "f": "floating-point"}
    if array.dtype.kind != kind:
        raise _Problem(f"array {name} has dtype {array.dtype}: must be {kinds[kind]}")
    if (shape is None and array.ndim != 1) or (shape is not None and array.shape != shape):
        raise _Problem(f"array {name} has shape {array.shape}: must be {'1-D' if shape is None else shape}")
    return array


def _first_bad(array: np.ndarray, bad: np.ndarray) -> str:
    """The first offending value and where it is, e.g. ``nan at [0, 3]``."""
    index = tuple(int(i) for i in np.argwhere(bad)[0])
    return f"{excerpt(array[index].item())} at {list(index)}"
