"""The drives of the realistic world as one Drake system: amplifier, current loop, motor, friction.

Per joint, everything expressed at the joint (reflected through the gear), the two-mass model of Spong
(1987) with the rotor's own spin as its only kinetic energy:

    J_m θ̈_m = τ_m(t) − τ_s − τ_f(θ̇_m),      τ_s = K (θ_m − q) + D (θ̇_m − q̇),

τ_s acting on the link (the plant's actuation, whose rigid model then carries no rotor inertia; the world
computes it with a Drake gain from the plant's state and this system's ``motor_state``, and integrates it into
the ``transmitted_impulse``) and τ_f the motor-side friction with stiction
(:func:`~csm_pipeline.world.friction.friction_step`).

The motor is stepped by this system every ``step_s`` (a whole fraction of the control period T), symplectic
Euler: at the end of each step its speed takes the step's impulses — the motor torque averaged exactly over
the step, minus the impulse the transmission actually gave the link over that step (so the momentum the link
gains is exactly the momentum the motor loses), with friction implicit — and its position, held over the next
step while the simulator integrates the link side continuously, advances by that speed. Dry friction is
set-valued and stiff, which a continuous integrator resolves only with a regularisation (and then creeps under
any torque below τ_c) or with tiny steps; a time-stepping update sticks exactly.

Timing: every control tick the amplifier samples the controller's command, saturates it at the effort limits
and holds it until the next tick. The controller's own output at tick k is computed from that tick's
measurements, so the command sampled at tick k + 1 is the one computed at tick k: one period of computation
delay, zero-order hold. The current loop is a first-order lag of corner ω_c = 2π f_c between the held
command u and the motor torque, τ_m(t) = u + (τ_m(t_k) − u) e^{−ω_c (t − t_k)}: exact for a held command.

Ports: inputs ``command`` (n, N·m or N) and ``transmitted_impulse`` ∫τ_s dt (n); output ``motor_state``
[θ_m, θ̇_m] (2n). Discrete state: the motor [θ_m, θ̇_m, ∫τ_s dt at the last step] (3n) and the amplifier
[u (n), τ_m(t_k) (n), t_k].
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Context, DiscreteValues, LeafSystem

from csm_pipeline.robots.drive import DriveParameters
from csm_pipeline.world.friction import FrictionStep


class FlexibleDrives(LeafSystem):
    def __init__(self, drive: DriveParameters, effort_limits: np.ndarray, period_s: float, step_s: float):
        super().__init__()
        n = drive.num_joints
        self._n = n
        self._drive = drive
        self._limits = np.asarray(effort_limits, dtype=float)
        self._lower_limits = -self._limits
        self._corner = 2.0 * np.pi * drive.current_loop_bandwidth_hz
        self._period_s = float(period_s)
        self._step_s = float(step_s)
        self._steps_per_tick = int(round(period_s / step_s))
        if not np.isclose(self._steps_per_tick * step_s, period_s, rtol=1e-12, atol=0.0):
            raise ValueError(f"drive step {step_s} s must divide the control period {period_s} s")
        # Mean of e^{-ω_c s} over one step, for the exact average motor torque of a step.
        x = self._corner * self._step_s
        self._mean_decay = -np.expm1(-x) / x
        self._friction = FrictionStep(drive.motor_inertia, self._step_s, drive.viscous_friction, drive.coulomb_friction)
        self.set_name("drives")
        self._command = self.DeclareVectorInputPort("command", n)
        self._impulse = self.DeclareVectorInputPort("transmitted_impulse", n)
        self._motor = self.DeclareDiscreteState(3 * n)
        self._amplifier = self.DeclareDiscreteState(2 * n + 1)
        self.DeclarePeriodicDiscreteUpdateEvent(self._step_s, 0.0, self._step)
        self._motor_state = self.DeclareVectorOutputPort(
            "motor_state", 2 * n,
            lambda context, out: out.SetFromVector(context.get_discrete_state(self._motor).get_value()[:2 * n]),
            {self.xd_ticket()},
        )

    def get_command_input_port(self):
        return self._command

    def get_transmitted_impulse_input_port(self):
        return self._impulse

    def get_motor_state_output_port(self):
        return self._motor_state

    @property
    def step_s(self) -> float:
        return self._step_s

    @property
    def effort_limits(self) -> np.ndarray:
        return self._limits

    def set_state(self, context: Context, motor_position: np.ndarray, torque: np.ndarray,
                  impulse: np.ndarray | None = None) -> None:
        """At rest at ``motor_position``, the amplifier holding ``torque`` (saturated) with the current loop
        settled on it; the first command is sampled at t = T (over [0, T) the drive holds ``torque``).
        ``impulse``: the transmitted-impulse integrator's value now (default 0)."""
        held = np.clip(np.asarray(torque, dtype=float), -self._limits, self._limits)
        impulse = np.zeros(self._n) if impulse is None else np.asarray(impulse, dtype=float)
        context.SetDiscreteState(self._motor, np.concatenate(
            [np.asarray(motor_position, dtype=float), np.zeros(self._n), impulse]))
        context.SetDiscreteState(self._amplifier, np.concatenate([held, held, [context.get_time()]]))

    def motor_torque(self, context: Context) -> np.ndarray:
        """τ_m at the context's time: the current loop's response to the held command."""
        return self._torque_at(context.get_discrete_state(self._amplifier).get_value(), context.get_time())

    def _step(self, context: Context, discrete_state: DiscreteValues) -> None:
        """The step that ends now (its impulses into the motor speed), then the next step's position and, on
        a tick from T on, the amplifier's new sample."""
        n, h = self._n, self._step_s
        t = context.get_time()
        motor = context.get_discrete_state(self._motor).get_value()  # [θ_m, θ̇_m, ∫τ_s dt at the last step]
        impulse_now = self._impulse.Eval(context)
        step_index = int(round(t / h))
        amplifier = context.get_discrete_state(self._amplifier).get_value()
        speed = motor[n:2 * n]
        if step_index > 0:
            held = amplifier[:n]
            start = self._torque_at(amplifier, t - h)  # the current loop over the step that ends now
            mean_torque = held + (start - held) * self._mean_decay
            transmitted = (impulse_now - motor[2 * n:]) / h
            speed = self._friction(speed, mean_torque - transmitted)
        discrete_state.set_value(self._motor, np.concatenate((motor[:n] + h * speed, speed, impulse_now)))
        if step_index >= self._steps_per_tick and step_index % self._steps_per_tick == 0:  # a tick from T on
            command = np.minimum(np.maximum(self._command.Eval(context), self._lower_limits), self._limits)
            discrete_state.set_value(self._amplifier, np.concatenate((command, self._torque_at(amplifier, t), (t,))))

    def _torque_at(self, amplifier: np.ndarray, t: float) -> np.ndarray:
        n = self._n
        held, start, t_k = amplifier[:n], amplifier[n:2 * n], amplifier[2 * n]
        return held + (start - held) * np.exp(-self._corner * (t - t_k))
