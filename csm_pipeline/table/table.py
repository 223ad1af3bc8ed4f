"""The configuration space memory: coefficient tables and their evaluation.

A :class:`ConfigurationSpaceTable` holds one or two :class:`CoefficientTable` s: a single ``GJC`` table
when gravity and the inertia/velocity terms depend on the same joints, else a ``G`` table and a ``JC``
table with their own grids. Each stores, per grid node, only the coefficients left after the reductions
(:mod:`csm_pipeline.table.reduction`), in the storage dtype.

With payload terms (:class:`PayloadTerms`) it also holds, per inertial parameter of a part in the hand,
the G, J, C_i that parameter multiplies. Evaluation (:class:`TableLookup`) returns G, J, C_i or the torque
τ = G + J θ̈ + [θ̇ᵀ C_i θ̇] by the ``nearest`` node (the paper's hyper-region lookup) or ``multilinear``
interpolation, for one sample (cheap enough for a 1 kHz loop) or a batch (vectorised), and a declared part's added
G, J, C_i or torque.
Queries outside the joint limits are clamped and counted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from csm_pipeline.errors import ConfigError

try:
    from csm_pipeline.table import _kernel
except ImportError as exc:  # a source tree whose extension was never built
    raise ImportError(
        f"csm_pipeline.table._kernel, the table's compiled lookup, is not built ({exc}): install the "
        "package (pip install .) or build it in place (pip install -e .); it needs a C compiler and "
        "the Python headers"
    ) from None
from csm_pipeline.robots.inertial_parameters import NUM_PARAMETERS
from csm_pipeline.table.coefficients import SlotLayout
from csm_pipeline.table.grid import LOOKUP_MODES, Grid
from csm_pipeline.table.payload_frame import PayloadFrame
from csm_pipeline.table.reduction import Reduction

STORAGE_DTYPES = ("float64", "float32", "float16")
TABLE_NAMES = ("GJC", "G", "JC")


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

    def __getstate__(self) -> dict:
        """Pickled (to a worker process, a Dask cluster) without its working arrays (the cached properties):
        they are rebuilt where the table is unpickled, from values that may arrive there unaligned."""
        cached = {name for name, attribute in vars(type(self)).items() if isinstance(attribute, cached_property)}
        return {key: value for key, value in self.__dict__.items() if key not in cached}

    @cached_property
    def _gather(self) -> tuple[np.ndarray, np.ndarray]:
        """Per slot: the stored column to read and the sign to apply (0 for a zero slot, which reads column 0)."""
        r = self.reduction
        live = r.slot_source >= 0
        return np.where(live, r.slot_source, 0), np.where(live, r.slot_sign, 0.0)

    @cached_property
    def _values64(self) -> np.ndarray:
        """The stored values in float64: ``values`` itself when stored in float64, C-contiguous and aligned (the
        table is held once), else one float64 working copy (node rows contiguous, aligned). Alignment matters:
        an array rebuilt from a network buffer (a table scattered to Dask workers) can arrive unaligned, and
        numpy then copies the whole array to gather a single row (3.5 ms a lookup instead of 1 µs)."""
        values = self.values
        if values.dtype == np.float64 and values.flags.c_contiguous and values.flags.aligned:
            return values
        return np.array(values, dtype=np.float64, order="C", copy=True)

    def stored(self, q: np.ndarray, mode: str) -> tuple[np.ndarray, np.ndarray]:
        """(..., num_stored) stored values at joint vectors q (..., n) by ``mode``, and the mask (...) of
        queries that were clamped onto the grid."""
        if q.ndim == 1:
            return self.stored_single(self.grid.stencil_single(q.tolist(), mode))
        if mode == "nearest":
            nodes, outside = self.grid.nearest(q)
            return np.take(self._values64, nodes, axis=0), outside
        nodes, weights, outside = self.grid.corners(q)
        corner_values = np.take(self._values64, nodes.ravel(), axis=0).reshape(*nodes.shape, -1)
        return np.matmul(weights[..., None, :], corner_values)[..., 0, :], outside

    def stored_single(self, stencil: tuple) -> tuple[np.ndarray, bool]:
        """(num_stored,) stored values at one joint vector given its stencil (:meth:`Grid.stencil_single`), and
        whether it was clamped. A nearest lookup returns a view of the node's row: not to be written to."""
        node, weights, outside, _ = stencil
        values = self._values64
        if weights is None:
            return values[node], outside
        return np.dot(weights, values.take(node, axis=0)), outside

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
            self.reduction.slot_sign[local] * np.tile(factor, NUM_PARAMETERS)[mine]
        )[live]
        return (
            columns,
            k[mine][live],
            np.tile(u, NUM_PARAMETERS)[mine][live],
            np.tile(w, NUM_PARAMETERS)[mine][live],
            summing,
        )


_NO_PART = np.ones(1)  # the parameters [1] of a torque without payload terms


def _vectors(*values) -> tuple[np.ndarray, ...]:
    """The public single-sample readers' vector arguments as the kernel reads them (contiguous float64)."""
    return tuple(np.ascontiguousarray(x, dtype=float) for x in values)


# The kinds of torque term a single-sample pass can be limited to, by (u, w, row) of each term (z = [1, θ̈, θ̇]):
# gravity G_i (1 · 1), the inertia diagonal J_ii θ̈_i (1 · θ̈_row), or every term.
TERM_SELECTIONS = {
    "all": lambda u, w, row: np.ones(u.shape, dtype=bool),
    "gravity": lambda u, w, row: (u == 0) & (w == 0),
    "inertia_diagonal": lambda u, w, row: (u == 0) & (w == 1 + row),
}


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
    held_joints: tuple[str, ...] = ()  # joints it depends on a little, held at home (TableRequest.held_joints)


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

    One sample (the control loop's call) takes a path of its own. Its torque, bare or with the payload's
    terms, is one call of a compiled kernel (:mod:`csm_pipeline.table._kernel`) over a fused plan of all the
    tables' terms (:meth:`_single_plan`: one gather, one product with the monomials of [1, π] ⊗ z ⊗ z, one
    sum), which also gives the cell :meth:`locate` would read; the Stanford scheme's G and J diagonal are two
    such calls over those terms alone (:data:`TERM_SELECTIONS`). The controllers call it as
    :meth:`control_torque` and :meth:`control_gravity_and_diagonal`, which return that cell too and convert
    nothing. The other single-sample readers (the coefficients themselves, :meth:`locate`) share one grid
    stencil and stored row per table at a joint vector.
    """

    def __init__(self, table: ConfigurationSpaceTable, mode: str):
        self.table = table
        self.mode = mode
        self.queries = 0
        self.clamped = 0
        self._layout = table.layout
        self._plans = [(part, *part.torque_plan(table.layout)) for part in table.tables]
        self._payload_plans = None  # made on the first payload torque
        self._single_plans: dict[tuple[bool, bool, str], tuple] = {}  # (bare, payload, selection) → fused plan
        self._zero, self._one = np.zeros(table.n), np.ones(table.n)  # the state of the G and J_ii passes
        self._declared: tuple[bytes | None, np.ndarray | None] = (
            None,
            None,
        )  # a declared part: its kernel parameters or their turning
        self._cell_grid = max(table.tables, key=lambda part: part.grid.ndim).grid
        # one stencil per distinct grid: equal grids (the bare arm's and the payload's tables) share it
        distinct: list[Grid] = []
        self._grid_number: dict[int, int] = {}  # id(grid) → the number of its distinct grid
        for part in (*table.tables, *(() if table.payload is None else table.payload.tables)):
            if part.grid not in distinct:
                distinct.append(part.grid)
            self._grid_number[id(part.grid)] = distinct.index(part.grid)
        self._at: list[float] | None = None  # the joint vector of the memo below
        self._stencils: dict[int, tuple] = {}  # at self._at: grid number → its stencil
        self._stored: dict[int, tuple] = {}  # at self._at: id(table) → (stored values, clamped)
        self._kernels: dict[tuple[bool, bool, str], object] = {}  # (bare, payload, selection) → compiled plan

    def __deepcopy__(self, memo) -> TableLookup:
        """A fresh lookup (its own counters) on the same table: the table is shared, never copied."""
        return TableLookup(self.table, self.mode)

    def _count(self, outside: np.ndarray) -> None:
        self.queries += int(outside.size)
        self.clamped += int(np.count_nonzero(outside))

    def _move_to(self, q: np.ndarray) -> None:
        """Keep the memo if q is (by value) the joint vector it was made at, else start a new one."""
        values = q.tolist()
        if values != self._at:
            self._at, self._stencils, self._stored = values, {}, {}

    def _stencil(self, grid: Grid) -> tuple:
        key = self._grid_number[id(grid)]
        stencil = self._stencils.get(key)
        if stencil is None:
            stencil = self._stencils[key] = grid.stencil_single(self._at, self.mode)
        return stencil

    def _stored_at(self, q: np.ndarray, parts: tuple[CoefficientTable, ...]) -> tuple[list[np.ndarray], bool]:
        """Each table's stored values at one joint vector q, and whether q was clamped on any of them;
        memoised for the last q (by value)."""
        self._move_to(q)
        memo = self._stored
        out, clamped = [], False
        for part in parts:
            hit = memo.get(id(part))
            if hit is None:
                hit = memo[id(part)] = part.stored_single(self._stencil(part.grid))
            out.append(hit[0])
            clamped = clamped or hit[1]
        return out, clamped

    def locate(self, q: np.ndarray) -> tuple[int, bool]:
        """The cell (flat node index of the largest table) a nearest lookup at one joint vector q reads, and
        whether q lies outside that table's span (shares the stencil of the other readers at the same q)."""
        self._move_to(np.asarray(q, dtype=float))
        _, _, outside, cell = self._stencil(self._cell_grid)
        return cell, outside

    def coefficients(self, q: np.ndarray) -> Coefficients:
        """G, J, C at one joint vector (n,) or a batch (N, n)."""
        q = np.asarray(q, dtype=float)
        slots = np.empty((*q.shape[:-1], self.table.num_slots))
        clamped = np.zeros(q.shape[:-1], dtype=bool)
        for part in self.table.tables:
            slots[..., part.slot_start : part.slot_stop], outside = part.slots(q, self.mode)
            clamped |= outside
        self._count(clamped)
        return self._unpack(slots)

    def gravity_and_diagonal(self, q: np.ndarray, pi_B: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """G (n,) and the diagonal of J (n,) at one joint vector q (the Stanford scheme's terms), with a declared
        part ``pi_B`` its terms included: two passes of the compiled kernel over those terms alone (G with
        z = 1; J_ii with θ̈ = 1), one query (one per table kind)."""
        return self._gravity_and_diagonal(np.asarray(q, dtype=float), pi_B, bare=True)[:2]

    def control_gravity_and_diagonal(
        self, q: np.ndarray, pi_B: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray, int, bool]:
        """The control loop's call of the Stanford scheme: :meth:`gravity_and_diagonal` at q (a float64 vector),
        and the cell and clamping :meth:`locate` gives there, from the same kernel passes."""
        gravity, diagonal, cell, outside = self._gravity_and_diagonal(q, pi_B, bare=True)
        return (gravity, diagonal, cell, outside) if cell >= 0 else (gravity, diagonal, *self.locate(q))

    def _gravity_and_diagonal(
        self, q: np.ndarray, pi_B: np.ndarray | None, bare: bool
    ) -> tuple[np.ndarray, np.ndarray, int, bool]:
        """G and J_ii at q (a float64 vector) over the bare arm's terms (``bare``) and, with ``pi_B``, the part's:
        two kernel passes over those terms alone (G with z = 1; J_ii with θ̈ = 1), counted as one query; with the
        cell and clamping the first pass read, as :meth:`_torque_single` gives them."""
        gravity, cell, outside = self._torque_single(q, self._zero, self._zero, pi_B, bare=bare, selection="gravity")
        diagonal, _, _ = self._torque_single(
            q, self._zero, self._one, pi_B, bare=bare, selection="inertia_diagonal", count=False
        )
        return gravity, diagonal, cell, outside

    def control_torque(
        self, q: np.ndarray, v: np.ndarray, a: np.ndarray, pi_B: np.ndarray | None
    ) -> tuple[np.ndarray, int, bool]:
        """The control loop's call: τ at one sample (float64 vectors (n,) as a controller reads them), with the
        declared part's terms when ``pi_B`` is given, and the cell and clamping :meth:`locate` gives at q: one
        pass of the compiled kernel, no conversion of its arguments."""
        tau, cell, outside = self._torque_single(q, v, a, pi_B)
        return (tau, cell, outside) if cell >= 0 else (tau, *self.locate(q))

    def torque(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """τ = G + J a + [vᵀ C_i v] for one sample (n,) each, or a batch (..., n) each (one compiled pass over
        the samples, :mod:`csm_pipeline.table._kernel`)."""
        q = np.asarray(q, dtype=float)
        if q.ndim == 1:
            return self._torque_single(q, *_vectors(v, a), None)[0]
        plan, _ = self._kernel_plan(True, False)
        rows = [
            np.ascontiguousarray(np.broadcast_to(np.asarray(x, dtype=float), q.shape)).reshape(-1, q.shape[-1])
            for x in (q, v, a)
        ]
        out = np.empty(rows[0].shape)
        clamped, _ = _kernel.torque_rows(plan, *rows, _NO_PART, out)
        self.queries += rows[0].shape[0]
        self.clamped += clamped
        return out.reshape(q.shape)

    def torque_with_payload(self, q: np.ndarray, v: np.ndarray, a: np.ndarray, pi_B: np.ndarray) -> np.ndarray:
        """:meth:`torque` plus :meth:`payload_torque` at one sample, in one pass over both tables' terms
        (counted as the two queries they are)."""
        return self._torque_single(np.asarray(q, dtype=float), *_vectors(v, a), pi_B)[0]

    def _torque_single(
        self,
        q: np.ndarray,
        v: np.ndarray,
        a: np.ndarray,
        pi_B: np.ndarray | None,
        bare: bool = True,
        selection: str = "all",
        count: bool = True,
    ) -> tuple[np.ndarray, int, bool]:
        """The torque of one sample (float64 vectors) over the bare arm's terms (``bare``) and, with a part
        ``pi_B``, its payload terms, of the kinds ``selection`` names (:data:`TERM_SELECTIONS`): Σ stored[column]
        · m[monomial] per joint, m = [1, π] ⊗ z ⊗ z flattened, evaluated by the compiled kernel
        (:mod:`csm_pipeline.table._kernel`) over the plan of :meth:`_single_plan`; ``count``: count the query
        (once per table kind). With it the cell the kernel read in the cell's table and whether q lies outside
        that table's span; (−1, False) when the plan reads no table on that grid."""
        payload = pi_B is not None
        plan, has_cell = self._kernel_plan(bare, payload, selection)
        tau = np.empty(self._zero.size)
        flags, cell = _kernel.torque(plan, q, v, a, self._declared_turning(pi_B) if payload else _NO_PART, tau)
        if count:
            if bare:
                self.queries += 1
                self.clamped += flags & 1
            if payload:
                self.queries += 1
                self.clamped += (flags >> 1) & 1
        return (tau, cell, bool(flags & 4)) if has_cell else (tau, -1, False)

    def _kernel_plan(self, bare: bool, payload: bool, selection: str = "all") -> tuple[object, bool]:
        """The compiled form of :meth:`_single_plan` (made once), and whether it reads the cell's table."""
        made = self._kernels.get((bare, payload, selection))
        if made is not None:
            return made
        bare_parts, payload_parts, columns, monomials, summing = self._single_plan(bare, payload, selection)
        size = 1 + 2 * self.table.n  # len(z)
        parameter, state = np.divmod(monomials, size * size)
        u, w = np.divmod(state, size)
        rows = np.argmax(summing != 0, axis=1)  # each term feeds one joint
        coefficients = summing[np.arange(summing.shape[0]), rows]
        parts = (*bare_parts, *payload_parts)
        specs = []
        for number, part in enumerate(parts):
            joint, lower, inverse, top, stride, last_base = (
                list(zip(*part.grid._single_constants, strict=True)) or [()] * 6
            )
            specs.append(
                (
                    part._values64,
                    joint,
                    lower,
                    inverse,
                    top,
                    stride,
                    last_base,
                    part.grid._corner_steps.tolist(),
                    0 if number < len(bare_parts) else 1,
                )
            )
        cell_part = next((k for k, part in enumerate(parts) if part.grid == self._cell_grid), -1)
        plan = _kernel.make(
            self.table.n,
            int(self.mode != "nearest"),
            specs,
            (columns.tolist(), parameter.tolist(), u.tolist(), w.tolist(), rows.tolist(), coefficients.tolist()),
            cell_part,
            1 + NUM_PARAMETERS if payload else 1,
            self.table.payload.frame.joint if payload else -1,
        )
        made = self._kernels[(bare, payload, selection)] = (plan, cell_part >= 0)
        return made

    def _single_plan(self, bare: bool, payload: bool, selection: str = "all") -> tuple:
        """The bare arm's and the payload's tables a single-sample torque reads, and its terms of the kinds
        ``selection`` names over their joined stored values: the
        column of each, its monomial (index into [1, π] ⊗ z ⊗ z flattened: parameter k + 1 for a payload
        term, 0 for the bare arm's) and the (terms, n) matrix that signs, scales and sums them into joint
        torques."""
        plan = self._single_plans.get((bare, payload, selection))
        if plan is not None:
            return plan
        wanted = TERM_SELECTIONS[selection]
        size = 1 + 2 * self.table.n  # len(z)
        parts, columns, monomials, summings = [], [], [], []
        offset = 0
        pieces = []
        bare_count = len(self._plans) if bare else 0
        if bare:
            pieces += [
                (part, columns_, np.zeros_like(u), u, w, summing) for part, columns_, u, w, summing in self._plans
            ]
        if payload:
            pieces += [
                (part, columns_, 1 + k, u, w, summing)
                for part, (columns_, k, u, w, summing) in zip(
                    self.table.payload.tables, self._payload_torque_plans(), strict=True
                )
            ]
        for part, columns_, k, u, w, summing in pieces:
            keep = wanted(u, w, np.argmax(summing != 0, axis=1))
            columns_, k, u, w, summing = columns_[keep], k[keep], u[keep], w[keep], summing[keep]
            parts.append(part)
            columns.append(columns_ + offset)
            monomials.append((k * size + u) * size + w)
            summings.append(summing)
            offset += part.num_stored
        plan = (
            tuple(parts[:bare_count]),
            tuple(parts[bare_count:]),
            np.concatenate(columns),
            np.concatenate(monomials),
            np.vstack(summings),
        )
        self._single_plans[(bare, payload, selection)] = plan
        return plan

    def torque_batch(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """τ for N samples: q, v, a (N, n) → (N, n) (a single sample counts as one row)."""
        return self.torque(*(np.atleast_2d(np.asarray(x, dtype=float)) for x in (q, v, a)))

    def _payload_terms(self) -> PayloadTerms:
        payload = self.table.payload
        if payload is None:
            raise ConfigError("table", "payload", "none", "this table holds no payload terms (build it with them)")
        return payload

    def _payload_parameters(self, q: np.ndarray, pi_B: np.ndarray) -> np.ndarray:
        """The table-frame parameters of a part declared as ``pi_B`` (hand body frame) at joint positions q, for
        the numpy readers (the compiled kernel is given :meth:`_declared_turning` and turns it itself); the
        fixed hand-to-joint transform and the turning polynomial (:meth:`PayloadFrame.turning`) are computed
        once per declared part."""
        turning = self._declared_turning(pi_B)
        joint = self.table.payload.frame.joint
        if joint < 0:
            return turning[1:]
        s, c = math.sin(q[joint]), math.cos(q[joint])
        return (np.array((1.0, s, c, s * s, s * c, c * c)) @ turning)[1:]

    def _declared_turning(self, pi_B: np.ndarray) -> np.ndarray:
        """For the declared part ``pi_B``, made once per part: with a payload joint, the (6, 11) T' whose
        [1, s, c, s², s·c, c²] @ T' is the kernel's parameters [1, π] at the joint's angle (column 0 the
        constant 1, the rest :meth:`PayloadFrame.turning`); without one, [1, π_M] itself."""
        key = pi_B.tobytes()
        if self._declared[0] != key:
            frame = self._payload_terms().frame
            pi_M = frame.in_joint_frame(pi_B)
            if frame.joint < 0:
                made = np.concatenate(((1.0,), pi_M))
            else:
                made = np.zeros((6, 1 + NUM_PARAMETERS))
                made[0, 0] = 1.0
                made[:, 1:] = frame.turning(pi_M)
            self._declared = (key, made)
        return self._declared[1]

    def _payload_torque_plans(self) -> list[tuple[np.ndarray, ...]]:
        if self._payload_plans is None:
            self._payload_plans = [part.payload_torque_plan(self._layout) for part in self._payload_terms().tables]
        return self._payload_plans

    def _payload_stored(self, q: np.ndarray) -> list[np.ndarray]:
        """Per payload table, its stored values at q; counts the query."""
        stored, clamped = self._stored_at(q, self._payload_terms().tables)
        self.queries += 1
        self.clamped += clamped
        return stored

    def payload_slots(self, q: np.ndarray, pi_B: np.ndarray) -> np.ndarray:
        """(num_slots,) the G, J, C slots (the bare arm's layout) a part of inertial parameters ``pi_B`` (in the
        hand body's frame, :mod:`~csm_pipeline.robots.inertial_parameters`) adds at one joint vector q."""
        q = np.asarray(q, dtype=float)
        pi = self._payload_parameters(q, pi_B)
        n, p = self.table.n, self._layout.num_pairs
        flat = np.empty(NUM_PARAMETERS * self.table.num_slots)
        for part, stored in zip(self.table.payload.tables, self._payload_stored(q), strict=True):
            index, sign = part._gather
            flat[part.slot_start : part.slot_stop] = stored[index] * sign
        g_end, j_end = NUM_PARAMETERS * n, NUM_PARAMETERS * (n + p)
        return np.concatenate(
            [
                pi @ flat[:g_end].reshape(NUM_PARAMETERS, n),
                pi @ flat[g_end:j_end].reshape(NUM_PARAMETERS, p),
                pi @ flat[j_end:].reshape(NUM_PARAMETERS, n * p),
            ]
        )

    def payload_gravity_and_diagonal(self, q: np.ndarray, pi_B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """G (n,) and the diagonal of J (n,) the part adds at one joint vector q (the Stanford scheme's terms),
        over those payload terms alone."""
        self._payload_terms()
        return self._gravity_and_diagonal(np.asarray(q, dtype=float), pi_B, bare=False)[:2]

    def payload_coefficients(self, q: np.ndarray, pi_B: np.ndarray) -> Coefficients:
        """G, J, C the part adds at one joint vector q."""
        return self._unpack(self.payload_slots(q, pi_B))

    def payload_torque(self, q: np.ndarray, v: np.ndarray, a: np.ndarray, pi_B: np.ndarray) -> np.ndarray:
        """τ_p = G_p + J_p a + [vᵀ C_p,i v] the part adds at one sample, term by term over the live payload
        coefficients: (stored[columns] · π[k] · z[u] · z[w]) @ summing (see
        :meth:`CoefficientTable.payload_torque_plan`)."""
        self._payload_terms()
        return self._torque_single(np.asarray(q, dtype=float), *_vectors(v, a), pi_B, bare=False)[0]

    def _unpack(self, slots: np.ndarray) -> Coefficients:
        n, p = self.table.n, self._layout.num_pairs
        pair_of = self._layout.pair_of
        C_upper = slots[..., n + p :].reshape(*slots.shape[:-1], n, p)
        return Coefficients(G=slots[..., :n], J=slots[..., n : n + p][..., pair_of], C=C_upper[..., pair_of])

    def inverse_dynamics(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Alias of :meth:`torque`, the ``inverse_dynamics(q, v, a) -> tau`` callable timing code takes."""
        return self.torque(q, v, a)
