"""Which joints the coefficients depend on, found numerically — never assumed per robot.

For seeded random configurations within the limits, each joint in turn is moved to another random value
and G, J and the bias term at a random velocity are recomputed. A joint is a table dimension of a group
(gravity ``G``; inertia and velocity terms ``J, C``) when moving it changes that group by more than
``rel_tol`` of the group's magnitude. θ1 drops out of every group when its axis is parallel to gravity;
θn drops out when the hand is axially symmetric about its joint axis (its mass properties then do not
change when it turns). The payload terms (:mod:`.payload`) are checked the same way.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from csm_pipeline.robots import Robot
from csm_pipeline.table.coefficients import gravity_term

DEFAULT_SAMPLES = 12
DEFAULT_REL_TOL = 1e-9


@dataclass(frozen=True)
class Dependence:
    """Joint indices each group depends on, and the largest relative change moving each joint caused."""

    gravity_joints: tuple[int, ...]
    inertia_joints: tuple[int, ...]
    gravity_change: tuple[float, ...]
    inertia_change: tuple[float, ...]
    rel_tol: float


def detect_dependence(
    robot: Robot, *, samples: int = DEFAULT_SAMPLES, rel_tol: float = DEFAULT_REL_TOL, seed: int = 0
) -> Dependence:
    """The bare arm's dependence: G, and J with the bias term at a random velocity."""
    plant = robot.plant
    context = plant.CreateDefaultContext()

    def evaluate(q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        plant.SetPositions(context, q)
        plant.SetVelocities(context, v)
        inertia = np.concatenate([plant.CalcMassMatrix(context).ravel(), plant.CalcBiasTerm(context)])
        return gravity_term(plant, context), inertia

    return detect_group_dependence(robot, evaluate, samples=samples, rel_tol=rel_tol, seed=seed)


def detect_group_dependence(
    robot: Robot,
    evaluate: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]],
    *,
    samples: int = DEFAULT_SAMPLES,
    rel_tol: float = DEFAULT_REL_TOL,
    seed: int = 0,
) -> Dependence:
    """The dependence of the two groups ``evaluate(q, v) -> (gravity values, inertia/velocity values)``
    returns, found by moving each joint in turn at seeded random states."""
    spec = robot.spec
    rng = np.random.default_rng(seed)
    n = spec.num_joints
    lower, upper = spec.position_lower, spec.position_upper
    base_q = rng.uniform(lower, upper, size=(samples, n))
    base_v = rng.uniform(-1.0, 1.0, size=(samples, n)) * spec.velocity_limits
    moved = rng.uniform(lower, upper, size=(samples, n))
    reference = [evaluate(q, v) for q, v in zip(base_q, base_v, strict=True)]
    g_scale = max(np.max(np.abs(g)) for g, _ in reference) or 1.0
    jc_scale = max(np.max(np.abs(jc)) for _, jc in reference) or 1.0
    g_change = np.zeros(n)
    jc_change = np.zeros(n)
    for joint in range(n):
        for s in range(samples):
            q = base_q[s].copy()
            q[joint] = moved[s, joint]
            g, jc = evaluate(q, base_v[s])
            g_change[joint] = max(g_change[joint], np.max(np.abs(g - reference[s][0])) / g_scale)
            jc_change[joint] = max(jc_change[joint], np.max(np.abs(jc - reference[s][1])) / jc_scale)
    return Dependence(
        gravity_joints=tuple(int(j) for j in np.flatnonzero(g_change > rel_tol)),
        inertia_joints=tuple(int(j) for j in np.flatnonzero(jc_change > rel_tol)),
        gravity_change=tuple(float(c) for c in g_change),
        inertia_change=tuple(float(c) for c in jc_change),
        rel_tol=rel_tol,
    )
