"""The world that runs ("truth"), apart from the nominal model the controllers are built from.

Two profiles:

* ``ideal`` — the rigid MultibodyPlant of the robot (rotor inertia as armature), the controller's torque
  applied at once, exact joint positions and velocities read back: the rigid world of the regression test.
* ``realistic`` — per joint the drive of :mod:`~csm_pipeline.world.drives` (one period of computation
  delay, zero-order hold, saturation, current loop, motor inertia, motor-side friction, flexible
  transmission) between the controller and a rigid link-side plant without rotor inertia, and the motor
  encoders of :mod:`~csm_pipeline.world.sensors` as the only measurement.

Either profile can carry model error (:mod:`~csm_pipeline.world.model_error`): the plant's link inertias
are the perturbed ones, set in the simulation context; in the realistic world the drives (stiffness, damping,
motor inertia, friction) are the perturbed ones too. :func:`build_world` adds the world to a diagram;
:class:`World` holds its handles: ``command_input`` (the controller's torque, n), ``measurement_output``
([θ̂, v̂], 2n: what a controller sees), the plant (the true link state) and the drives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Context, DiagramBuilder
from pydrake.systems.primitives import Integrator, MatrixGain, Multiplexer

from csm_pipeline.errors import ConfigError
from csm_pipeline.robots import Robot, add_robot_model
from csm_pipeline.robots.drive import DriveParameters
from csm_pipeline.robots.loader import actuated_joints, apply_drive_armature, joint_actuators
from csm_pipeline.world.drives import FlexibleDrives
from csm_pipeline.world.model_error import (
    DrivePerturbation,
    check_friction_error,
    check_model_error,
    draw_drive_perturbation,
    draw_perturbations,
    link_extents,
    perturbed,
)
from csm_pipeline.world.sensors import MotorEncoders

WORLD_PROFILES = ("ideal", "realistic")
DEFAULT_MODEL_ERROR = 0.1
# The realistic world's step: the control period over a power of two (drive steps and ticks then coincide exactly),
# small enough for the fastest drive mode and for the motors' stick-slip (docs/world.md#the-step says why 8).
MODE_STEP = 0.2
MIN_STEPS_PER_PERIOD = 8
# A resolution world's change of the motors' Coulomb friction, relative: far below what a cell could hold or
# measure, enough to move a discrete event (docs/world.md#what-a-figure-resolves).
RESOLUTION_STEP = 1e-6
MAX_FRICTION_CHANGE = 1e-3


def resolution_changes(count: int) -> tuple[float, ...]:
    """The friction changes of ``count`` worlds that differ by physically nothing: 0 (the world itself), then
    +1, −1, +2, −2, … × ``RESOLUTION_STEP``."""
    return tuple((-1) ** (j + 1) * ((j + 1) // 2) * RESOLUTION_STEP for j in range(count))


@dataclass(frozen=True)
class WorldConfig:
    """``profile``: ideal or realistic; ``model_error`` F (links; the realistic world's drives too);
    ``friction_error`` F_f (the realistic world's friction; 0: the datasheet's, the commands default to
    ``DEFAULT_FRICTION_ERROR``); ``seed`` of the draws; ``friction_change``: the realistic world's motors' Coulomb
    friction times 1 + this after the draws (a world of :func:`resolution_changes`; 0: the seed's own)."""

    profile: str = "realistic"
    model_error: float = DEFAULT_MODEL_ERROR
    seed: int = 0
    friction_error: float = 0.0
    friction_change: float = 0.0

    def checked(self) -> WorldConfig:
        """The values alone (profile, model error, seed), without a robot."""
        if self.profile not in WORLD_PROFILES:
            raise ConfigError("--world", "world", self.profile, f"allowed: {', '.join(WORLD_PROFILES)}")
        check_model_error(self.model_error)
        check_friction_error(self.friction_error)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError("--seed", "seed", self.seed, "must be an integer >= 0")
        change = self.friction_change
        if isinstance(change, bool) or not isinstance(change, (int, float)) or not abs(change) <= MAX_FRICTION_CHANGE:
            raise ConfigError(
                "world", "friction_change", change, f"must be a number within ±{MAX_FRICTION_CHANGE:g} (relative)"
            )
        return self

    def validated(self, robot: Robot) -> WorldConfig:
        self.checked()
        if self.profile == "realistic" and robot.spec.drive is None:
            where = robot.description.description_path or robot.spec.model_path
            raise ConfigError(
                str(where),
                "drive",
                None,
                "the realistic world needs a drive: section (motor inertia, stiffness, friction, "
                "encoders per joint); use --world ideal",
            )
        return self


@dataclass(frozen=True)
class TruthPlant:
    """The world's finalised link-side plant (rotor inertia on the link only in the ideal world), the
    model-error inertias to set in its context and, in the realistic world, its drives (the datasheet's with the
    drive draw applied)."""

    plant: MultibodyPlant
    instance: object
    link_inertias: dict
    perturbations: tuple
    drive: DriveParameters | None = None
    drive_perturbation: DrivePerturbation | None = None

    def set_inertias(self, plant_context: Context) -> None:
        for name, inertia in self.link_inertias.items():
            self.plant.GetBodyByName(name, self.instance).SetSpatialInertiaInBodyFrame(plant_context, inertia)


@dataclass
class World:
    """The world in a diagram: its truth plant, the port the controller's torque goes to, the port of what
    the controller reads, and (realistic) the drives and encoders; ``time_step_s`` of the integration."""

    config: WorldConfig
    truth: TruthPlant
    command_input: object
    measurement_output: object
    drive: DriveParameters | None
    drives: FlexibleDrives | None
    encoders: MotorEncoders | None
    time_step_s: float

    @property
    def plant(self) -> MultibodyPlant:
        return self.truth.plant

    @property
    def instance(self):
        return self.truth.instance

    def initialise(self, root: Context, q0: np.ndarray) -> None:
        """The world at rest at link position ``q0``: the model-error inertias set, and in the realistic
        world the transmissions carrying the static load, the amplifiers holding it (so the arm holds
        still until the first command arrives)."""
        plant_context = self.plant.GetMyMutableContextFromRoot(root)
        self.truth.set_inertias(plant_context)
        self.plant.SetPositions(plant_context, self.instance, q0)
        if self.drives is None:
            return
        limits = self.drives.effort_limits
        held = np.clip(-self.plant.CalcGravityGeneralizedForces(plant_context), -limits, limits)
        motor = np.asarray(q0, dtype=float) + held / self.drive.stiffness
        self.drives.set_state(self.drives.GetMyMutableContextFromRoot(root), motor, held)
        self.encoders.set_state(self.encoders.GetMyMutableContextFromRoot(root), motor)

    def motor_velocities(self, root: Context) -> np.ndarray | None:
        if self.drives is None:
            return None
        n = self.plant.num_velocities()
        return self.drives.get_motor_state_output_port().Eval(self.drives.GetMyContextFromRoot(root))[n:]


def truth_plant(robot: Robot, config: WorldConfig) -> TruthPlant:
    plant = MultibodyPlant(time_step=0.0)
    plant.set_name("truth")
    instance = add_robot_model(plant, robot.description)
    plant.Finalize()
    if config.profile == "realistic":
        actuators = joint_actuators(plant, instance)
        for joint in actuated_joints(plant, instance):
            actuators[joint.index()].set_default_rotor_inertia(0.0)  # the rotors spin in the drives
    else:
        apply_drive_armature(plant, instance, robot.description)
    extents = link_extents(plant, instance)
    draws = draw_perturbations(extents, config.model_error, config.seed) if config.model_error > 0 else ()
    inertias = {d.body: perturbed(plant.GetBodyByName(d.body, instance).default_spatial_inertia(), d) for d in draws}
    if config.profile != "realistic":
        return TruthPlant(plant, instance, inertias, draws)
    drive_draw = None
    if config.model_error > 0 or config.friction_error > 0:
        drive_draw = draw_drive_perturbation(
            robot.spec.num_joints, config.model_error, config.friction_error, config.seed
        )
    drive = robot.spec.drive if drive_draw is None else drive_draw.apply(robot.spec.drive)
    if config.friction_change:
        drive = replace(drive, coulomb_friction=drive.coulomb_friction * (1.0 + config.friction_change))
    return TruthPlant(plant, instance, inertias, draws, drive, drive_draw)


def build_world(
    builder: DiagramBuilder,
    robot: Robot,
    config: WorldConfig,
    period_s: float,
    link_inertia_range: tuple[np.ndarray, np.ndarray] | None = None,
    step_s: float | None = None,
) -> World:
    """Add the world of ``config`` to ``builder``. ``link_inertia_range``: per joint, the smallest and
    largest link-side diagonal inertia the run will meet (for the integration step; default: at home);
    ``step_s``: the realistic world's step instead of :func:`integration_step`'s (a whole fraction of the
    period; for convergence studies)."""
    config = config.validated(robot)
    truth = truth_plant(robot, config)
    plant, instance = builder.AddSystem(truth.plant), truth.instance
    if config.profile == "ideal":
        return World(
            config,
            truth,
            plant.get_actuation_input_port(instance),
            plant.get_state_output_port(instance),
            None,
            None,
            None,
            period_s,
        )
    drive = truth.drive
    if link_inertia_range is None:
        home = link_side_inertia(robot, np.asarray(robot.spec.home_q))
        link_inertia_range = (home, home)
    step = (
        integration_step(period_s, drive, link_inertia_range[0])
        if step_s is None
        else check_world_step(period_s, step_s)
    )
    n = robot.spec.num_joints
    drives = builder.AddSystem(FlexibleDrives(drive, robot.spec.effort_limits, period_s, step))
    encoders = builder.AddSystem(MotorEncoders(drive.encoder_resolution, period_s))
    # τ_s = K (θ_m − q) + D (θ̇_m − q̇) from [q, q̇, θ_m, θ̇_m], in C++ (the integrator evaluates it often).
    states = builder.AddSystem(Multiplexer([2 * n, 2 * n]))
    K, D = np.diag(drive.stiffness), np.diag(drive.damping)
    transmission = builder.AddSystem(MatrixGain(np.hstack([-K, -D, K, D])))
    transmission.set_name("transmission")
    builder.Connect(plant.get_state_output_port(instance), states.get_input_port(0))
    builder.Connect(drives.get_motor_state_output_port(), states.get_input_port(1))
    builder.Connect(states.get_output_port(0), transmission.get_input_port())
    builder.Connect(transmission.get_output_port(), plant.get_actuation_input_port(instance))
    impulse = builder.AddSystem(Integrator(n))
    impulse.set_name("transmitted_impulse")
    builder.Connect(transmission.get_output_port(), impulse.get_input_port())
    builder.Connect(impulse.get_output_port(), drives.get_transmitted_impulse_input_port())
    builder.Connect(drives.get_motor_state_output_port(), encoders.get_motor_state_input_port())
    return World(
        config,
        truth,
        drives.get_command_input_port(),
        encoders.get_measured_state_output_port(),
        drive,
        drives,
        encoders,
        step,
    )


def link_side_inertia(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Diagonal of the link-side mass matrix at q (the nominal model without its rotor inertia)."""
    context = robot.plant.CreateDefaultContext()
    robot.plant.SetPositions(context, q)
    return np.diag(robot.plant.CalcMassMatrix(context)) - robot.spec.armature


def drive_mode_frequencies(drive, link_inertia: np.ndarray) -> np.ndarray:
    """Per joint, the free (motor-free) transmission mode ω = √(K (1/J_m + 1/J_l)) (rad/s)."""
    return np.sqrt(drive.stiffness * (1.0 / drive.motor_inertia + 1.0 / np.asarray(link_inertia, dtype=float)))


def integration_step(period_s: float, drive, smallest_link_inertia: np.ndarray) -> float:
    """The world's step (s): the control period over the smallest power of two, at least
    MIN_STEPS_PER_PERIOD, that keeps the fastest drive mode at ω h ≤ MODE_STEP."""
    omega = float(np.max(drive_mode_frequencies(drive, smallest_link_inertia)))
    needed = max(float(MIN_STEPS_PER_PERIOD), period_s * omega / MODE_STEP)
    return period_s / 2 ** math.ceil(math.log2(needed) - 1e-9)


def check_world_step(period_s: float, step_s: float) -> float:
    """A world step must be the control period over a power of two (see MODE_STEP's comment)."""
    ratio = period_s / step_s if step_s > 0 and math.isfinite(step_s) else 0.0
    steps = round(ratio)
    if steps < 1 or steps & (steps - 1) or not math.isclose(ratio, steps, rel_tol=1e-12):
        raise ConfigError(
            "simulation",
            "world_step_s",
            step_s,
            f"must be the control period {period_s:g} s over a power of two (1, 2, 4, ...)",
        )
    return period_s / steps
