"""Iterative learning over repeated cycles (docs/learning.md): the Stanford arm's assembly cycle run N times in one
world, the controller learning its feedforward correction from each cycle for the next.

``run assembly_task --speed 4.0`` at the defaults (realistic world, seed 0, servo at max, the drive feedforward),
one controller (default csm) with :func:`csm_pipeline.execution.learning.simulate_cycles`. It prints the design's
convergence factor per joint, then per cycle the cycle time, settle time, fine-move max and RMS error, the
saturated share of ticks and whether the run passed, and checks the targets:

* the last cycle's fine-move max error is at most 1/3 of cycle 1's;
* no cycle's fine-move max error is above the best before it by more than 5 %;
* the settle time falls (the last cycle's below cycle 1's).

One cycle is one full realistic run (tens of seconds on the shared machine); the cycles run one after another.

Run: python benchmarks/bench_learning.py [--cycles 10] [--speed 4] [--controller csm] [--gain 0.5]
[--settle-window 0.1] [--fine-entry-tolerance MM] [--error-source motor|link-estimate] [--seed 0]
[--corner-per-move] [--lead-ticks 1] [--full-updates 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from csm_pipeline.execution.learning import LearningConfig, simulate_cycles
from csm_pipeline.execution.max_servo import nominal_inertia
from csm_pipeline.execution.metrics import run_metrics
from csm_pipeline.execution.servo import ServoGains
from csm_pipeline.io.table_store import load_or_build
from csm_pipeline.planning.planner import plan_task
from csm_pipeline.robots import load_robot
from csm_pipeline.study.requests import RunRequest
from csm_pipeline.study.setup import (
    drive_feedforward,
    drive_variants,
    make_law,
    servo_settings,
    simulation_config,
    table_request,
)
from csm_pipeline.tasks import load_task
from csm_pipeline.world.task_analysis import analyse_task_world


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cycles", type=int, default=10)
    parser.add_argument("--speed", type=float, default=4.0)
    parser.add_argument("--controller", default="csm", choices=("csm", "computed-torque"))
    parser.add_argument("--gain", type=float, default=LearningConfig.gain)
    parser.add_argument(
        "--settle-window",
        type=float,
        default=LearningConfig.settle_window_s,
        help="how far into each move's settle the correction reaches (s)",
    )
    parser.add_argument("--task", default="assembly_task")
    parser.add_argument(
        "--error-source",
        default=LearningConfig.error_source,
        choices=("motor", "link-estimate"),
        help="what the update learns from: the motor encoder's error or the estimated link error",
    )
    parser.add_argument("--seed", type=int, default=0, help="the realistic world's seed")
    parser.add_argument(
        "--lead-ticks", type=int, default=LearningConfig.lead_ticks, help="how far ahead L reads the error (ticks)"
    )
    parser.add_argument(
        "--full-updates",
        type=int,
        default=LearningConfig.full_updates,
        help="full steps before the steps shrink as N/(k+1) (0: every step full)",
    )
    parser.add_argument(
        "--corner-per-move",
        action="store_true",
        help="Q's corner per move, on the link inertias each move meets (default: per joint, over the task)",
    )
    parser.add_argument(
        "--fine-entry-tolerance",
        type=float,
        default=None,
        help="at most this settle tolerance (mm) before a fine move (default: the task's)",
    )
    args = parser.parse_args()

    task = load_task(args.task)
    robot = load_robot(task.robot)
    request = (
        RunRequest(
            task.name,
            args.speed,
            controllers=(args.controller,),
            fine_entry_tolerance_mm=args.fine_entry_tolerance,
            seed=args.seed,
        )
        .validated()
        .for_robot(robot)
    )
    table = load_or_build(robot, table_request(request, robot))
    plan = plan_task(task, request.speed)
    world = analyse_task_world(robot, request.world_config(robot), plan, task, request.period_s)
    nominal = nominal_inertia(robot)
    servo = servo_settings(request, robot, table, nominal, world, task).controllers[args.controller]
    gains = ServoGains.from_rule(servo.bandwidth_rad_s, request.damping, nominal, robot.spec.effort_limits)
    law = make_law(args.controller, robot, table, request.lookup, nominal)
    learning = LearningConfig(
        cycles=args.cycles,
        gain=args.gain,
        settle_window_s=args.settle_window,
        error_source=args.error_source,
        corner_per_move=args.corner_per_move,
        lead_ticks=args.lead_ticks,
        full_updates=args.full_updates or None,
    )
    start = time.perf_counter()
    header = "cycle  cycle_s  settle_s  fine_max_mm  fine_rms_mm  saturated  ok   wall_s"
    entry = "the task's" if args.fine_entry_tolerance is None else f"{args.fine_entry_tolerance:g} mm"
    print(
        f"{args.task} at speed {args.speed:g}, {args.controller}+ilc, gain {learning.gain:g}, "
        f"settle window {learning.settle_window_s:g} s, fine entry tolerance {entry}, "
        f"error source {learning.error_source}, corner {'per move' if args.corner_per_move else 'per joint'}, "
        f"lead {learning.lead_ticks} ticks, full steps {learning.full_updates or 'all'}, seed {args.seed}, "
        f"{args.cycles} cycles"
    )

    def report(cycle: int, log) -> None:
        if cycle == 0:
            print(header, flush=True)
        m = run_metrics(log)
        ok = "yes" if m.success else "NO "
        print(
            f"{cycle + 1:5d}  {m.cycle_time_s:7.3f}  {m.settle_time_s:8.3f}  {m.fine_max_error_mm:11.3f}  "
            f"{m.fine_rms_error_mm:11.3f}  {100 * m.saturated_fraction:8.1f}%  {ok}"
            f"  {time.perf_counter() - start:6.0f}",
            flush=True,
        )

    run = simulate_cycles(
        plan,
        robot,
        task,
        law,
        gains,
        simulation_config(request, robot, world),
        drive_feedforward(args.controller, request, robot, world.config.profile),
        learning,
        drive_variants(robot, world),
        on_cycle=report,
    )
    design = run.design
    print("Q corner per joint (Hz): " + ", ".join(f"{c:.2f}" for c in design.corner_hz))
    if design.segment_corner_hz:
        moves = np.array(design.segment_corner_hz)
        print(
            "per-move corners per joint, min–max (Hz): "
            + ", ".join(f"{lo:.1f}–{hi:.1f}" for lo, hi in zip(moves.min(0), moves.max(0), strict=True))
        )
    print("error source per joint: " + ", ".join(design.source(i) for i in range(len(design.corner_hz))))
    learned = np.concatenate(run.learned.torque)
    print(
        "learned correction RMS per joint (N·m or N): " + ", ".join(f"{x:.3g}" for x in np.sqrt(np.mean(learned**2, 0)))
    )
    print(
        "convergence factor per joint (the larger of frequency and lifted): "
        + ", ".join(f"{f:.3f}" for f in design.factor)
    )
    corrections = [np.concatenate(c.torque) for c in (*run.corrections, run.learned)]
    changes = [float(np.linalg.norm(b - a)) for a, b in zip(corrections[1:], corrections[2:], strict=False)]
    if changes:
        print(
            "change of the correction per cycle, ‖u_k+1 − u_k‖ / ‖u_2 − u_1‖: "
            + ", ".join(f"{c / changes[0]:.3f}" for c in changes)
        )
    metrics = run.metrics()
    fine = [m.fine_max_error_mm for m in metrics]
    settle = [m.settle_time_s for m in metrics]
    worst_rise = max((fine[k] / min(fine[:k]) - 1.0 for k in range(1, len(fine))), default=0.0)
    print(
        f"fine max: cycle 1 {fine[0]:.3f} mm, last {fine[-1]:.3f} mm ({fine[-1] / fine[0]:.2f} × cycle 1; "
        f"target <= 0.33) -> {'met' if fine[-1] <= fine[0] / 3 else 'NOT met'}"
    )
    print(
        f"largest rise above the best before: {100 * worst_rise:.1f} % (target <= 5 %) -> "
        f"{'met' if worst_rise <= 0.05 else 'NOT met'}"
    )
    falls = "falls" if settle[-1] < settle[0] else "does NOT fall"
    print(f"settle: cycle 1 {settle[0]:.3f} s, last {settle[-1]:.3f} s -> {falls}")


if __name__ == "__main__":
    main()
