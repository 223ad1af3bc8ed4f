"""Storage reductions of one coefficient table, all detected from the computed values.

Applied in order to the symmetric slot layout (symmetry of J and of each C_i is already used there):

1. **zeros** — a slot whose magnitude over every node stays below ``rel_tol`` × its block's magnitude
   (block: G, J or C) is identically zero over the workspace and is not stored;
2. **duplicates** — a slot equal, or equal and opposite in sign, to an earlier slot of the same block at
   every node (within the same tolerance) is stored once and read back with its sign;
3. **pruning** (optional, off by default) — a stored coefficient whose largest torque contribution over
   the workspace, at the robot's velocity and acceleration limits, is below ``prune_threshold`` (N·m, or
   N on a prismatic joint) is dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DEFAULT_REL_TOL = 1e-10
_CANDIDATE_ROWS = 64


@dataclass(frozen=True)
class Reduction:
    """How the slots of a table map onto its stored columns."""

    stored_slots: np.ndarray  # (num_stored,) slot index each stored column holds
    slot_source: np.ndarray  # (num_slots,) stored column of each slot, -1 where the slot is zero
    slot_sign: np.ndarray  # (num_slots,) ±1
    nonzero: int  # slots left after removing zeros
    unique: int  # ... and duplicates
    pruned: int  # stored columns dropped by pruning
    pruned_max_contribution: float  # the largest torque contribution among the pruned (N·m or N)

    @property
    def num_stored(self) -> int:
        return int(self.stored_slots.size)


def reduce_table(
    values: np.ndarray,
    blocks: np.ndarray,
    contribution_scale: np.ndarray,
    *,
    prune_threshold: float | None = None,
    rel_tol: float = DEFAULT_REL_TOL,
) -> Reduction:
    """``values`` (num_nodes, num_slots) in float64; ``blocks`` (num_slots,) labels; ``contribution_scale``
    (num_slots,) the factor turning a coefficient into its largest torque contribution (1 for G, the
    acceleration limit for J, products of velocity limits for C)."""
    num_slots = values.shape[1]
    peak = _column_peaks(values)
    tolerance = np.empty(num_slots)
    for label in np.unique(blocks):
        in_block = blocks == label
        tolerance[in_block] = rel_tol * max(float(np.max(peak[in_block])), np.finfo(float).tiny)
    nonzero = peak > tolerance

    source = np.full(num_slots, -1, dtype=np.int64)  # representative slot, before numbering
    sign = np.ones(num_slots)
    representatives: list[int] = []
    sample_rows = values[np.linspace(0, values.shape[0] - 1, min(_CANDIDATE_ROWS, values.shape[0])).astype(int)]
    for slot in np.flatnonzero(nonzero):
        match = _find_duplicate(values, sample_rows, slot, representatives, blocks, tolerance)
        if match is None:
            representatives.append(int(slot))
            source[slot] = slot
        else:
            source[slot], sign[slot] = match
    unique = len(representatives)

    # Pruning: a representative's contribution is the largest over the slots that read it.
    contribution = {rep: 0.0 for rep in representatives}
    for slot in np.flatnonzero(source >= 0):
        rep = int(source[slot])
        contribution[rep] = max(contribution[rep], float(peak[slot] * contribution_scale[slot]))
    dropped = set() if prune_threshold is None else {r for r in representatives if contribution[r] < prune_threshold}
    kept = [r for r in representatives if r not in dropped]

    column_of = {rep: k for k, rep in enumerate(kept)}
    slot_source = np.array([column_of.get(int(s), -1) if s >= 0 else -1 for s in source], dtype=np.int64)
    return Reduction(
        stored_slots=np.array(kept, dtype=np.int64),
        slot_source=slot_source,
        slot_sign=np.where(slot_source >= 0, sign, 1.0),
        nonzero=int(np.count_nonzero(nonzero)),
        unique=unique,
        pruned=len(dropped),
        pruned_max_contribution=max((contribution[r] for r in dropped), default=0.0),
    )


def _column_peaks(values: np.ndarray, rows_per_pass: int = 2048) -> np.ndarray:
    """max |values| per column, a band of rows at a time (no temporary the size of the table)."""
    peak = np.zeros(values.shape[1])
    for begin in range(0, values.shape[0], rows_per_pass):
        np.maximum(peak, np.max(np.abs(values[begin : begin + rows_per_pass]), axis=0), out=peak)
    return peak


def _find_duplicate(
    values: np.ndarray,
    sample_rows: np.ndarray,
    slot: int,
    representatives: list[int],
    blocks: np.ndarray,
    tolerance: np.ndarray,
) -> tuple[int, float] | None:
    """An earlier representative equal (+1) or opposite (-1) to ``slot`` at every node, if any.

    Candidates are screened on a fixed subset of nodes, then confirmed on all of them.
    """
    same_block = [r for r in representatives if blocks[r] == blocks[slot]]
    if not same_block:
        return None
    column = sample_rows[:, slot]
    candidates = sample_rows[:, same_block]
    for s in (1.0, -1.0):
        close = np.max(np.abs(candidates - s * column[:, None]), axis=0) <= tolerance[slot]
        for k in np.flatnonzero(close):
            rep = same_block[k]
            if np.max(np.abs(values[:, rep] - s * values[:, slot])) <= tolerance[slot]:
                return rep, s
    return None
