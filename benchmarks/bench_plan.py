"""``csm-pipeline plan``: the wall time of planning a task as a user runs it, against its target.

Runs ``csm-pipeline plan TASK --speed S --json`` as a fresh process ``--repeat`` times (default 3; every run plans:
the ``plan`` command keeps no plan cache) and prints each wall time, their median and the target: the Stanford
arm's ``assembly_task`` at speed 2 within 20 s, imports included. The machine is shared: read the median, and
re-run when the runs disagree by more than 2×.

Run: python benchmarks/bench_plan.py [--task assembly_task] [--speed 2.0] [--repeat 3]
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

TARGET_S = 20.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="assembly_task")
    parser.add_argument("--speed", type=float, default=2.0)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    command = shutil.which("csm-pipeline") or str(Path(sys.executable).with_name("csm-pipeline"))
    walls = []
    for k in range(args.repeat):
        started = time.perf_counter()
        subprocess.run(
            [command, "plan", args.task, "--speed", str(args.speed), "--json"],
            check=True,
            stdout=subprocess.DEVNULL,
        )
        walls.append(time.perf_counter() - started)
        print(f"run {k + 1}: {walls[-1]:.2f} s")
    median = statistics.median(walls)
    verdict = "met" if median <= TARGET_S else "NOT met"
    print(
        f"plan {args.task} --speed {args.speed:g}: median {median:.2f} s of {len(walls)} "
        f"(target <= {TARGET_S:g} s: {verdict})"
    )


if __name__ == "__main__":
    main()
