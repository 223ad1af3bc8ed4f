"""Timed plans of the shipped tasks: limits at every control sample, speed scaling, torque bound, payload.

Plans are cached per (task, speed) for the module. Limits and torques are re-checked here independently of
``Plan.verify``: the plan is sampled over its whole span at 1 kHz and the torques of every move (gross and
fine) are recomputed with a Drake plant built here (with the part welded on while it is held).
"""

from __future__ import annotations

import dataclasses
import math
from itertools import pairwise
from pathlib import Path

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable, MultibodyForces, RotationalInertia, SpatialInertia

from csm_pipeline.errors import DiscontinuityError, LimitViolationError, PlanningError
from csm_pipeline.planning import Event, FineSegment, GrossSegment, plan_task
from csm_pipeline.robots import add_robot_model, load_robot
from csm_pipeline.robots.loader import apply_drive_armature
from csm_pipeline.tasks import GraspStep, JointTarget, MoveStep, PoseTarget, ReleaseStep, load_task

TASKS = ("assembly_task", "ur5_assembly_task")
SPEEDS = (0.25, 0.5, 1.0, 2.0, 4.0)
RATE_HZ = 1000.0
REL_TOL = 1e-6


@pytest.fixture(scope="module")
def plans():
    cache = {}

    def get(task: str, speed: float):
        if (task, speed) not in cache:
            cache[task, speed] = plan_task(task, speed)
        return cache[task, speed]

    return get


class IndependentDynamics:
    """τ = M q̈ + C q̇ − τ_g on a plant built here: the bare robot, or with the task's part welded on."""

    def __init__(self, task_name: str, with_part: bool):
        task = load_task(task_name)
        robot = load_robot(task.robot)
        self.plant = MultibodyPlant(0.0)
        self.instance = add_robot_model(self.plant, robot.description)
        frame = self.plant.GetFrameByName(task.tool.frame or robot.spec.tool_frame, self.instance)
        if with_part:
            part = task.part
            body = self.plant.AddRigidBody(
                "test_part",
                self.plant.AddModelInstance("test_part"),
                SpatialInertia.MakeFromCentralInertia(part.mass_kg, np.zeros(3), RotationalInertia(*part.inertia_kgm2)),
            )
            self.plant.WeldFrames(frame, body.body_frame(), RigidTransform(np.add(task.tool.p_FT, part.p_TP)))
        self.plant.Finalize()
        apply_drive_armature(self.plant, self.instance, robot.description)  # a URDF without rotors gets the drives'

        self.context = self.plant.CreateDefaultContext()

    def segment_torques(self, segment) -> np.ndarray:
        """τ at the segment's control samples (1 kHz and its end), one row per sample."""
        t = segment.sample_times(RATE_HZ)
        return np.array([self(*x) for x in zip(segment.q(t), segment.qd(t), segment.qdd(t), strict=True)])

    def __call__(self, q, v, a):
        self.plant.SetPositions(self.context, self.instance, q)
        self.plant.SetVelocities(self.context, self.instance, v)
        gravity = self.plant.CalcGravityGeneralizedForces(self.context)
        return self.plant.CalcInverseDynamics(self.context, a, MultibodyForces(self.plant)) - gravity


@pytest.mark.parametrize("speed", SPEEDS)
@pytest.mark.parametrize("task", TASKS)
def test_every_control_sample_within_limits(plans, task, speed):
    plan = plans(task, speed)
    lim = plan.limits
    t = np.arange(0.0, plan.motion_time_s, 1.0 / RATE_HZ)
    q, qd, qdd = plan.sample(t)
    span = lim.position_upper - lim.position_lower
    assert np.all(q >= lim.position_lower - REL_TOL * span) and np.all(q <= lim.position_upper + REL_TOL * span)
    assert np.max(np.abs(qd) / lim.velocity) <= 1 + REL_TOL
    assert np.max(np.abs(qdd) / lim.acceleration) <= 1 + REL_TOL
    models = {held: IndependentDynamics(task, held) for held in (False, True)}
    for segment in plan.segments:
        tau = models[segment.holding_part].segment_torques(segment)
        assert np.max(np.abs(tau) / lim.effort) <= 1 + REL_TOL, (segment.kind, segment.step_index)


@pytest.mark.parametrize("task", TASKS)
def test_limits_scale_with_speed_and_torque_never_does(plans, task):
    spec = load_robot(load_task(task).robot).spec
    for speed in SPEEDS:
        lim = plans(task, speed).limits
        np.testing.assert_allclose(lim.velocity, spec.velocity_limits * speed)
        np.testing.assert_allclose(lim.acceleration, spec.acceleration_limits * speed**2)
        np.testing.assert_allclose(lim.jerk, spec.jerk_limits * speed**3)
        np.testing.assert_allclose(lim.effort, spec.effort_limits * 0.8)


@pytest.mark.parametrize("task", TASKS)
def test_segments_contiguous_and_continuous(plans, task):
    plan = plans(task, 2.0)
    items = plan.items
    assert items[0].t_start_s == 0.0
    for before, after in pairwise(items):
        assert after.t_start_s == pytest.approx(before.t_end_s, abs=1e-12)
    for item in items:
        if isinstance(item, Event):
            continue
        for t in (item.t_start_s, item.t_end_s):
            np.testing.assert_allclose(item.qd(t)[0], 0.0, atol=1e-9)
        # Just inside the segment and just outside it (the neighbour, or the hold), q agrees.
        q_in, _, _ = plan.sample(np.array([item.t_end_s - 1e-7]))
        q_out, qd_out, _ = plan.sample(np.array([item.t_end_s + 1e-7]))
        np.testing.assert_allclose(q_in, q_out, atol=1e-6)
        assert np.abs(qd_out).max() < 1e-3


@pytest.mark.parametrize("task", TASKS)
def test_durations_non_increasing_with_speed_and_never_below_the_torque_bound(plans, task):
    runs = [plans(task, s) for s in SPEEDS]
    for k in range(len(runs[0].segments)):
        durations = [run.segments[k].duration_s for run in runs]
        assert all(b <= a * (1 + 1e-9) for a, b in pairwise(durations)), durations
        bounds = [run.segments[k].bound_duration_s for run in runs]
        assert max(bounds) - min(bounds) < 1e-9 * max(bounds), "the torque bound does not depend on speed"
        assert all(d >= b for d, b in zip(durations, bounds, strict=True)), (durations, bounds)
    motion = [run.motion_time_s for run in runs]
    assert all(b < a for a, b in pairwise(motion)), motion


@pytest.mark.parametrize("task", TASKS)
def test_durations_scale_as_one_over_speed_while_torque_does_not_bind(plans, task):
    slow, fast = plans(task, 0.25), plans(task, 0.5)
    for a, b, peaks in zip(slow.segments, fast.segments, fast.verify(), strict=True):
        if isinstance(b, GrossSegment):
            assert peaks.torque[0] < 0.98, "precondition: the torque constraint is slack at this speed"
        assert a.duration_s / b.duration_s == pytest.approx(2.0, rel=0.01), a.step_index


@pytest.mark.parametrize("task", TASKS)
def test_fine_moves_scale_exactly_as_one_over_speed_below_the_torque_limit(plans, task):
    """Up to speed 2 no fine move of the shipped tasks is torque-limited: the kinematic profile, exactly."""
    runs = {speed: plans(task, speed) for speed in (0.25, 0.5, 1.0, 2.0)}
    for k, segment in enumerate(runs[1.0].segments):
        if not isinstance(segment, FineSegment):
            continue
        for speed, run in runs.items():
            assert not run.segments[k].trajectory.torque_limited, (speed, segment.step_index)
            assert run.segments[k].duration_s * speed == pytest.approx(segment.duration_s, rel=1e-9)


REGRESSION_TASK = str(Path(__file__).parent / "data" / "regression_assembly_task.yaml")  # fine moves uncapped


def test_high_speed_fine_moves_are_torque_limited(plans):
    """At speed 4 the regression cycle's fine moves (no tool speed cap) would need about 2.2 times the torque budget
    on joint2 if timed by the joint limits alone (1/4 of their speed-1 durations); the torque bound slows them
    to within 6 % of their torque-limited duration, with the peak torque (recomputed here) close to the budget."""
    fast, slow = plans(REGRESSION_TASK, 4.0), plans(REGRESSION_TASK, 1.0)
    models = {held: IndependentDynamics(REGRESSION_TASK, held) for held in (False, True)}
    fine = [(a, b) for a, b in zip(fast.segments, slow.segments, strict=True) if isinstance(a, FineSegment)]
    assert len(fine) == 4
    for segment, at_speed_1 in fine:
        assert segment.trajectory.torque_limited
        assert segment.duration_s > 1.3 * at_speed_1.duration_s / 4.0, segment.step_index
        assert segment.bound_duration_s <= segment.duration_s <= 1.06 * segment.bound_duration_s
        ratio = np.abs(models[segment.holding_part].segment_torques(segment)) / fast.limits.effort
        assert 0.95 <= ratio.max() <= 1 + REL_TOL, (segment.step_index, ratio.max())
        assert fast.joint_names[np.unravel_index(np.argmax(ratio), ratio.shape)[1]] == "joint2"


@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("speed", (0.5, 1.0, 2.0))
def test_capped_fine_moves_keep_the_tool_within_their_speed_limit_and_reach_it(plans, task, speed):
    """A fine move's ``speed_limit_mm_s`` × the fine speed factor bounds the tool point's speed along the line
    (finite differences of its position at the 1 kHz samples) and, on a line long enough, is reached."""
    plan = plans(task, speed)
    robot = load_robot(load_task(task).robot)
    steps = load_task(task).steps
    kinematics = IndependentDynamics(task, with_part=False)
    plant, context = kinematics.plant, kinematics.context
    frame = plant.GetFrameByName(load_task(task).tool.frame or robot.spec.tool_frame, kinematics.instance)
    p_FT = np.asarray(load_task(task).tool.p_FT)
    capped = [seg for seg in plan.segments if isinstance(seg, FineSegment) and steps[seg.step_index].speed_limit_mm_s]
    assert capped
    for segment in capped:
        cap = steps[segment.step_index].speed_limit_mm_s * speed
        t = segment.sample_times(RATE_HZ)
        points = []
        for q in segment.q(t):
            plant.SetPositions(context, kinematics.instance, q)
            points.append(plant.CalcPointsPositions(context, frame, p_FT, plant.world_frame())[:, 0])
        speeds = 1e3 * np.linalg.norm(np.diff(points, axis=0), axis=1) / np.diff(t)
        assert speeds.max() <= cap * (1 + 1e-3), (segment.step_index, speeds.max(), cap)
        assert speeds.max() >= 0.9 * cap * 0.99, (segment.step_index, speeds.max(), cap)


def test_a_fine_move_that_cannot_hold_still_within_the_torque_limit_names_its_step():
    """At 10 % of the actuators' effort, gravity alone on the approach line exceeds the budget."""
    task = load_task("assembly_task")
    pre_grasp = plan_task(task, 1.0).segments[0].target.q
    weak = dataclasses.replace(
        task,
        start=JointTarget(q=tuple(pre_grasp)),
        steps=(task.steps[1],),
        limits=dataclasses.replace(task.limits, effort_fraction=0.1),
    )
    with pytest.raises(PlanningError) as info:
        plan_task(weak, 1.0)
    assert info.value.step_index == 0
    assert "holding the arm still" in info.value.reason and "joint2" in info.value.reason


def test_high_speed_gross_moves_reach_the_torque_limited_bound(plans):
    plan = plans("assembly_task", 4.0)
    for segment, peaks in zip(plan.segments, plan.verify(), strict=True):
        if isinstance(segment, GrossSegment):
            assert peaks.torque[0] == pytest.approx(0.99, abs=0.01), "the torque constraint binds"
            assert segment.duration_s <= 1.02 * segment.bound_duration_s
    slow = plans("assembly_task", 0.5)
    assert all(s.duration_s > 2 * s.bound_duration_s for s in slow.segments if isinstance(s, GrossSegment))


def test_planning_is_deterministic(plans):
    again = plan_task("assembly_task", 2.0)
    first = plans("assembly_task", 2.0)
    assert [s.duration_s for s in again.segments] == [s.duration_s for s in first.segments]
    for a, b in zip(again.segments, first.segments, strict=True):
        np.testing.assert_array_equal(a.target.q, b.target.q)


def test_verify_raises_with_the_offending_data(plans):
    plan = plans("ur5_assembly_task", 1.0)
    segment = plan.segments[0]
    tighter = dataclasses.replace(segment.limits, velocity=segment.limits.velocity * 0.5)
    broken = dataclasses.replace(plan, segments=(dataclasses.replace(segment, limits=tighter), *plan.segments[1:]))
    with pytest.raises(LimitViolationError) as info:
        broken.verify()
    error = info.value
    assert error.step_index == segment.step_index and error.quantity == "velocity"
    assert error.joint in plan.joint_names and abs(error.value) > error.limit
    assert segment.t_start_s <= error.time_s <= segment.t_end_s
    assert error.limit == pytest.approx(tighter.velocity[plan.joint_names.index(error.joint)])

    shifted = dataclasses.replace(plan.segments[1], t_start_s=plan.segments[1].t_start_s + 0.01)
    gap = dataclasses.replace(plan, segments=(plan.segments[0], shifted, *plan.segments[2:]))
    with pytest.raises(DiscontinuityError):
        gap.verify()


@pytest.mark.parametrize("kind", (GrossSegment, FineSegment))
def test_torque_limit_is_checked_by_verify(plans, kind):
    plan = plans("assembly_task", 4.0)
    segment = next(s for s in plan.segments if isinstance(s, kind))
    weaker = dataclasses.replace(segment.limits, effort=segment.limits.effort * 0.9)
    broken = dataclasses.replace(
        plan, segments=tuple(dataclasses.replace(s, limits=weaker) if s is segment else s for s in plan.segments)
    )
    with pytest.raises(LimitViolationError) as info:
        broken.verify()
    assert info.value.quantity == "torque"


@pytest.mark.parametrize("task", TASKS)
def test_events_and_payload_follow_the_task(plans, task):
    plan = plans(task, 1.0)
    steps = load_task(task).steps
    kinds = {e.step_index: e.kind for e in plan.events}
    expected = {i: type(s).__name__.removesuffix("Step").lower() for i, s in enumerate(steps)}
    assert kinds == {i: kind for i, kind in expected.items() if not isinstance(steps[i], MoveStep)}
    holding = False
    for i, step in enumerate(steps):
        holding = isinstance(step, GraspStep) or (holding and not isinstance(step, ReleaseStep))
        if isinstance(step, MoveStep):
            segment = next(s for s in plan.segments if s.step_index == i)
            assert segment.holding_part == holding
            assert segment.kind == step.kind and segment.method == {"gross": "toppra", "fine": "ruckig"}[step.kind]
    dwell = next(e for e in plan.events if e.kind == "dwell")
    q, qd, _ = plan.sample(np.linspace(dwell.t_start_s, dwell.t_end_s, 7))
    np.testing.assert_allclose(q, np.tile(dwell.q, (7, 1)))
    assert np.all(qd == 0.0)


def test_held_part_adds_its_weight_to_the_torque_model(plans):
    """Statically, the held model minus the bare one is J_v(P_cm)ᵀ (m g_up): the part's weight on the joints."""
    plan = plans("assembly_task", 1.0)
    task = load_task("assembly_task")
    held = next(s for s in plan.segments if s.holding_part)
    free = next(s for s in plan.segments if not s.holding_part)
    robot = load_robot("stanford_arm")
    context = robot.plant.CreateDefaultContext()
    zero = np.zeros(6)
    for q in (held.target.q, np.array(robot.spec.home_q)):
        robot.plant.SetPositions(context, q)
        J = robot.plant.CalcJacobianTranslationalVelocity(
            context,
            JacobianWrtVariable.kV,
            robot.tool_frame,
            np.add(task.tool.p_FT, task.part.p_TP),
            robot.plant.world_frame(),
            robot.plant.world_frame(),
        )
        expected = J.T @ np.array([0.0, 0.0, task.part.mass_kg * 9.81])
        np.testing.assert_allclose(
            held.inverse_dynamics(q, zero, zero) - free.inverse_dynamics(q, zero, zero), expected, atol=1e-9
        )


def test_a_custom_inverse_dynamics_model_is_used_for_the_torque_constraint(plans):
    default = plans("ur5_assembly_task", 4.0)
    robot = load_robot("ur5")
    context = robot.plant.CreateDefaultContext()

    def twice_as_heavy(q, v, a):
        robot.plant.SetPositions(context, q)
        robot.plant.SetVelocities(context, v)
        tau = robot.plant.CalcInverseDynamics(context, a, MultibodyForces(robot.plant))
        return 2.0 * (tau - robot.plant.CalcGravityGeneralizedForces(context))

    heavy = plan_task("ur5_assembly_task", 4.0, inverse_dynamics=twice_as_heavy)
    for a, b in zip(default.segments, heavy.segments, strict=True):
        if isinstance(a, GrossSegment):
            assert b.bound_duration_s == pytest.approx(a.bound_duration_s * math.sqrt(2.0), rel=0.03)
        else:
            # Gravity (not doubled in time) is a larger share of a fine move's torque: more than √2 slower.
            assert b.bound_duration_s > a.bound_duration_s * math.sqrt(2.0)
        assert b.duration_s > a.duration_s


@pytest.mark.parametrize("speed", (1.0, 4.0))
@pytest.mark.parametrize("task", TASKS)
def test_fine_moves_follow_their_line_within_0_1_mm(plans, task, speed):
    plan = plans(task, speed)
    robot = load_robot(plan.robot)
    spec = load_task(task)
    frame = robot.plant.GetFrameByName(spec.tool.frame or robot.spec.tool_frame, robot.model_instance)
    context = robot.plant.CreateDefaultContext()

    def tool_point(q):
        robot.plant.SetPositions(context, q)
        world = robot.plant.world_frame()
        return robot.plant.CalcPointsPositions(context, frame, np.array(spec.tool.p_FT), world)[:, 0]

    fine = [s for s in plan.segments if isinstance(s, FineSegment)]
    assert len(fine) == sum(1 for s in spec.steps if isinstance(s, MoveStep) and s.kind == "fine") == 6
    for segment in fine:
        t = segment.sample_times(RATE_HZ)
        points = np.array([tool_point(q) for q in segment.q(t)])
        start, end = points[0], points[-1]
        axis = (end - start) / np.linalg.norm(end - start)
        off_line = np.linalg.norm((points - start) - np.outer((points - start) @ axis, axis), axis=1)
        assert off_line.max() < 1e-4, (segment.step_index, off_line.max())
        along = (points - start) @ axis
        assert np.all(np.diff(along) >= -1e-9), "the tool point moves monotonically along the line"
        assert 0.015 - 1e-9 <= np.linalg.norm(end - start) <= 0.065 + 1e-9  # the shipped fine moves: 15-65 mm
        target = spec.steps[segment.step_index].target
        assert np.linalg.norm(end - np.array(target.p_WT)) < 1e-6
        assert segment.line_deviation_mm < 0.1


@pytest.mark.parametrize("task", TASKS)
def test_pose_targets_and_via_points_are_reached(plans, task):
    plan = plans(task, 1.0)
    spec = load_task(task)
    robot = load_robot(plan.robot)
    context = robot.plant.CreateDefaultContext()
    frame = robot.plant.GetFrameByName(spec.tool.frame or robot.spec.tool_frame, robot.model_instance)

    def pose(q):
        robot.plant.SetPositions(context, q)
        return robot.plant.CalcRelativeTransform(context, robot.plant.world_frame(), frame) @ RigidTransform(
            np.array(spec.tool.p_FT)
        )

    for segment in plan.segments:
        step = spec.steps[segment.step_index]
        if isinstance(step.target, PoseTarget):
            X = pose(segment.q(segment.t_end_s)[0])
            assert np.linalg.norm(X.translation() - step.target.p_WT) < step.tolerance_mm * 1e-3
            assert np.linalg.norm(X.translation() - step.target.p_WT) < 1e-6
        if isinstance(segment, GrossSegment):
            path = segment.trajectory.path  # the spline through the waypoints, at its breakpoints
            for via, q_via in zip(step.via, path(path.breaks)[1:-1], strict=True):
                assert np.linalg.norm(pose(q_via).translation() - via.p_WT) < 1e-6
    np.testing.assert_allclose(plan.segments[-1].target.q, robot.spec.home_q, atol=1e-12)


@pytest.mark.parametrize(
    "length_m, limits", [(0.04, (0.2, 2.0, 40.0)), (0.003, (0.5, 1.0, 5.0)), (0.1, (0.05, 3.0, 100.0))]
)
def test_jerk_profile_reproduces_ruckig(length_m, limits):
    """The copied-out profile equals Ruckig's own evaluation (at_time) across the move."""
    from ruckig import InputParameter, Ruckig, Trajectory

    from csm_pipeline.planning.fine import JerkProfile

    request = InputParameter(1)
    request.current_position, request.current_velocity, request.current_acceleration = [0.0], [0.0], [0.0]
    request.target_position, request.target_velocity, request.target_acceleration = [length_m], [0.0], [0.0]
    request.max_velocity, request.max_acceleration, request.max_jerk = [limits[0]], [limits[1]], [limits[2]]
    trajectory = Trajectory(1)
    Ruckig(1).calculate(request, trajectory)
    profile = JerkProfile.from_ruckig(trajectory)
    times = np.linspace(0.0, trajectory.duration, 257)
    expected = np.array([[x[0] for x in trajectory.at_time(float(t))] for t in times])
    np.testing.assert_allclose(np.column_stack(profile.at(times)), expected, rtol=1e-12, atol=1e-12)
    assert profile.peak_speed() == pytest.approx(np.max(np.abs(expected[:, 1])), rel=1e-6)
    del trajectory


@pytest.mark.parametrize("gross, fine", [(1.0, 2.0), (2.0, 0.5)])
def test_gross_and_fine_moves_take_their_own_speed_factors(plans, gross, fine):
    """Each kind of move is timed as in a plan at its own speed factor; the other kind does not change it."""
    split = plan_task("assembly_task", gross, fine_speed=fine)
    assert split.speed == gross and split.fine_speed == fine
    by_kind = {"gross": plans("assembly_task", gross), "fine": plans("assembly_task", fine)}
    for segment in split.segments:
        reference = next(s for s in by_kind[segment.kind].segments if s.step_index == segment.step_index)
        assert segment.duration_s == pytest.approx(reference.duration_s, rel=1e-9), segment.name
        assert segment.limits.speed == (gross if segment.kind == "gross" else fine)
    summary = split.to_dict(rate_hz=10.0)
    assert summary["gross_speed"] == gross and summary["fine_speed"] == fine
