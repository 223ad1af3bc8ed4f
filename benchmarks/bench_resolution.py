"""What a realistic-world figure resolves: the fine-move max error and the cycle time of one run against the same
run on worlds that differ from it by physically nothing.

A realistic run is reproducible exactly, but its figures hang on discrete decisions: encoder counts flip, motors
stick and slip, and a move is settled at the check (every 5 ms) where the controller's reading has held in position
for the dwell. Where such a decision sits at its threshold, the smallest change moves it, and everything after it
moves with it: the next move starts a check later, from another state. Per (model, controller, speed, seed) this
runs the point on worlds whose motors' Coulomb friction is the seed's times (1 + δ), δ in ``--changes`` (default 0,
±1e-6, ±1e-4: a millionth is nothing any cell could hold or measure), and prints the spread of both figures, the
moves whose settle moved, and where the first one did.

Then issue 26's comparison, the controllers built from the arm identified on each seed's own world against the
datasheet's, on the sweep's five worlds (δ = 0: the figures of ``bench_identified_sweep.py``) and on the ensemble
of all seeds and changes (nearest-rank 95th percentiles, as the sweep's statistics).

Run: python benchmarks/bench_resolution.py [--task assembly_task] [--speeds 2,4] [--seeds 0,1,2,3,4]
[--controllers csm,computed-torque] [--models datasheet,identified] [--changes 0,1e-6,-1e-6,1e-4,-1e-4]
[--jobs 2] [--table-cells N]
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace

from bench_identified_sweep import improves  # issue 26's criterion, defined with its sweep

from csm_pipeline.execution.metrics import run_metrics
from csm_pipeline.execution.simulate import simulate
from csm_pipeline.robots import load_robot
from csm_pipeline.study.jobs import controller_setup, prepare_context
from csm_pipeline.study.requests import RunRequest
from csm_pipeline.study.statistics import rank
from csm_pipeline.tasks import load_task


@dataclass(frozen=True)
class Point:
    model: str
    controller: str
    speed: float
    seed: int


@dataclass(frozen=True)
class Outcome:
    """One point's runs, one per friction change: fine-move max (mm, None where a run failed), cycle (s), and per
    move its settle time (s)."""

    point: Point
    fine_max_mm: tuple[float | None, ...]
    cycle_s: tuple[float, ...]
    settles_s: tuple[tuple[tuple[str, float], ...], ...]
    wall_s: float


def run_point(point: Point, changes: tuple[float, ...], task_name: str, table_cells: int | None) -> Outcome:
    started = time.perf_counter()
    task = load_task(task_name)
    robot = load_robot(task.robot)
    request = RunRequest(
        task.name,
        point.speed,
        controllers=(point.controller,),
        seed=point.seed,
        model=None if point.model == "datasheet" else point.model,
        table_cells=table_cells,
    )
    job_request, context = prepare_context(request.validated().for_robot(robot), task=task, robot=robot)
    setup = controller_setup(context, job_request, point.controller)
    plan, truth, *rest = setup.arguments()
    drive = truth.spec.drive
    fine, cycle, settles = [], [], []
    for change in changes:
        # the world's draws multiply the datasheet's friction, so this scales the seed's world by 1 + δ
        world = replace(
            truth,
            spec=replace(truth.spec, drive=replace(drive, coulomb_friction=drive.coulomb_friction * (1.0 + change))),
        )
        metrics = run_metrics(simulate(plan, world, *rest))
        fine.append(metrics.fine_max_error_mm if metrics.success else None)
        cycle.append(metrics.cycle_time_s)
        settles.append(tuple((s.name, s.settle_time_s or 0.0) for s in metrics.steps if s.is_move))
    return Outcome(point, tuple(fine), tuple(cycle), tuple(settles), time.perf_counter() - started)


def nearest_rank(values: list[float], percent: int) -> float:
    return sorted(values)[rank(len(values), percent) - 1]


def spread_line(outcome: Outcome) -> str:
    fine = [f for f in outcome.fine_max_mm if f is not None]
    # a failed run ends at its failing move, so its settles are compared as far as it got
    moves = [
        (name, s0, s)
        for other in outcome.settles_s[1:]
        for (name, s), (_, s0) in zip(other, outcome.settles_s[0], strict=False)
        if s != s0
    ]
    where = f"{moves[0][0]} {1e3 * moves[0][1]:.0f} -> {1e3 * moves[0][2]:.0f} ms" if moves else "-"
    failed = sum(f is None for f in outcome.fine_max_mm)
    cycle_ms = 1e3 * (max(outcome.cycle_s) - min(outcome.cycle_s)) / 2
    p = outcome.point
    return (
        f"  {p.model:<10} {p.controller:<16} {p.speed:g} seed {p.seed}: fine max "
        f"{', '.join('fail' if f is None else f'{f:.3f}' for f in outcome.fine_max_mm)} mm "
        f"(±{50 * (max(fine) - min(fine)) / (sum(fine) / len(fine)):.0f} %), cycle "
        f"{', '.join(f'{c:.3f}' for c in outcome.cycle_s)} s (±{cycle_ms:.0f} ms); "
        f"settles moved on {len({m[0] for m in moves})} move(s), the first: {where}"
        + (f"; {failed} failed" if failed else "")
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="assembly_task")
    parser.add_argument("--speeds", default="2,4")
    parser.add_argument("--seeds", default="0,1,2,3,4")
    parser.add_argument("--controllers", default="csm,computed-torque")
    parser.add_argument("--models", default="datasheet,identified")
    parser.add_argument("--changes", default="0,1e-6,-1e-6,1e-4,-1e-4", help="relative changes of Coulomb friction")
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--table-cells", type=int, default=None, help="the tables' cell budget, as run --table-cells")
    args = parser.parse_args()
    changes = tuple(float(c) for c in args.changes.split(","))
    if changes[0] != 0.0:
        parser.error("--changes must start with 0: the unchanged world is the reference")
    points = [
        Point(model, controller, float(speed), int(seed))
        for model in args.models.split(",")
        for controller in args.controllers.split(",")
        for speed in args.speeds.split(",")
        for seed in args.seeds.split(",")
    ]
    started = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        futures = [pool.submit(run_point, p, changes, args.task, args.table_cells) for p in points]
        outcomes = []
        for future in futures:
            outcomes.append(future.result())
            print(spread_line(outcomes[-1]), flush=True)
    print(f"{len(points) * len(changes)} runs in {time.perf_counter() - started:.0f} s of wall time")

    def figures(model: str, controller: str, speed: float, all_changes: bool) -> tuple[list[float], list[float]]:
        fine, cycle = [], []
        for o in outcomes:
            p = o.point
            if (p.model, p.controller, p.speed) == (model, controller, speed):
                count = len(changes) if all_changes else 1
                fine += [float("inf") if f is None else f for f in o.fine_max_mm[:count]]
                cycle += list(o.cycle_s[:count])
        return fine, cycle

    models = args.models.split(",")
    if models != ["datasheet", "identified"]:
        return
    print("\nissue 26: p95 fine-move max (mm) and cycle (s), datasheet -> identified")
    for label, all_changes in (("the sweep's worlds (δ = 0)", False), ("every seed and change", True)):
        print(f"  on {label}:")
        verdicts = []
        for controller in args.controllers.split(","):
            for speed in (float(s) for s in args.speeds.split(",")):
                sheet, mine = (figures(m, controller, speed, all_changes) for m in models)
                error = (nearest_rank(sheet[0], 95), nearest_rank(mine[0], 95))
                cycle = (nearest_rank(sheet[1], 95), nearest_rank(mine[1], 95))
                verdicts.append(improves(error, cycle))
                print(
                    f"    {controller:<16} {speed:g} ({len(sheet[0])} worlds): {error[0]:.3f} -> {error[1]:.3f} mm, "
                    f"{cycle[0]:.3f} -> {cycle[1]:.3f} s  {'better' if verdicts[-1] else 'NOT better'}"
                )
        print(f"    criterion at {sum(verdicts)} of {len(verdicts)} points")


if __name__ == "__main__":
    main()
