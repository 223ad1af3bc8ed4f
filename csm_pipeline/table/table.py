"""The configuration space memory: coefficient tables and their evaluation.

A :class:`ConfigurationSpaceTable` holds one or two :class:`CoefficientTable` s: a single ``GJC`` table
when gravity and the inertia/velocity terms depend on the same joints, else a ``G`` table and a ``JC``
table with their own grids. Each stores, per grid node, only the coefficients left after the reductions
(:mod:`csm_pipeline.table.reduction`), in the storage dtype.

With payload terms (:class:`PayloadTerms`) it also holds, per inertial parameter of a part in the hand,
the G, J, C_i that parameter multiplies. Evaluation (:class:`TableLookup`) returns G, J, C_i or the torque τ = G + J θ̈ + [θ̇ᵀ C_i θ̇] by the
``nearest`` node (the paper's hyper-region lookup) or ``multilinear`` interpolation, for one sample (cheap
enough for a 1 kHz loop) or a batch (vectorised), and a declared part's added G, J, C_i or torque.
Queries outside the joint limits are clamped and counted.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from csm_pipeline.errors import ConfigError
from csm_pipeline.table.coefficients import SlotLayout
from csm_pipeline.table.grid import LOOKUP_MODES, Grid
from csm_pipeline.robots.inertial_parameters import NUM_PARAMETERS
from csm_pipeline.table.payload_frame import PayloadFrame
from csm_pipeline.table.reduction import Reduction

STORAGE_DTYPES = ("float64", "float32", "float16")
TABLE_NAMES = ("GJC", "G", "JC")
_BATCH_CHUNK = 512  # samples per vectorised step: keeps the working set in cache


@dataclass(frozen=True)
class CoefficientTable:
    """One grid and its stored coefficients; it covers the global slots ``[slot_start, slot_stop)``."""

    name: str
    grid: Grid
    slot_start: int
    slot_stop: int
    values: np.ndarray  # (num_nodes, num_stored), storage dtype
    reduction: Reduction

    @property
    def num_stored(self) -> int:
        return self.reduction.num_stored

    @cached_property
    def _gather(self) -> tuple[np.ndarray, np.ndarray]:
        """Per slot: the column of [stored values, 0] to read, and the sign to apply."""
        r = self.reduction
        return np.where(r.slot_source >= 0, r.slot_source, r.num_stored), r.slot_sign

    @cached_property
    def _values64(self) -> np.ndarray:
        """The stored values in float64 with a trailing zero column (read by zero slots)."""
        out = np.zeros((self.values.shape[0], self.values.shape[1] + 1))  # C order: node rows contiguous
        out[:, :-1] = self.values
        return out

    def stored(self, q: np.ndarray, mode: str) -> tuple[np.ndarray, np.ndarray]:
        """(..., num_stored + 1) stored values (and a trailing 0) at joint vectors q (..., n) by ``mode``,
        and the mask (...) of queries that were clamped onto the grid."""
        if q.ndim == 1:
            if mode == "nearest":
                node, outside = self.grid.nearest_single(q)
                return self._values64[node], outside
            nodes, weights, outside = self.grid.corners_single(q)
            return weights @ self._values64[nodes], outside
        if mode == "nearest":
            nodes, outside = self.grid.nearest(q)
            return self._values64[nodes], outside
        nodes, weights, outside = self.grid.corners(q)
        corner_values = np.take(self._values64, nodes.ravel(), axis=0).reshape(*nodes.shape, -1)
        return np.matmul(weights[..., None, :], corner_values)[..., 0, :], outside

    def node_values(self, slots: np.ndarray) -> np.ndarray:
        """(num_nodes, len(slots)) the values of the given global slots at every node."""
        index, sign = self._gather
        local = np.asarray(slots) - self.slot_start
        return self._values64[:, index[local]] * sign[local]

    def slots(self, q: np.ndarray, mode: str) -> tuple[np.ndarray, np.ndarray]:
        """(..., num_slots) slot values at joint vectors q (..., n), and the clamped mask (...)."""
        stored, outside = self.stored(q, mode)
        index, sign = self._gather
        return stored[..., index] * sign, outside

    def torque_plan(self, layout: SlotLayout) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The live terms of τ this table feeds: the stored column and the two state factors (indices
        into z = [1, θ̈, θ̇]) of each term, and the (terms, n) matrix that signs, scales and sums them
        into joint torques."""
        slot, row, u, w, factor = layout.torque_terms
        mine = (slot >= self.slot_start) & (slot < self.slot_stop)
        local = slot[mine] - self.slot_start
        live = self.reduction.slot_source[local] >= 0
        columns = self.reduction.slot_source[local][live]
        summing = np.zeros((columns.size, layout.n))
        summing[np.arange(columns.size), row[mine][live]] = (self.reduction.slot_sign[local] * factor[mine])[live]
        return columns, u[mine][live], w[mine][live], summing

    def payload_torque_plan(self, layout: SlotLayout) -> tuple[np.ndarray, ...]:
        """:meth:`torque_plan` for a payload table: the live terms' stored columns, parameter indices, state
        factors and summing matrix (each payload slot is a bare-arm term times one parameter)."""
        param_of, bare_of = payload_slot_map(layout.n)
        slot, row, u, w, factor = layout.torque_terms
        # every (parameter, bare term) pair: the payload slot that holds it
        payload_slot_of = np.empty((NUM_PARAMETERS, int(bare_of.max()) + 1), dtype=np.int64)
        payload_slot_of[param_of, bare_of] = np.arange(param_of.size)
        k = np.repeat(np.arange(NUM_PARAMETERS), slot.size)
        global_slot = payload_slot_of[k, np.tile(slot, NUM_PARAMETERS)]
        mine = (global_slot >= self.slot_start) & (global_slot < self.slot_stop)
        local = global_slot[mine] - self.slot_start
        live = self.reduction.slot_source[local] >= 0
        columns = self.reduction.slot_source[local][live]
        summing = np.zeros((columns.size, layout.n))
        summing[np.arange(columns.size), np.tile(row, NUM_PARAMETERS)[mine][live]] = (
            self.reduction.slot_sign[local] * np.tile(factor, NUM_PARAMETERS)[mine])[live]
        return (columns, k[mine][live], np.tile(u, NUM_PARAMETERS)[mine][live], np.tile(w, NUM_PARAMETERS)[mine][live],
                summing)


def payload_slot_map(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Per global payload slot (:mod:`csm_pipeline.table.payload`'s order), its parameter and its slot in the
    bare arm's layout."""
    layout = SlotLayout(n)
    p = layout.num_pairs
    params, bare = [], []
    for start, size in ((0, n), (n, p), (n + p, n * p)):  # G, J, C blocks, parameter-major
        params.append(np.repeat(np.arange(NUM_PARAMETERS), size))
        bare.append(np.tile(np.arange(start, start + size), NUM_PARAMETERS))
    return np.concatenate(params), np.concatenate(bare)


@dataclass(frozen=True)
class TableMetadata:
    """What identifies a table file: robot, model hash, joints, storage dtype, pruning, format; and, measured
    when it was built, the relative RMS torque error each storage dtype adds to the float64 coefficients
    (``dtype_added_rel_rms``, nearest lookup on seeded states; 0 for float64)."""

    robot_name: str
    model_sha256: str
    joint_names: tuple[str, ...]
    dtype: str
    prune_threshold: float | None
    format_version: int
    dtype_added_rel_rms: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class PayloadTerms:
    """The payload coefficients (:mod:`csm_pipeline.table.payload`): their frame and their tables (``PGJC``,
    or ``PG`` and ``PJC``), whose slots are the global payload slots."""

    frame: PayloadFrame
    tables: tuple[CoefficientTable, ...]


@dataclass(frozen=True)
class ConfigurationSpaceTable:
    metadata: TableMetadata
    tables: tuple[CoefficientTable, ...]
    velocity_limits: np.ndarray = field(repr=False)
    acceleration_limits: np.ndarray = field(repr=False)
    payload: PayloadTerms | None = None

    @property
    def n(self) -> int:
        return len(self.metadata.joint_names)

    @cached_property
    def layout(self) -> SlotLayout:
        return SlotLayout(self.n)

    @property
    def num_slots(self) -> int:
        return self.n + self.layout.num_pairs * (1 + self.n)

    def lookup(self, mode: str = "nearest") -> TableLookup:
        if mode not in LOOKUP_MODES:
            raise ConfigError("lookup", "mode", mode, f"allowed: {', '.join(LOOKUP_MODES)}")
        return TableLookup(self, mode)


@dataclass(frozen=True)
class Coefficients:
    """G (..., n), J (..., n, n) and C (..., n, n, n) with C[..., i, :, :] = C_i, all symmetric."""

    G: np.ndarray
    J: np.ndarray
    C: np.ndarray


class TableLookup:
    """Evaluates a table by one lookup mode and counts the queries that had to be clamped.

    The torque is evaluated term by term over the live coefficients only: each table contributes
    (stored[columns] · z[u] · z[w]) @ summing, with z = [1, θ̈, θ̇] (see ``SlotLayout.torque_terms``).
    """

    def __init__(self, table: ConfigurationSpaceTable, mode: str):
        self.table = table
        self.mode = mode
        self.queries = 0
        self.clamped = 0
        self._layout = table.layout
        self._plans = [(part, *part.torque_plan(table.layout)) for part in table.tables]
        self._payload_plans = None  # made on the first payload torque
        self._diagonal_plan = None  # made on the first payload gravity and diagonal
        self._declared: tuple[bytes | None, np.ndarray | None] = (None, None)  # a declared part, in the joint frame
        self._one = np.ones(1)

    def __deepcopy__(self, memo) -> TableLookup:
        """A fresh lookup (its own counters) on the same table: the table is shared, never copied."""
        return TableLookup(self.table, self.mode)

    def _count(self, outside: np.ndarray) -> None:
        self.queries += int(outside.size)
        self.clamped += int(np.count_nonzero(outside))

    def coefficients(self, q: np.ndarray) -> Coefficients:
        """G, J, C at one joint vector (n,) or a batch (N, n)."""
        q = np.asarray(q, dtype=float)
        slots = np.empty((*q.shape[:-1], self.table.num_slots))
        clamped = np.zeros(q.shape[:-1], dtype=bool)
        for part in self.table.tables:
            slots[..., part.slot_start:part.slot_stop], outside = part.slots(q, self.mode)
            clamped |= outside
        self._count(clamped)
        return self._unpack(slots)

    def torque(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """τ = G + J a + [vᵀ C_i v] for one sample (n,) each, or a batch (N, n) each."""
        q = np.asarray(q, dtype=float)
        if q.ndim == 1:
            return self._torque_single(q, v, a)
        z = self._layout.augmented_state(np.asarray(v, dtype=float), np.asarray(a, dtype=float))
        tau = 0.0
        clamped = False
        for part, columns, u, w, summing in self._plans:
            stored, outside = part.stored(q, self.mode)
            terms = stored[..., columns]
            terms *= z[..., u]
            terms *= z[..., w]
            tau = tau + terms @ summing
            clamped = clamped | outside
        self._count(clamped)
        return tau

    def _torque_single(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """:meth:`torque` for one sample, with as few numpy calls as possible (the control-loop path)."""
        z = np.concatenate((self._one, a, v))
        tau = None
        clamped = False
        for part, columns, u, w, summing in self._plans:
            stored, outside = part.stored(q, self.mode)
            terms = stored[columns]
            terms *= z[u]
            terms *= z[w]
            contribution = terms @ summing
            tau = contribution if tau is None else tau + contribution
            clamped = clamped or bool(outside)
        self.queries += 1
        self.clamped += clamped
        return tau

    def torque_batch(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """τ for N samples: q, v, a (N, n) → (N, n), vectorised in chunks."""
        q, v, a = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (q, v, a))
        out = np.empty_like(q)
        for start in range(0, q.shape[0], _BATCH_CHUNK):
            chunk = slice(start, start + _BATCH_CHUNK)
            out[chunk] = self.torque(q[chunk], v[chunk], a[chunk])
        return out

    def _payload_parameters(self, q: np.ndarray, pi_B: np.ndarray) -> np.ndarray:
        """The table-frame parameters of a part declared as ``pi_B`` (hand body frame) at joint positions q; the
        fixed hand-to-joint transform is computed once per declared part."""
        payload = self.table.payload
        if payload is None:
            raise ConfigError("table", "payload", "none", "this table holds no payload terms (build it with them)")
        key = pi_B.tobytes()
        if self._declared[0] != key:
            self._declared = (key, payload.frame.in_joint_frame(pi_B))
        return payload.frame.turn(self._declared[1], q)

    def _payload_stored(self, q: np.ndarray):
        """Per payload table, its stored values (and a trailing 0) at q; counts the query."""
        clamped = False
        out = []
        for part in self.table.payload.tables:
            stored, outside = part.stored(q, self.mode)
            out.append(stored)
            clamped = clamped or bool(outside)
        self.queries += 1
        self.clamped += clamped
        return out

    def payload_slots(self, q: np.ndarray, pi_B: np.ndarray) -> np.ndarray:
        """(num_slots,) the G, J, C slots (the bare arm's layout) a part of inertial parameters ``pi_B`` (in the
        hand body's frame, :mod:`~csm_pipeline.robots.inertial_parameters`) adds at one joint vector q."""
        q = np.asarray(q, dtype=float)
        pi = self._payload_parameters(q, pi_B)
        n, p = self.table.n, self._layout.num_pairs
        flat = np.empty(NUM_PARAMETERS * self.table.num_slots)
        for part, stored in zip(self.table.payload.tables, self._payload_stored(q), strict=True):
            index, sign = part._gather
            flat[part.slot_start:part.slot_stop] = stored[index] * sign
        g_end, j_end = NUM_PARAMETERS * n, NUM_PARAMETERS * (n + p)
        return np.concatenate([pi @ flat[:g_end].reshape(NUM_PARAMETERS, n),
                               pi @ flat[g_end:j_end].reshape(NUM_PARAMETERS, p),
                               pi @ flat[j_end:].reshape(NUM_PARAMETERS, n * p)])

    def payload_gravity_and_diagonal(self, q: np.ndarray, pi_B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """G (n,) and the diagonal of J (n,) the part adds at one joint vector q (the Stanford scheme's terms),
        reading only those slots."""
        q = np.asarray(q, dtype=float)
        pi = self._payload_parameters(q, pi_B)
        if self._diagonal_plan is None:
            n, p = self.table.n, self._layout.num_pairs
            k, joint = np.divmod(np.arange(NUM_PARAMETERS * n), n)
            wanted = np.concatenate([k * n + joint, NUM_PARAMETERS * n + k * p + self._layout.pair_of[joint, joint]])
            plan = []
            for part in self.table.payload.tables:
                mine = np.flatnonzero((wanted >= part.slot_start) & (wanted < part.slot_stop))
                index, sign = part._gather
                local = wanted[mine] - part.slot_start
                plan.append((mine, index[local], sign[local]))
            self._diagonal_plan = plan
        values = np.empty(2 * NUM_PARAMETERS * self.table.n)
        for stored, (mine, index, sign) in zip(self._payload_stored(q), self._diagonal_plan, strict=True):
            values[mine] = stored[index] * sign
        both = pi @ values.reshape(2, NUM_PARAMETERS, self.table.n)
        return both[0], both[1]

    def payload_coefficients(self, q: np.ndarray, pi_B: np.ndarray) -> Coefficients:
        """G, J, C the part adds at one joint vector q."""
        return self._unpack(self.payload_slots(q, pi_B))

    def payload_torque(self, q: np.ndarray, v: np.ndarray, a: np.ndarray, pi_B: np.ndarray) -> np.ndarray:
        """τ_p = G_p + J_p a + [vᵀ C_p,i v] the part adds at one sample, term by term over the live payload
        coefficients: (stored[columns] · π[k] · z[u] · z[w]) @ summing (see :meth:`CoefficientTable.payload_torque_plan`)."""
        q = np.asarray(q, dtype=float)
        pi = self._payload_parameters(q, pi_B)
        if self._payload_plans is None:
            self._payload_plans = [part.payload_torque_plan(self._layout) for part in self.table.payload.tables]
        z = np.concatenate((self._one, a, v))
        tau = 0.0
        for stored, (columns, k, u, w, summing) in zip(self._payload_stored(q), self._payload_plans, strict=True):
            terms = stored[columns]
            terms *= pi[k]
            terms *= z[u]
            terms *= z[w]
            tau = tau + terms @ summing
        return tau

    def _unpack(self, slots: np.ndarray) -> Coefficients:
        n, p = self.table.n, self._layout.num_pairs
        pair_of = self._layout.pair_of
        C_upper = slots[..., n + p:].reshape(*slots.shape[:-1], n, p)
        return Coefficients(G=slots[..., :n], J=slots[..., n:n + p][..., pair_of], C=C_upper[..., pair_of])

    def inverse_dynamics(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Alias of :meth:`torque`, the ``inverse_dynamics(q, v, a) -> tau`` callable timing code takes."""
        return self.torque(q, v, a)
