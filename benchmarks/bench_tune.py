"""``tune`` wall time: a five-controller tune of ``assembly_task`` at one precision on all cores, each controller
over its default candidate bandwidths (20 rad/s, 0.5max, max; csm-1978 its 20 rad/s alone).

Prints, per repetition and as the median of ``--repeat`` (default 3): the wall time (target <= 15 min on two
cores), the runs made, the CPU time over wall time (how many cores the tune kept busy; 2.0 = both), and the
answer per controller. Each repetition tunes into a fresh directory (nothing resumed); the tables are built
once before the first.

Run: python benchmarks/bench_tune.py [--precision 2.0] [--jobs 2] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import tempfile
import time
from pathlib import Path

from csm_pipeline.study.jobs import prepare_context
from csm_pipeline.study.requests import RunRequest, TuneRequest
from csm_pipeline.study.tune import run_tune

CONTROLLERS = ("csm", "csm-1978", "pd", "stanford", "computed-torque")


def cpu_seconds() -> float:
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="assembly_task")
    parser.add_argument("--precision", type=float, default=2.0)
    parser.add_argument("--jobs", type=int, default=os.cpu_count())
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    request = TuneRequest(RunRequest(args.task, controllers=CONTROLLERS), args.precision, jobs=args.jobs)
    prepare_context(request.run)
    walls, busy = [], []
    for k in range(args.repeat):
        with tempfile.TemporaryDirectory() as directory:
            cpu0, t0 = cpu_seconds(), time.perf_counter()
            outcome = run_tune(request, Path(directory) / "tune")
            wall = time.perf_counter() - t0
            walls.append(wall)
            busy.append((cpu_seconds() - cpu0) / wall)
        answers = ", ".join(
            f"{name} at {e['bandwidth']} {e['gross_speed']:.3g}/{e['fine_speed']:.3g} {e['cycle_time_s']:.2f} s "
            f"{e['fine_max_error_mm']:.3f} mm"
            if e["met"]
            else f"{name} - (>= {e['best_fine_max_error_mm']} mm)"
            for name, e in outcome.summary["controllers"].items()
        )
        print(
            f"repetition {k + 1}: {wall / 60:.2f} min wall, {outcome.ran} runs, {busy[-1]:.2f} cores busy; {answers}",
            flush=True,
        )
    median = statistics.median(walls)
    print(
        f"median of {args.repeat}: {median / 60:.2f} min wall "
        f"(target <= 15 min: {'met' if median <= 900 else 'NOT met'}), "
        f"{statistics.median(busy):.2f} cores busy of {args.jobs}"
    )


if __name__ == "__main__":
    main()
