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
        return np.array([int(np.prod(self.levels[k + 1:], dtype=np.int64)) for k in range(self.ndim)], dtype=np.int64)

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

    def _single_coordinates(self, q: np.ndarray) -> tuple[list[float], bool]:
        """Clamped node coordinates of one joint vector, in plain floats (the 1 kHz loop's path)."""
        values = q.tolist()
        coordinates, outside = [], False
        for joint, lower, inverse, top in zip(self.joints, self.lower, self._single_constants, self._tops, strict=True):
            x = (values[joint] - lower) * inverse
            if x < 0.0 or x > top:
                outside = outside or (x < -1e-9 or x > top + 1e-9)
                x = 0.0 if x < 0.0 else top
            coordinates.append(x)
        return coordinates, outside

    @cached_property
    def _single_constants(self) -> tuple[float, ...]:
        return tuple(float(x) for x in 1.0 / self.spacing)

    @cached_property
    def _tops(self) -> tuple[float, ...]:
        return tuple(float(m - 1) for m in self.levels)

    @cached_property
    def _int_strides(self) -> tuple[int, ...]:
        return tuple(int(s) for s in self.strides)

    def nearest_single(self, q: np.ndarray) -> tuple[int, bool]:
        """:meth:`nearest` for one joint vector (n,)."""
        coordinates, outside = self._single_coordinates(q)
        return sum(round(x) * s for x, s in zip(coordinates, self._int_strides, strict=True)), outside

    def corners_single(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        """:meth:`corners` for one joint vector (n,)."""
        coordinates, outside = self._single_coordinates(q)
        base_index = 0
        fractions = []
        for x, top, stride in zip(coordinates, self._tops, self._int_strides, strict=True):
            base = min(int(x), int(top) - 1)
            base_index += base * stride
            fractions.append(x - base)
        _, _, _, _, offsets = self._lookup_constants
        t = np.array(fractions)
        weights = np.prod(np.where(offsets == 1, t, 1.0 - t), axis=-1)
        return base_index + self._corner_steps, weights, outside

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
