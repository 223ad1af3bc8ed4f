"""The drives of the realistic world as one Drake system: amplifier, current loop, motor, friction.

Per joint, everything expressed at the joint (reflected through the gear), the two-mass model of Spong
(1987) with the rotor's own spin as its only kinetic energy:

    J_m θ̈_m = τ_m(t) − τ_s − τ_f(θ̇_m),      τ_s = K (θ_m − q) + D (θ̇_m − q̇),

τ_s acting on the link (the plant's actuation, whose rigid model then carries no rotor inertia; the world
computes it with a Drake gain from the plant's state and this system's ``motor_state``, and integrates it into
the ``transmitted_impulse``) and τ_f the motor-side friction with stiction.

The motor is stepped by this system every ``step_s`` (a whole fraction of the control period T), symplectic
Euler: at the end of each step its speed takes the step's impulses — the motor torque averaged exactly over
the step, minus the impulse the transmission actually gave the link over that step (so the momentum the link
gains is exactly the momentum the motor loses), with friction implicit — and its position, held over the next
step while the simulator integrates the link side continuously, advances by that speed. Dry friction is
set-valued and stiff, which a continuous integrator resolves only with a regularisation (and then creeps under
any torque below τ_c) or with tiny steps; a time-stepping update sticks exactly.

Friction, viscous plus Coulomb with stiction, τ_f = b θ̇_m + τ_c s with s = sign(θ̇_m) when moving and any
s ∈ [−1, 1] at rest (b in N·m·s/rad or N·s/m, τ_c in N·m or N; Drake ignores URDF friction, so the drive
applies it itself), is stepped by backward Euler, the classic time-stepping treatment of this set-valued law:
with the free speed ω = θ̇_m + h τ_net / J_m after the step's other impulses, the motor sticks (θ̇_m = 0)
when |ω| ≤ h τ_c / J_m and otherwise slides, θ̇_m = (ω − sign(ω) h τ_c / J_m) / (1 + h b / J_m): no
regularisation velocity, no creep under a torque below τ_c, no stiffness limit on the step.

Timing: every control tick the amplifier samples the controller's command, saturates it at the effort limits
and holds it until the next tick. The controller's own output at tick k is computed from that tick's
measurements, so the command sampled at tick k + 1 is the one computed at tick k: one period of computation
delay, zero-order hold. The current loop is a first-order lag of corner ω_c = 2π f_c between the held
command u and the motor torque, τ_m(t) = u + (τ_m(t_k) − u) e^{−ω_c (t − t_k)}: exact for a held command.

Ports: inputs ``command`` (n, N·m or N) and ``transmitted_impulse`` ∫τ_s dt (n); output ``motor_state``
[θ_m, θ̇_m] (2n). Discrete state: the motor [θ_m, θ̇_m] (2n) and the drive's memory [∫τ_s dt at the last
step (n), the amplifier's held u (n), τ_m(t_k) (n), t_k]. The step's arithmetic is compiled
(:mod:`csm_pipeline.world._kernel`).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Context, DiscreteValues, LeafSystem

from csm_pipeline.robots.drive import DriveParameters
from csm_pipeline.world import _kernel


class FlexibleDrives(LeafSystem):
    def __init__(self, drive: DriveParameters, effort_limits: np.ndarray, period_s: float, step_s: float):
        super().__init__()
        n = drive.num_joints
        self._n = n
        self._drive = drive
        self._limits = np.asarray(effort_limits, dtype=float)
        self._corner = 2.0 * np.pi * drive.current_loop_bandwidth_hz
        self._period_s = float(period_s)
        self._step_s = float(step_s)
        self._steps_per_tick = int(round(period_s / step_s))
        if not np.isclose(self._steps_per_tick * step_s, period_s, rtol=1e-12, atol=0.0):
            raise ValueError(f"drive step {step_s} s must divide the control period {period_s} s")
        # Mean of e^{-ω_c s} over one step, for the exact average motor torque of a step.
        x = self._corner * self._step_s

        def per_joint(values) -> np.ndarray:
            return np.ascontiguousarray(np.broadcast_to(np.asarray(values, dtype=float), (n,)))

        self._kernel = _kernel.drives(
            per_joint(self._limits),
            per_joint(self._corner),
            per_joint(-np.expm1(-x) / x),
            per_joint(drive.motor_inertia),
            self._step_s,
            per_joint(drive.viscous_friction),
            per_joint(drive.coulomb_friction),
        )
        self.set_name("drives")
        self._command = self.DeclareVectorInputPort("command", n)
        self._impulse = self.DeclareVectorInputPort("transmitted_impulse", n)
        self._motor = self.DeclareDiscreteState(2 * n)
        self._memory = self.DeclareDiscreteState(3 * n + 1)
        self._motor_group, self._memory_group = int(self._motor), int(self._memory)
        self.DeclarePeriodicDiscreteUpdateEvent(self._step_s, 0.0, self._step)
        self._motor_state = self.DeclareStateOutputPort("motor_state", self._motor)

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

    def set_state(
        self, context: Context, motor_position: np.ndarray, torque: np.ndarray, impulse: np.ndarray | None = None
    ) -> None:
        """At rest at ``motor_position``, the amplifier holding ``torque`` (saturated) with the current loop
        settled on it; the first command is sampled at t = T (over [0, T) the drive holds ``torque``).
        ``impulse``: the transmitted-impulse integrator's value now (default 0)."""
        held = np.clip(np.asarray(torque, dtype=float), -self._limits, self._limits)
        impulse = np.zeros(self._n) if impulse is None else np.asarray(impulse, dtype=float)
        context.SetDiscreteState(
            self._motor, np.concatenate([np.asarray(motor_position, dtype=float), np.zeros(self._n)])
        )
        context.SetDiscreteState(self._memory, np.concatenate([impulse, held, held, [context.get_time()]]))

    def motor_torque(self, context: Context) -> np.ndarray:
        """τ_m at the context's time: the current loop's response to the held command."""
        return self._torque_at(context.get_discrete_state(self._memory).get_value()[self._n :], context.get_time())

    def _step(self, context: Context, discrete_state: DiscreteValues) -> None:
        """The step that ends now (its impulses into the motor speed), then the next step's position and, on
        a tick from T on, the amplifier's new sample: one compiled step (:mod:`csm_pipeline.world._kernel`) on
        the update's copies of the two state groups (the motor's own, so that ``motor_state`` is Drake's copy of
        it, and the drive's memory)."""
        t = context.get_time()
        step_index = round(t / self._step_s)
        on_tick = step_index >= self._steps_per_tick and step_index % self._steps_per_tick == 0  # a tick from T on
        _kernel.step(
            self._kernel,
            step_index,
            t,
            self._impulse.Eval(context),
            self._command.Eval(context) if on_tick else None,
            discrete_state.get_mutable_value(self._motor_group),
            discrete_state.get_mutable_value(self._memory_group),
        )

    def _torque_at(self, amplifier: np.ndarray, t: float) -> np.ndarray:
        n = self._n
        held, start, t_k = amplifier[:n], amplifier[n : 2 * n], amplifier[2 * n]
        return held + (start - held) * np.exp(-self._corner * (t - t_k))
