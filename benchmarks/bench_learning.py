"""Iterative learning over repeated cycles (docs/learning.md): a task's cycle run N times in one world, the
controller learning its feedforward correction from each cycle for the next, on one seed or several.

``run TASK --speed S --cycles N --controller csm+ilc`` at the defaults (realistic world, servo at max, the drive
feedforward, ``--learn-from`` link-estimate), built by the study layer's own
:func:`csm_pipeline.study.jobs.controller_setup` and run with
:func:`csm_pipeline.execution.learning.simulate_cycles`, the update's options overridable one by one. Per seed it
prints the design (Q's corners, the convergence factor), per cycle the cycle time, settle time, fine-move max and
RMS error, the saturated share of ticks and whether the run passed, the correction's change per cycle, and checks
issue 29's targets:

* the last cycle's fine-move max error is at most 1/3 of cycle 1's;
* no cycle's fine-move max error is above the best before it by more than 5 %;
* the settle time falls (the last cycle's below cycle 1's).

With several seeds (``--seeds 0,1,2,3,4``) the seeds run in ``--jobs`` processes and a table of the targets per
seed ends the output. One cycle is one full realistic run (about 2 s on a quiet machine).

Run: python benchmarks/bench_learning.py [--task assembly_task] [--speed 4] [--cycles 10] [--seeds 0]
[--jobs 1] [--controller csm] [--learn-from link-estimate|motor] [--gain G] [--settle-window S]
[--lead-ticks K] [--full-updates N] [--fine-entry-tolerance MM] [--model identified|DIR] [--table-cells N]
[--changes D,D,...]

``--changes 0,1e-6,-1e-6,1e-4,-1e-4`` runs each seed's learning again on worlds whose motors' Coulomb friction is the
seed's times (1 + δ), physically the same cell whose discrete events (encoder counts, settle checks) fall
otherwise (``bench_resolution.py``), and ends with each cycle's median over those worlds and the targets on it.

``--model identified`` builds the controllers, the table, the plan and the update's drives from each seed's arm as
``identify`` measured it on that seed's world (read from the model cache after the first time), as ``run --model``.
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace

import numpy as np

from csm_pipeline.execution.learning import simulate_cycles
from csm_pipeline.execution.metrics import run_metrics
from csm_pipeline.robots import load_robot
from csm_pipeline.study.jobs import controller_setup, prepare_context
from csm_pipeline.study.requests import LEARNING_ERRORS, LEARNING_SUFFIX, RunRequest
from csm_pipeline.study.setup import learning_config
from csm_pipeline.tasks import load_task


@dataclass(frozen=True)
class SeedOutcome:
    """One seed's printed report and its figures per cycle."""

    seed: int
    change: float
    text: str
    fine_max_mm: tuple[float, ...]
    settle_s: tuple[float, ...]
    cycle_s: tuple[float, ...]


def run_seed(args: argparse.Namespace, seed: int, live: bool = False, change: float = 0.0) -> SeedOutcome:
    """The cycles on ``seed``'s world, its motors' Coulomb friction times 1 + ``change``: the study's setup, the
    request's update with the options given; ``live``: each line printed as it comes too."""
    task = load_task(args.task)
    robot = load_robot(task.robot)
    name = args.controller + LEARNING_SUFFIX
    request = RunRequest(
        task.name,
        args.speed,
        controllers=(name,),
        fine_entry_tolerance_mm=args.fine_entry_tolerance,
        seed=seed,
        cycles=args.cycles,
        learn_from=args.learn_from,
        model=args.model,
        table_cells=args.table_cells,
    )
    job_request, context = prepare_context(request.validated().for_robot(robot), task=task, robot=robot)
    setup = controller_setup(context, job_request, name)
    plan, truth, *rest = setup.arguments()
    drive = truth.spec.drive
    # the world's draws multiply the datasheet's friction, so this scales the seed's world by 1 + change
    world = replace(
        truth, spec=replace(truth.spec, drive=replace(drive, coulomb_friction=drive.coulomb_friction * (1 + change)))
    )
    given = (("gain", args.gain), ("settle_window_s", args.settle_window), ("lead_ticks", args.lead_ticks))
    overrides = {field: value for field, value in given if value is not None}
    if args.full_updates is not None:
        overrides["full_updates"] = args.full_updates or None  # 0: every step full
    learning = replace(learning_config(job_request), **overrides)
    lines = []

    def say(line: str) -> None:
        lines.append(line)
        if live:
            print(line, flush=True)

    say(
        f"{args.task} at speed {args.speed:g}, {name}, learning from {learning.error_source}, "
        f"gain {learning.gain:g}, settle window {learning.settle_window_s:g} s, "
        f"corner {'per move' if learning.corner_per_move else 'per joint'}, lead {learning.lead_ticks} ticks, "
        f"full steps {learning.full_updates or 'all'}, seed {seed}, {args.cycles} cycles, "
        f"model {args.model or 'datasheet'}" + (f", Coulomb friction x (1 {change:+g})" if change else "")
    )
    say("cycle  cycle_s  settle_s  fine_max_mm  fine_rms_mm  saturated  ok   wall_s")
    start = time.perf_counter()

    def report(cycle: int, log) -> None:
        m = run_metrics(log)
        say(
            f"{cycle + 1:5d}  {m.cycle_time_s:7.3f}  {m.settle_time_s:8.3f}  {m.fine_max_error_mm:11.3f}  "
            f"{m.fine_rms_error_mm:11.3f}  {100 * m.saturated_fraction:8.1f}%  {'yes' if m.success else 'NO '}"
            f"  {time.perf_counter() - start:6.0f}"
        )

    run = simulate_cycles(plan, world, *rest, learning, setup.drives, on_cycle=report, model=setup.model)
    design = run.design
    say("Q corner per joint (Hz): " + ", ".join(f"{c:.2f}" for c in design.corner_hz))
    if design.segment_corner_hz:
        moves = np.array(design.segment_corner_hz)
        say(
            "per-move corners per joint, min–max (Hz): "
            + ", ".join(f"{lo:.1f}–{hi:.1f}" for lo, hi in zip(moves.min(0), moves.max(0), strict=True))
        )
    say("error source per joint: " + ", ".join(design.source(i) for i in range(len(design.corner_hz))))
    learned = np.concatenate(run.learned.torque)
    say(
        "learned correction RMS per joint (N·m or N): " + ", ".join(f"{x:.3g}" for x in np.sqrt(np.mean(learned**2, 0)))
    )
    say(
        "convergence factor per joint (the larger of frequency and lifted): "
        + ", ".join(f"{f:.3f}" for f in design.factor)
    )
    corrections = [np.concatenate(c.torque) for c in (*run.corrections, run.learned)]
    steps = [float(np.linalg.norm(b - a)) for a, b in zip(corrections[1:], corrections[2:], strict=False)]
    if steps and steps[0] > 0:
        say(
            "change of the correction per cycle, ‖u_k+1 − u_k‖ / ‖u_2 − u_1‖: "
            + ", ".join(f"{c / steps[0]:.3f}" for c in steps)
        )
    metrics = run.metrics()
    fine = tuple(m.fine_max_error_mm for m in metrics)
    settle = tuple(m.settle_time_s for m in metrics)
    say(
        f"fine max: cycle 1 {fine[0]:.3f} mm, last {fine[-1]:.3f} mm ({fine[-1] / fine[0]:.2f} × cycle 1; "
        f"target <= 0.33) -> {'met' if third(fine) else 'NOT met'}"
    )
    say(
        f"largest rise above the best before: {100 * rise(fine):.1f} % (target <= 5 %) -> "
        f"{'met' if rise(fine) <= 0.05 else 'NOT met'}"
    )
    say(
        f"settle: cycle 1 {settle[0]:.3f} s, last {settle[-1]:.3f} s -> "
        f"{'falls' if settle[-1] < settle[0] else 'does NOT fall'}"
    )
    return SeedOutcome(seed, change, "\n".join(lines), fine, settle, tuple(m.cycle_time_s for m in metrics))


def third(fine: tuple[float, ...]) -> bool:
    """Whether the last cycle's fine-move max is at most 1/3 of cycle 1's."""
    return fine[-1] <= fine[0] / 3


def rise(fine: tuple[float, ...]) -> float:
    """The largest fine-move max above the best of the cycles before it, as a fraction."""
    return max((fine[k] / min(fine[:k]) - 1.0 for k in range(1, len(fine))), default=0.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="assembly_task")
    parser.add_argument("--speed", type=float, default=4.0)
    parser.add_argument("--cycles", type=int, default=10)
    parser.add_argument("--seeds", default="0", help="the realistic worlds' seeds, comma-separated")
    parser.add_argument("--jobs", type=int, default=1, help="processes, one seed each")
    parser.add_argument("--controller", default="csm", choices=("csm", "computed-torque"))
    parser.add_argument("--learn-from", default=RunRequest.learn_from, choices=LEARNING_ERRORS)
    parser.add_argument(
        "--model", default=None, help="the controllers' model, as run --model (identified: each seed's own arm)"
    )
    parser.add_argument("--table-cells", type=int, default=None, help="csm's table design's budget, as run's")
    parser.add_argument("--gain", type=float, default=None, help="γ (default: the update's)")
    parser.add_argument("--settle-window", type=float, default=None, help="how far into a settle it learns (s)")
    parser.add_argument("--lead-ticks", type=int, default=None, help="how far ahead L reads the error (ticks)")
    parser.add_argument(
        "--full-updates", type=int, default=None, help="full steps before the steps shrink (0: every step full)"
    )
    parser.add_argument(
        "--changes", default="0", help="relative changes of the worlds' Coulomb friction, one learning run each"
    )
    parser.add_argument(
        "--fine-entry-tolerance", type=float, default=None, help="at most this settle tolerance (mm) before a fine move"
    )
    args = parser.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    changes = [float(c) for c in args.changes.split(",")]
    runs = [(seed, change) for seed in seeds for change in changes]
    if args.jobs == 1:
        outcomes = [run_seed(args, seed, True, change) for seed, change in runs]
    else:
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            seeds_of, changes_of = ([run[k] for run in runs] for k in (0, 1))
            outcomes = list(pool.map(run_seed, [args] * len(runs), seeds_of, [False] * len(runs), changes_of))
        for outcome in outcomes:
            print(outcome.text + "\n", flush=True)
    if len(seeds) > 1:
        first = changes[0]
        targets_table(
            [o for o in outcomes if o.change == first],
            "the seeds' worlds" if first == 0 else f"the seeds' worlds, Coulomb friction x (1 {first:+g})",
        )
    if len(changes) > 1:
        medians = []
        for seed in seeds:
            mine = [o for o in outcomes if o.seed == seed]
            fine = np.array([o.fine_max_mm for o in mine])
            print(
                f"seed {seed}, fine max per cycle over {len(mine)} worlds (Coulomb friction x (1 + "
                f"{', '.join(f'{c:g}' for c in changes)})): median "
                + ", ".join(f"{x:.3f}" for x in np.median(fine, 0))
                + "; range "
                + ", ".join(f"{lo:.3f}–{hi:.3f}" for lo, hi in zip(fine.min(0), fine.max(0), strict=True))
            )
            medians.append(
                SeedOutcome(
                    seed,
                    0.0,
                    "",
                    tuple(np.median(fine, 0)),
                    tuple(np.median([o.settle_s for o in mine], 0)),
                    tuple(np.median([o.cycle_s for o in mine], 0)),
                )
            )
        targets_table(medians, "each cycle's median over the worlds")


def targets_table(outcomes: list[SeedOutcome], label: str) -> None:
    """Issue 29's targets per seed and over the seeds, on ``outcomes``' figures per cycle."""
    print(f"{label}:")
    print("seed  cycle 1 → last fine max (mm)  × cycle 1  largest rise  settle 1 → last (s)  cycle 1 → last (s)")
    for o in outcomes:
        fine, ratio = o.fine_max_mm, o.fine_max_mm[-1] / o.fine_max_mm[0]
        print(
            f"{o.seed:4d}  {fine[0]:.3f} → {fine[-1]:.3f}{'':16s}{ratio:5.2f}  {100 * rise(fine):10.0f} %  "
            f"{o.settle_s[0]:.3f} → {o.settle_s[-1]:.3f}{'':8s}{o.cycle_s[0]:.3f} → {o.cycle_s[-1]:.3f}"
        )
    thirds = sum(third(o.fine_max_mm) for o in outcomes)
    steady = sum(rise(o.fine_max_mm) <= 0.05 for o in outcomes)
    falls = sum(o.settle_s[-1] < o.settle_s[0] for o in outcomes)
    print(
        f"targets over {len(outcomes)} seeds: last <= 1/3 of cycle 1 on {thirds}; no rise above 5 % on {steady}; "
        f"settle falls on {falls}"
    )


if __name__ == "__main__":
    main()
