"""Execute a plan in Drake under one controller: the closed loop, the payload, the executive.

The diagram: the robot's continuous MultibodyPlant (the "truth", with the part added to its hand while it
is held); a ``TrajectorySource`` of each phase
(:class:`~.trajectory_source.PlanPhases`); the
:class:`~.controller_system.TorqueController` ticking every ``period_s`` with its torques held between
ticks; loggers of the plant state, the desired trajectory and the controller's torques at every tick.
The plant is integrated with fixed-step second-order Runge–Kutta at the control period (the torque is
constant over each step, so the step sees smooth arm dynamics only).

The executive follows the plan item by item: a move's trajectory, then hold its final setpoint until the move is in
position (or ``settle_timeout_s`` passes: the step fails). In position is decided as a cell's controller decides
it, from what the controller read, never the true state: the tool point its own model's kinematics put at the
encoders' last reading less the drive deflection it commands (θ̂ − δ) within the step's tolerance, with no actuator
commanded beyond its limit, at every check over ``settle_dwell_s``, and moved by at most ``settle_speed_mm_s`` ×
the dwell between the first and the last (a positioning-completed signal: position, speed and a minimum time). The
true tool point only judges the result (each step's final error, the run's metrics). Grasp and release change the
plant's payload and what the controller is told of it (``SimulationConfig.payload``); dwells hold still. A torque
offset per move (``torque_offsets``, the learned feedforward of :mod:`~csm_pipeline.execution.learning`) is played
from the move's own first tick, tick for tick with its trajectory and on, for as many rows as it has, into its
settle and, where the settle ends sooner, into the steps after it, adding to theirs (a correction is never cut off
mid-way by a settle that ended early); after its rows it is zero. A run whose state turns non-finite or whose joint
speed exceeds ``divergence_factor`` × the velocity limits stops with a failure instead of going on.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, TrajectorySource

from csm_pipeline.errors import ConfigError
from csm_pipeline.execution.control_laws import ControlLaw
from csm_pipeline.execution.controller_system import TorqueController, telemetry_layout
from csm_pipeline.execution.drive_feedforward import DriveFeedforward
from csm_pipeline.execution.encoder import Encoder
from csm_pipeline.execution.payload_knowledge import PayloadKnowledge
from csm_pipeline.execution.servo import ServoGains
from csm_pipeline.execution.trajectory_source import PlanPhases
from csm_pipeline.planning.plan import Event, Plan
from csm_pipeline.robots import Robot
from csm_pipeline.robots.inertial_parameters import NUM_PARAMETERS
from csm_pipeline.robots.kinematics import ToolPointKinematics
from csm_pipeline.tasks import Task
from csm_pipeline.world import World, WorldConfig, build_world
from csm_pipeline.world.payload import Payload
from csm_pipeline.world.truth import check_world_step


@dataclass(frozen=True)
class SimulationConfig:
    """``period_s``: control period (s); settle criteria (in position: the reading within the step's tolerance, off
    the actuators' limits, for ``settle_dwell_s`` and moving at most ``settle_speed_mm_s`` on average over it);
    ``encoder``: None = exact joint positions;
    ``world``: the simulated arm (default the ideal rigid one without model error); ``link_inertia_range``:
    per joint the smallest and largest link-side inertia of the run (sets the realistic world's step);
    ``payload``: what the controller is told of the part at grasp (default: nothing)."""

    period_s: float = 1e-3
    settle_speed_mm_s: float = 5.0
    settle_dwell_s: float = 0.04
    settle_timeout_s: float = 2.0
    divergence_factor: float = 20.0
    settle_check_ticks: int = 5
    encoder: Encoder | None = None
    world: WorldConfig = WorldConfig(profile="ideal", model_error=0.0)
    link_inertia_range: tuple[np.ndarray, np.ndarray] | None = None
    world_step_s: float | None = None  # None: the world's own rule
    payload: PayloadKnowledge = PayloadKnowledge(knowledge="none")
    # at most this settle tolerance (mm) for a move that a fine move follows (None: the task's own)
    fine_entry_tolerance_mm: float | None = None

    def __post_init__(self):
        for name in ("period_s", "settle_speed_mm_s", "settle_timeout_s", "divergence_factor"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ConfigError("simulation", name, value, "must be a finite number > 0")
        if self.world_step_s is not None:
            check_world_step(self.period_s, self.world_step_s)
        entry = self.fine_entry_tolerance_mm
        if entry is not None and not (np.isfinite(entry) and entry > 0):
            raise ConfigError("simulation", "fine_entry_tolerance_mm", entry, "must be a finite number > 0")
        self.payload.checked()
        if not (isinstance(self.settle_check_ticks, int) and self.settle_check_ticks >= 1):
            raise ConfigError("simulation", "settle_check_ticks", self.settle_check_ticks, "must be an integer >= 1")
        # the dwell counts whole checks, so it is the rounded-up dwell that must fit in the timeout
        if not (
            np.isfinite(self.settle_dwell_s)
            and self.settle_dwell_s > 0
            and (self.held_checks - 1) * self.settle_check_ticks * self.period_s < self.settle_timeout_s
        ):
            raise ConfigError(
                "simulation",
                "settle_dwell_s",
                self.settle_dwell_s,
                "must be a finite number > 0 whose whole checks fit below the timeout",
            )

    @property
    def held_checks(self) -> int:
        """The in-position checks a dwell spans, the first at the move's end."""
        return 1 + int(np.ceil(self.settle_dwell_s / (self.settle_check_ticks * self.period_s) - 1e-9))


@dataclass(frozen=True)
class StepRecord:
    """What the executive did at one task step. Times are simulation times (s); for events the move and
    settle times coincide with the step's start and end."""

    step_index: int
    name: str
    kind: str  # gross, fine, grasp, release, dwell
    t_start_s: float
    t_move_end_s: float
    t_end_s: float
    settled: bool
    tolerance_mm: float | None
    p_target_W: np.ndarray | None  # the move's target tool point (m)
    final_error_mm: float | None = None  # the true tool point to the target when the step ended (moves only)


@dataclass(frozen=True)
class SimulationLog:
    """Everything sampled at the control ticks (row k at time t[k]) and the executive's record."""

    controller: str
    t: np.ndarray
    q: np.ndarray  # the true link positions and velocities
    v: np.ndarray
    q_measured: np.ndarray  # what the controller read (the encoders in the realistic world)
    v_measured: np.ndarray
    q_d: np.ndarray
    v_d: np.ndarray
    a_d: np.ndarray
    tau: np.ndarray  # applied (saturated)
    tau_commanded: np.ndarray
    tau_model: np.ndarray
    cell: np.ndarray
    clamped: np.ndarray
    steps: tuple[StepRecord, ...]
    failure: str | None
    effort_limits: np.ndarray
    bandwidth_rad_s: np.ndarray  # per joint
    payload_mass_kg: float
    tool_points: dict = field(default_factory=dict)  # "actual", "desired": (K, 3) tool points (m)
    # the controller's transmission offset δ (rad or m): its motor setpoint is θ_d + δ (None: not recorded)
    transmission_offset: np.ndarray | None = None
    # the torque offset (the learned correction) added to the command at each tick (None: not recorded)
    torque_offset: np.ndarray | None = None


DIVERGENCE_CHECK_S = 0.1


def simulate(
    plan: Plan,
    robot: Robot,
    task: Task,
    law: ControlLaw,
    gains: ServoGains,
    config: SimulationConfig,
    feedforward: DriveFeedforward | None = None,
    progress: Callable[[float], None] | None = None,
    torque_offsets: Sequence[np.ndarray] | None = None,
) -> SimulationLog:
    """``feedforward``: the controller's drive feedforward (None: none); ``progress``: called with the simulated
    time (s) as the run goes on (every ``DIVERGENCE_CHECK_S`` of it at most); ``torque_offsets``: per plan segment
    (``plan.segments`` order), the torque (N·m or N) added to the controller's command at each tick from its start,
    (rows, n) with row k at its k-th tick: at least its trajectory's ticks, the rows beyond them played on through
    its settle and the steps after (None: none)."""
    period = config.period_s
    builder = DiagramBuilder()
    world = build_world(builder, robot, config.world, period, config.link_inertia_range, config.world_step_s)
    plant, instance = world.plant, world.instance
    n = plant.num_velocities()
    phases = PlanPhases(plan, period)
    # a settle's last check is the first on the checks' grid at or after the timeout, so every window spans the dwell
    checks = config.settle_check_ticks
    settle_ticks = checks * int(np.ceil(int(np.ceil(config.settle_timeout_s / period - 1e-9)) / checks))
    offsets = _checked_offsets(torque_offsets, phases, len(plan.segments), n)
    source = builder.AddSystem(TrajectorySource(phases.hold(plan.q_start)))
    source.set_name("plan_source")
    controller = builder.AddSystem(
        TorqueController(law, gains, robot.spec.effort_limits, period, encoder=config.encoder, feedforward=feedforward)
    )
    builder.Connect(world.measurement_output, controller.get_estimated_state_input_port())
    builder.Connect(source.get_output_port(), controller.get_desired_input_port())
    declared = builder.AddSystem(ConstantVectorSource(np.zeros(NUM_PARAMETERS)))
    declared.set_name("declared_payload")
    builder.Connect(declared.get_output_port(), controller.get_payload_input_port())
    player = None
    if offsets is not None:
        offset_source = builder.AddSystem(TrajectorySource(phases.constant(np.zeros(n))))
        offset_source.set_name("torque_offset")
        builder.Connect(offset_source.get_output_port(), controller.get_torque_offset_input_port())
        player = _OffsetPlayer(offset_source, phases, n)
    builder.Connect(controller.get_actuation_output_port(), world.command_input)
    logger = LogVectorOutput(controller.get_telemetry_output_port(), builder, period)
    state_logger = LogVectorOutput(plant.get_state_output_port(instance), builder, period)
    diagram = builder.Build()

    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    ResetIntegratorFromFlags(simulator, "runge_kutta2", world.time_step_s)
    plant_context = plant.GetMyMutableContextFromRoot(root)
    world.initialise(root, plan.q_start)
    simulator.Initialize()

    tool_frame = task.tool.frame or robot.spec.tool_frame
    tool = plant.GetFrameByName(tool_frame, instance)
    p_FT = np.asarray(task.tool.p_FT, dtype=float)
    payload = Payload(plant, tool, p_FT, task.part) if task.part is not None else None
    declaration = config.payload.declared(robot, task)  # what the robot program tells the controller at grasp
    declared_value = declared.get_mutable_source_value(declared.GetMyMutableContextFromRoot(root))
    reading = _InPositionReading(controller, controller.GetMyContextFromRoot(root), robot, tool_frame, p_FT)
    executive = _Executive(
        simulator,
        world,
        plant_context,
        tool,
        p_FT,
        reading,
        config.divergence_factor * robot.spec.velocity_limits,
        period,
        config.settle_check_ticks,
        progress,
    )

    steps: list[StepRecord] = []
    unsettled: str | None = None  # the first move that timed out (the run goes on)
    segments = {id(segment): k for k, segment in enumerate(plan.segments)}
    tolerances = settle_tolerances(plan.segments, config.fine_entry_tolerance_mm)
    for item in plan.items:
        t0, tick0 = root.get_time(), executive.tick
        if isinstance(item, Event):
            if item.kind == "grasp" and payload is not None:
                payload.attach(plant_context)
                if declaration is not None:
                    declared_value.SetFromVector(declaration)
            elif item.kind == "release" and payload is not None:
                payload.detach(plant_context)
                declared_value.SetFromVector(np.zeros(NUM_PARAMETERS))
            source.UpdateTrajectory(phases.hold(item.q))
            event_ticks = int(np.ceil(item.duration_s / period - 1e-9))
            if player is not None:
                player.start(tick0, None, event_ticks + 1)
            if not executive.advance(event_ticks):
                break
            t1 = root.get_time()
            steps.append(StepRecord(item.step_index, item.name, item.kind, t0, t1, t1, True, None, None))
            continue
        index = segments[id(item)]
        source.UpdateTrajectory(phases.move(index, tick0))
        if player is not None:
            player.start(tick0, offsets[index], phases.ticks(index) + settle_ticks + 1)
        if not executive.advance(phases.ticks(index)):
            break
        t_move_end = root.get_time()
        source.UpdateTrajectory(phases.hold(item.target.q))
        p_target = item.target.X_WT.translation()
        tolerance_mm = tolerances[index]
        settled = executive.settle(p_target, tolerance_mm, config.settle_speed_mm_s, config.held_checks, settle_ticks)
        if executive.failure is not None:
            break
        p_final = executive.true_tool_point()
        final_error_mm = float(1e3 * np.linalg.norm(p_final - p_target))
        steps.append(
            StepRecord(
                item.step_index,
                item.name,
                item.kind,
                t0,
                t_move_end,
                root.get_time(),
                settled,
                tolerance_mm,
                p_target,
                final_error_mm,
            )
        )
        if not settled and unsettled is None:
            unsettled = (
                f"step {item.step_index} ({item.name}) did not settle within {config.settle_timeout_s:g} s: "
                f"final error {final_error_mm:.3g} mm, tolerance {tolerance_mm:g} mm"
            )

    rows = logger.FindLog(root).data().T
    layout = telemetry_layout(n)
    rows = rows[rows[:, layout["t"].start] >= 0.0]  # drop the initial value, logged before the first tick
    rows = rows[np.unique(rows[:, layout["t"].start], return_index=True)[1]]
    columns = {name: rows[:, where].copy() for name, where in layout.items()}
    true_state = _at_ticks(state_logger.FindLog(root), columns["t"][:, 0])
    log = SimulationLog(
        controller=law.name,
        t=columns["t"][:, 0],
        q=true_state[:, :n],
        v=true_state[:, n:],
        q_measured=columns["q"],
        v_measured=columns["v"],
        q_d=columns["q_d"],
        v_d=columns["v_d"],
        a_d=columns["a_d"],
        tau=columns["tau"],
        tau_commanded=columns["tau_commanded"],
        tau_model=columns["tau_model"],
        cell=columns["cell"][:, 0].astype(np.int64),
        clamped=columns["clamped"][:, 0] > 0.5,
        steps=tuple(steps),
        failure=executive.failure or unsettled,
        effort_limits=robot.spec.effort_limits,
        bandwidth_rad_s=np.broadcast_to(gains.bandwidth_rad_s, (n,)).astype(float),
        payload_mass_kg=0.0 if task.part is None else task.part.mass_kg,
        transmission_offset=columns["transmission_offset"],
        torque_offset=columns["torque_offset"],
    )
    log.tool_points.update(executive.tool_points(log.q, log.q_d))
    return log


def _checked_offsets(
    offsets: Sequence[np.ndarray] | None, phases: PlanPhases, segments: int, n: int
) -> list[np.ndarray] | None:
    """Per segment, its torque offsets (rows, n) as float arrays; ConfigError unless there is one finite array per
    segment with at least the segment's trajectory ticks."""
    if offsets is None:
        return None
    if len(offsets) != segments:
        raise ConfigError(
            "simulation", "torque_offsets", f"{len(offsets)} arrays", f"one per plan segment ({segments})"
        )
    out = []
    for index, rows in enumerate(offsets):
        rows = np.asarray(rows, dtype=float)
        ticks = phases.ticks(index)
        if rows.ndim != 2 or rows.shape[1] != n or rows.shape[0] < ticks or not np.all(np.isfinite(rows)):
            raise ConfigError(
                "simulation",
                f"torque_offsets[{index}]",
                f"shape {rows.shape}",
                f"finite values, rows of {n}, at least one per tick of the segment ({ticks})",
            )
        out.append(rows)
    return out


class _OffsetPlayer:
    """Feeds the torque offset source step by step: a move's rows from its first tick, plus what is left of the
    rows started before it (a window that outlasted its settle goes on adding), then zeros."""

    def __init__(self, source, phases: PlanPhases, n: int):
        self._source = source
        self._phases = phases
        self._n = n
        self._playing: tuple[int, np.ndarray] | None = None  # the first tick and rows of what is being played

    def start(self, tick: int, own: np.ndarray | None, reads: int) -> None:
        """At a step's first ``tick``: its own rows (a move's; None for an event) added to the rest of what is
        playing, padded with zeros to at least ``reads`` ticks (the longest the step can last, plus one)."""
        parts = [] if own is None else [own]
        if self._playing is not None:
            first, rows = self._playing
            parts.append(rows[tick - first :])
        played = np.zeros((max([len(part) for part in parts] + [0]), self._n))
        for part in parts:
            played[: len(part)] += part
        self._playing = (tick, played)
        samples = np.vstack([played, np.zeros((max(0, reads - len(played)), self._n))])
        self._source.UpdateTrajectory(self._phases.at_ticks(samples[:, :, None], tick))


def settle_tolerances(moves, fine_entry_mm: float | None) -> list[float]:
    """Per move (in order; each with a ``kind`` and a ``tolerance_mm``: the plan's segments, the task's move
    steps), the settle tolerance (mm) the executive holds it to: the task's, at most ``fine_entry_mm`` for a move
    that a fine move follows (a fine move starts where the move before it was accepted as settled, like a cell's
    in-position zone before a precise move)."""
    tolerances = [move.tolerance_mm for move in moves]
    if fine_entry_mm is not None:
        for k, following in enumerate(moves[1:]):
            if following.kind == "fine":
                tolerances[k] = min(tolerances[k], fine_entry_mm)
    return tolerances


def _at_ticks(state_log, tick_times: np.ndarray) -> np.ndarray:
    """The logged plant state (rows) at each control tick time (the logger samples at the ticks)."""
    times = state_log.sample_times()
    data = state_log.data().T
    unique_times, first = np.unique(times, return_index=True)
    index = np.searchsorted(unique_times, tick_times - 1e-12)
    if np.any(index >= unique_times.size) or np.any(
        np.abs(unique_times[np.minimum(index, unique_times.size - 1)] - tick_times) > 1e-9
    ):
        raise RuntimeError("plant state log does not hold every control tick")
    return data[first[index]].copy()


class _InPositionReading:
    """What the controller's last tick gives the in-position check, from its telemetry: where it believes the tool
    point is (its kinematic model at its reading θ̂ less the transmission offset δ it adds to its setpoint, the
    drive deflection it expects), and whether it commanded some actuator beyond its limit (a drive at its torque
    limit is not holding a position: a loop in a limit cycle at its limits reads in position on average).

    The executive stops the simulator at tick times before that tick's update, so this is the previous tick's
    reading: the one-tick latency of a cell's in-position signal."""

    def __init__(self, controller: TorqueController, controller_context, robot: Robot, frame_name: str, p_FT):
        self._port = controller.get_telemetry_output_port()
        self._context = controller_context
        layout = telemetry_layout(robot.plant.num_velocities())
        self._q, self._offset, self._commanded = layout["q"], layout["transmission_offset"], layout["tau_commanded"]
        self._limits = robot.spec.effort_limits
        frame = robot.plant.GetFrameByName(frame_name, robot.model_instance)
        self._kinematics = ToolPointKinematics(robot.plant, robot.model_instance, frame, p_FT)

    def read(self) -> tuple[np.ndarray, bool]:
        """p_WT (m) at the controller's last reading, and whether that tick saturated some actuator."""
        telemetry = self._port.Eval(self._context)
        saturated = bool(np.any(np.abs(telemetry[self._commanded]) > self._limits))
        return self._kinematics.points((telemetry[self._q] - telemetry[self._offset])[None, :])[0], saturated


class _Executive:
    """Advances the simulator tick by tick in chunks, checking between them for divergence (every
    ``DIVERGENCE_CHECK_S``) and, while settling, whether the controller's reading is in position (every
    ``settle_check_ticks`` control ticks: the resolution of the measured settle times). It counts time in
    control ticks and stops the simulator only at tick times k·T, the very times of the controller's periodic
    events, so the integrator never takes a sliver of a step to meet a stop that floating-point sums of
    durations would have put a rounding error away from a tick."""

    def __init__(
        self,
        simulator,
        world: World,
        plant_context,
        tool,
        p_FT,
        reading: _InPositionReading,
        limit_speed,
        period_s,
        settle_check_ticks,
        progress: Callable[[float], None] | None = None,
    ):
        self._simulator = simulator
        self._world = world
        plant = world.plant
        self._plant = plant
        self._plant_context = plant_context
        self._kinematics = ToolPointKinematics(plant, world.instance, tool, p_FT)
        self._reading = reading
        self._limit_speed = limit_speed
        self._period_s = period_s
        self._settle_ticks = settle_check_ticks
        self._check_ticks = max(1, round(DIVERGENCE_CHECK_S / period_s))
        self.tick = round(simulator.get_context().get_time() / period_s)
        self.failure: str | None = None
        self._progress = progress

    def _advance_to(self, tick: int) -> bool:
        self._simulator.AdvanceTo(tick * self._period_s)
        self.tick = tick
        if self._progress is not None:
            self._progress(tick * self._period_s)
        v = self._plant.GetVelocities(self._plant_context)
        motor = self._world.motor_velocities(self._simulator.get_context())
        for what, speeds in (("joint", v), ("motor", motor)):
            if speeds is not None and not np.all(np.abs(speeds) <= self._limit_speed):  # also false for NaN
                k = int(np.flatnonzero(~(np.abs(speeds) <= self._limit_speed))[0])
                self.failure = (
                    f"diverged at t = {self._simulator.get_context().get_time():.3f} s: {what} {k} "
                    f"speed {speeds[k]:.3g} beyond {self._limit_speed[k]:.3g}"
                )
                break
        return self.failure is None

    def advance(self, ticks: int) -> bool:
        """Run ``ticks`` control ticks on; False if the loop diverged on the way."""
        end = self.tick + ticks
        while self.tick < end:
            if not self._advance_to(min(end, self.tick + self._check_ticks)):
                return False
        return True

    def settle(
        self, p_target: np.ndarray, tolerance_mm: float, speed_mm_s: float, held_checks: int, timeout_ticks: int
    ) -> bool:
        """Hold until the reading has been within tolerance, off the actuators' limits, at ``held_checks`` checks in
        a row and has moved between the first and the last of them at most ``speed_mm_s`` on average (True), or
        until ``timeout_ticks`` (a whole number of checks) have passed or the loop diverged (False)."""
        deadline = self.tick + timeout_ticks
        span_s = (held_checks - 1) * self._settle_ticks * self._period_s
        held: list[np.ndarray] = []  # the readings of the current run of checks in position
        while True:
            p, saturated = self._reading.read()
            inside = not saturated and 1e3 * np.linalg.norm(p - p_target) <= tolerance_mm
            held = held[max(0, len(held) + 1 - held_checks) :] + [p] if inside else []
            if len(held) == held_checks and 1e3 * np.linalg.norm(held[-1] - held[0]) <= speed_mm_s * span_s:
                return True
            if self.tick >= deadline:
                return False
            if not self._advance_to(self.tick + self._settle_ticks):
                return False

    def true_tool_point(self) -> np.ndarray:
        """The tool point in the world (m) in the current simulation state."""
        return self._kinematics.points(self._plant.GetPositions(self._plant_context)[None, :])[0]

    def tool_points(self, q: np.ndarray, q_d: np.ndarray) -> dict[str, np.ndarray]:
        """Tool points (K, 3) for logged actual and desired joint positions, all rows at once."""
        return {name: self._kinematics.points(rows) for name, rows in (("actual", q), ("desired", q_d))}
