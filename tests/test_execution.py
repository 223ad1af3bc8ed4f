"""The closed loop: controller systems against exact references, then whole runs of the assembly task."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
import yaml
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from csm_pipeline.execution import _servo
from csm_pipeline.execution.control_laws import (
    ComputedTorque,
    ConfigurationSpaceMethod,
    IndependentJointPD,
    StanfordScheme,
)
from csm_pipeline.execution.controller_system import TorqueController, telemetry_layout
from csm_pipeline.execution.max_servo import nominal_inertia
from csm_pipeline.execution.servo import PAPER_BANDWIDTH, ServoGains, max_stable_bandwidth, sampled_loop_radius
from csm_pipeline.planning.dynamics import held_part_inverse_dynamics
from csm_pipeline.robots import ExactInverseDynamics, add_robot_model, load_robot
from csm_pipeline.study.requests import DRIVE_AWARE, RunRequest
from csm_pipeline.study.run import run_experiment
from csm_pipeline.table import TableRequest, build_table
from csm_pipeline.tasks import load_task
from csm_pipeline.world.payload import Payload

PERIOD_S = 1e-3
REGRESSION_TASK = str(Path(__file__).parent / "data" / "regression_assembly_task.yaml")


@pytest.fixture(scope="module")
def robot():
    return load_robot("stanford_arm")


@pytest.fixture(scope="module")
def table(robot):
    return build_table(robot, TableRequest(levels=4), jobs=1)


@pytest.fixture(scope="module")
def gains(robot):
    return ServoGains.from_rule(20.0, 1.0, nominal_inertia(robot), robot.spec.effort_limits)


def _tick(controller, x, desired):
    """One controller update from fixed inputs: (applied torque, telemetry)."""
    context = controller.CreateDefaultContext()
    controller.get_estimated_state_input_port().FixValue(context, x)
    controller.get_desired_input_port().FixValue(context, desired)
    values = controller.EvalUniquePeriodicDiscreteUpdate(context)
    return values.get_vector(0).get_value().copy(), values.get_vector(1).get_value().copy()


def _node_state(robot, table, rng):
    part = table.tables[-1]
    q = rng.uniform(robot.spec.position_lower, robot.spec.position_upper)
    nodes = part.grid.node_positions()
    q[list(part.grid.joints)] = nodes[rng.integers(nodes.shape[0])]
    v = rng.uniform(-0.5, 0.5, size=q.shape) * robot.spec.velocity_limits
    a = rng.uniform(-0.5, 0.5, size=q.shape) * robot.spec.acceleration_limits
    return q, v, a


@pytest.mark.parametrize("mode", ["nearest", "multilinear"])
@pytest.mark.parametrize("seed", range(4))
def test_csm_output_at_a_node_with_zero_error_is_exact_inverse_dynamics(robot, table, gains, mode, seed):
    q, v, a = _node_state(robot, table, np.random.default_rng(seed))
    big = np.full(robot.spec.num_joints, 1e6)  # no saturation: compare the model term itself
    controller = TorqueController(ConfigurationSpaceMethod(table, mode), gains, big, PERIOD_S)
    applied, telemetry = _tick(controller, np.r_[q, v], np.r_[q, v, a])
    exact = ExactInverseDynamics(robot.plant)(q, v, a)
    assert np.linalg.norm(applied - exact) <= 1e-9 * np.linalg.norm(exact)
    layout = telemetry_layout(robot.spec.num_joints)
    np.testing.assert_array_equal(telemetry[layout["tau_model"]], applied)
    assert telemetry[layout["cell"]][0] >= 0


def test_computed_torque_output_is_exact_inverse_dynamics_off_the_grid(robot, gains):
    rng = np.random.default_rng(7)
    q = rng.uniform(robot.spec.position_lower, robot.spec.position_upper)
    v, a = rng.normal(size=6), rng.normal(size=6)
    controller = TorqueController(
        ComputedTorque(robot.plant, robot.tool_frame.body().name()), gains, np.full(6, 1e6), PERIOD_S
    )
    applied, _ = _tick(controller, np.r_[q, v], np.r_[q, v, a])
    np.testing.assert_allclose(applied, ExactInverseDynamics(robot.plant)(q, v, a), rtol=1e-12, atol=1e-9)


def test_pd_is_the_shared_servo_and_saturates_at_the_effort_limit(robot, gains):
    q = np.asarray(robot.spec.home_q)
    error = np.array([0.01, -0.02, 0.003, 0.05, -0.04, 0.02])
    rate = np.array([0.1, 0.0, -0.05, 0.2, 0.0, -0.1])
    controller = TorqueController(IndependentJointPD(6), gains, robot.spec.effort_limits, PERIOD_S)
    applied, telemetry = _tick(controller, np.r_[q, np.zeros(6)], np.r_[q + error, rate, np.zeros(6)])
    integral = error * PERIOD_S  # one tick of the integrator
    expected = gains.kp * error + gains.kd * rate + gains.ki * integral
    np.testing.assert_allclose(applied, expected, rtol=1e-12)
    huge, telemetry = _tick(controller, np.r_[q, np.zeros(6)], np.r_[q + 10.0, np.zeros(12)])
    layout = telemetry_layout(6)
    np.testing.assert_allclose(huge, robot.spec.effort_limits)
    assert np.all(telemetry[layout["tau_commanded"]] > robot.spec.effort_limits)


@pytest.mark.parametrize("ticks", [1, 7, 400])
def test_the_servo_integral_accumulates_tick_by_tick_and_is_clamped(robot, gains, ticks):
    """Under a constant error the controller's ∫e grows by T e a tick (each tick's update starts from the last
    one's telemetry) until K_i ∫e reaches the anti-windup clamp, half the effort limit; the applied torque is
    K_p e + K_i ∫e."""
    q = np.asarray(robot.spec.home_q, dtype=float)
    error = np.array([0.5, -0.8, 0.02, 0.4, -0.6, 0.3])
    builder = DiagramBuilder()
    controller = builder.AddSystem(TorqueController(IndependentJointPD(6), gains, robot.spec.effort_limits, PERIOD_S))
    for port, value in (
        (controller.get_estimated_state_input_port(), np.r_[q, np.zeros(6)]),
        (controller.get_desired_input_port(), np.r_[q + error, np.zeros(12)]),
        (controller.get_payload_input_port(), np.zeros(10)),
    ):
        builder.Connect(builder.AddSystem(ConstantVectorSource(value)).get_output_port(), port)
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(ticks * PERIOD_S)  # the updates at ticks 0 .. ticks - 1
    telemetry = controller.get_telemetry_output_port().Eval(controller.GetMyContextFromRoot(simulator.get_context()))
    layout = telemetry_layout(6)
    bound = gains.integral_limit / gains.ki
    expected_integral = np.minimum(ticks * PERIOD_S * np.abs(error), bound) * np.sign(error)
    np.testing.assert_allclose(telemetry[layout["integral"]], expected_integral, rtol=1e-12)
    commanded = gains.kp * error + gains.ki * expected_integral
    np.testing.assert_allclose(telemetry[layout["tau_commanded"]], commanded, rtol=1e-12)
    np.testing.assert_allclose(
        telemetry[layout["tau"]], np.clip(commanded, -robot.spec.effort_limits, robot.spec.effort_limits), rtol=1e-12
    )
    assert telemetry[layout["t"]][0] == pytest.approx((ticks - 1) * PERIOD_S, abs=1e-15)
    clamped = ticks * PERIOD_S * np.abs(error) > bound
    assert np.any(clamped) == (ticks == 400)  # the longest run reaches the clamp, the others do not
    np.testing.assert_allclose(np.abs(telemetry[layout["integral"]])[clamped], bound[clamped], rtol=1e-12)


def test_the_compiled_servo_refuses_arrays_of_the_wrong_size_or_type(gains):
    zeros = np.zeros(6)
    servo = _servo.make(
        *(
            np.ascontiguousarray(x, dtype=float)
            for x in (gains.kp, gains.kd, gains.ki, gains.kp, gains.kp, *[zeros] * 6)
        ),
        PERIOD_S,
    )
    n = 6
    good = dict(
        q=np.zeros(n),
        x=np.zeros(2 * n),
        desired=np.zeros(3 * n),
        tau_model=np.zeros(n),
        actuation=np.zeros(n),
        telemetry=np.zeros(11 * n + 3),
    )

    def tick(**change):
        values = good | change
        _servo.tick(
            servo,
            values["q"],
            values["x"],
            values["desired"],
            values["tau_model"],
            1.0,
            -1,
            False,
            0.0,
            values["actuation"],
            values["telemetry"],
        )

    tick()
    for name, wrong in (
        ("q", np.zeros(n + 1)),
        ("x", np.zeros(n)),
        ("desired", np.zeros(3 * n, dtype=np.float32)),
        ("tau_model", np.zeros(2 * n)[::2]),
        ("telemetry", np.zeros(10 * n + 3)),  # the layout before the torque offset had its slot
    ):
        with pytest.raises((ValueError, BufferError), match=f"^{name} must be" if name != "tau_model" else None):
            tick(**{name: wrong})
    with pytest.raises(ValueError, match="read-only"):
        readonly = np.zeros(n)
        readonly.flags.writeable = False
        tick(actuation=readonly)
    with pytest.raises(ValueError, match="kp: 1 to"):
        _servo.make(*(np.zeros(0) for _ in range(11)), PERIOD_S)
    with pytest.raises(ValueError, match="coulomb_speed"):  # a Coulomb term needs its smooth sign's scale
        _servo.make(
            *(
                np.ascontiguousarray(x, dtype=float)
                for x in (gains.kp, gains.kd, gains.ki, gains.kp, gains.kp, zeros, np.ones(6), *[zeros] * 4)
            ),
            PERIOD_S,
        )


def test_stanford_scheme_uses_gravity_diagonal_inertia_and_scheduled_gains(robot, table, gains):
    q, v, a = _node_state(robot, table, np.random.default_rng(3))
    error = np.full(6, 0.01)
    controller = TorqueController(
        StanfordScheme(table, "nearest", gains.nominal_inertia), gains, np.full(6, 1e6), PERIOD_S
    )
    applied, _ = _tick(controller, np.r_[q, v], np.r_[q + error, v, a])
    plant = robot.plant
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    M = plant.CalcMassMatrix(context)
    gravity = -plant.CalcGravityGeneralizedForces(context)
    schedule = np.diag(M) / gains.nominal_inertia
    servo = schedule * (gains.kp * error + gains.ki * error * PERIOD_S)
    np.testing.assert_allclose(applied, gravity + np.diag(M) * a + servo, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("ratio", [1.0, 0.4])
@pytest.mark.parametrize("damping", [0.7, 1.0])
def test_sampled_loop_radius_matches_an_independent_discretisation(ratio, damping):
    """The plant [θ, θ̇] discretised by the matrix exponential of its zero-order-hold augmented system; the
    controller's integrator and law as :class:`TorqueController` runs them (I += T e, then u)."""
    w, T = 150.0, 2e-3
    radius = sampled_loop_radius(w, damping, ratio, T)
    augmented = np.zeros((3, 3))
    augmented[0, 1] = 1.0
    augmented[1, 2] = 1.0 / ratio
    phi = scipy.linalg.expm(augmented * T)
    Ad, Bd = phi[:2, :2], phi[:2, 2]
    kp, kd, ki = w**2, 2 * damping * w, w**3 / 10

    def step(state):
        theta, rate, integral = state
        integral = integral + T * (-theta)
        u = kp * (-theta) + kd * (-rate) + ki * integral
        plant = Ad @ np.array([theta, rate]) + Bd * u
        return np.array([plant[0], plant[1], integral])

    closed = np.column_stack([step(e) for e in np.eye(3)])
    assert radius == pytest.approx(np.max(np.abs(np.linalg.eigvals(closed))), rel=1e-10)


def test_max_stable_bandwidth_is_the_stability_edge_with_margin():
    period, damping, ratio = 1e-3, 1.0, np.array([0.9, 0.5, 0.7])
    w = max_stable_bandwidth(period, damping, ratio)
    worst = 0.5 / 2.0  # smallest ratio over the 6 dB gain margin
    assert sampled_loop_radius(w * 0.999, damping, worst, period) < 1.0
    assert sampled_loop_radius(w * 1.01, damping, worst, period) >= 1.0
    assert max_stable_bandwidth(2 * period, damping, ratio) == pytest.approx(w / 2, rel=1e-3)


def test_payload_matches_the_planners_held_part_model(robot):
    """The truth plant with the part attached equals an independently built plant with the part welded."""
    task = load_task("assembly_task")
    plant = MultibodyPlant(0.0)
    instance = add_robot_model(plant, robot.description)
    plant.Finalize()
    tool = plant.GetFrameByName(task.tool.frame or robot.spec.tool_frame, instance)
    payload = Payload(plant, tool, np.asarray(task.tool.p_FT), task.part)
    context = plant.CreateDefaultContext()
    welded = held_part_inverse_dynamics(robot, tool.name(), np.asarray(task.tool.p_FT), task.part)
    truth = ExactInverseDynamics(plant)
    rng = np.random.default_rng(5)
    for _ in range(5):
        q = rng.uniform(robot.spec.position_lower, robot.spec.position_upper)
        v, a = rng.normal(size=6), rng.normal(size=6)
        bare = truth(q, v, a)
        payload.attach(truth._context)
        held = truth(q, v, a)
        payload.detach(truth._context)
        np.testing.assert_allclose(held, welded(q, v, a), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(truth(q, v, a), bare, rtol=0, atol=0)
        assert np.linalg.norm(held - bare) > 1e-3
    del context


# ---- whole runs --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def run_at_speed_2():
    """The bare arm's model terms compared alone: the ideal world (rigid, exact sensing) without model error, no
    part declared, the table read nearest (with multilinear lookup csm's torque is within 2 % of exact and its
    fine-move error, set by the unmodelled part, ties computed torque's to 0.2 %), on the regression cycle,
    whose fine moves run as fast as the joints allow (the shipped task's guarded fine moves are slow enough
    that every model term tracks them alike)."""
    return run_experiment(
        RunRequest(
            REGRESSION_TASK,
            2.0,
            world="ideal",
            model_error=0.0,
            lookup="nearest",
            payload_knowledge="none",
            bandwidth=PAPER_BANDWIDTH,
        )
    )


# The moves with and without the part meet the same friction only when the drives' friction is the datasheet's:
# a friction draw moves the bare gross moves' own floor (csm's 12.2 -> 10.8 mm at the default draw), and comparing
# the transfer with them would then measure the draw, not the part.
SAME_FRICTION = 0.0


@pytest.fixture(scope="module")
def realistic_run_at_speed_2():
    """The model terms alone at one servo (the paper's 20 rad/s) on the realistic world, no drive feedforward, the
    drives' friction the datasheet's (:data:`SAME_FRICTION`)."""
    return run_experiment(
        RunRequest(
            "assembly_task",
            2.0,
            controllers=("csm", "pd", "stanford", "computed-torque"),
            bandwidth=PAPER_BANDWIDTH,
            drive_feedforward=(),
            friction_error=SAME_FRICTION,
        )
    )


@pytest.fixture(scope="module")
def run_slow():
    return run_experiment(RunRequest("assembly_task", 0.5))


def test_slow_speed_every_controller_meets_the_tolerances(run_slow):
    """Every controller is in position by its own reading; the truth agrees for those that command their drives'
    deflection (the transmission term), while the paper's design, without it, leaves a link hanging past one."""
    for name, metrics in run_slow.result.controllers.items():
        assert metrics.success, (name, metrics.failure, [s for s in metrics.steps if s.success is False])
        beyond = [s.name for s in metrics.steps if s.tolerance_mm is not None and s.final_error_mm > s.tolerance_mm]
        if name in DRIVE_AWARE:
            assert not beyond, (name, beyond)
        elif name == "csm-1978":
            assert beyond, name


def test_fine_error_ordering_at_speed_2(run_at_speed_2):
    """The physics: exact model ≤ table model < diagonal model < no model (all at the same servo)."""
    errors = {name: m.fine_max_error_mm for name, m in run_at_speed_2.result.controllers.items()}
    assert errors["computed-torque"] <= errors["csm"] < errors["stanford"] < errors["pd"], errors


def test_on_the_realistic_world_every_model_term_still_beats_none(realistic_run_at_speed_2):
    """With flexible drives, friction, encoders, delay and 10 % model error, at the same servo: each model-based
    controller's fine-move error is under half of pd's (measured: csm 1.29 mm, pd 3.31 mm; the guarded fine
    moves are slow, so gravity and the part's weight, not the dynamics, set pd's error), and only pd misses the
    tolerances."""
    metrics = realistic_run_at_speed_2.result.controllers
    for name in ("csm", "stanford", "computed-torque"):
        assert metrics[name].fine_max_error_mm < metrics["pd"].fine_max_error_mm / 2, name
        assert metrics[name].success, (name, metrics[name].failure)
    assert not metrics["pd"].success


@pytest.fixture(scope="module")
def undeclared_realistic_run_at_speed_2():
    return run_experiment(
        RunRequest(
            "assembly_task",
            2.0,
            controllers=("csm", "computed-torque"),
            payload_knowledge="none",
            bandwidth=PAPER_BANDWIDTH,
            drive_feedforward=(),
            friction_error=SAME_FRICTION,
        )
    )


def _transfer_and_bare_moves(metrics: dict) -> tuple[float, float]:
    """The largest tracking error of the moves made holding the part, and of the gross moves without it."""
    held, bare, holding = [], [], False
    for step in metrics.steps:
        if step.kind in ("grasp", "release"):
            holding = step.kind == "grasp"
        elif step.kind in ("gross", "fine"):
            (held if holding else bare if step.kind == "gross" else []).append(step.max_error_mm)
    assert max(held) == pytest.approx(metrics.carrying_max_error_mm)
    return max(held), max(bare)


@pytest.mark.parametrize("name, factor", [("csm", 5.0), ("computed-torque", 15.0)])
def test_a_declared_part_cuts_the_carrying_error_on_the_ideal_world(name, factor):
    """Rigid world, exact link model, the paper's low-gain servo: told the part at grasp, csm (table payload terms,
    multilinear) and computed torque (the part in its model) track the moves that carry it 5× and 15× better than
    told nothing (measured: 24.2 → 4.6 mm and 20.7 → 1.1 mm at speed 2; at max the stiff servo alone holds the
    part's weight to 0.15 mm)."""
    errors = {}
    for knowledge in ("none", "declared"):
        run = run_experiment(
            RunRequest(
                "assembly_task",
                2.0,
                controllers=(name,),
                world="ideal",
                model_error=0.0,
                payload_knowledge=knowledge,
                bandwidth=PAPER_BANDWIDTH,
            )
        )
        errors[knowledge] = run.result.controllers[name].carrying_max_error_mm
    assert errors["declared"] * factor < errors["none"], errors


def test_a_declared_part_brings_the_carrying_error_down_to_the_worlds_floor(
    realistic_run_at_speed_2, undeclared_realistic_run_at_speed_2
):
    """Realistic world (friction, flexible drives, delay, 10 % link model error, none of them in the controllers;
    the paper's servo):
    told nothing, the transfer tracks about twice as badly as the gross moves without the part; told the part, it
    tracks within 25 % of them — the part's error is gone, what is left is the world's own (measured: computed
    torque 24.4 → 11.7 mm against 11.9 mm without the part)."""
    for name in ("csm", "computed-torque"):
        declared_held, declared_bare = _transfer_and_bare_moves(realistic_run_at_speed_2.result.controllers[name])
        none_held, none_bare = _transfer_and_bare_moves(undeclared_realistic_run_at_speed_2.result.controllers[name])
        assert none_held > 1.8 * none_bare, (name, none_held, none_bare)
        assert declared_held < 1.25 * declared_bare, (name, declared_held, declared_bare)


def test_metrics_are_finite_and_cycle_times_consistent_with_the_plan(run_at_speed_2):
    results = run_at_speed_2.result
    plan_motion = sum(segment.duration_s for segment in results.plan_segments)
    segments = len(results.plan_segments)
    for name, m in results.controllers.items():
        for key in (
            "cycle_time_s",
            "motion_time_s",
            "settle_time_s",
            "dwell_time_s",
            "fine_max_error_mm",
            "fine_rms_error_mm",
            "place_error_mm",
            "peak_effort_ratio",
            "saturated_fraction",
        ):
            assert math.isfinite(getattr(m, key)), (name, key)
        assert m.cycle_time_s == pytest.approx(m.motion_time_s + m.settle_time_s + m.dwell_time_s, abs=1e-9)
        assert m.fine_motion_time_s + m.gross_motion_time_s == pytest.approx(m.motion_time_s, abs=1e-9)
        share = m.composition
        assert share.fine + share.gross + share.dwell + share.settle == pytest.approx(1.0, abs=1e-9)
        assert share.fine == pytest.approx(m.fine_motion_time_s / m.cycle_time_s)
        assert share.settle == pytest.approx(m.settle_time_s / m.cycle_time_s)
        # Each move's trajectory phase is its planned duration rounded up to the control period.
        assert plan_motion - 1e-9 <= m.motion_time_s <= plan_motion + segments * 1e-3 + 1e-9
        assert m.fine_rms_error_mm <= m.fine_max_error_mm
        assert len([s for s in m.steps if s.kind in ("gross", "fine")]) == segments


def test_logs_hold_every_tick(run_at_speed_2):
    for name, log in run_at_speed_2.logs.items():
        assert np.allclose(np.diff(log.t), 1e-3), name
        assert log.t[-1] == pytest.approx(run_at_speed_2.result.controllers[name].cycle_time_s, abs=2e-3)
        assert np.all(np.abs(log.tau) <= log.effort_limits + 1e-9), name


def test_runs_are_deterministic():
    request = RunRequest("assembly_task", 2.0, controllers=("csm",), levels=4)
    first, second = run_experiment(request), run_experiment(request)
    assert first.result.controllers == second.result.controllers


def test_controllers_side_by_side_give_the_numbers_of_one_after_another():
    """``run`` simulates its controllers in worker processes forked after the plan; in this process one after
    another (jobs=1) the results and every logged tick are the same to the bit."""
    request = RunRequest("assembly_task", 2.0, controllers=("csm", "pd", "computed-torque"), levels=4, world="ideal")
    apart, together = run_experiment(request, jobs=1), run_experiment(request, jobs=2)
    assert apart.result == together.result
    assert list(together.logs) == list(request.controllers)
    for name in request.controllers:
        for field in ("t", "q", "v", "tau", "tau_model", "cell"):
            assert np.array_equal(getattr(apart.logs[name], field), getattr(together.logs[name], field)), (name, field)


def test_a_heavier_part_raises_pd_errors_and_place_error(tmp_path):
    """The controllers do not know the part. pd's errors in the moves that carry it grow with its mass, and so does
    the place error: pd holds its motors in position, so the insert settles by its reading, while the heavier part
    deflects the drives it does not model and the true place error grows past the insert's tolerance."""
    task = yaml.safe_load(open(load_task("assembly_task").source))
    steps, place = {}, {}
    for scale in (1.0, 4.0, 10.0):
        heavy = dict(
            task,
            part=dict(
                task["part"],
                mass_kg=task["part"]["mass_kg"] * scale,
                inertia_kgm2=[x * scale for x in task["part"]["inertia_kgm2"]],
            ),
        )
        path = tmp_path / f"task_x{scale:g}.yaml"
        path.write_text(yaml.safe_dump(heavy))
        metrics = run_experiment(RunRequest(str(path), 1.0, controllers=("pd",), levels=4)).result.controllers["pd"]
        steps[scale] = {step.name: step for step in metrics.steps}
        place[scale] = metrics.place_error_mm
    for name in ("lift", "insert"):
        errors = [steps[scale][name].max_error_mm for scale in (1.0, 4.0, 10.0)]
        assert errors[0] < errors[1] < errors[2], (name, errors)
    tolerance = steps[1.0]["insert"].tolerance_mm
    assert place[1.0] <= tolerance < place[10.0], place
    assert place[1.0] < place[4.0] < place[10.0], place
    assert steps[10.0]["insert"].success  # in position by what pd reads


def test_a_runaway_stops_the_run_with_a_divergence_failure(robot, gains):
    """Joint speeds past divergence_factor × the velocity limits end the run at once with a clear failure
    (here the factor is set below what the plan itself asks, so the first gross move trips it)."""
    from csm_pipeline.execution.metrics import run_metrics
    from csm_pipeline.execution.simulate import SimulationConfig, simulate
    from csm_pipeline.planning import plan_task

    task = load_task("assembly_task")
    plan = plan_task(task, 2.0)
    log = simulate(
        plan,
        robot,
        task,
        ComputedTorque(robot.plant, robot.tool_frame.body().name()),
        gains,
        SimulationConfig(divergence_factor=0.2),
    )
    metrics = run_metrics(log)
    assert not metrics.success
    assert metrics.failure.startswith("diverged at t = ") and "beyond" in metrics.failure
    assert log.t[-1] < plan.segments[0].duration_s + 0.1 + 1e-9  # stopped within one check interval
    assert np.all(np.isfinite(log.q))
    assert metrics.cycle_time_s == pytest.approx(log.t[-1])


def test_csm_1978_is_the_papers_design_beside_the_best_csm():
    """Every default run lists csm-1978 (the paper's table: M = 8, nearest, float16, θ1 and θ6 dropped) beside
    csm (multilinear on the run's table unless --lookup says otherwise)."""
    from csm_pipeline.execution.control_laws import PAPER_TABLE, PaperConfigurationSpaceMethod
    from csm_pipeline.io.table_store import load_or_build
    from csm_pipeline.study.requests import ALL_CONTROLLERS
    from csm_pipeline.study.setup import make_law

    assert RunRequest("assembly_task").controllers == ALL_CONTROLLERS
    assert ALL_CONTROLLERS.index("csm-1978") == ALL_CONTROLLERS.index("csm") + 1
    assert RunRequest("assembly_task").lookup == "multilinear"
    robot = load_robot("stanford_arm")
    paper = load_or_build(robot, PAPER_TABLE)
    law = make_law("csm-1978", robot, None, "multilinear", nominal_inertia(robot), paper)
    assert isinstance(law, PaperConfigurationSpaceMethod) and law.mode == "nearest" and law.table is paper
    assert paper.metadata.dtype == "float16" and all(set(part.grid.levels) == {8} for part in paper.tables)
    results = run_experiment(RunRequest("assembly_task", 2.0, controllers=("csm-1978",), levels=3)).result
    table = results.table_csm_1978
    assert table.table_dims == ("joint2", "joint3", "joint4", "joint5") and table.levels == 8
    assert table.coefficients_per_cell["after_pruning"] == 54 and table.words == 221184
    assert table.dtype == "float16" and table.bytes == 2 * 221184
    assert (
        results.request.lookup == "multilinear" and results.controllers["csm-1978"].table_clamped_fraction is not None
    )
