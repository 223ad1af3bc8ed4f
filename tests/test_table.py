"""The configuration-space table against Drake's exact inverse dynamics and its own claims."""

from __future__ import annotations

import mmap

import numpy as np
import pytest

from csm_pipeline.robots import ExactInverseDynamics, load_robot, shipped_robot_names
from csm_pipeline.table import TableRequest, build_table, detect_dependence
from csm_pipeline.table import build as build_module
from csm_pipeline.table.accounting import accounting, accuracy, paper_ops_per_eval, random_states
from csm_pipeline.table.coefficients import SlotLayout, gravity_term, velocity_coefficients_upper
from csm_pipeline.table.payload import PayloadEvaluator, payload_frame

ROBOTS = shipped_robot_names()


@pytest.fixture(scope="module", params=ROBOTS)
def robot(request):
    return load_robot(request.param)


@pytest.fixture(scope="module")
def stanford():
    return load_robot("stanford_arm")


@pytest.fixture(scope="module")
def coarse_table(robot):
    return build_table(robot, TableRequest(levels=3), jobs=1)


def _node_states(robot, table, rng, count):
    """Random states whose table joints sit on grid nodes; the other joints anywhere within limits."""
    spec = robot.spec
    q, v, a = random_states(robot, count, seed=int(rng.integers(1 << 31)))
    for part in table.tables:
        nodes = part.grid.node_positions()
        picks = nodes[rng.integers(0, nodes.shape[0], size=count)]
        q[:, list(part.grid.joints)] = picks
    # a table dimension that is shared keeps the node of the last table: all tables share node values
    # on common joints only if their grids agree there, which they do (same limits, same levels).
    assert np.all(q >= spec.position_lower - 1e-12) and np.all(q <= spec.position_upper + 1e-12)
    return q, v, a


@pytest.mark.parametrize("mode", ["nearest", "multilinear"])
def test_nodes_equal_exact_inverse_dynamics(robot, coarse_table, mode, rng):
    q, v, a = _node_states(robot, coarse_table, rng, 40)
    exact = ExactInverseDynamics(robot.plant).batch(q, v, a)
    lookup = coarse_table.lookup(mode)
    batch = lookup.torque_batch(q, v, a)
    single = np.array([lookup.torque(*state) for state in zip(q, v, a, strict=True)])
    scale = np.linalg.norm(exact, axis=1)
    assert np.all(np.linalg.norm(batch - exact, axis=1) <= 1e-9 * scale)
    assert np.all(np.linalg.norm(single - exact, axis=1) <= 1e-9 * scale)
    assert lookup.clamped == 0


def test_coefficients_are_symmetric_and_match_drake_terms(robot, coarse_table, rng):
    q, v, _ = _node_states(robot, coarse_table, rng, 10)
    plant = robot.plant
    context = plant.CreateDefaultContext()
    coefficients = coarse_table.lookup("nearest").coefficients(q)
    for k in range(q.shape[0]):
        plant.SetPositions(context, q[k])
        plant.SetVelocities(context, v[k])
        J, C = coefficients.J[k], coefficients.C[k]
        np.testing.assert_allclose(J, J.T, rtol=0, atol=0)
        np.testing.assert_allclose(C, np.swapaxes(C, 1, 2), rtol=0, atol=0)
        M = plant.CalcMassMatrix(context)
        assert np.max(np.abs(J - M)) <= 1e-10 * np.max(np.abs(M))
        G = gravity_term(plant, context)
        assert np.max(np.abs(coefficients.G[k] - G)) <= 1e-10 * max(np.max(np.abs(G)), 1.0)
        bias = plant.CalcBiasTerm(context)
        quadratic = np.einsum("ijk,j,k->i", C, v[k], v[k])
        assert np.max(np.abs(quadratic - bias)) <= 1e-9 * max(np.max(np.abs(bias)), 1.0)


def test_stanford_arm_table_is_the_papers_four_dimensional_table(stanford):
    dependence = detect_dependence(stanford)
    names = stanford.spec.joint_names
    assert [names[j] for j in dependence.inertia_joints] == ["joint2", "joint3", "joint4", "joint5"]
    assert set(dependence.gravity_joints) <= set(dependence.inertia_joints)
    assert 0 not in dependence.gravity_joints and 5 not in dependence.gravity_joints


@pytest.mark.parametrize("seed", [11, 12])
def test_detected_independence_matches_perturbation(robot, seed):
    """Moving a dropped joint leaves G, J and the bias term unchanged to 1e-10; moving a kept one does not."""
    dependence = detect_dependence(robot)
    spec = robot.spec
    plant = robot.plant
    context = plant.CreateDefaultContext()
    q_all, v_all, _ = random_states(robot, 8, seed)
    moved = np.random.default_rng(seed + 1000).uniform(spec.position_lower, spec.position_upper, size=q_all.shape)

    def terms(q, v):
        plant.SetPositions(context, q)
        plant.SetVelocities(context, v)
        return gravity_term(plant, context), np.concatenate(
            [plant.CalcMassMatrix(context).ravel(), plant.CalcBiasTerm(context)]
        )

    for joint in range(spec.num_joints):
        g_change = jc_change = 0.0
        for q, v, q_new in zip(q_all, v_all, moved, strict=True):
            g0, jc0 = terms(q, v)
            q2 = q.copy()
            q2[joint] = q_new[joint]
            g1, jc1 = terms(q2, v)
            g_change = max(g_change, np.max(np.abs(g1 - g0)) / max(np.max(np.abs(g0)), 1e-300))
            jc_change = max(jc_change, np.max(np.abs(jc1 - jc0)) / max(np.max(np.abs(jc0)), 1e-300))
        assert (g_change > 1e-10) == (joint in dependence.gravity_joints), (joint, g_change)
        assert (jc_change > 1e-10) == (joint in dependence.inertia_joints), (joint, jc_change)


def test_error_falls_as_levels_grow_and_multilinear_beats_nearest(stanford):
    errors = {}
    for levels in (3, 5, 9):
        table = build_table(stanford, TableRequest(levels=levels), jobs=1)
        errors[levels] = accuracy(table, stanford, samples=150, seed=3)
    for mode in ("nearest", "multilinear"):
        assert errors[3][mode]["rel_rms"] > errors[5][mode]["rel_rms"] > errors[9][mode]["rel_rms"]
    for levels in errors:
        assert errors[levels]["multilinear"]["rel_rms"] < errors[levels]["nearest"]["rel_rms"]


def test_out_of_range_queries_clamp_and_are_counted(stanford):
    table = build_table(stanford, TableRequest(levels=3), jobs=1)
    lookup = table.lookup("multilinear")
    spec = stanford.spec
    inside = np.asarray(spec.home_q)
    outside = inside.copy()
    outside[2] = spec.position_upper[2] + 0.2  # the boom beyond its stroke
    boundary = inside.copy()
    boundary[2] = spec.position_upper[2]
    v = np.full(spec.num_joints, 0.3)
    a = np.full(spec.num_joints, 0.5)
    np.testing.assert_array_equal(lookup.torque(outside, v, a), lookup.torque(boundary, v, a))
    assert (lookup.queries, lookup.clamped) == (2, 1)
    lookup.torque_batch(np.array([outside, inside, outside]), np.array([v] * 3), np.array([a] * 3))
    assert (lookup.queries, lookup.clamped) == (5, 3)


@pytest.mark.parametrize("threshold", [0.01, 0.1, 1.0])
def test_pruning_drops_only_small_contributions(stanford, threshold):
    full = build_table(stanford, TableRequest(levels=3), jobs=1)
    pruned = build_table(stanford, TableRequest(levels=3, prune_threshold=threshold), jobs=1)
    report = accounting(pruned)
    assert report["pruned"] > 0
    assert report["pruned_max_contribution"] < threshold
    assert (
        report["coefficients_per_cell"]["after_pruning"]
        == report["coefficients_per_cell"]["after_duplicates"] - report["pruned"]
    )
    # Within the limits, the torque changes by at most the sum of the dropped contributions.
    q, v, a = random_states(stanford, 100, seed=5)
    difference = np.abs(pruned.lookup().torque_batch(q, v, a) - full.lookup().torque_batch(q, v, a))
    assert np.max(difference) <= report["pruned"] * threshold


def test_accounting_counts(robot, coarse_table):
    report = accounting(coarse_table)
    n = robot.spec.num_joints
    stages = report["coefficients_per_cell"]
    assert stages["nominal"] == n + n**2 + n**3
    assert stages["after_symmetry"] == n + n * (n + 1) // 2 * (n + 1)
    assert stages["after_symmetry"] >= stages["after_zeros"] >= stages["after_duplicates"] >= stages["after_pruning"]
    assert report["words"] == sum(t["cells"] * t["stored_coefficients"] for t in report["tables"])
    assert report["bytes"] == 8 * report["words"]
    assert 0 < report["ops_per_eval"] <= paper_ops_per_eval(n)
    assert report["paper_formula_coefficients"] == pytest.approx(n**3 / 4 + 5 * n**2 / 4 + 1.5 * n)


@pytest.mark.parametrize("dtype, bound", [("float32", 1e-6), ("float16", 5e-3)])
def test_narrow_storage_adds_bounded_error(stanford, dtype, bound):
    wide = build_table(stanford, TableRequest(levels=3), jobs=1)
    narrow = build_table(stanford, TableRequest(levels=3, dtype=dtype), jobs=1)
    assert all(part.values.dtype == np.dtype(dtype) for part in narrow.tables)
    q, v, a = random_states(stanford, 100, seed=8)
    reference = wide.lookup().torque_batch(q, v, a)
    error = np.abs(narrow.lookup().torque_batch(q, v, a) - reference)
    assert 0 < np.max(error) <= bound * np.max(np.abs(reference))


def test_forked_build_workers_write_into_the_shared_slot_buffer():
    buffer = build_module._slot_buffer(5, 2)
    assert isinstance(build_module._mapping_of(buffer[1:3]), mmap.mmap)
    assert not isinstance(build_module._mapping_of(np.empty((5, 2))[1:3]), mmap.mmap)


@pytest.mark.parametrize("start_method", sorted({build_module.START_METHOD, "spawn"}))
def test_parallel_build_equals_serial_build(stanford, start_method, monkeypatch):
    """Forked workers write their rows into the shared slot buffer, spawned ones send them back."""
    serial = build_table(stanford, TableRequest(levels=4), jobs=1)
    monkeypatch.setattr(build_module, "START_METHOD", start_method)
    parallel = build_table(stanford, TableRequest(levels=4), jobs=2)
    for a, b in zip(serial.tables + serial.payload.tables, parallel.tables + parallel.payload.tables, strict=True):
        np.testing.assert_array_equal(a.values, b.values)


def test_polarising_only_the_live_pairs_gives_the_full_polarisation(robot, rng):
    """Pairs whose C_i[j, k] vanish everywhere cost no bias evaluation and change nothing; an off-diagonal
    pair left out is returned as zero and leaves the others as they were."""
    plant = robot.plant
    context = plant.CreateDefaultContext()
    layout = SlotLayout(robot.spec.num_joints)
    q, _, _ = random_states(robot, 8, seed=int(rng.integers(1 << 31)))
    full = []
    for qi in q:
        plant.SetPositions(context, qi)
        full.append(velocity_coefficients_upper(plant, context, layout))
    full = np.array(full)
    scale = np.max(np.abs(full))
    live = np.max(np.abs(full), axis=(0, 1)) > 1e-9 * scale
    assert not np.all(live)  # both arms have a pair that vanishes identically (below)
    rows, cols = layout.pairs
    dropped = np.flatnonzero(live & (rows != cols))[0]
    for qi, reference in zip(q, full, strict=True):
        plant.SetPositions(context, qi)
        np.testing.assert_allclose(
            velocity_coefficients_upper(plant, context, layout, live), reference, rtol=0, atol=1e-12 * scale
        )
        narrowed = live.copy()
        narrowed[dropped] = False
        partial = velocity_coefficients_upper(plant, context, layout, narrowed)
        assert np.all(partial[:, dropped] == 0.0)
        np.testing.assert_allclose(
            np.delete(partial, dropped, axis=1), np.delete(reference, dropped, axis=1), rtol=0, atol=1e-12 * scale
        )
        assert np.all(plant.GetVelocities(context) == 0.0)


def test_vanishing_pairs_found_on_the_probes_are_the_arms_structural_zeros(stanford):
    """The Stanford arm's prismatic boom (joint3) carries no velocity product with itself or the wrist (nor
    does a part held in the hand), and its axially symmetric hand none of joint6's speed squared (a part can):
    exactly those pairs are left out."""
    layout = SlotLayout(stanford.spec.num_joints)
    n, p = layout.n, layout.num_pairs
    evaluator = PayloadEvaluator(stanford, payload_frame(stanford))
    plant = stanford.plant
    context = plant.CreateDefaultContext()
    arm, part = [], []
    for qi in random_states(stanford, 64, seed=5)[0]:
        plant.SetPositions(context, qi)
        arm.append(velocity_coefficients_upper(plant, context, layout).ravel())
        part.append(evaluator.blocks(qi)[2].ravel())
    rows, cols = layout.pairs

    def dead(probes, first):
        live = build_module._live_pairs(probes, first, first + probes.shape[1], first, p)
        return {(int(j), int(k)) for j, k in zip(rows[~live], cols[~live], strict=True)}

    assert dead(np.array(arm), n + p) == {(2, 2), (2, 3), (2, 4), (2, 5), (5, 5)}
    assert dead(np.array(part), 10 * (n + p)) == {(2, 2), (2, 3), (2, 4), (2, 5)}
    assert build_module._live_pairs(np.array(arm)[:, :n], 0, n, n + p, p) is None  # a gravity table has no C


def test_a_build_that_skips_the_vanishing_pairs_equals_one_that_polarises_all(robot, monkeypatch):
    """The bare arm's tables and the payload terms' alike."""
    lean = build_table(robot, TableRequest(levels=4), jobs=1)
    monkeypatch.setattr(build_module, "_live_pairs", lambda *args: None)
    full = build_table(robot, TableRequest(levels=4), jobs=1)
    assert lean.payload is not None and lean.payload.tables
    for a, b in zip(lean.tables + lean.payload.tables, full.tables + full.payload.tables, strict=True):
        np.testing.assert_array_equal(a.reduction.stored_slots, b.reduction.stored_slots)
        np.testing.assert_array_equal(a.reduction.slot_source, b.reduction.slot_source)
        np.testing.assert_array_equal(a.reduction.slot_sign, b.reduction.slot_sign)
        np.testing.assert_allclose(a.values, b.values, rtol=0, atol=1e-13 * np.max(np.abs(b.values)))


@pytest.mark.parametrize("n", [1, 3, 6])
def test_torque_terms_reproduce_the_equation_of_motion(n, rng):
    """Summing the layout's terms over a random symmetric G, J, C_i gives G + J a + [vᵀ C_i v]."""
    layout = SlotLayout(n)
    G = rng.normal(size=n)
    J = rng.normal(size=(n, n))
    J = J + J.T
    C = rng.normal(size=(n, n, n))
    C = C + np.swapaxes(C, 1, 2)
    rows, cols = layout.pairs
    slots = np.concatenate([G, J[rows, cols], C[:, rows, cols].ravel()])
    v, a = rng.normal(size=n), rng.normal(size=n)
    z = layout.augmented_state(v, a)
    slot, row, u, w, factor = layout.torque_terms
    tau = np.zeros(n)
    np.add.at(tau, row, slots[slot] * z[u] * z[w] * factor)
    np.testing.assert_allclose(tau, G + J @ a + np.einsum("ijk,j,k->i", C, v, v), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("levels", [3, 4, 5])
def test_slots_stored_as_zero_or_duplicate_hold_off_the_grid(robot, levels, rng):
    """What a table does not store (zeros) or stores once (duplicates) must hold between the nodes too."""
    table = build_table(robot, TableRequest(levels=levels), jobs=1)
    q, v, _ = random_states(robot, 60, seed=int(rng.integers(1 << 31)))
    plant = robot.plant
    context = plant.CreateDefaultContext()
    layout = table.layout
    for part in table.tables:
        for qi in q:
            plant.SetPositions(context, qi)
            exact = np.concatenate([gravity_term(plant, context), plant.CalcMassMatrix(context)[layout.pairs]])
            exact = np.concatenate([exact, velocity_coefficients_upper(plant, context, layout).ravel()])
            local = exact[part.slot_start : part.slot_stop]
            reduction = part.reduction
            scale = max(np.max(np.abs(local)), 1e-12)
            zeros = reduction.slot_source < 0
            assert np.max(np.abs(local[zeros]), initial=0.0) <= 1e-8 * scale
            stored = reduction.stored_slots
            for slot in np.flatnonzero(~zeros):
                representative = stored[reduction.slot_source[slot]]
                assert local[slot] == pytest.approx(reduction.slot_sign[slot] * local[representative], abs=1e-8 * scale)


def test_reduction_counts_do_not_depend_on_the_levels(robot):
    counts = {
        levels: accounting(build_table(robot, TableRequest(levels=levels), jobs=1))["coefficients_per_cell"]
        for levels in (3, 4, 5)
    }
    assert counts[3] == counts[4] == counts[5], counts


@pytest.mark.parametrize("mode", ["nearest", "multilinear"])
def test_single_sample_path_equals_the_vectorised_path_off_the_grid(robot, coarse_table, mode, rng):
    """The control loop's single-sample path (the compiled kernel's stencil and fused pass over the terms) and
    the batched one (the kernel over rows) against G + J a + [vᵀ C_i v] assembled from the coefficients the
    numpy path unpacks (which shares no term plan with the kernel), off the grid and clamped."""
    q, v, a = random_states(robot, 30, seed=int(rng.integers(1 << 31)))
    q[:5] += 0.5 * (robot.spec.position_upper - robot.spec.position_lower)  # some outside: clamped
    batch_lookup, single, control = (coarse_table.lookup(mode) for _ in range(3))
    coefficients = batch_lookup.coefficients(q)
    expected = (
        coefficients.G + np.einsum("nij,nj->ni", coefficients.J, a) + np.einsum("nijk,nj,nk->ni", coefficients.C, v, v)
    )
    np.testing.assert_allclose(
        batch_lookup.torque_batch(q, v, a), expected, rtol=1e-12, atol=1e-12 * np.max(np.abs(expected))
    )
    cell_grid = max(coarse_table.tables, key=lambda part: part.grid.ndim).grid
    cells, outside = cell_grid.nearest(q)
    for k in range(q.shape[0]):
        np.testing.assert_allclose(
            single.torque(q[k], v[k], a[k]), expected[k], rtol=1e-12, atol=1e-12 * np.max(np.abs(expected[k]))
        )
        gravity, diagonal = single.gravity_and_diagonal(q[k].copy())  # equal values share the stencil
        np.testing.assert_allclose(gravity, coefficients.G[k], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(diagonal, np.diagonal(coefficients.J[k]), rtol=1e-12, atol=1e-15)
        assert single.locate(q[k]) == (int(cells[k]), bool(outside[k]))
        # the controllers' calls: the same values, and the cell the kernel read is the one locate gives
        tau, *located = control.control_torque(q[k], v[k], a[k], None)
        np.testing.assert_array_equal(tau, control.torque(q[k], v[k], a[k]))
        gravity_c, diagonal_c, *located_gd = control.control_gravity_and_diagonal(q[k], None)
        np.testing.assert_array_equal(np.stack([gravity_c, diagonal_c]), np.stack([gravity, diagonal]))
        assert located == located_gd == [int(cells[k]), bool(outside[k])]
    # both counted a torque and a coefficient query per sample
    assert (single.queries, single.clamped) == (batch_lookup.queries, batch_lookup.clamped)
    assert single.clamped > 0


def test_single_sample_stencil_is_the_batched_stencil(stanford, rng):
    table = build_table(stanford, TableRequest(levels=5), jobs=1)
    grid = table.tables[0].grid
    q, _, _ = random_states(stanford, 50, seed=int(rng.integers(1 << 31)))
    nodes, weights, outside = grid.corners(q)
    nearest, _ = grid.nearest(q)
    for k in range(q.shape[0]):
        corner_nodes, corner_weights, clamped, cell = grid.stencil_single(q[k].tolist(), "multilinear")
        np.testing.assert_array_equal(corner_nodes, nodes[k])
        np.testing.assert_allclose(corner_weights, weights[k], rtol=0, atol=1e-15)
        assert clamped == outside[k] and cell == nearest[k]
        assert grid.stencil_single(q[k].tolist(), "nearest") == (nearest[k], None, outside[k], nearest[k])


def _unaligned(values: np.ndarray) -> np.ndarray:
    """The same float64 values in a buffer one byte off alignment, as an array rebuilt from a network frame
    (a table scattered to Dask workers) can be."""
    raw = np.empty(values.nbytes + 1, dtype=np.uint8)
    copy = np.frombuffer(raw.data[1:], dtype=np.float64).reshape(values.shape)
    copy[...] = values
    return copy


@pytest.mark.parametrize("mode", ["nearest", "multilinear"])
def test_a_table_whose_values_arrive_unaligned_is_evaluated_from_an_aligned_copy(stanford, mode, rng):
    from dataclasses import replace

    table = build_table(stanford, TableRequest(levels=3), jobs=1)
    moved = replace(table, tables=tuple(replace(part, values=_unaligned(part.values)) for part in table.tables))
    assert not any(part.values.flags.aligned for part in moved.tables)
    assert all(part._values64.flags.aligned for part in moved.tables)
    q, v, a = random_states(stanford, 5, seed=int(rng.integers(1 << 31)))
    single, expected = moved.lookup(mode), table.lookup(mode)
    for k in range(q.shape[0]):
        np.testing.assert_array_equal(single.torque(q[k], v[k], a[k]), expected.torque(q[k], v[k], a[k]))


def test_a_pickled_table_carries_values_not_its_working_arrays(stanford):
    """A table sent to a worker leaves its working arrays behind: the receiver rebuilds them from the values
    it got (aligned there), rather than using a copy that may have arrived unaligned."""
    import pickle

    table = build_table(stanford, TableRequest(levels=3), jobs=1)
    lookup = table.lookup("multilinear")
    q = 0.5 * (stanford.spec.position_lower + stanford.spec.position_upper)
    before = lookup.torque(q, np.zeros(q.size), np.zeros(q.size))
    assert all("_values64" in vars(part) for part in table.tables)  # the evaluation made them here
    sent = pickle.loads(pickle.dumps(table))
    assert not any({"_values64", "_gather"} & set(vars(part)) for part in sent.tables)
    np.testing.assert_array_equal(sent.lookup("multilinear").torque(q, np.zeros(q.size), np.zeros(q.size)), before)


def test_the_compiled_kernel_refuses_vectors_of_the_wrong_size_or_type(coarse_table, robot):
    from csm_pipeline.table import _kernel

    lookup = coarse_table.lookup("multilinear")
    q, v, a = random_states(robot, 4, seed=3)
    plan, _ = lookup._kernel_plan(True, False)
    good = (q[0], v[0], a[0], np.ones(1), np.empty(6))
    for position, bad, name in (
        (1, v[0][:3], "v"),
        (0, q[0].astype(np.float32), "q"),
        (4, np.empty(5), "out"),
        (4, np.empty(6)[::-1], None),
        (3, np.ones(2), "p"),
    ):  # None: not contiguous
        arguments = list(good)
        arguments[position] = bad
        with pytest.raises((ValueError, BufferError), match=name and f"^{name} must be"):
            _kernel.torque(plan, *arguments)
    with pytest.raises(ValueError, match="one sample"):
        _kernel.torque(plan, q[:2].ravel(), v[:2].ravel(), a[:2].ravel(), np.ones(1), np.empty(12))
    if coarse_table.payload is not None and coarse_table.payload.frame.joint >= 0:
        # a part turned by the payload joint is given as its 6 × 11 turning matrix, not as [1, π]
        turning, _ = lookup._kernel_plan(True, True)
        with pytest.raises(ValueError, match="^p must be a contiguous float64 array of 66 values"):
            _kernel.torque(turning, q[0], v[0], a[0], np.ones(11), np.empty(6))
    with pytest.raises(ValueError, match="turning joint 6"):
        _kernel.make(6, 1, [], ([], [], [], [], [], []), -1, 1, 6)
    # batches of any leading shape: the rows of the flat batch
    shaped = lookup.torque(q.reshape(2, 2, 6), v.reshape(2, 2, 6), a.reshape(2, 2, 6))
    np.testing.assert_array_equal(shaped.reshape(4, 6), lookup.torque_batch(q, v, a))
