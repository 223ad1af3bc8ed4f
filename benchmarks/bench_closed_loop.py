"""Closed loop on both worlds: real-time factor per controller, per-tick costs, step convergence, whole run.

Prints figures measured in one run, each a median of ``--repeat`` (default 3, at least 3) repetitions,
controllers interleaved so that a noisy slice of the shared machine does not decide one controller's figure;
a ratio is formed within each repetition (side by side), then its median taken, with the spread of the runs:

* real-time factor (simulated s per wall s) of each controller on ``assembly_task`` at speed 2.0, 1 kHz, on the
  ideal and the realistic world; targets >= 20x (csm, ideal) and >= 10x (csm, realistic); next to it the floor,
  what the rigid plant alone costs integrated at the world's step;
* per-tick cost of the controller update alone (the LeafSystem callback) csm / computed-torque, target <= 1.2x;
* convergence of the realistic world's integration: csm's fine-move max error at the world's step and at half
  of it, each on an ensemble of five worlds whose motors' Coulomb friction differs by 0, ±1e-4, ±1e-3 (the error
  is set by discrete events, encoder counts and stick-slip, so any perturbation moves it a little): the
  step's bias (the difference of the ensembles' means) must be within the ensembles' spread, or < 1 %;
* the run's table held once in memory (no float64 working copy beside the stored values);
* wall time and peak memory of the whole default ``run`` (all controllers, cached table and plan, ``--no-record``)
  on each world, run as the CLI in a process of its own, the worlds interleaved; targets <= 4 s (ideal),
  <= 30 s (realistic), <= 1.5 GB; and the time that process spends importing modules (``-X importtime``,
  top-level imports, lazy ones included), target <= 0.5 s.

Beside two targets, what bounds them from below, measured in the same run: under the realistic loop, the rigid
plant integrated as the world integrates it, and Drake's cheapest way to step the same plant at the same step
(its discrete plant, TAMSI, no contact: one solve a step instead of RK2's two derivatives); under the imports,
a process that imports only numpy and the pydrake modules a run simulates with.

Run: python benchmarks/bench_closed_loop.py [--task assembly_task] [--speed 2.0] [--repeat 3] [--table-cells N]
(``--table-cells``: the run's table design's cell budget, as ``run --table-cells``, in every figure here)
"""

from __future__ import annotations

import argparse
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from pydrake.multibody.plant import DiscreteContactApproximation, MultibodyPlant
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from csm_pipeline.execution import controller_system
from csm_pipeline.execution.control_laws import PAPER_TABLE
from csm_pipeline.execution.max_servo import nominal_inertia
from csm_pipeline.execution.metrics import run_metrics
from csm_pipeline.execution.simulate import simulate
from csm_pipeline.io.table_store import load_or_build
from csm_pipeline.planning.planner import plan_task
from csm_pipeline.robots import load_robot
from csm_pipeline.robots.loader import add_robot_model
from csm_pipeline.study.requests import ALL_CONTROLLERS, RunRequest
from csm_pipeline.study.setup import (
    drive_feedforward,
    make_law,
    servo_settings,
    simulation_config,
    table_request,
)
from csm_pipeline.tasks import load_task
from csm_pipeline.world import WorldConfig, build_world
from csm_pipeline.world.task_analysis import analyse_task_world


class UpdateTimer:
    """Wraps TorqueController._update to accumulate its wall time."""

    def __init__(self):
        self.seconds = 0.0
        self.calls = 0
        self._original = controller_system.TorqueController._update

    def __enter__(self):
        original = self._original

        def timed(system, context, discrete_state):
            start = time.perf_counter()
            original(system, context, discrete_state)
            self.seconds += time.perf_counter() - start
            self.calls += 1

        controller_system.TorqueController._update = timed
        return self

    def __exit__(self, *exc):
        controller_system.TorqueController._update = self._original


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="assembly_task")
    parser.add_argument("--speed", type=float, default=2.0)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--table-cells", type=int, default=None)
    args = parser.parse_args()
    cells = [] if args.table_cells is None else ["--table-cells", str(args.table_cells)]

    task = load_task(args.task)
    robot = load_robot(task.robot)
    plan = plan_task(task, args.speed)
    nominal = nominal_inertia(robot)
    paper = load_or_build(robot, PAPER_TABLE)
    for profile in ("ideal", "realistic"):
        request = RunRequest(args.task, args.speed, world=profile, table_cells=args.table_cells).validated()
        table = load_or_build(robot, table_request(request, robot))
        world = analyse_task_world(robot, request.world_config(robot), plan, task, request.period_s)
        servo = servo_settings(request, robot, table, nominal, world, task)
        config = simulation_config(request, robot, world)
        rtf: dict[str, list[float]] = {name: [] for name in ALL_CONTROLLERS}
        update: dict[str, list[float]] = {name: [] for name in ALL_CONTROLLERS}
        for _ in range(args.repeat):
            for name in ALL_CONTROLLERS:
                law = make_law(name, robot, table, request.lookup, nominal, paper)
                gains = servo.gains(name, robot.spec.effort_limits)
                feedforward = drive_feedforward(name, request, robot, profile)
                with UpdateTimer() as timer:
                    start = time.perf_counter()
                    log = simulate(plan, robot, task, law, gains, config, feedforward)
                    wall = time.perf_counter() - start
                rtf[name].append(float(log.t[-1]) / wall)
                update[name].append(timer.seconds / timer.calls)
        print(f"{profile} world (step {world.time_step_s * 1e6:.0f} us), median of {args.repeat}:")
        for name in ALL_CONTROLLERS:
            print(
                f"  {name:>16}: real-time factor {statistics.median(rtf[name]):5.1f}x "
                f"(runs {', '.join(f'{r:.1f}' for r in rtf[name])}); controller update "
                f"{statistics.median(update[name]) * 1e6:5.1f} us/tick"
            )
        target = 20.0 if profile == "ideal" else 10.0
        floors = [plant_floor(robot, request.period_s, world.time_step_s) for _ in range(args.repeat)]
        floor = statistics.median(floors)
        print(
            f"  the floor: the plant alone (held torque, Drake's fixed-step RK2 at {world.time_step_s * 1e6:.0f} us) "
            f"costs {floor * 1e6:.1f} us per simulated ms (runs {', '.join(f'{f * 1e6:.1f}' for f in floors)}): at "
            f"most {1e-3 / floor:.1f}x real time with a controller that cost nothing"
        )
        if profile == "realistic":
            stepped = [discrete_plant_floor(robot, request.period_s, world.time_step_s) for _ in range(args.repeat)]
            cheapest = statistics.median(stepped)
            print(
                f"  Drake's cheapest step of that plant: its discrete plant (TAMSI, no contact) at "
                f"{world.time_step_s * 1e6:.0f} us costs {cheapest * 1e6:.1f} us per simulated ms (runs "
                f"{', '.join(f'{f * 1e6:.1f}' for f in stepped)}): at most {1e-3 / cheapest:.1f}x real time before "
                f"drives, sensors and controller"
            )
        csm = statistics.median(rtf["csm"])
        ratios = [c / t for c, t in zip(update["csm"], update["computed-torque"], strict=True)]
        ratio = statistics.median(ratios)
        print(
            f"  csm real-time factor {csm:.1f}x (target >= {target:g}x: {'met' if csm >= target else 'NOT met'}); "
            f"update csm / computed-torque {ratio:.2f}x (runs {', '.join(f'{r:.2f}' for r in ratios)}; "
            f"target <= 1.2x: {'met' if ratio <= 1.2 else 'NOT met'})"
        )
        held = sum(
            part.values.nbytes + (0 if part._values64 is part.values else part._values64.nbytes)
            for part in (*table.tables, *(table.payload.tables if table.payload else ()))
        )
        stored = sum(part.values.nbytes for part in (*table.tables, *(table.payload.tables if table.payload else ())))
        print(
            f"  the run's table: {stored / 2**20:.1f} MB stored, {held / 2**20:.1f} MB held while evaluating "
            f"({'held once' if held == stored else 'NOT held once'})"
        )
        if profile == "realistic":
            convergence(
                plan,
                robot,
                task,
                make_law("csm", robot, table, request.lookup, nominal),
                servo.gains("csm", robot.spec.effort_limits),
                config,
                world.time_step_s,
                drive_feedforward("csm", request, robot, profile),
            )

    # The whole run as a user starts it, in a process of its own, so that its peak memory is its own.
    cli = Path(sys.executable).with_name("csm-pipeline")
    walls: dict[str, list[float]] = {"ideal": [], "realistic": []}
    imports: list[float] = []
    with tempfile.TemporaryDirectory() as scratch:  # a warm cache: the table and the plan made before timing
        subprocess.run(
            [
                str(cli),
                "run",
                args.task,
                "--speed",
                str(args.speed),
                "--world",
                "ideal",
                "--no-record",
                *cells,
                "--out",
                str(Path(scratch) / "run"),
            ],
            check=True,
            capture_output=True,
        )
    for _ in range(args.repeat):
        for profile in walls:
            with tempfile.TemporaryDirectory() as scratch:
                command = [
                    sys.executable,
                    "-X",
                    "importtime",
                    str(cli),
                    "run",
                    args.task,
                    "--speed",
                    str(args.speed),
                    "--world",
                    profile,
                    "--no-record",
                    *cells,
                    "--out",
                    str(Path(scratch) / "run"),
                ]
                start = time.perf_counter()
                done = subprocess.run(command, check=True, capture_output=True, text=True)
                walls[profile].append(time.perf_counter() - start)
                if profile == "ideal":
                    imports.append(import_seconds(done.stderr))
    for profile, bound in (("ideal", 4.0), ("realistic", 30.0)):
        wall = statistics.median(walls[profile])
        print(
            f"whole default run, {profile} world ({len(ALL_CONTROLLERS)} controllers, cached table and plan, "
            "--no-record): "
            f"median {wall:.1f} s wall (runs {', '.join(f'{w:.1f}' for w in walls[profile])}; target <= {bound:g} s: "
            f"{'met' if wall <= bound else 'NOT met'})"
        )
    peak_gb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 2**20
    print(
        f"peak memory of a run's process {peak_gb:.2f} GB (target <= 1.5 GB: {'met' if peak_gb <= 1.5 else 'NOT met'})"
    )
    spent = statistics.median(imports)
    print(
        f"imports of a --no-record run (ideal world): median {spent:.2f} s "
        f"(runs {', '.join(f'{i:.2f}' for i in imports)}; "
        f"target <= 0.5 s: {'met' if spent <= 0.5 else 'NOT met'})"
    )
    import_floors = []
    for _ in range(args.repeat):
        done = subprocess.run(
            [sys.executable, "-X", "importtime", "-c", f"import {', '.join(SIMULATION_MODULES)}"],
            check=True,
            capture_output=True,
            text=True,
        )
        import_floors.append(import_seconds(done.stderr))
    print(
        f"  the floor: a process importing only {', '.join(SIMULATION_MODULES)}: median "
        f"{statistics.median(import_floors):.2f} s (runs {', '.join(f'{i:.2f}' for i in import_floors)})"
    )


def plant_floor(robot, period_s: float, step_s: float, duration_s: float = 2.0) -> float:
    """Wall seconds per simulated ms of the robot's rigid plant alone under a held zero torque, integrated as the
    worlds integrate it (fixed-step RK2 at ``step_s``, state logged every ``period_s``): what Drake's dynamics
    cost a closed loop before any controller, drive or sensor."""
    builder = DiagramBuilder()
    world = build_world(builder, robot, WorldConfig(profile="ideal", model_error=0.0), period_s)

    def start(simulator):
        ResetIntegratorFromFlags(simulator, "runge_kutta2", step_s)
        world.initialise(simulator.get_mutable_context(), np.asarray(robot.spec.home_q, dtype=float))

    return _held_torque_cost(
        builder,
        world.command_input,
        world.plant.get_state_output_port(world.instance),
        robot,
        period_s,
        start,
        duration_s,
    )


def discrete_plant_floor(robot, period_s: float, step_s: float, duration_s: float = 2.0) -> float:
    """Wall seconds per simulated ms of the robot's rigid plant as Drake's discrete plant (TAMSI, no contact) at
    ``step_s`` under a held zero torque, state logged every ``period_s``: the cheapest stepping of the same
    dynamics Drake offers (one discrete step a step, no integrator), for comparison with :func:`plant_floor`."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(time_step=step_s))
    plant.set_discrete_contact_approximation(DiscreteContactApproximation.kTamsi)
    instance = add_robot_model(plant, robot.description)
    plant.Finalize()

    def start(simulator):
        plant.SetPositions(
            plant.GetMyMutableContextFromRoot(simulator.get_mutable_context()),
            instance,
            np.asarray(robot.spec.home_q, dtype=float),
        )

    return _held_torque_cost(
        builder,
        plant.get_actuation_input_port(instance),
        plant.get_state_output_port(instance),
        robot,
        period_s,
        start,
        duration_s,
    )


def _held_torque_cost(builder, command_input, state_output, robot, period_s: float, start, duration_s: float) -> float:
    """Wall seconds per simulated ms of ``builder``'s plant under a held zero torque on ``command_input``, its
    ``state_output`` logged every ``period_s``; ``start(simulator)`` sets the integrator and the initial state."""
    command = builder.AddSystem(ConstantVectorSource(np.zeros(robot.spec.num_joints)))
    builder.Connect(command.get_output_port(), command_input)
    LogVectorOutput(state_output, builder, period_s)
    simulator = Simulator(builder.Build())
    start(simulator)
    simulator.Initialize()
    begin = time.perf_counter()
    simulator.AdvanceTo(duration_s)
    return (time.perf_counter() - begin) / (duration_s * 1e3)


# What a run imports to simulate, and no more: the import floor of any run.
SIMULATION_MODULES = (
    "numpy",
    "pydrake.multibody.plant",
    "pydrake.multibody.parsing",
    "pydrake.systems.analysis",
    "pydrake.systems.primitives",
)

FRICTION_PERTURBATIONS = (0.0, 1e-4, -1e-4, 1e-3, -1e-3)  # relative changes of the motors' Coulomb friction


def convergence(plan, robot, task, law, gains, config, step_s: float, feedforward=None) -> None:
    """The realistic world's step against half of it, for csm's fine-move max error. That error is set by
    discrete events (encoder counts flipping, motors sticking and slipping), so it moves under any small
    perturbation, a step change included: each step is run on an ensemble of worlds whose Coulomb friction
    differs by FRICTION_PERTURBATIONS (physically nothing; enough to move those events), and the step's bias
    (the ensembles' mean difference) is compared with the ensembles' own spread."""
    drive = robot.spec.drive
    ensembles = []
    for step in (step_s, step_s / 2):
        errors = []
        for change in FRICTION_PERTURBATIONS:
            perturbed = replace(
                robot,
                spec=replace(
                    robot.spec, drive=replace(drive, coulomb_friction=drive.coulomb_friction * (1.0 + change))
                ),
            )
            log = simulate(plan, perturbed, task, law, gains, replace(config, world_step_s=step), feedforward)
            errors.append(run_metrics(log).fine_max_error_mm)
        ensembles.append(errors)
        print(
            f"  convergence: csm fine-move max error at {step * 1e6:.1f} us, Coulomb friction x (1 + "
            f"{', '.join(f'{c:g}' for c in FRICTION_PERTURBATIONS)}): {', '.join(f'{e:.4f}' for e in errors)} mm; "
            f"mean {statistics.mean(errors):.4f} mm, spread {min(errors):.4f} to {max(errors):.4f} mm"
        )
    coarse, fine = (statistics.mean(errors) for errors in ensembles)
    bias = (coarse - fine) / fine
    spread = max((max(errors) - min(errors)) / 2 / statistics.mean(errors) for errors in ensembles)
    print(
        f"  the step's bias {100 * bias:+.2f} % of the half step's mean; the ensembles' half-spread up to "
        f"{100 * spread:.2f} % (target: bias within the spread, or < 1 %: "
        f"{'met' if abs(bias) <= max(spread, 0.01) else 'NOT met'})"
    )


def import_seconds(importtime: str) -> float:
    """The time a process spent importing: the sum of the cumulative times (µs) of its top-level imports in
    ``python -X importtime`` output (a nested import is indented under the one that caused it)."""
    total = 0
    for line in importtime.splitlines():
        if line.startswith("import time:") and "|" in line:
            _, cumulative, name = line.split("|", 2)
            if cumulative.strip().isdigit() and not name[1:].startswith(" "):
                total += int(cumulative)
    return total / 1e6


if __name__ == "__main__":
    main()
