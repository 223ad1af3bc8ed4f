"""The paper's "computational and storage costs" of a table, and its accuracy against Drake.

Coefficients per cell are counted at each stage: nominal n + n² + n³ (G, J, C_i with no structure used),
after symmetry (J and each C_i stored as upper triangles), after zeros, after duplicates, after pruning;
next to Raibert & Horn's formula (1/4)n³ + (5/4)n² + (3/2)n. Operations are multiply-adds per torque
evaluation by nearest lookup, next to the paper's bound n³ + 3n².

Accuracy is measured on seeded random states within the limits (positions uniform over the joint limits,
velocities and accelerations uniform within ± their limits) against Drake's exact inverse dynamics:
with e = τ_table − τ_exact and s_j the RMS of τ_exact on joint j over the samples,
``rel_rms`` = RMS over samples and joints of e_j / s_j, and ``rel_max`` = max of |e_j| / s_j.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from csm_pipeline.robots import ExactInverseDynamics, Robot
from csm_pipeline.robots.inertial_parameters import NUM_PARAMETERS, PARAMETER_NAMES
from csm_pipeline.table.grid import LOOKUP_MODES
from csm_pipeline.table.table import STORAGE_DTYPES, ConfigurationSpaceTable

ACCURACY_SAMPLES = 200


def paper_formula_coefficients(n: int) -> float:
    return n**3 / 4 + 5 * n**2 / 4 + 3 * n / 2


def paper_ops_per_eval(n: int) -> int:
    return n**3 + 3 * n**2


def accounting(table: ConfigurationSpaceTable) -> dict:
    n = table.n
    layout = table.layout
    p = layout.num_pairs
    names = table.metadata.joint_names
    dims = sorted({j for part in table.tables for j in part.grid.joints})
    levels = {names[j]: m for part in table.tables for j, m in zip(part.grid.joints, part.grid.levels, strict=True)}
    uniform = len(set(levels.values())) == 1
    words = sum(part.grid.num_nodes * part.num_stored for part in table.tables)
    itemsize = np.dtype(table.metadata.dtype).itemsize
    return {
        "robot": table.metadata.robot_name,
        "n": n,
        "table_dims": [names[j] for j in dims],
        "held_joints": list(table.metadata.held_joints),
        "levels": next(iter(levels.values())) if uniform and levels else [levels[names[j]] for j in dims],
        "cells": sum(part.grid.num_nodes for part in table.tables),
        "coefficients_per_cell": {
            "nominal": n + n**2 + n**3,
            "after_symmetry": n + p + n * p,
            "after_zeros": sum(part.reduction.nonzero for part in table.tables),
            "after_duplicates": sum(part.reduction.unique for part in table.tables),
            "after_pruning": sum(part.num_stored for part in table.tables),
        },
        "paper_formula_coefficients": paper_formula_coefficients(n),
        "words": words,
        "dtype": table.metadata.dtype,
        "bytes": words * itemsize,
        "ops_per_eval": ops_per_eval(table),
        "paper_ops_per_eval": paper_ops_per_eval(n),
        "prune_threshold": table.metadata.prune_threshold,
        "pruned": sum(part.reduction.pruned for part in table.tables),
        "pruned_max_contribution": max((part.reduction.pruned_max_contribution for part in table.tables), default=0.0),
        "tables": [_part_summary(part, names) for part in table.tables],
    } | payload_accounting(table)


def _part_summary(part, names: tuple[str, ...]) -> dict:
    return {
        "name": part.name,
        "dims": [names[j] for j in part.grid.joints],
        "levels": list(part.grid.levels),
        "cells": part.grid.num_nodes,
        "stored_coefficients": part.num_stored,
        "words": part.grid.num_nodes * part.num_stored,
    }


def payload_accounting(table: ConfigurationSpaceTable) -> dict:
    """The payload terms' share (``payload: false`` and no other key when the table has none): coefficients
    per cell at each stage (nominal: ten parameters × n + n² + n³), words, bytes, dims, and the payload frame."""
    payload = table.payload
    if payload is None:
        return {"payload": False}
    n, names = table.n, table.metadata.joint_names
    parts = payload.tables
    words = sum(part.grid.num_nodes * part.num_stored for part in parts)
    frame = payload.frame
    return {
        "payload": True,
        "payload_parameters": list(PARAMETER_NAMES),
        "payload_frame": (
            f"the hand body {frame.body!r}"
            if frame.joint < 0
            else f"{names[frame.joint]}'s parent side (the parameters turn with {names[frame.joint]})"
        ),
        "payload_table_dims": sorted({names[j] for part in parts for j in part.grid.joints}, key=names.index),
        "payload_cells": sum(part.grid.num_nodes for part in parts),
        "payload_coefficients_per_cell": {
            "nominal": NUM_PARAMETERS * (n + n**2 + n**3),
            "after_symmetry": NUM_PARAMETERS * (n + table.layout.num_pairs * (1 + n)),
            "after_zeros": sum(part.reduction.nonzero for part in parts),
            "after_duplicates": sum(part.reduction.unique for part in parts),
            "after_pruning": sum(part.num_stored for part in parts),
        },
        "payload_words": words,
        "payload_bytes": words * np.dtype(table.metadata.dtype).itemsize,
        "payload_tables": [_part_summary(part, names) for part in parts],
    }


def ops_per_eval(table: ConfigurationSpaceTable) -> int:
    """Multiply-adds of τ = G + J θ̈ + [θ̇ᵀ C_i θ̇] over the slots left non-zero (nearest lookup):
    one add per G_i; one per J entry (two for an off-diagonal upper entry, which serves J_jk and J_kj);
    one multiply per velocity product θ̇_j θ̇_k some C slot uses, and one multiply-add per C slot."""
    n = table.n
    layout = table.layout
    p = layout.num_pairs
    live = np.zeros(table.num_slots, dtype=bool)
    for part in table.tables:
        live[part.slot_start : part.slot_stop] = part.reduction.slot_source >= 0
    gravity_ops = int(np.count_nonzero(live[:n]))
    rows, cols = layout.pairs
    inertia_ops = int(np.sum(np.where(rows == cols, 1, 2)[live[n : n + p]]))
    c_live = live[n + p :].reshape(n, p)
    product_ops = int(np.count_nonzero(np.any(c_live, axis=0)))
    return gravity_ops + inertia_ops + product_ops + int(np.count_nonzero(c_live))


def random_states(robot: Robot, samples: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    spec = robot.spec
    rng = np.random.default_rng(seed)
    q = rng.uniform(spec.position_lower, spec.position_upper, size=(samples, spec.num_joints))
    v = rng.uniform(-1.0, 1.0, size=q.shape) * spec.velocity_limits
    a = rng.uniform(-1.0, 1.0, size=q.shape) * spec.acceleration_limits
    return q, v, a


def torque_error(estimate: np.ndarray, exact: np.ndarray) -> dict[str, float]:
    scale = np.sqrt(np.mean(exact**2, axis=0))
    relative = (estimate - exact) / np.where(scale > 0, scale, 1.0)
    return {"rel_rms": float(np.sqrt(np.mean(relative**2))), "rel_max": float(np.max(np.abs(relative)))}


def accuracy(table: ConfigurationSpaceTable, robot: Robot, *, samples: int = ACCURACY_SAMPLES, seed: int = 0) -> dict:
    """Per lookup mode, ``{"rel_rms", "rel_max"}`` of the table's torque against Drake's exact inverse
    dynamics on seeded random states."""
    q, v, a = random_states(robot, samples, seed)
    exact = ExactInverseDynamics(robot.plant).batch(q, v, a)
    return {mode: torque_error(table.lookup(mode).torque_batch(q, v, a), exact) for mode in LOOKUP_MODES}


def dtype_errors(
    table: ConfigurationSpaceTable, robot: Robot, *, samples: int = ACCURACY_SAMPLES, seed: int = 0
) -> dict:
    """The relative RMS torque error each storage dtype adds to ``table`` (nearest lookup, the same seeded
    states as :func:`accuracy`); measured against a float64 table, so build with float64 values."""
    q, v, a = random_states(robot, samples, seed)
    reference = table.lookup("nearest").torque_batch(q, v, a)
    return {
        dtype: torque_error(cast_table(table, dtype).lookup("nearest").torque_batch(q, v, a), reference)["rel_rms"]
        for dtype in STORAGE_DTYPES
    }


def cast_table(table: ConfigurationSpaceTable, dtype: str) -> ConfigurationSpaceTable:
    def cast(parts):
        return tuple(dataclasses.replace(part, values=part.values.astype(dtype)) for part in parts)

    payload = table.payload
    return dataclasses.replace(
        table,
        metadata=dataclasses.replace(table.metadata, dtype=dtype),
        tables=cast(table.tables),
        payload=None if payload is None else dataclasses.replace(payload, tables=cast(payload.tables)),
    )
