"""Configuration-space table: evaluation cost per sample vs Drake, and build rate.

Prints ratios measured in one run (the machine is shared and noisy, so only same-run ratios mean much):

* per-sample cost of single-sample and batched table evaluation (nearest, multilinear) against a
  per-sample loop over Drake's exact inverse dynamics (CalcInverseDynamics), on the same samples;
  target: batched >= 20x cheaper per sample than the Drake loop;
* build rate (cells/s) and wall time of the Stanford arm's table at M = 16 on all cores, without and with the
  payload terms (medians of ``--repeat``); target <= 10 s for the bare arm.

Run: python benchmarks/bench_table.py [--robot stanford_arm] [--levels 16] [--samples 20000]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

from csm_pipeline.robots import ExactInverseDynamics, load_robot
from csm_pipeline.table import TableRequest, build_table
from csm_pipeline.table.accounting import random_states


def per_sample_seconds(function, samples: int, repeats: int = 3) -> float:
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        best = min(best, time.perf_counter() - start)
    return best / samples


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robot", default="stanford_arm")
    parser.add_argument("--levels", type=int, default=16)
    parser.add_argument("--eval-levels", type=int, default=8, help="levels of the table timed for evaluation")
    parser.add_argument("--samples", type=int, default=20000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()

    robot = load_robot(args.robot)
    print(f"robot {args.robot}, {os.cpu_count()} cores")

    walls = {}
    for payload in (False, True):
        runs = []
        for _ in range(args.repeat):
            start = time.perf_counter()
            big = build_table(robot, TableRequest(levels=args.levels, payload=payload))
            runs.append(time.perf_counter() - start)
        walls[payload] = statistics.median(runs)
        cells = sum(part.grid.num_nodes for part in big.tables)
        what = "with payload terms" if payload else "bare arm"
        print(f"build M={args.levels}, {what}: {cells} cells in {walls[payload]:.2f} s wall (median of "
              f"{args.repeat}: {', '.join(f'{r:.2f}' for r in runs)}) = {cells / walls[payload]:.0f} cells/s"
              + ("" if payload else f" (target <= 10 s: {'met' if walls[payload] <= 10 else 'NOT met'})"))
    print(f"payload terms cost {walls[True] / walls[False]:.2f}x the bare arm's build")

    table = build_table(robot, TableRequest(levels=args.eval_levels))
    q, v, a = random_states(robot, args.samples, seed=0)
    exact = ExactInverseDynamics(robot.plant)
    n_single = min(args.samples, 5000)
    drake = per_sample_seconds(lambda: exact.batch(q[:n_single], v[:n_single], a[:n_single]), n_single)
    print(f"Drake CalcInverseDynamics loop: {drake * 1e6:.2f} us/sample")
    for mode in ("nearest", "multilinear"):
        lookup = table.lookup(mode)
        single = per_sample_seconds(
            lambda: [lookup.torque(q[k], v[k], a[k]) for k in range(n_single)], n_single
        )
        batched = per_sample_seconds(lambda: lookup.torque_batch(q, v, a), args.samples)
        print(f"{mode:>11}: single {single * 1e6:7.2f} us/sample ({drake / single:5.2f}x Drake), "
              f"batched {batched * 1e6:6.3f} us/sample ({drake / batched:6.1f}x cheaper than Drake; "
              f"target >= 20x: {'met' if drake / batched >= 20 else 'NOT met'})")


if __name__ == "__main__":
    main()
