"""Issue 26's acceptance: controllers built from the arm identified on their own world against the datasheet's.

Two Monte Carlo sweeps of the same worlds (``sweep TASK --speeds 2,4 --model-error-samples 5 --controller
csm,computed-torque``): the controllers built from the datasheet (the default), and with ``--model identified``
(each seed's arm identified first on that seed's world with ``identify``'s defaults, kept in the model cache, so a
second run of this script skips the identifications). The worlds are the same in both: the datasheet arm with the
seeded model and friction error. Prints per (controller, speed) the 95th-percentile (nearest rank) fine-move error
and cycle time of both, the success rates, each seed's figures, and the verdict of the issue's criterion: both
95th percentiles no worse and at least one better, for every point.

Run: python benchmarks/bench_identified_sweep.py [--out DIR] [--speeds 2,4] [--samples 5] [--jobs 2]
[--table-cells N]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from csm_pipeline.study.requests import RunRequest, SweepRequest
from csm_pipeline.study.statistics import seed_rows, statistics
from csm_pipeline.study.sweep import execute_sweep


def improves(error: tuple[float, float], cycle: tuple[float, float]) -> bool:
    """Issue 26's criterion at one point, each figure (datasheet, identified): both no worse, and one better."""
    no_worse = error[1] <= error[0] and cycle[1] <= cycle[0]
    return no_worse and (error[1] < error[0] or cycle[1] < cycle[0])


def sweep(
    task: str,
    model: str | None,
    speeds,
    samples: int,
    jobs: int | None,
    directory: Path,
    table_cells: int | None = None,
) -> dict:
    request = SweepRequest(
        RunRequest(task, controllers=("csm", "computed-torque"), model=model, table_cells=table_cells),
        speeds=speeds,
        jobs=jobs,
        model_error_samples=samples,
    )
    started = time.perf_counter()

    def progress(done: int, total: int, finished: str = "") -> None:
        if finished:
            print(
                f"  [{model or 'datasheet'}] {done}/{total} {finished} ({time.perf_counter() - started:.0f} s)",
                flush=True,
            )

    outcome, _ = execute_sweep(request, directory, progress=progress, say=lambda line: print(f"  {line}", flush=True))
    return {
        "statistics": statistics(outcome.samples),
        "seeds": seed_rows(outcome.samples),
        "wall_s": time.perf_counter() - started,
    }


def _mm(row: dict) -> str:
    return "-" if row["fine_max_error_mm"] is None else f"{row['fine_max_error_mm']:.3f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="assembly_task")
    parser.add_argument("--speeds", default="2,4")
    parser.add_argument("--samples", type=int, default=5)
    parser.add_argument("--jobs", type=int, default=None)
    parser.add_argument("--table-cells", type=int, default=None, help="the tables' cell budget, as run --table-cells")
    parser.add_argument("--out", type=Path, default=None, help="where the two sweeps go [default: a temporary folder]")
    args = parser.parse_args()
    speeds = tuple(float(s) for s in args.speeds.split(","))
    root = args.out or Path(tempfile.mkdtemp(prefix="bench-identified-"))
    results = {}
    for label, model in (("identified", "identified"), ("datasheet", None)):  # identified first: its cost first
        print(f"sweep with the controllers' model: {label}", flush=True)
        results[label] = sweep(args.task, model, speeds, args.samples, args.jobs, root / label, args.table_cells)
        print(f"  {results[label]['wall_s']:.0f} s", flush=True)
    (root / "bench_identified_sweep.json").write_text(json.dumps(results, indent=2, default=str))
    points = {
        label: {(p["controller"], p["speed"]): p for p in r["statistics"]["points"]} for label, r in results.items()
    }
    print("\ncontroller       speed  p95 fine error mm (datasheet -> identified)", end="")
    print("  p95 cycle s (datasheet -> identified)  passed")
    verdicts = []
    for key, sheet in points["datasheet"].items():
        mine = points["identified"][key]

        def p95(point: dict, name: str) -> float:
            value = point[name]["p95"]
            return float("inf") if value is None else value

        error = (p95(sheet, "fine_max_error_mm"), p95(mine, "fine_max_error_mm"))
        cycle = (p95(sheet, "cycle_time_s"), p95(mine, "cycle_time_s"))
        verdicts.append(improves(error, cycle))
        print(
            f"{key[0]:<16} {key[1]:>5g}  {error[0]:8.3f} -> {error[1]:8.3f}"
            f"                        {cycle[0]:7.3f} -> {cycle[1]:7.3f}"
            f"                      {sheet['passed']}/{sheet['samples']} -> {mine['passed']}/{mine['samples']}"
            f"  {'better' if verdicts[-1] else 'NOT better'}"
        )
    print("\nper seed (controller, speed, seed: datasheet -> identified fine error mm, cycle s)")
    rows = {label: {(r["controller"], r["speed"], r["seed"]): r for r in results[label]["seeds"]} for label in results}
    for key, sheet in rows["datasheet"].items():
        mine = rows["identified"][key]
        print(
            f"  {key[0]:<16} {key[1]:g} seed {key[2]}: {_mm(sheet)} -> {_mm(mine)} mm, "
            f"{sheet['cycle_time_s']:.3f} -> {mine['cycle_time_s']:.3f} s"
            + ("" if sheet["success"] and mine["success"] else f" (passed: {sheet['success']} -> {mine['success']})")
        )
    print(
        f"\nissue 26 criterion (every point no worse in both, better in one): {'met' if all(verdicts) else 'NOT met'}"
    )
    print(f"sweeps and figures: {root}")


if __name__ == "__main__":
    main()
