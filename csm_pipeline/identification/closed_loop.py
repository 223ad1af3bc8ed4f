"""An excitation run: the arm follows the excitation under the ``pd`` servo at ``max``, in the chosen world.

The diagram is the one ``run`` simulates, without a task: the world of :func:`csm_pipeline.world.build_world`, a
``TrajectorySource`` of the excitation sampled at the control ticks, the
:class:`~csm_pipeline.execution.controller_system.TorqueController` with the model-free law, a logger of its
telemetry. What it returns is what the controller had: the position it read (the motor encoders in the realistic
world, exact in the ideal one) and the torque it applied, at every tick.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import (
    ConstantVectorSource,
    LogVectorOutput,
    TrajectorySource,
)
from pydrake.trajectories import DiscreteTimeTrajectory

from csm_pipeline.errors import InfeasibleMotionError
from csm_pipeline.execution.control_laws import IndependentJointPD
from csm_pipeline.execution.controller_system import TorqueController, telemetry_layout
from csm_pipeline.execution.servo import ServoGains
from csm_pipeline.identification.excitation import FourierExcitation
from csm_pipeline.robots import Robot
from csm_pipeline.robots.inertial_parameters import NUM_PARAMETERS
from csm_pipeline.world import WorldConfig, build_world

ADVANCE_S = 1.0  # simulated time between progress reports and divergence checks


@dataclass(frozen=True)
class Telemetry:
    """Per control tick k at time t[k] (s): the position the controller read (rad or m), the torque it applied
    (N·m or N, saturated; the realistic world applies it from tick k + 1), and the true link position."""

    t: np.ndarray
    q_measured: np.ndarray
    tau: np.ndarray
    tau_commanded: np.ndarray
    q_true: np.ndarray
    time_step_s: float


def run_excitation(
    robot: Robot,
    world: WorldConfig,
    excitation: FourierExcitation,
    periods: int,
    gains: ServoGains,
    control_period_s: float,
    link_inertia_range: tuple[np.ndarray, np.ndarray],
    progress: Callable[[float, float], None] | None = None,
) -> Telemetry:
    """The ramp period and ``periods`` more of ``excitation`` in closed loop. ``progress(done_s, total_s)``."""
    ticks = round(excitation.period_s / control_period_s)
    total = (periods + 1) * ticks
    t = np.arange(total + 1) * control_period_s
    q, v, a = excitation.sample(t)
    samples = list(np.hstack([q, v, a])[:, :, None])
    builder = DiagramBuilder()
    built = build_world(builder, robot, world, control_period_s, link_inertia_range)
    source = builder.AddSystem(TrajectorySource(DiscreteTimeTrajectory(t.tolist(), samples, 1e-9 * control_period_s)))
    n = robot.spec.num_joints
    controller = builder.AddSystem(
        TorqueController(IndependentJointPD(n), gains, robot.spec.effort_limits, control_period_s)
    )
    builder.Connect(built.measurement_output, controller.get_estimated_state_input_port())
    builder.Connect(source.get_output_port(), controller.get_desired_input_port())
    declared = builder.AddSystem(ConstantVectorSource(np.zeros(NUM_PARAMETERS)))
    builder.Connect(declared.get_output_port(), controller.get_payload_input_port())
    builder.Connect(controller.get_actuation_output_port(), built.command_input)
    logger = LogVectorOutput(controller.get_telemetry_output_port(), builder, control_period_s)
    state_logger = LogVectorOutput(built.plant.get_state_output_port(built.instance), builder, control_period_s)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    ResetIntegratorFromFlags(simulator, "runge_kutta2", built.time_step_s)
    built.initialise(root, excitation.q0)
    simulator.Initialize()
    end_s = total * control_period_s
    done = 0.0
    while done < end_s:
        done = min(end_s, done + ADVANCE_S)
        simulator.AdvanceTo(round(done / control_period_s) * control_period_s)
        if not np.all(np.isfinite(built.plant.GetPositions(built.plant.GetMyContextFromRoot(root)))):
            raise InfeasibleMotionError(f"the excitation run diverged at t = {done:.1f} s")
        if progress is not None:
            progress(done, end_s)
    rows = logger.FindLog(root).data().T
    layout = telemetry_layout(n)
    rows = rows[rows[:, layout["t"].start] >= 0.0]
    rows = rows[np.unique(rows[:, layout["t"].start], return_index=True)[1]]
    states = state_logger.FindLog(root)
    _, first = np.unique(states.sample_times(), return_index=True)
    q_true = states.data().T[first][: len(rows), :n]
    return Telemetry(
        rows[:, layout["t"]][:, 0],
        rows[:, layout["q"]],
        rows[:, layout["tau"]],
        rows[:, layout["tau_commanded"]],
        q_true,
        built.time_step_s,
    )
