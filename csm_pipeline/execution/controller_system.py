"""The controller as a Drake LeafSystem: a sampled servo with a model term, torques held between ticks.

Ports: inputs ``estimated_state`` [θ, θ̇] (2n), ``desired`` [θ_d, θ̇_d, θ̈_d] (3n) and, optionally,
``payload`` (10: the declared part's inertial parameters in the hand body's frame; zero mass or unconnected:
no part declared) and ``torque_offset`` (n: a torque added to the command at the motor, the learned
feedforward of :mod:`~csm_pipeline.execution.learning`; unconnected: none); outputs ``actuation``
(n, the saturated torque applied until the next tick) and ``telemetry``: what the last tick saw and did,
[θ, θ̇ (2n, as the controller read them), θ_d, θ̇_d, θ̈_d (3n), τ_applied, τ_commanded, τ_model (3n, τ_model with
the friction feedforward and the torque offset), table cell, clamped flag, tick time, ∫e (n), the transmission
offset δ (n), the torque offset (n)] (11n + 3), so one logger records the whole loop (:func:`telemetry_layout`).
Every ``period_s`` the system reads its inputs, evaluates its
:class:`~csm_pipeline.execution.control_laws.ControlLaw`, adds the drive feedforward
(:mod:`~csm_pipeline.execution.drive_feedforward`), the torque offset and the shared PID servo and saturates at
the actuators' effort limits (that arithmetic and the telemetry's packing are one compiled step,
:mod:`csm_pipeline.execution._servo`). Its per-simulation working memory (a table lookup or a plant context for the
exact inverse dynamics) lives in a cache entry, not in the system.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem, ValueProducer

from csm_pipeline.execution import _servo
from csm_pipeline.execution.control_laws import ControlLaw
from csm_pipeline.execution.drive_feedforward import DriveFeedforward
from csm_pipeline.execution.encoder import Encoder
from csm_pipeline.execution.servo import ServoGains
from csm_pipeline.robots.inertial_parameters import NUM_PARAMETERS


def telemetry_layout(n: int) -> dict[str, slice]:
    """Where each quantity sits in the telemetry vector of an n-joint controller."""
    names = ("q", "v", "q_d", "v_d", "a_d", "tau", "tau_commanded", "tau_model")
    layout = {name: slice(k * n, (k + 1) * n) for k, name in enumerate(names)}
    base = len(names) * n
    layout |= {
        "cell": slice(base, base + 1),
        "clamped": slice(base + 1, base + 2),
        "t": slice(base + 2, base + 3),
        "integral": slice(base + 3, base + 3 + n),
        "transmission_offset": slice(base + 3 + n, base + 3 + 2 * n),
        "torque_offset": slice(base + 3 + 2 * n, base + 3 + 3 * n),
    }
    return layout


class TorqueController(LeafSystem):
    def __init__(
        self,
        law: ControlLaw,
        gains: ServoGains,
        effort_limits: np.ndarray,
        period_s: float,
        encoder: Encoder | None = None,
        feedforward: DriveFeedforward | None = None,
    ):
        super().__init__()
        n = len(effort_limits)
        self._n = n
        self._law = law
        self._gains = gains
        self._limits = np.asarray(effort_limits, dtype=float)
        self._period_s = float(period_s)
        self._encoder = encoder
        with np.errstate(divide="ignore"):  # |∫e| bound of the anti-windup clamp (none without integral action)
            integral_bound = np.where(gains.ki > 0, gains.integral_limit / gains.ki, np.inf)
        self.set_name(f"{law.name}_controller")
        self._estimated_state = self.DeclareVectorInputPort("estimated_state", 2 * n)
        self._desired = self.DeclareVectorInputPort("desired", 3 * n)
        self._payload = self.DeclareVectorInputPort("payload", NUM_PARAMETERS)
        self._torque_offset = self.DeclareVectorInputPort("torque_offset", n)
        layout = telemetry_layout(n)
        initial = np.zeros(11 * n + 3)
        initial[layout["cell"]] = -1.0
        initial[layout["t"]] = -1.0  # no tick yet
        self._actuation_state = self.DeclareDiscreteState(n)
        self._telemetry_state = self.DeclareDiscreteState(BasicVector(initial))
        self._actuation_group, self._telemetry_group = int(self._actuation_state), int(self._telemetry_state)
        feedforward = DriveFeedforward.none(n) if feedforward is None else feedforward
        self.feedforward = feedforward
        self._servo = _servo.make(
            *(
                np.ascontiguousarray(np.broadcast_to(values, (n,)), dtype=float)
                for values in (
                    gains.kp,
                    gains.kd,
                    gains.ki,
                    integral_bound,
                    self._limits,
                    feedforward.viscous,
                    feedforward.coulomb,
                    feedforward.coulomb_speed,
                    feedforward.compliance,
                    feedforward.motor_inertia,
                    feedforward.offset_pole(gains.bandwidth_rad_s, self._period_s),
                )
            ),
            self._period_s,
        )
        self.DeclarePeriodicDiscreteUpdateEvent(self._period_s, 0.0, self._update)
        self._actuation = self.DeclareStateOutputPort("actuation", self._actuation_state)
        self._telemetry = self.DeclareStateOutputPort("telemetry", self._telemetry_state)
        self._scratch = self.DeclareCacheEntry(
            "scratch",
            ValueProducer(allocate=lambda: AbstractValue.Make(law.make_scratch()), calc=lambda context, value: None),
            {self.nothing_ticket()},
        )

    @property
    def period_s(self) -> float:
        return self._period_s

    def get_estimated_state_input_port(self):
        return self._estimated_state

    def get_desired_input_port(self):
        return self._desired

    def get_payload_input_port(self):
        return self._payload

    def get_torque_offset_input_port(self):
        return self._torque_offset

    def get_actuation_output_port(self):
        return self._actuation

    def get_telemetry_output_port(self):
        return self._telemetry

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        n = self._n
        x = self._estimated_state.Eval(context)
        desired = self._desired.Eval(context)
        t = context.get_time()
        # what the controller reads as its position
        q = x[:n] if self._encoder is None else self._encoder.measure(x[:n], int(round(t / self._period_s)))
        scratch = self._scratch.get_mutable_cache_entry_value(context).GetMutableValueOrThrow()
        payload = self._payload.Eval(context) if self._payload.HasValue(context) else None
        if payload is not None and not payload[0] > 0.0:
            payload = None
        tau_model, schedule, cell, clamped = self._law.evaluate(
            scratch, q, desired[n : 2 * n], desired[2 * n :], payload
        )
        offset = self._torque_offset.Eval(context) if self._torque_offset.HasValue(context) else None
        # the servo, the saturation and the telemetry in one compiled step; the telemetry it writes into starts
        # as this state's copy, whose last 2n values are the last tick's ∫e and δ
        _servo.tick(
            self._servo,
            q,
            x,
            desired,
            tau_model,
            schedule,
            cell,
            clamped,
            t,
            discrete_state.get_mutable_value(self._actuation_group),
            discrete_state.get_mutable_value(self._telemetry_group),
            offset,
        )
