"""The coefficients of the equations of motion at one configuration, from Drake.

    τ = G(θ) + J(θ) θ̈ + [θ̇ᵀ C_i(θ) θ̇]_i

* ``G`` (n): the torque that holds the arm against gravity, ``G = -CalcGravityGeneralizedForces``
  (Drake returns the generalized force *of* gravity, the opposite sign).
* ``J`` (n×n, symmetric): the inertia matrix, ``CalcMassMatrix`` — it includes the reflected rotor
  inertia of the actuators.
* ``C_i`` (n×n, symmetric, one per joint i): the velocity coefficients, found by polarisation of Drake's
  bias term b(θ, θ̇) = C(θ, θ̇) θ̇, which is a quadratic form in θ̇ for each i:
  ``C_i[j, j] = b_i(e_j)`` and ``C_i[j, k] = (b_i(e_j + e_k) - b_i(e_j) - b_i(e_k)) / 2``, j < k,
  i.e. n(n+1)/2 bias evaluations per configuration, exact to round-off (fewer where pairs (j, k) are known
  to vanish for every i: :func:`velocity_coefficients_upper`'s ``live``).

The *symmetric slot layout* stores each group once: G (n), the upper triangle of J (n(n+1)/2), and for
each i the upper triangle of C_i (n · n(n+1)/2).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Context


@dataclass(frozen=True)
class SlotLayout:
    """Index bookkeeping of the symmetric slot layout for n joints."""

    n: int

    @cached_property
    def pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """Row and column of each upper-triangle entry (j <= k), row-major."""
        return np.triu_indices(self.n)

    @property
    def num_pairs(self) -> int:
        return self.n * (self.n + 1) // 2

    @cached_property
    def pair_of(self) -> np.ndarray:
        """(n, n) index of entry (j, k) in the upper-triangle list, symmetric."""
        index = np.empty((self.n, self.n), dtype=np.int64)
        rows, cols = self.pairs
        index[rows, cols] = np.arange(self.num_pairs)
        index[cols, rows] = np.arange(self.num_pairs)
        return index

    @cached_property
    def pair_factor(self) -> np.ndarray:
        """1 on the diagonal, 2 off it: vᵀ C v = Σ_{j<=k} factor_jk C_jk v_j v_k."""
        rows, cols = self.pairs
        return np.where(rows == cols, 1.0, 2.0)

    @cached_property
    def polarisation_velocities(self) -> list[np.ndarray]:
        """Per upper-triangle entry (j, k): e_j if j == k, else e_j + e_k."""
        rows, cols = self.pairs
        basis = np.eye(self.n)
        return [basis[j] if j == k else basis[j] + basis[k] for j, k in zip(rows, cols, strict=True)]

    @cached_property
    def torque_terms(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Every term of τ as (global slot, output row, u, w, factor): τ_row += slot × z_u × z_w × factor,
        with the augmented state z = [1, θ̈ (n), θ̇ (n)] (:meth:`augmented_state`).

        G_i → row i, 1·1; J_jk → row j, θ̈_k and, off the diagonal, row k, θ̈_j;
        C_i[j, k] → row i, θ̇_j θ̇_k, factor 2 off the diagonal.
        """
        n, p = self.n, self.num_pairs
        terms = [(i, i, 0, 0, 1.0) for i in range(n)]
        for q, (j, k) in enumerate(zip(*self.pairs, strict=True)):
            terms.append((n + q, j, 0, 1 + k, 1.0))
            if j != k:
                terms.append((n + q, k, 0, 1 + j, 1.0))
        for i in range(n):
            for q, (j, k) in enumerate(zip(*self.pairs, strict=True)):
                terms.append((n + p + i * p + q, i, 1 + n + j, 1 + n + k, 1.0 if j == k else 2.0))
        slot, row, u, w, factor = zip(*terms, strict=True)
        return np.array(slot), np.array(row), np.array(u), np.array(w), np.array(factor)

    def augmented_state(self, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """(..., 1 + 2n) z = [1, a, v], the factors of every torque term."""
        return np.concatenate([np.ones((*np.shape(a)[:-1], 1)), a, v], axis=-1)


def gravity_term(plant: MultibodyPlant, context: Context) -> np.ndarray:
    """G(θ) at the context's positions (sign: the torque that balances gravity)."""
    return -plant.CalcGravityGeneralizedForces(context)


def inertia_upper(plant: MultibodyPlant, context: Context, layout: SlotLayout) -> np.ndarray:
    """The upper triangle of J(θ), (num_pairs,)."""
    return plant.CalcMassMatrix(context)[layout.pairs]


def velocity_coefficients_upper(
    plant: MultibodyPlant, context: Context, layout: SlotLayout, live: np.ndarray | None = None
) -> np.ndarray:
    """(n, num_pairs): row i is the upper triangle of C_i(θ), by polarisation of the bias term.

    ``live`` (num_pairs,) bool, default all: the pairs (j, k) to polarise. A pair left out is one whose
    coefficients C_i[j, k] vanish for every i (a prismatic joint's own speed squared, say): it is returned as
    zero and costs no bias evaluation, and when it is a diagonal pair its b(e_j), which is then the zero vector,
    is not evaluated for the off-diagonal pairs of j either."""
    set_velocities, bias = plant.SetVelocities, plant.CalcBiasTerm
    b = np.zeros((layout.num_pairs, layout.n))  # b(e_j) on the diagonal pairs, b(e_j + e_k) off it
    for index, u in enumerate(layout.polarisation_velocities):
        if live is None or live[index]:
            set_velocities(context, u)
            b[index] = bias(context)
    rows, cols = layout.pairs
    diagonal = b[layout.pair_of[rows, rows]], b[layout.pair_of[cols, cols]]
    out = np.where((rows == cols)[:, None], b, 0.5 * (b - diagonal[0] - diagonal[1]))
    if live is not None:
        out[~np.asarray(live, dtype=bool)] = 0.0
    set_velocities(context, np.zeros(layout.n))
    return out.T
