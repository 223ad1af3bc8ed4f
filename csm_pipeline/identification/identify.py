"""The ``identify`` command: identify an arm from its own motion and write the model it found.

:func:`identify_robot` designs the excitation on the datasheet model, runs it and a validation trajectory (another
Fourier series, not used for fitting) in closed loop in the chosen world under the ``pd`` servo at ``max``,
estimates the base parameters (IDIM-WLS) from what the controller measured, fits a physically consistent full
model to them, and writes ``identify.json``, the robot folder ``robot/`` and the report documents it is given.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from csm_pipeline.errors import ConfigError, InfeasibleMotionError
from csm_pipeline.execution.max_servo import MaxServo, max_servo
from csm_pipeline.identification.closed_loop import Telemetry, run_excitation
from csm_pipeline.identification.consistent import ConsistentFit, consistent_parameters
from csm_pipeline.identification.description import (
    DESCRIPTION_FILE,
    identified_description,
    identified_urdf,
)
from csm_pipeline.identification.estimation import (
    BaseParameters,
    Estimate,
    base_parameters,
    random_states,
    weighted_least_squares,
)
from csm_pipeline.identification.excitation import ExcitationDesign, design_excitation
from csm_pipeline.identification.measurement import Measurement, measure
from csm_pipeline.identification.regressor import Regressor, drake_parameters
from csm_pipeline.io.atomic import write_atomically
from csm_pipeline.io.run_store import (
    IDENTIFY_FILE,
    ROBOT_FOLDER,
    job_directory,
    new_run_dir,
    refuse_existing,
    write_json,
)
from csm_pipeline.robots import Robot, RobotSpec, load_robot
from csm_pipeline.world import DEFAULT_MODEL_ERROR, WorldConfig
from csm_pipeline.world.model_error import DEFAULT_FRICTION_ERROR
from csm_pipeline.world.truth import truth_plant

VALIDATION_SEED = 1  # the validation trajectory's coefficients: another seeded draw, not optimised


@dataclass(frozen=True)
class IdentifyRequest:
    """What to identify and on which world (``world`` None: realistic if the robot has drives, else ideal), and
    the excitation: ``harmonics``, base ``period_s`` (s), ``periods`` measured after the ramp period (and
    ``validation_periods`` of the validation trajectory); ``control_period_s`` (s) of the servo and the log;
    ``optimise``: refine the excitation's coefficients (False: the best seeded random draw, seconds quicker)."""

    robot: str
    world: str | None = None
    model_error: float = DEFAULT_MODEL_ERROR
    friction_error: float = DEFAULT_FRICTION_ERROR
    seed: int = 0
    harmonics: int = 5
    period_s: float = 10.0
    periods: int = 4
    validation_periods: int = 2
    control_period_s: float = 1e-3
    optimise: bool = True

    def world_config(self, robot: Robot) -> WorldConfig:
        profile = self.world or ("realistic" if robot.spec.drive is not None else "ideal")
        for name, low in (("harmonics", 1), ("periods", 1), ("validation_periods", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ConfigError(f"--{name.replace('_', '-')}", name, value, f"must be an integer >= {low}")
        for name in ("period_s", "control_period_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError("identify", name, value, "must be a finite number > 0 (s)")
        ticks = self.period_s / self.control_period_s
        if abs(ticks - round(ticks)) > 1e-9 * ticks:
            raise ConfigError("identify", "period_s", self.period_s, "must be a whole number of control periods")
        return WorldConfig(profile, self.model_error, self.seed, self.friction_error).validated(robot)


@dataclass(frozen=True)
class IdentifyOutcome:
    """``summary``: identify.json's content; ``validation``: the validation period's time (s) and torques (N·m or
    N; measured, datasheet model, identified consistent model), for the figure; the written paths."""

    summary: dict
    validation: dict[str, np.ndarray]
    out_dir: Path
    robot_dir: Path
    written: list[Path] = field(default_factory=list)


def _relative_rms(measured: np.ndarray, predicted: np.ndarray) -> np.ndarray:
    """Per joint, RMS of the error over RMS of the measured torque."""
    return np.sqrt(np.mean((measured - predicted) ** 2, axis=0) / np.mean(measured**2, axis=0))


def _over_joints(errors: np.ndarray) -> float:
    """The joints' relative RMS errors combined as their RMS (every joint counts alike, whatever its torque)."""
    return float(np.sqrt(np.mean(errors**2)))


def _finite(values: np.ndarray) -> list:
    return [float(x) if math.isfinite(x) else None for x in np.asarray(values, dtype=float)]


def check_excitation_run(telemetry: Telemetry, robot: Robot, what: str) -> None:
    """An excitation must stay within the joints' position limits and never saturate an actuator."""
    spec = robot.spec
    names = spec.joint_names
    low = telemetry.q_true < spec.position_lower
    high = telemetry.q_true > spec.position_upper
    if np.any(low | high):
        tick, k = np.argwhere(low | high)[0]
        raise InfeasibleMotionError(
            f"the {what} trajectory left joint {names[k]}'s position limits [{spec.position_lower[k]:.4g}, "
            f"{spec.position_upper[k]:.4g}] at t = {telemetry.t[tick]:.3f} s ({telemetry.q_true[tick, k]:.4g}): "
            f"lower the amplitude (fewer harmonics or a longer --period)"
        )
    saturated = np.abs(telemetry.tau_commanded) > spec.effort_limits
    if np.any(saturated):
        tick, k = np.argwhere(saturated)[0]
        raise InfeasibleMotionError(
            f"the {what} trajectory saturated joint {names[k]} at t = {telemetry.t[tick]:.3f} s (commanded "
            f"{telemetry.tau_commanded[tick, k]:.4g}, effort limit {spec.effort_limits[k]:.4g})"
        )


@dataclass(frozen=True)
class _Findings:
    """What an identification found, before it is written: the designs and their runs' measurement, the base
    parameters, their estimate and the consistent fit, the datasheet's and the world's π, the validation errors."""

    request: IdentifyRequest
    spec: RobotSpec
    world_record: dict
    design: ExcitationDesign
    validation_design: ExcitationDesign
    servo: MaxServo
    fitting: Measurement
    base: BaseParameters
    estimate: Estimate
    fit: ConsistentFit
    datasheet: np.ndarray
    true_pi: np.ndarray
    errors: dict[str, np.ndarray]

    def summary(self, description_path: Path) -> dict:
        """identify.json's content (without the run time)."""
        names, n = self.spec.joint_names, self.spec.num_joints
        base, estimate, fit, design = self.base, self.estimate, self.fit, self.design
        rsd = estimate.relative_standard_deviation_percent
        least_squares = np.full(len(fit.pi), np.nan)  # β̂ at the base columns (friction never groups)
        least_squares[base.columns] = estimate.beta

        def per_joint(values: np.ndarray, kind: int) -> dict:
            return dict(zip(names, _finite(values[(10 + kind) * n : (11 + kind) * n]), strict=True))

        friction = {
            name: {
                "identified": per_joint(fit.pi, kind),
                "least_squares": per_joint(least_squares, kind),
                "world": per_joint(self.true_pi, kind),
                "datasheet": per_joint(self.datasheet, kind),
            }
            for kind, name in ((1, "viscous"), (2, "coulomb"))
        }
        true_beta = base.of(self.true_pi)
        return {
            "robot": self.spec.name,
            "world": self.world_record,
            "excitation": {
                "harmonics": self.request.harmonics,
                "period_s": self.request.period_s,
                "periods": self.request.periods,
                "ramp_periods": 1,
                "criterion": "condition number of the base regressor with unit-norm columns",
                "condition_number": design.condition_number,
                "validation_condition_number": self.validation_design.condition_number,
                "velocity_ratio": dict(zip(names, design.velocity_ratio.tolist(), strict=True)),
                "acceleration_ratio": dict(zip(names, design.acceleration_ratio.tolist(), strict=True)),
                "datasheet_effort_ratio": dict(zip(names, design.effort_ratio.tolist(), strict=True)),
                "coefficients": design.excitation.to_dict(),
            },
            "servo": {
                "controller": "pd",
                "rule": self.servo.rule,
                "bandwidth_rad_s": dict(zip(names, self.servo.gains.bandwidth_rad_s.tolist(), strict=True)),
            },
            "measurement": {
                "signals": "motor encoder positions and applied torques at the control rate",
                "filter": f"zero-phase Butterworth, order 4, {self.fitting.cutoff_hz:g} Hz, periods averaged",
                "cutoff_hz": self.fitting.cutoff_hz,
                "samples_per_period": len(self.fitting.t),
            },
            "base_parameters": [
                {
                    "name": name,
                    "grouping": grouping,
                    "estimate": float(b),
                    "relative_std_percent": s,
                    "world": float(t),
                    "consistent": float(c),
                }
                for name, grouping, b, s, t, c in zip(
                    base.names, base.groupings, estimate.beta, _finite(rsd), true_beta, fit.beta, strict=True
                )
            ],
            "weighted_condition_number": estimate.condition_number,
            "joint_torque_sigma": dict(zip(names, estimate.joint_sigma.tolist(), strict=True)),
            "consistent_fit": {
                "max_deviation_sigma": fit.max_deviation_sigma,
                "max_relative_deviation": fit.max_relative_deviation,
            },
            "friction": friction,
            "validation_error": {
                name: {"per_joint": dict(zip(names, e.tolist(), strict=True)), "over_joints": _over_joints(e)}
                for name, e in self.errors.items()
            },
            "error_ratio": _over_joints(self.errors["consistent"]) / _over_joints(self.errors["datasheet"]),
            "robot_description": str(description_path),
        }


def datasheet_parameters(robot: Robot, profile: str) -> np.ndarray:
    """π (13 n) of the datasheet model as the controllers know it: the nominal links and armature, and on the
    realistic world the drives' friction (the ideal world has none)."""
    drive = robot.spec.drive if profile == "realistic" else None
    return drake_parameters(
        robot.plant,
        robot.plant.CreateDefaultContext(),
        robot.model_instance,
        robot.spec.armature,
        None if drive is None else drive.viscous_friction,
        None if drive is None else drive.coulomb_friction,
    )


def world_parameters(robot: Robot, world: WorldConfig) -> np.ndarray:
    """π (13 n) of the world itself: its links with their model error, its motor inertia and friction (the
    simulator's truth, for the report; the ideal world has the datasheet's armature and no friction)."""
    truth = truth_plant(robot, world)
    context = truth.plant.CreateDefaultContext()
    truth.set_inertias(context)
    if world.profile != "realistic":
        return drake_parameters(truth.plant, context, truth.instance, robot.spec.armature)
    return drake_parameters(
        truth.plant,
        context,
        truth.instance,
        truth.drive.motor_inertia,
        truth.drive.viscous_friction,
        truth.drive.coulomb_friction,
    )


def identify_robot(
    request: IdentifyRequest,
    out_dir: Path | None = None,
    *,
    documents: Callable[[IdentifyOutcome], dict[str, bytes]] | None = None,
    progress: Callable[[str], None] | None = None,
) -> IdentifyOutcome:
    """Identify ``request.robot`` and write the results to ``out_dir`` (default ``runs/identify-<robot>-<time>``).
    ``documents(outcome)``: report files to write beside identify.json (name → content); ``progress``: told each
    stage as it starts."""
    started = time.perf_counter()
    say = progress or (lambda message: None)
    robot = load_robot(request.robot)
    world = request.world_config(robot)
    spec, n = robot.spec, robot.spec.num_joints
    directory = new_run_dir(f"identify-{spec.name}") if out_dir is None else Path(out_dir)
    with job_directory(directory, "identify", created=out_dir is None):
        refuse_existing(directory, (IDENTIFY_FILE, ROBOT_FOLDER))
        realistic = world.profile == "realistic"
        regressor = Regressor(robot)
        base = base_parameters(
            regressor(*random_states(spec.position_lower, spec.position_upper)).reshape(-1, regressor.num_parameters),
            regressor.parameter_names,
        )
        datasheet = datasheet_parameters(robot, world.profile)
        say(f"designing the excitation ({request.harmonics} harmonics, {request.period_s:g} s)")
        design = design_excitation(
            spec, regressor, base, datasheet, request.harmonics, request.period_s, optimise=request.optimise
        )
        validation_design = design_excitation(
            spec, regressor, base, datasheet, request.harmonics, request.period_s, seed=VALIDATION_SEED, optimise=False
        )
        samples = np.linspace(0.0, 2.0 * request.period_s, 400)
        configurations = np.vstack([d.excitation.sample(samples)[0] for d in (design, validation_design)])
        servo = max_servo(robot, world.profile, request.control_period_s, configurations)
        inertia_range = (servo.inertia_min, servo.inertia_max)
        runs = {}
        for what, chosen, periods in (
            ("excitation", design, request.periods),
            ("validation", validation_design, request.validation_periods),
        ):
            say(f"running the {what} trajectory: {(periods + 1) * request.period_s:g} s on the {world.profile} world")
            telemetry = run_excitation(
                robot, world, chosen.excitation, periods, servo.gains, request.control_period_s, inertia_range
            )
            check_excitation_run(telemetry, robot, what)
            runs[what] = measure(
                telemetry, regressor, request.period_s, request.harmonics, request.control_period_s, delayed=realistic
            )
        say("estimating")
        fitting, checking = runs["excitation"], runs["validation"]
        estimate = weighted_least_squares(base.regressor(fitting.Y), fitting.tau)
        fit = consistent_parameters(base, estimate, datasheet, n)

        true_pi = world_parameters(robot, world)
        predicted = {
            "datasheet": checking.Y @ datasheet,
            "identified": base.regressor(checking.Y) @ estimate.beta,
            "consistent": checking.Y @ fit.pi,
        }
        errors = {name: _relative_rms(checking.tau, tau) for name, tau in predicted.items()}

        robot_dir = directory / ROBOT_FOLDER
        model_file = spec.model_path.stem + "_identified.urdf"
        world_record = {
            "profile": world.profile,
            "model_error": world.model_error,
            "friction_error": world.friction_error if realistic else None,
            "seed": world.seed,
        }
        source = (
            f"identified by csm-pipeline identify from {spec.name} on the {world.profile} world (model error "
            f"{world.model_error:g}, friction error {world.friction_error if realistic else 0:g}, seed "
            f"{world.seed})"
        )
        findings = _Findings(
            request,
            spec,
            world_record,
            design,
            validation_design,
            servo,
            fitting,
            base,
            estimate,
            fit,
            datasheet,
            true_pi,
            errors,
        )
        summary = findings.summary(robot_dir / DESCRIPTION_FILE)
        urdf = identified_urdf(robot, fit.pi)
        description = identified_description(robot, fit.pi, model_file, world_record, source)
        written = []
        for name, text in ((model_file, urdf), (DESCRIPTION_FILE, description)):
            write_atomically(robot_dir / name, lambda stream, text=text: stream.write(text.encode()))
            written.append(robot_dir / name)
        summary["run_time_s"] = time.perf_counter() - started
        outcome = IdentifyOutcome(
            summary, {"t": checking.t, "measured": checking.tau, **predicted}, directory, robot_dir, written
        )
        for name, content in (documents(outcome) if documents is not None else {}).items():
            write_atomically(directory / name, lambda stream, content=content: stream.write(content))
            written.append(directory / name)
        write_json(directory / IDENTIFY_FILE, summary)
        written.append(directory / IDENTIFY_FILE)
    return outcome
