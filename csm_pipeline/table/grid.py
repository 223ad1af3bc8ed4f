"""The quantised grid over the joints a coefficient table depends on.

Each table dimension is one joint; its ``levels`` nodes span the joint's limits inclusively, so node
``k`` of a dimension sits at ``lower + k (upper - lower) / (levels - 1)``. A ``nearest`` lookup returns the
node of the hyper-region (the paper's quantisation) a position falls in; a ``multilinear`` lookup weights
the ``2^d`` nodes of the grid cell around it. Positions outside the limits are clamped onto the grid and
counted by the caller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

LOOKUP_MODES = ("nearest", "multilinear")


@dataclass(frozen=True)
class Grid:
    """A regular grid: ``joints`` are indices into the robot's joint order, one per dimension."""

    joints: tuple[int, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    levels: tuple[int, ...]

    @property
    def ndim(self) -> int:
        return len(self.joints)

    @property
    def shape(self) -> tuple[int, ...]:
        return self.levels

    @property
    def num_nodes(self) -> int:
        return math.prod(self.levels)

    @cached_property
    def spacing(self) -> np.ndarray:
        return (np.asarray(self.upper) - np.asarray(self.lower)) / (np.asarray(self.levels) - 1)

    @cached_property
    def strides(self) -> np.ndarray:
        """Flat-index strides of a C-ordered array of ``shape``."""
        return np.array([int(np.prod(self.levels[k + 1 :], dtype=np.int64)) for k in range(self.ndim)], dtype=np.int64)

    @cached_property
    def _lookup_constants(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Arrays every lookup needs: joint indices, lower limits, 1/spacing, top node, corner offsets."""
        return (
            np.asarray(self.joints, dtype=np.int64),
            np.asarray(self.lower, dtype=float),
            1.0 / self.spacing,
            np.asarray(self.levels, dtype=float) - 1.0,
            _corner_offsets(self.ndim),
        )

    def node_positions(self) -> np.ndarray:
        """(num_nodes, ndim) joint values of every node, in flat (C) order."""
        axes = [np.linspace(lo, hi, m) for lo, hi, m in zip(self.lower, self.upper, self.levels, strict=True)]
        if not axes:
            return np.zeros((1, 0))
        mesh = np.meshgrid(*axes, indexing="ij")
        return np.stack([m.reshape(-1) for m in mesh], axis=1)

    def fractional_index(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(..., ndim) continuous node coordinates of full joint vectors ``q`` (..., n), clamped; and a
        boolean (...) mask of which queries were outside the grid's span on some dimension."""
        joints, lower, inverse_spacing, top, _ = self._lookup_constants
        x = (q[..., joints] - lower) * inverse_spacing
        clamped = np.clip(x, 0.0, top)
        outside = np.any(np.abs(clamped - x) > 1e-9, axis=-1)
        return clamped, outside

    def stencil_single(self, values: list[float], mode: str) -> tuple[int | np.ndarray, np.ndarray | None, bool, int]:
        """One joint vector (as a list of floats) in one pass over the dimensions, in plain floats (the 1 kHz
        loop's path): the node (``nearest``) or the corner nodes (2^d) and their weights (``multilinear``;
        None for nearest), whether it was clamped, and the flat index of its nearest node (its hyper-region).
        The nodes and weights are those of :meth:`nearest` and :meth:`corners`."""
        outside = False
        cell = base_index = 0
        weights = [1.0]
        multilinear = mode != "nearest"
        for joint, lower, inverse, top, stride, last_base in self._single_constants:
            x = (values[joint] - lower) * inverse
            if x < 0.0 or x > top:
                outside = outside or (x < -1e-9 or x > top + 1e-9)
                x = 0.0 if x < 0.0 else top
            cell += round(x) * stride
            if multilinear:
                base = min(int(x), last_base)
                base_index += base * stride
                t = x - base
                weights = [w * f for w in weights for f in (1.0 - t, t)]  # dimension 0 is the offsets' high bit
        if not multilinear:
            return cell, None, outside, cell
        return base_index + self._corner_steps, np.array(weights), outside, cell

    @cached_property
    def _single_constants(self) -> tuple[tuple[int, float, float, float, int, int], ...]:
        """Per dimension, in plain numbers: joint, lower limit, 1/spacing, top node, stride, last cell base."""
        return tuple(
            (int(j), float(lo), float(inv), float(m - 1), int(st), int(m) - 2)
            for j, lo, inv, m, st in zip(
                self.joints, self.lower, 1.0 / self.spacing, self.levels, self.strides, strict=True
            )
        )

    @cached_property
    def _corner_steps(self) -> np.ndarray:
        return _corner_offsets(self.ndim) @ self.strides

    def nearest(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flat node index (...) of the hyper-region each query falls in, and the outside mask."""
        x, outside = self.fractional_index(q)
        return np.rint(x).astype(np.int64) @ self.strides, outside

    def corners(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Multilinear stencil: flat indices (..., 2^d) and weights (..., 2^d) of the cell's corner nodes,
        and the outside mask. Weights sum to one; at a node they select it exactly."""
        x, outside = self.fractional_index(q)
        _, _, _, top, offsets = self._lookup_constants
        base = np.minimum(np.floor(x), top - 1.0)
        t = (x - base)[..., None, :]
        index = (base.astype(np.int64) @ self.strides)[..., None] + offsets @ self.strides
        weights = np.prod(np.where(offsets == 1, t, 1.0 - t), axis=-1)
        return index, weights, outside


def _corner_offsets(ndim: int) -> np.ndarray:
    return ((np.arange(2**ndim)[:, None] >> np.arange(ndim)[::-1]) & 1).astype(np.int64)
