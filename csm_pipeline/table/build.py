"""Build the configuration space table of a robot from its Drake model.

Steps: detect which joints each group depends on (:mod:`.dependence`); lay a grid of ``levels`` nodes per
dimension over those joints' limits; compute G, J and C_i at every node from Drake
(:mod:`.coefficients`), in parallel worker processes; reduce (:mod:`.reduction`), with the zero and duplicate
relations required to hold at seeded off-grid probes as well as at the nodes; cast to the storage dtype. The
payload terms (:mod:`.payload`, unless the request leaves them out) go through the same steps on their own
dependence. The joints a table does not depend on sit at the robot's home position while it is computed.
"""

from __future__ import annotations

import dataclasses
import math
import mmap
import multiprocessing
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from csm_pipeline.errors import ConfigError
from csm_pipeline.progress import Progress
from csm_pipeline.robots import Robot, load_robot
from csm_pipeline.robots.inertial_parameters import NUM_PARAMETERS
from csm_pipeline.table.accounting import cast_table, dtype_errors
from csm_pipeline.table.coefficients import (
    SlotLayout,
    gravity_term,
    inertia_upper,
    velocity_coefficients_upper,
)
from csm_pipeline.table.dependence import Dependence, detect_dependence
from csm_pipeline.table.grid import Grid
from csm_pipeline.table.payload import PayloadEvaluator, detect_payload_dependence, payload_frame
from csm_pipeline.table.payload_frame import PayloadFrame
from csm_pipeline.table.reduction import DEFAULT_REL_TOL, reduce_table
from csm_pipeline.table.table import (
    STORAGE_DTYPES,
    CoefficientTable,
    ConfigurationSpaceTable,
    PayloadTerms,
    TableMetadata,
)

FORMAT_VERSION = 2  # 2: payload terms
DEFAULT_LEVELS = 8
MIN_LEVELS = 2
MAX_LEVELS = 64  # per dimension; the storage a build needs is bounded too (MAX_BUILD_BYTES)
MAX_BUILD_BYTES = 4 * 2**30  # the float64 coefficients a build may compute: cells x slots x 8 bytes, all tables
PROBES = 64  # off-grid configurations the reductions are also checked on
PROBE_SEED = 17
# how build workers start: forked ones inherit the slot buffer and write into it; spawned ones send their rows
START_METHOD = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"


@dataclass(frozen=True)
class TableRequest:
    """What to build: levels per table dimension (``default`` for every joint not in ``per_joint``),
    storage dtype, optional significance pruning threshold (N·m / N), and whether to hold payload terms."""

    levels: int = DEFAULT_LEVELS
    per_joint_levels: Mapping[str, int] | None = None
    dtype: str = "float64"
    prune_threshold: float | None = None
    payload: bool = True  # also store the payload terms (:mod:`.payload`)
    # joints the coefficients depend on that the table holds at home instead (:mod:`.design`: at the same cells
    # the other dimensions' resolution is worth more than their weak dependence)
    held_joints: tuple[str, ...] = ()

    @classmethod
    def from_text(cls, levels: str, dtype: str = "float64", prune_threshold: float | None = None) -> TableRequest:
        """From ``table --levels`` text: ``M`` or ``M,JOINT=M,...`` (the levels of the named joints' dimensions)."""
        default, *overrides = levels.split(",")
        per_joint = {}
        try:
            for item in overrides:
                name, _, value = item.partition("=")
                per_joint[name.strip()] = int(value)
            return cls(
                levels=int(default), per_joint_levels=per_joint or None, dtype=dtype, prune_threshold=prune_threshold
            )
        except ValueError:
            raise ConfigError(
                "--levels",
                "levels",
                levels,
                f"must be M or M,JOINT=M,... with integers M in [{MIN_LEVELS}, {MAX_LEVELS}]",
            ) from None

    def validated(self, joint_names: tuple[str, ...]) -> TableRequest:
        for name, m in {"*": self.levels, **(self.per_joint_levels or {})}.items():
            field = "levels" if name == "*" else f"levels[{name}]"
            if isinstance(m, bool) or not isinstance(m, int) or not MIN_LEVELS <= m <= MAX_LEVELS:
                raise ConfigError("table", field, m, f"must be an integer in [{MIN_LEVELS}, {MAX_LEVELS}]")
            if name != "*" and name not in joint_names:
                raise ConfigError("table", "levels", name, f"not a joint; joints: {', '.join(joint_names)}")
        if self.dtype not in STORAGE_DTYPES:
            raise ConfigError("table", "dtype", self.dtype, f"allowed: {', '.join(STORAGE_DTYPES)}")
        if not isinstance(self.payload, bool):
            raise ConfigError("table", "payload", self.payload, "must be true or false")
        if self.prune_threshold is not None and not (np.isfinite(self.prune_threshold) and self.prune_threshold > 0):
            raise ConfigError("table", "prune", self.prune_threshold, "must be a finite number > 0 (N·m)")
        for name in self.held_joints:
            if name not in joint_names:
                raise ConfigError("table", "held_joints", name, f"not a joint; joints: {', '.join(joint_names)}")
        return self

    def levels_for(self, joint_name: str) -> int:
        return (self.per_joint_levels or {}).get(joint_name, self.levels)


def build_table(
    robot: Robot,
    request: TableRequest = TableRequest(),
    *,
    jobs: int | None = None,
    progress: Progress | None = None,
    dependence: Dependence | None = None,
) -> ConfigurationSpaceTable:
    spec = robot.spec
    request = request.validated(spec.joint_names)
    frame, specs = _planned_tables(robot, request, dependence or detect_dependence(robot))
    total = sum(grid.num_nodes for _, (_, grid, _, _) in specs)
    done = 0

    def advance(count: int) -> None:
        nonlocal done
        done += count
        if progress is not None:
            progress(done, total)

    home = np.asarray(spec.home_q)
    probe_rng = np.random.default_rng(PROBE_SEED)
    built: dict[str, list[CoefficientTable]] = {"arm": [], "payload": []}
    for plan, (name, grid, start, stop) in specs:
        # Reductions must hold over the workspace, not only at the nodes (coarse grids alias: a ±2π joint
        # at 3 levels has one pose): they are detected on the nodes and on seeded off-grid probes too. The
        # probes come first: the velocity pairs that vanish on all of them are not polarised at the nodes.
        q_probes = np.repeat(home[None, :], PROBES, axis=0)
        q_probes[:, list(grid.joints)] = probe_rng.uniform(grid.lower, grid.upper, size=(PROBES, grid.ndim))
        raw = _slot_buffer(grid.num_nodes + PROBES, stop - start)  # the nodes' rows, then the probes'
        probes = raw[grid.num_nodes :]
        _compute_slots(robot, plan.kind, q_probes, start, stop, probes, jobs=1, advance=lambda count: None)
        layout = SlotLayout(spec.num_joints)
        velocity_start = (layout.n + layout.num_pairs) * (1 if plan.kind == "arm" else NUM_PARAMETERS)
        live = _live_pairs(probes, start, stop, velocity_start, layout.num_pairs)
        q_nodes = np.repeat(home[None, :], grid.num_nodes, axis=0)
        q_nodes[:, list(grid.joints)] = grid.node_positions()
        _compute_slots(
            robot, plan.kind, q_nodes, start, stop, raw[: grid.num_nodes], jobs=jobs, advance=advance, live=live
        )
        reduction = reduce_table(
            raw, plan.blocks[start:stop], plan.scale[start:stop], prune_threshold=request.prune_threshold
        )
        values = np.ascontiguousarray(raw[: grid.num_nodes, reduction.stored_slots], dtype=np.float64)
        del raw, probes
        built[plan.kind].append(CoefficientTable(name, grid, start, stop, values, reduction))
    parts = built["arm"]
    full = ConfigurationSpaceTable(
        metadata=TableMetadata(
            robot_name=spec.name,
            model_sha256=spec.content_sha256,
            joint_names=spec.joint_names,
            dtype="float64",
            prune_threshold=request.prune_threshold,
            format_version=FORMAT_VERSION,
            held_joints=tuple(request.held_joints),
        ),
        tables=tuple(parts),
        payload=None if frame is None else PayloadTerms(frame, tuple(built["payload"])),
        velocity_limits=spec.velocity_limits,
        acceleration_limits=spec.acceleration_limits,
    )
    added = dtype_errors(full, robot)
    table = cast_table(full, request.dtype)
    return dataclasses.replace(table, metadata=dataclasses.replace(table.metadata, dtype_added_rel_rms=added))


def check_build_size(robot: Robot, request: TableRequest) -> None:
    """Refuse, with a one-line :class:`ConfigError`, a request :func:`build_table` would refuse for its size
    (or its levels), without computing the tables: for commands that check their options before writing."""
    _planned_tables(robot, request.validated(robot.spec.joint_names), detect_dependence(robot))


def _planned_tables(
    robot: Robot, request: TableRequest, dependence: Dependence
) -> tuple[PayloadFrame | None, list[tuple[_GroupPlan, tuple[str, Grid, int, int]]]]:
    """The payload frame (None without payload terms) and, per table to build, its group plan and (name, grid,
    slot start, slot stop); refuses per-joint levels of a joint no table depends on, and a size over
    ``MAX_BUILD_BYTES``."""
    spec = robot.spec
    held = {spec.joint_names.index(name) for name in request.held_joints}
    dependence = _without(dependence, held)
    dims = {spec.joint_names[j] for j in (*dependence.gravity_joints, *dependence.inertia_joints)}
    for name in sorted(set(request.per_joint_levels or {}) - dims):
        raise ConfigError(
            "table",
            f"levels[{name}]",
            request.per_joint_levels[name],
            f"{name} is not a table dimension; dimensions: {', '.join(sorted(dims)) or 'none'}",
        )
    layout = SlotLayout(spec.num_joints)
    n, p = layout.n, layout.num_pairs
    scale = _contribution_scale(layout, spec.velocity_limits, spec.acceleration_limits)
    blocks = np.array(["G"] * n + ["J"] * p + ["C"] * (n * p))
    plans = [_GroupPlan("", "arm", dependence, (n, p * (1 + n)), blocks, scale)]
    frame = payload_frame(robot) if request.payload else None
    if frame is not None:
        # per parameter, the bare arm's blocks and scales (a unit parameter's contribution), parameter-major
        k = NUM_PARAMETERS
        per_block = ((0, n), (n, n + p), (n + p, n + p + n * p))  # G, J, C
        plans.append(
            _GroupPlan(
                "P",
                "payload",
                _without(detect_payload_dependence(robot, frame), held),
                (k * n, k * p * (1 + n)),
                np.concatenate([np.tile(blocks[a:b], k) for a, b in per_block]),
                np.concatenate([np.tile(scale[a:b], k) for a, b in per_block]),
            )
        )
    specs = [(plan, group) for plan in plans for group in plan.groups(spec, request)]
    _check_build_size(spec.name, request, [(grid, stop - start) for _, (_, grid, start, stop) in specs])
    return frame, specs


def _without(dependence: Dependence, held: set[int]) -> Dependence:
    """``dependence`` with the ``held`` joints taken out of both groups (held at home while the nodes are
    computed, like every joint the table does not depend on)."""
    return dataclasses.replace(
        dependence,
        gravity_joints=tuple(j for j in dependence.gravity_joints if j not in held),
        inertia_joints=tuple(j for j in dependence.inertia_joints if j not in held),
    )


def _check_build_size(robot_name: str, request: TableRequest, groups: list[tuple[Grid, int]]) -> None:
    """Refuse, before anything is allocated, tables (grid, slots) needing more than ``MAX_BUILD_BYTES``; name
    the most uniform levels that fit."""

    def needed(levels_of: Callable[[Grid], tuple[int, ...]]) -> int:
        return 8 * sum(math.prod(levels_of(grid)) * slots for grid, slots in groups)

    size = needed(lambda grid: grid.levels)
    if size <= MAX_BUILD_BYTES:
        return
    fitting = [
        m for m in range(MIN_LEVELS, MAX_LEVELS + 1) if needed(lambda grid, m=m: (m,) * grid.ndim) <= MAX_BUILD_BYTES
    ]
    hint = f"levels in [{MIN_LEVELS}, {fitting[-1]}] fit" if fitting else "no levels fit"
    overrides = "".join(f",{name}={m}" for name, m in sorted((request.per_joint_levels or {}).items()))
    raise ConfigError(
        "table",
        "levels",
        f"{request.levels}{overrides}" if overrides else request.levels,
        f"{robot_name}'s tables would need {size / 2**30:.3g} GiB to build (cells x coefficient slots x "
        f"8 bytes), more than the {MAX_BUILD_BYTES // 2**30} GiB allowed; {hint}",
    )


@dataclass(frozen=True)
class _GroupPlan:
    """One family of coefficients to tabulate (the bare arm's or the payload's): its slot-name prefix, kind,
    dependence, the sizes of its gravity and inertia/velocity slot ranges, block labels and contribution
    scales per slot."""

    prefix: str
    kind: str
    dependence: Dependence
    sizes: tuple[int, int]
    blocks: np.ndarray
    scale: np.ndarray

    def groups(self, spec, request: TableRequest) -> list[tuple[str, Grid, int, int]]:
        """(name, grid, slot start, slot stop) per table: one ``GJC`` when both groups have the same
        dimensions, else ``G`` and ``JC``."""
        dep, (g, jc) = self.dependence, self.sizes
        same = dep.gravity_joints == dep.inertia_joints
        layout = (
            [("GJC", dep.inertia_joints, 0, g + jc)]
            if same
            else [("G", dep.gravity_joints, 0, g), ("JC", dep.inertia_joints, g, g + jc)]
        )
        return [
            (
                self.prefix + name,
                Grid(
                    joints=joints,
                    lower=tuple(float(spec.position_lower[j]) for j in joints),
                    upper=tuple(float(spec.position_upper[j]) for j in joints),
                    levels=tuple(request.levels_for(spec.joint_names[j]) for j in joints),
                ),
                start,
                stop,
            )
            for name, joints, start, stop in layout
        ]


def _contribution_scale(layout: SlotLayout, velocity: np.ndarray, acceleration: np.ndarray) -> np.ndarray:
    """Per global slot, the factor giving a coefficient's largest torque contribution at the limits."""
    rows, cols = layout.pairs
    inertia = np.maximum(acceleration[rows], acceleration[cols])
    velocity_product = layout.pair_factor * velocity[rows] * velocity[cols]
    return np.concatenate([np.ones(layout.n), inertia, np.tile(velocity_product, layout.n)])


# ---- node evaluation, in-process or in worker processes ------------------------------------------

_WORKER: dict = {}


def _live_pairs(probes: np.ndarray, start: int, stop: int, first: int, num_pairs: int) -> np.ndarray | None:
    """(num_pairs,) bool: the velocity pairs (j, k) some coefficient of which does not vanish on the probes
    (``probes``: a table's slots [start, stop) at each probe; its velocity block, pair-minor, runs from global
    slot ``first`` to ``stop``); None if the table holds no velocity block. The others are zero over the
    workspace (at round-off, ~1e-17 of the block, where the reduction calls zero what stays below
    ``DEFAULT_REL_TOL`` of it: a thousandth of that decides here, so that no pair the reduction would keep is
    skipped), and the nodes need not polarise them."""
    if stop <= first:
        return None
    C = probes[:, first - start :].reshape(probes.shape[0], -1, num_pairs)
    peak = np.max(np.abs(C), axis=(0, 1))
    return peak > 1e-3 * DEFAULT_REL_TOL * max(float(np.max(peak)), np.finfo(float).tiny)


def _slot_buffer(rows: int, cols: int) -> np.ndarray:
    """An uninitialised (rows, cols) float64 array in an anonymous shared mapping: worker processes forked
    after it is made write their rows into it directly instead of sending them through the pool's pipes (a
    payload table at M = 16 is 0.8 GB)."""
    return np.frombuffer(mmap.mmap(-1, max(8 * rows * cols, 1)), dtype=np.float64, count=rows * cols).reshape(
        rows, cols
    )


def _compute_slots(
    robot: Robot,
    kind: str,
    q_nodes: np.ndarray,
    start: int,
    stop: int,
    out: np.ndarray,
    *,
    jobs: int | None,
    advance: Callable[[int], None],
    live: np.ndarray | None = None,
) -> None:
    """Writes slots [start, stop) of ``kind`` at each configuration into the rows of ``out``, on ``jobs``
    worker processes; ``live``: the velocity pairs to polarise (:func:`velocity_coefficients_upper`), default
    all. Forked workers write into ``out`` itself when it is a :func:`_slot_buffer`'s."""
    jobs = jobs or os.cpu_count() or 1
    if jobs == 1 or q_nodes.shape[0] < 256:
        _init_worker_with(robot)
        for begin in range(0, q_nodes.shape[0], 256):
            chunk = q_nodes[begin : begin + 256]
            out[begin : begin + chunk.shape[0]] = _evaluate_nodes((kind, chunk, start, stop, live))
            advance(chunk.shape[0])
        return
    chunk_size = max(64, q_nodes.shape[0] // (jobs * 16))
    shared = START_METHOD == "fork" and isinstance(_mapping_of(out), mmap.mmap)
    tasks = [
        ((kind, q_nodes[b : b + chunk_size], start, stop, live), b if shared else None)
        for b in range(0, q_nodes.shape[0], chunk_size)
    ]
    _WORKER["out"] = out if shared else None  # inherited by the workers forked below
    try:
        with multiprocessing.get_context(START_METHOD).Pool(
            jobs, initializer=_init_worker, initargs=(_robot_source(robot),)
        ) as pool:
            begin = 0
            for rows in pool.imap(_evaluate_into, tasks):
                count = rows if shared else rows.shape[0]
                if not shared:
                    out[begin : begin + count] = rows
                begin += count
                advance(count)
    finally:
        _WORKER.pop("out", None)


def _mapping_of(array: np.ndarray) -> object:
    """The buffer at the root of ``array``'s chain of views."""
    while isinstance(array, np.ndarray) and array.base is not None:
        array = array.base
    return array.obj if isinstance(array, memoryview) else array


def _evaluate_into(task: tuple[tuple, int | None]) -> np.ndarray | int:
    """:func:`_evaluate_nodes` of ``task[0]``; with a row ``task[1]``, written into the shared buffer from that
    row on, and the row count returned instead."""
    nodes, begin = task
    rows = _evaluate_nodes(nodes)
    if begin is None:
        return rows
    _WORKER["out"][begin : begin + rows.shape[0]] = rows
    return rows.shape[0]


def _robot_source(robot: Robot) -> str:
    description = robot.description
    return str(description.description_path or description.model_path)


def _init_worker(source: str | Path) -> None:
    _init_worker_with(load_robot(source))


def _init_worker_with(robot: Robot) -> None:
    _WORKER.pop("payload", None)  # made for this robot when first needed
    _WORKER["robot"] = robot
    _WORKER["plant"] = robot.plant
    _WORKER["context"] = robot.plant.CreateDefaultContext()
    _WORKER["layout"] = SlotLayout(robot.spec.num_joints)


def _evaluate_nodes(task: tuple[str, np.ndarray, int, int, np.ndarray | None]) -> np.ndarray:
    """Global slots [start, stop) of the bare arm (kind ``arm``) or of the payload terms (``payload``) at each
    configuration of the chunk, polarising the velocity pairs ``live`` (None: all)."""
    kind, q_chunk, start, stop, live = task
    if kind == "payload":
        if "payload" not in _WORKER:
            robot = _WORKER["robot"]
            _WORKER["payload"] = PayloadEvaluator(robot, payload_frame(robot))
        evaluator = _WORKER["payload"]
        return np.array([evaluator.slots(q, start, stop, live) for q in q_chunk])
    plant, context, layout = _WORKER["plant"], _WORKER["context"], _WORKER["layout"]
    n = layout.n
    out = np.empty((q_chunk.shape[0], stop - start))
    for row, q in enumerate(q_chunk):
        plant.SetPositions(context, q)
        plant.SetVelocities(context, np.zeros(n))
        pieces = []
        if start < n:
            pieces.append(gravity_term(plant, context))
        if stop > n:
            pieces.append(inertia_upper(plant, context, layout))
            pieces.append(velocity_coefficients_upper(plant, context, layout, live).ravel())
        out[row] = np.concatenate(pieces)
    return out
