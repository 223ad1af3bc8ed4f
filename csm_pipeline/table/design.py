"""The default table's design under a cell budget: which joints are its dimensions, at how many levels.

The coefficients depend on the joints :func:`~.dependence.detect_dependence` finds. A model identified from
measurements depends on every joint a little (the Stanford arm's identified hand, its centre of mass off the roll
axis, adds θ6 with a 3 % change of the inertia terms), and at a fixed number of cells each extra dimension costs
all the others resolution: 9 levels over five joints instead of 16 over four. :func:`design_table` therefore
weighs each candidate — the joints found, and those with their one or two weakest dropped — by the error it would
make: per seeded configuration within the limits, the multilinear lookup of G and M on the candidate's grid
(the dropped joints, like every joint no table depends on, held at home while the nodes are computed) against
Drake's exact values, relative to their largest magnitude. The candidate with the smallest largest error wins;
a tie keeps more dimensions. On the Stanford arm it is the dependence itself (its weakest joint changes the
inertia terms by 20 %); the UR5 holds its last wrist joint at home (5 % of the inertia terms, none of the payload's,
its ±2π joints 90° apart at 9 levels over five), which keeps 16 levels over the other four.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from csm_pipeline.errors import ConfigError
from csm_pipeline.robots import Robot
from csm_pipeline.robots.inertial_parameters import NUM_PARAMETERS
from csm_pipeline.table.build import MAX_LEVELS, MIN_LEVELS, TableRequest
from csm_pipeline.table.coefficients import SlotLayout, gravity_term
from csm_pipeline.table.dependence import detect_dependence
from csm_pipeline.table.grid import Grid
from csm_pipeline.table.payload import PayloadEvaluator, detect_payload_dependence, payload_frame

# The default table's size: the most levels per dimension that keep it within this many cells, over the dimensions
# design_table chooses (16 levels over 4 joints on both shipped arms).
DEFAULT_CELL_BUDGET = 65536
DESIGN_SAMPLES = 64  # seeded configurations per candidate: 2^d + 1 evaluations each
MAX_HELD = 2  # at most this many of the weakest joints are tried without their dimension


@dataclass(frozen=True)
class TableDesign:
    """The chosen grid: ``levels`` per dimension over ``dimensions`` (joint names), ``held_joints`` the joints the
    coefficients depend on that the table holds at home; ``estimated_error`` its largest relative lookup error
    over the samples and groups (:func:`coefficient_groups`), and ``candidates`` every candidate's (dimensions,
    levels, error)."""

    levels: int
    dimensions: tuple[str, ...]
    held_joints: tuple[str, ...]
    estimated_error: float
    candidates: tuple[tuple[tuple[str, ...], int, float], ...]


def budget_levels(dims: int, cell_budget: int) -> int:
    """The most levels per dimension with ``levels ** dims`` within ``cell_budget``."""
    return min(MAX_LEVELS, max(MIN_LEVELS, int(math.floor(cell_budget ** (1.0 / max(dims, 1)) + 1e-9))))


_designs: dict[tuple, TableDesign] = {}  # by the model's content digest: a run asks before and after its claim


def design_table(robot: Robot, cell_budget: int, *, samples: int = DESIGN_SAMPLES, seed: int = 0) -> TableDesign:
    """The candidate grid with the smallest lookup error within ``cell_budget`` cells (module docstring)."""
    key = (robot.spec.content_sha256, cell_budget, samples, seed)
    if key not in _designs:
        _designs[key] = _design(robot, cell_budget, samples, seed)
    return _designs[key]


def _design(robot: Robot, cell_budget: int, samples: int, seed: int) -> TableDesign:
    spec = robot.spec
    groups = coefficient_groups(robot)
    change = np.max([group.change for group in groups], axis=0)
    found = sorted({j for group in groups for j in group.joints})
    weakest = sorted(found, key=lambda j: change[j])
    q = design_samples(robot, samples, seed)
    candidates = []
    for held in range(min(MAX_HELD, max(len(found) - 1, 0)) + 1):
        joints = tuple(j for j in found if j not in weakest[:held])
        levels = budget_levels(len(joints), cell_budget)
        errors = lookup_errors(robot, groups, set(weakest[:held]), levels, q)
        candidates.append((joints, levels, max(errors.values())))
    joints, levels, error = min(candidates, key=lambda c: (c[2], -len(c[0])))
    names = spec.joint_names
    return TableDesign(
        levels=levels,
        dimensions=tuple(names[j] for j in joints),
        held_joints=tuple(names[j] for j in found if j not in joints),
        estimated_error=error,
        candidates=tuple((tuple(names[j] for j in c), m, e) for c, m, e in candidates),
    )


@dataclass(frozen=True)
class CoefficientGroup:
    """One family of coefficients a table holds: its name, its exact values at q (Drake), the joints it depends
    on and each joint's relative change of it (:func:`~.dependence.detect_group_dependence`)."""

    name: str
    evaluate: Callable[[np.ndarray], np.ndarray]
    joints: tuple[int, ...]
    change: np.ndarray


def coefficient_groups(robot: Robot) -> list[CoefficientGroup]:
    """The bare arm's G and M and, where the robot has a payload frame, the payload's G and J per inertial
    parameter (each table group's lookup is the same multilinear weighting of its nodes)."""
    plant = robot.plant
    context = plant.CreateDefaultContext()

    def arm_gravity(q: np.ndarray) -> np.ndarray:
        plant.SetPositions(context, q)
        return gravity_term(plant, context)

    def arm_inertia(q: np.ndarray) -> np.ndarray:
        plant.SetPositions(context, q)
        return plant.CalcMassMatrix(context)

    arm = detect_dependence(robot)
    groups = [
        CoefficientGroup("G", arm_gravity, arm.gravity_joints, np.asarray(arm.gravity_change)),
        CoefficientGroup("M", arm_inertia, arm.inertia_joints, np.asarray(arm.inertia_change)),
    ]
    frame = payload_frame(robot)
    if frame is not None:
        evaluator = PayloadEvaluator(robot, frame)
        payload = detect_payload_dependence(robot, frame)
        gravity_slots = NUM_PARAMETERS * robot.spec.num_joints  # the payload's G comes first and needs no bias
        no_pairs = np.zeros(SlotLayout(robot.spec.num_joints).num_pairs, dtype=bool)  # J alone: C is not wanted
        groups += [
            CoefficientGroup(
                "payload G",
                lambda q: evaluator.slots(q, 0, gravity_slots),
                payload.gravity_joints,
                np.asarray(payload.gravity_change),
            ),
            CoefficientGroup(
                "payload J",
                lambda q: evaluator.blocks(q, no_pairs)[1],
                payload.inertia_joints,
                np.asarray(payload.inertia_change),
            ),
        ]
    return groups


def design_samples(robot: Robot, samples: int = DESIGN_SAMPLES, seed: int = 0) -> np.ndarray:
    """The seeded configurations (samples, n), uniform within the joint limits, that the design is judged on."""
    spec = robot.spec
    return np.random.default_rng(seed).uniform(
        spec.position_lower, spec.position_upper, size=(samples, spec.num_joints)
    )


def lookup_errors(
    robot: Robot, groups: list[CoefficientGroup], held: set[int], levels: int, q: np.ndarray
) -> dict[str, float]:
    """Per group, the largest error over the samples ``q`` of its multilinear lookup on a table of ``levels``
    over its joints less ``held``, relative to its largest exact magnitude over them."""
    return {
        group.name: _lookup_error(robot, tuple(j for j in group.joints if j not in held), levels, q, group.evaluate)
        for group in groups
    }


def _lookup_error(robot: Robot, joints: tuple[int, ...], levels: int, q: np.ndarray, evaluate) -> float:
    """The largest error over the samples ``q``, relative to the largest exact magnitude, of ``evaluate``'s values
    looked up multilinearly on the grid of ``joints`` at ``levels`` (every other joint held at home while the
    nodes are computed)."""
    spec = robot.spec
    grid = Grid(
        joints=joints,
        lower=tuple(float(spec.position_lower[j]) for j in joints),
        upper=tuple(float(spec.position_upper[j]) for j in joints),
        levels=(levels,) * len(joints),
    )
    nodes = grid.node_positions()
    home = np.asarray(spec.home_q, dtype=float)
    exact = [np.asarray(evaluate(row)) for row in q]
    scale = max(float(np.max(np.abs(values))) for values in exact) or 1.0
    worst = 0.0
    for row, values in zip(q, exact, strict=True):
        index, weights, _ = grid.corners(row)
        looked_up = np.zeros_like(values)
        for node, weight in zip(np.atleast_1d(index), np.atleast_1d(weights), strict=True):
            at = home.copy()
            at[list(joints)] = nodes[node]
            looked_up += weight * np.asarray(evaluate(at))
        worst = max(worst, float(np.max(np.abs(looked_up - values))) / scale)
    return worst


def checked_cell_budget(cells: int | None, source: str, levels_given: bool) -> int:
    """The design's cell budget ``--table-cells`` ``cells`` (None: :data:`DEFAULT_CELL_BUDGET`), refused below 2
    cells and beside ``--levels``, which sets the table itself."""
    if cells is None:
        return DEFAULT_CELL_BUDGET
    if isinstance(cells, bool) or not isinstance(cells, int) or cells < 2:
        raise ConfigError(source, "--table-cells", cells, "must be an integer >= 2")
    if levels_given:
        raise ConfigError(
            source, "--table-cells", cells, "is the default table's budget, which --levels replaces: give one of them"
        )
    return cells


def designed_request(robot: Robot, cell_budget: int = DEFAULT_CELL_BUDGET, **fields) -> TableRequest:
    """The default table of ``robot``: :func:`design_table`'s levels and held joints within ``cell_budget`` cells;
    ``fields``: the request's other fields (dtype, prune threshold, payload)."""
    design = design_table(robot, cell_budget)
    return TableRequest(levels=design.levels, held_joints=design.held_joints, **fields)
