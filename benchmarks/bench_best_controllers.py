"""Every controller at its best, on the realistic world at the defaults: the figures behind docs/controllers.md.

Three studies, each side by side in one run:

1. **Stanford arm, ``run assembly_task --speed 4.0``**: every controller at the defaults (servo at max, csm and
   computed torque with the drive feedforward); csm's and computed torque's cycle and fine-move max error
   against pd's (the targets: both pass, cycle >= 1.3x shorter and error >= 1.3x smaller).
2. **UR5, ``run ur5_assembly_task --speed 1.0``**: csm and computed torque must pass every settle.
3. **The friction feedforward over K seeded worlds** (``sweep assembly_task --speeds 2 --controller csm
   --model-error-samples K``, default K = 10): csm with the whole drive feedforward against csm without its
   friction term; the target: csm passes on every seed, and its 95th-percentile fine-move error (nearest rank)
   is lower with the friction term.

Run: python benchmarks/bench_best_controllers.py [--samples 10] [--jobs 2]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from csm_pipeline.reports.run_table import model_code, run_rows
from csm_pipeline.study.requests import RunRequest, SweepRequest
from csm_pipeline.study.results import RunResult
from csm_pipeline.study.run import run_experiment
from csm_pipeline.study.statistics import statistics
from csm_pipeline.study.sweep import run_sweep


def table(results: RunResult) -> None:
    for row in run_rows(results):
        print("  " + "  ".join(cell.ljust(11) for cell in row))


def stanford_at_speed_4(jobs: int) -> None:
    start = time.perf_counter()
    results = run_experiment(RunRequest("assembly_task", 4.0), jobs=jobs).result
    print(f"1. Stanford arm, run assembly_task --speed 4.0 ({time.perf_counter() - start:.0f} s):")
    table(results)
    metrics = results.controllers
    pd = metrics["pd"]
    for name in ("csm", "computed-torque"):
        m = metrics[name]
        cycle, error = pd.cycle_time_s / m.cycle_time_s, pd.fine_max_error_mm / m.fine_max_error_mm
        met = m.success and pd.success and cycle >= 1.3 and error >= 1.3
        print(
            f"  {name} against pd: cycle {cycle:.2f}x shorter, fine-move max error {error:.2f}x smaller "
            f"(target: passes, both >= 1.3x: {'met' if met else 'NOT met'})"
        )


def ur5_at_speed_1(jobs: int) -> None:
    start = time.perf_counter()
    results = run_experiment(RunRequest("ur5_assembly_task", 1.0), jobs=jobs).result
    print(f"2. UR5, run ur5_assembly_task --speed 1.0 ({time.perf_counter() - start:.0f} s):")
    table(results)
    for name in ("csm", "computed-torque"):
        m = results.controllers[name]
        print(f"  {name}: {'passes every settle (met)' if m.success else 'NOT met: ' + str(m.failure)}")


def friction_over_seeds(samples: int, jobs: int) -> None:
    base = RunRequest("assembly_task", controllers=("csm",))
    variants = {"with friction": base, "without friction": replace(base, drive_feedforward=("transmission",))}
    p95 = {}
    print(f"3. sweep assembly_task --speeds 2 --controller csm --model-error-samples {samples}:")
    for label, run in variants.items():
        start = time.perf_counter()
        with tempfile.TemporaryDirectory() as folder:
            outcome = run_sweep(
                SweepRequest(run, speeds=(2.0,), jobs=jobs, model_error_samples=samples), Path(folder) / "sweep"
            )
        point = statistics(outcome.samples)["points"][0]
        p95[label] = point["fine_max_error_mm"]["p95"]
        terms = model_code(("rigid body", "payload", *run.drive_feedforward))
        print(
            f"  csm ({terms}) {label}: passed {point['passed']}/{point['samples']}, fine-move max error median "
            f"{point['fine_max_error_mm']['median']:.3f} mm, p95 {p95[label]:.3f} mm; cycle median "
            f"{point['cycle_time_s']['median']:.3f} s, p95 {point['cycle_time_s']['p95']:.3f} s "
            f"({time.perf_counter() - start:.0f} s)"
        )
        if label == "with friction":
            passed_all = point["passed"] == point["samples"]
    better = p95["with friction"] is not None and (
        p95["without friction"] is None or p95["with friction"] < p95["without friction"]
    )
    print(
        f"  target: passes on every seed, p95 lower with the friction term: "
        f"{'met' if passed_all and better else 'NOT met'}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--samples", type=int, default=10)
    parser.add_argument("--jobs", type=int, default=os.cpu_count())
    args = parser.parse_args()
    stanford_at_speed_4(args.jobs)
    ur5_at_speed_1(args.jobs)
    friction_over_seeds(args.samples, args.jobs)


if __name__ == "__main__":
    main()
