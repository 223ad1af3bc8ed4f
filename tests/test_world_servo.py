"""The servo on the realistic world: the sampled two-mass loop analysis against the simulated loop, and ``max``
as each controller's stiffest servo (its loop analysis holds, and 1.5 × its bandwidth is clearly worse)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from csm_pipeline.execution.flexible_loop import MAX_MARGIN, JointDrive, gain_margin, loop_radius
from csm_pipeline.execution.max_servo import nominal_inertia
from csm_pipeline.execution.metrics import run_metrics
from csm_pipeline.execution.servo import BandwidthChoice, ServoGains
from csm_pipeline.execution.simulate import simulate
from csm_pipeline.io.table_store import load_or_build
from csm_pipeline.planning.planner import plan_task
from csm_pipeline.robots import load_robot
from csm_pipeline.study.requests import RunRequest
from csm_pipeline.study.setup import (
    drive_feedforward,
    make_law,
    servo_settings,
    simulation_config,
    table_request,
)
from csm_pipeline.tasks import load_task
from csm_pipeline.world.task_analysis import analyse_task_world

PERIOD_S = 1e-3
ALPHA = float(np.exp(-2 * np.pi * 200.0 * PERIOD_S))  # the encoders' 200 Hz velocity filter, written out


def _simulated_growth(joint: JointDrive, bandwidth: float, nominal: float, gain: float, ticks: int = 4000) -> float:
    """Independent time-domain check: fine-step simulation (RK4 at T/50) of the continuous two-mass plant under
    the sampled controller; the ratio of the state's size over the last and the first 500 ticks."""
    kp = gain * nominal * bandwidth**2
    kd = gain * nominal * 2.0 * bandwidth
    ki = kp * bandwidth / 10.0
    wc = joint.current_corner_rad_s

    def f(x, u):
        tm, wm, q, wl, tau = x
        spring = joint.stiffness * (tm - q) + joint.damping * (wm - wl)
        return np.array(
            [
                wm,
                (tau - spring - joint.viscous_friction * wm) / joint.motor_inertia,
                wl,
                spring / joint.link_inertia,
                wc * (u - tau),
            ]
        )

    x = np.array([1e-3, 0.0, 1e-3, 0.0, 0.0])
    integral, u_applied, theta_previous, v_hat = 0.0, 0.0, x[0], 0.0
    sizes = []
    h = PERIOD_S / 50
    for _ in range(ticks):
        theta = x[0]
        v_hat = ALPHA * v_hat + (1 - ALPHA) * (theta - theta_previous) / PERIOD_S
        theta_previous = theta
        integral += PERIOD_S * (-theta)
        u_new = kp * (-theta) - kd * v_hat + ki * integral
        for _ in range(50):  # the previous tick's torque acts over this period: one period of delay
            k1 = f(x, u_applied)
            k2 = f(x + h / 2 * k1, u_applied)
            k3 = f(x + h / 2 * k2, u_applied)
            k4 = f(x + h * k3, u_applied)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        u_applied = u_new
        sizes.append(abs(x[0]) + abs(x[2]))
    return max(sizes[-500:]) / max(sizes[:500])


@pytest.mark.parametrize(
    "joint, nominal",
    [
        (JointDrive(0.953, 20.0, 8.0e4, 127.0, 5.8, 2 * np.pi * 1000), 1.68),  # Stanford waist, boom out; gains at home
        (JointDrive(0.953, 0.73, 8.0e4, 127.0, 5.8, 2 * np.pi * 1000), 1.68),  # Stanford waist, boom up
        (JointDrive(0.782, 7.1, 6.3e4, 67.0, 20.0, 2 * np.pi * 1000), 7.25),  # Stanford boom (kg, N/m)
        (JointDrive(0.07, 0.017, 4.7e3, 0.9, 1.5, 2 * np.pi * 2000), 0.087),  # UR5 wrist 3
    ],
)
def test_loop_analysis_agrees_with_a_time_domain_simulation_on_both_sides_of_the_margin(joint, nominal):
    bandwidth = 20.0
    margin = gain_margin(bandwidth, 1.0, nominal, [joint], PERIOD_S, ALPHA)
    assert 1.0 < margin < 1e4
    assert loop_radius(bandwidth, 1.0, nominal, joint, PERIOD_S, ALPHA, 0.9 * margin) < 1.0
    assert _simulated_growth(joint, bandwidth, nominal, 0.9 * margin) < 1.0
    assert _simulated_growth(joint, bandwidth, nominal, 1.1 * margin) > 1.0


@pytest.fixture(scope="module")
def speed_2():
    """The default task at speed 2 on the realistic world: request, robot, table, plan, world."""
    task = load_task("assembly_task")
    robot = load_robot(task.robot)
    request = RunRequest(task.name, 2.0).validated().for_robot(robot)
    table = load_or_build(robot, table_request(request, robot))
    plan = plan_task(task, request.speed)
    world = analyse_task_world(robot, request.world_config(robot), plan, task, request.period_s)
    return request, task, robot, table, plan, world


@pytest.mark.parametrize("name", ["pd", "stanford", "csm", "computed-torque", "csm-1978"])
def test_max_is_the_loop_analysis_edge_with_its_margin(speed_2, name):
    """At max every joint keeps exactly the stated margin; 1.5 × max leaves less than none (√2 < 1.5); csm-1978 keeps
    the paper's servo whatever is asked."""
    request, task, robot, table, plan, world = speed_2
    request = replace(request, controllers=(name,))
    servo = servo_settings(request, robot, table, nominal_inertia(robot), world, task).controllers[name]
    if name == "csm-1978":
        assert servo.bandwidth == "20" and np.all(servo.bandwidth_rad_s == 20.0)
        return
    np.testing.assert_allclose(servo.gain_margin, MAX_MARGIN, rtol=1e-6)
    faster = replace(request, bandwidth=BandwidthChoice(tuple(1.5 * servo.max_bandwidth_rad_s), None))
    over = servo_settings(faster, robot, table, nominal_inertia(robot), world, task).controllers[name]
    assert np.all(over.gain_margin < 1.0) and over.unstable_joints() == list(range(6))


@pytest.mark.parametrize("name", ["pd", "csm", "stanford"])
def test_max_is_each_controllers_stiffest_servo(speed_2, name):
    """On the realistic world every controller at max settles the task; at 1.5 × max the loop rings (more than 3 ×
    on some joint) into a limit cycle at its effort limits, which never reads in position: the run fails. Stanford's
    schedule raises its gains where the link is heaviest, so its max is lower, and the same holds for it."""
    request, task, robot, table, plan, world = speed_2
    request = replace(request, controllers=(name,))
    nominal = nominal_inertia(robot)
    bandwidth = servo_settings(request, robot, table, nominal, world, task).controllers[name].bandwidth_rad_s
    law = make_law(name, robot, table, request.lookup, nominal)
    runs = {}
    for factor in (1.0, 1.5):
        gains = ServoGains.from_rule(factor * bandwidth, request.damping, nominal, robot.spec.effort_limits)
        log = simulate(
            plan,
            robot,
            task,
            law,
            gains,
            simulation_config(request, robot, world),
            drive_feedforward(name, request, robot, world.config.profile),
        )
        ringing = np.sqrt(np.mean(np.diff(log.v, axis=0) ** 2, axis=0))  # tick-to-tick link speed change
        runs[factor] = (run_metrics(log), ringing)
    (best, ringing_best), (faster, ringing_faster) = runs[1.0], runs[1.5]
    assert best.success, best.failure
    assert np.max(ringing_faster / ringing_best) > 3.0
    assert not faster.success and ("did not settle" in faster.failure or "diverged" in faster.failure)


@pytest.mark.parametrize(
    "stiffness, motor_inertia, bandwidth", [(900.0, 0.05, 40.0), (4000.0, 0.2, 40.0), (4000.0, 0.02, 20.0)]
)
def test_loop_analysis_predicts_the_simulated_worlds_stability_margin(tmp_path, stiffness, motor_inertia, bandwidth):
    """The analysis against the world itself (drives, encoders, delay, current loop, controller system): one
    flexible joint under the servo at 0.9 × and 1.1 × the predicted gain margin decays and grows."""
    import dataclasses

    from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput
    from test_world import LINK_INERTIA, one_link_robot

    from csm_pipeline.execution.control_laws import IndependentJointPD
    from csm_pipeline.execution.controller_system import TorqueController
    from csm_pipeline.world import WorldConfig, build_world

    damping, viscous, current_hz = 0.5, 0.05, 2000.0
    robot = one_link_robot(
        tmp_path,
        motor_inertia=motor_inertia,
        stiffness=stiffness,
        damping=damping,
        viscous=viscous,
        counts=2.0**40,
        current_hz=current_hz,
        effort=1e6,
    )
    joint = JointDrive(motor_inertia, LINK_INERTIA, stiffness, damping, viscous, 2 * np.pi * current_hz)
    nominal = motor_inertia + LINK_INERTIA
    margin = gain_margin(bandwidth, 1.0, nominal, [joint], PERIOD_S, ALPHA)
    assert 1.0 < margin < 1e4
    growth = {}
    for factor in (0.9, 1.1):
        gains = ServoGains.from_rule(bandwidth, 1.0, np.array([nominal]), np.array([1e6]))
        g = factor * margin
        gains = dataclasses.replace(gains, kp=g * gains.kp, kd=g * gains.kd, ki=g * gains.ki)
        builder = DiagramBuilder()
        # A step fine enough for the loop's own fast motor-side response at these gains (K_d/J_m ~ 1e3 1/s).
        world = build_world(builder, robot, WorldConfig("realistic", 0.0, 0), PERIOD_S, step_s=PERIOD_S / 32)
        controller = builder.AddSystem(TorqueController(IndependentJointPD(1), gains, np.array([1e6]), PERIOD_S))
        builder.Connect(world.measurement_output, controller.get_estimated_state_input_port())
        builder.Connect(
            builder.AddSystem(ConstantVectorSource(np.zeros(3))).get_output_port(), controller.get_desired_input_port()
        )
        builder.Connect(controller.get_actuation_output_port(), world.command_input)
        log = LogVectorOutput(world.plant.get_state_output_port(world.instance), builder, PERIOD_S)
        simulator = Simulator(builder.Build())
        root = simulator.get_mutable_context()
        ResetIntegratorFromFlags(simulator, "runge_kutta2", world.time_step_s)
        world.initialise(root, np.array([1e-3]))
        simulator.AdvanceTo(4.0)
        q = np.abs(log.FindLog(root).data()[0])
        growth[factor] = np.max(q[-500:]) / np.max(q[:500])
    assert growth[0.9] < 1.0 < growth[1.1], growth
