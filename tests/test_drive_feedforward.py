"""The drive feedforward against analytic answers on one flexible joint: the controller system's arithmetic
(FixValue/Eval), the link's sag under gravity (K⁻¹ τ_g without the transmission term, at most one encoder count
with it), and tracking at constant speed against Coulomb and viscous friction."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import flexible_link_robot
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem

from csm_pipeline.execution.control_laws import ComputedTorque, ControlLaw
from csm_pipeline.execution.controller_system import TorqueController, telemetry_layout
from csm_pipeline.execution.drive_feedforward import COULOMB_SPEED_FRACTION, DRIVE_TERMS, DriveFeedforward
from csm_pipeline.execution.servo import ServoGains
from csm_pipeline.world import WorldConfig, build_world

PERIOD_S = 1e-3
MASS, RADIUS, IZZ = 3.0, 0.3, 0.02
GRAVITY = 9.81


def one_joint(
    tmp_path, *, axis: str, stiffness=2000.0, motor_inertia=0.05, viscous=0.0, coulomb=0.0, counts=4096.0, gear=100.0
):
    """One revolute link on a flexible drive: axis "z" is vertical (no gravity torque), "y" horizontal."""
    extra = (
        f"gravity_mps2: [0.0, 0.0, -{GRAVITY}]\nacceleration_limits: [10.0]\njerk_limits: [200.0]\n"
        f"armature: [{motor_inertia}]\nhome_q: [0.0]\n"
    )
    return flexible_link_robot(
        tmp_path,
        mass=MASS,
        radius=RADIUS,
        izz=IZZ,
        axis=axis,
        motor_inertia=motor_inertia,
        stiffness=stiffness,
        damping=1.0,
        viscous=viscous,
        coulomb=coulomb,
        counts=counts,
        gear=gear,
        current_hz=1000.0,
        effort=200.0,
        velocity=3.0,
        extra_yaml=extra,
        rotor_inertia=motor_inertia,
    )


class _Desired(LeafSystem):
    """[θ_d, θ̇_d, θ̈_d] of one joint as functions of time."""

    def __init__(self, q, v, a):
        super().__init__()
        self._functions = (q, v, a)
        self.DeclareVectorOutputPort("desired", 3, self._calc)

    def _calc(self, context, output: BasicVector) -> None:
        t = context.get_time()
        output.SetFromVector([f(t) for f in self._functions])


def closed_loop(
    robot, law: ControlLaw, feedforward: DriveFeedforward | None, desired, duration_s, q0, bandwidth_rad_s=40.0
):
    """The realistic world (the datasheet's drive, no model error) under ``law`` + servo: link position (true)
    and the controller's telemetry at every tick."""
    builder = DiagramBuilder()
    world = build_world(builder, robot, WorldConfig("realistic", 0.0, 0, friction_error=0.0), PERIOD_S)
    nominal = np.array([MASS * RADIUS**2 + IZZ + robot.spec.armature[0]])
    gains = ServoGains.from_rule(bandwidth_rad_s, 1.0, nominal, robot.spec.effort_limits)
    controller = builder.AddSystem(
        TorqueController(law, gains, robot.spec.effort_limits, PERIOD_S, feedforward=feedforward)
    )
    source = builder.AddSystem(_Desired(*desired))
    builder.Connect(world.measurement_output, controller.get_estimated_state_input_port())
    builder.Connect(source.get_output_port(), controller.get_desired_input_port())
    builder.Connect(controller.get_actuation_output_port(), world.command_input)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    ResetIntegratorFromFlags(simulator, "runge_kutta2", world.time_step_s)
    world.initialise(root, np.array([q0]))
    controller.get_payload_input_port().FixValue(controller.GetMyMutableContextFromRoot(root), np.zeros(10))
    simulator.Initialize()
    times, links, telemetry = [], [], []
    plant_context = world.plant.GetMyContextFromRoot(root)
    for k in range(1, round(duration_s / PERIOD_S) + 1):
        simulator.AdvanceTo(k * PERIOD_S)
        times.append(k * PERIOD_S)
        links.append(world.plant.GetPositions(plant_context)[0])
        telemetry.append(controller.get_telemetry_output_port().Eval(controller.GetMyContextFromRoot(root)).copy())
    return np.array(times), np.array(links), np.array(telemetry)


class _Gravity(ControlLaw):
    """The nominal model's gravity torque at the measured position (a held pose needs nothing else)."""

    name = "gravity"

    def __init__(self, robot):
        self._law = ComputedTorque(robot.plant, "link")

    def make_scratch(self):
        return self._law.make_scratch()

    def evaluate(self, scratch, q, v_d, a_d, payload):
        return self._law.evaluate(scratch, q, np.zeros(1), np.zeros(1), None)


class _NoModel(ControlLaw):
    name = "none"

    def evaluate(self, scratch, q, v_d, a_d, payload):
        return np.zeros(1), 1.0, -1, False


def test_the_controller_applies_the_friction_and_the_transmission_offset(tmp_path):
    """Two ticks of the controller system, its inputs fixed: τ_model + τ_f + servo on θ_d + δ − θ, with the
    deflection (τ − J_m θ̈_d) / K taken at once on the first tick and through the filter at the servo's
    bandwidth after it, and the filtered offset's rate in the velocity error."""
    robot = one_joint(tmp_path, axis="z", viscous=2.0, coulomb=1.5)
    drive = robot.spec.drive
    feedforward = DriveFeedforward.from_datasheet(drive, robot.spec.velocity_limits, DRIVE_TERMS)
    gains = ServoGains.from_rule(30.0, 1.0, np.array([0.3]), robot.spec.effort_limits)
    torques = iter([12.0, 14.0])

    class Scripted(_NoModel):
        def evaluate(self, scratch, q, v_d, a_d, payload):
            return np.array([next(torques)]), 1.0, -1, False

    controller = TorqueController(Scripted(), gains, robot.spec.effort_limits, PERIOD_S, feedforward=feedforward)
    context = controller.CreateDefaultContext()
    q, q_d, v_d, a_d = 0.19, 0.2, 0.01, 4.0
    controller.get_estimated_state_input_port().FixValue(context, [q, 0.0])
    controller.get_desired_input_port().FixValue(context, [q_d, v_d, a_d])
    controller.get_payload_input_port().FixValue(context, np.zeros(10))
    layout = telemetry_layout(1)
    friction = drive.viscous_friction[0] * v_d + drive.coulomb_friction[0] * math.tanh(
        v_d / (COULOMB_SPEED_FRACTION * robot.spec.velocity_limits[0])
    )
    pole = math.exp(-30.0 * PERIOD_S)
    offset, integral = 0.0, 0.0
    for tick, torque in enumerate((12.0, 14.0)):
        deflection = (torque - drive.motor_inertia[0] * a_d) / drive.stiffness[0]
        previous, offset = offset, deflection if tick == 0 else pole * offset + (1 - pole) * deflection
        rate = 0.0 if tick == 0 else (offset - previous) / PERIOD_S
        error = q_d + offset - q
        integral += PERIOD_S * error
        expected = torque + friction + gains.kp[0] * error + gains.kd[0] * (v_d + rate) + gains.ki[0] * integral
        context.SetTime(tick * PERIOD_S)
        context.SetDiscreteState(controller.EvalUniquePeriodicDiscreteUpdate(context))
        telemetry = controller.get_telemetry_output_port().Eval(context)
        assert telemetry[layout["transmission_offset"]][0] == pytest.approx(offset, rel=1e-12), tick
        assert telemetry[layout["tau_model"]][0] == pytest.approx(torque + friction, rel=1e-12), tick
        assert telemetry[layout["tau_commanded"]][0] == pytest.approx(expected, rel=1e-12), tick
    assert feedforward.friction(np.array([v_d]))[0] == pytest.approx(friction, rel=1e-12)
    assert feedforward.friction(np.array([0.0]))[0] == 0.0  # at rest: no Coulomb term
    assert DriveFeedforward.from_datasheet(drive, robot.spec.velocity_limits, ()).terms == ()


@pytest.mark.parametrize("q0", [0.0, 0.6])
def test_transmission_feedforward_lands_the_link_not_the_motor(tmp_path, q0):
    """Held against gravity: without the transmission term the motor lands on θ_d and the link sags by τ_g / K;
    with it the link lands within one encoder count."""
    robot = one_joint(tmp_path, axis="y")
    stiffness, resolution = robot.spec.drive.stiffness[0], robot.spec.drive.encoder_resolution[0]
    sag = MASS * GRAVITY * RADIUS * math.cos(q0) / stiffness  # τ_g / K, the link below its motor (q down: +)
    hold = (lambda t: q0, lambda t: 0.0, lambda t: 0.0)
    errors = {}
    for terms in ((), ("transmission",)):
        feedforward = DriveFeedforward.from_datasheet(robot.spec.drive, robot.spec.velocity_limits, terms)
        _, link, _ = closed_loop(robot, _Gravity(robot), feedforward, hold, 3.0, q0)
        errors[terms] = link[-1] - q0
    assert abs(errors[()]) == pytest.approx(sag, rel=0.05, abs=resolution)
    assert abs(errors[("transmission",)]) <= resolution
    assert sag > 20 * resolution  # the case is one the encoder can tell apart


@pytest.mark.parametrize("speed_rad_s", [0.3, 1.0])
def test_friction_feedforward_at_constant_speed(tmp_path, speed_rad_s):
    """A constant-speed move on a vertical joint with Coulomb and viscous friction: with the datasheet's
    friction fed forward, the link's tracking error is at most 1/5 of the servo's alone."""
    robot = one_joint(tmp_path, axis="z", viscous=4.0, coulomb=3.0, stiffness=8000.0)
    ramp_s = 0.2  # a smooth start (cosine speed ramp), then constant speed

    def v(t):
        return speed_rad_s * (0.5 - 0.5 * math.cos(math.pi * t / ramp_s)) if t < ramp_s else speed_rad_s

    def a(t):
        return speed_rad_s * 0.5 * math.pi / ramp_s * math.sin(math.pi * t / ramp_s) if t < ramp_s else 0.0

    def q(t):
        if t < ramp_s:
            return speed_rad_s * (0.5 * t - 0.5 * ramp_s / math.pi * math.sin(math.pi * t / ramp_s))
        return speed_rad_s * (0.5 * ramp_s + (t - ramp_s))

    errors = {}
    for terms in ((), ("friction",)):
        feedforward = DriveFeedforward.from_datasheet(robot.spec.drive, robot.spec.velocity_limits, terms)
        times, link, _ = closed_loop(robot, _NoModel(), feedforward, (q, v, a), 1.2, 0.0, bandwidth_rad_s=20.0)
        steady = times > ramp_s + 0.2
        errors[terms] = np.max(np.abs(link[steady] - np.array([q(t) for t in times[steady]])))
    assert errors[("friction",)] <= errors[()] / 5.0
