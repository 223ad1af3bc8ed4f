"""``identify`` on seeded realistic worlds: does the identified model predict the torque better than the datasheet?

For each seed (default 0-4), the default ``identify ROBOT`` (realistic world, 10 % link error, 30 % friction error)
into a fresh directory. Prints per seed the relative RMS torque error on the validation trajectory over the joints
(RMS of the joints' figures) of the datasheet model and of the identified one (the robot folder it writes), their
ratio (the aim: <= 1/3 on every seed), per joint both errors, the excitation's condition number and the wall time
of the whole command (target <= 3 min on two cores) with its CPU time (the wall time on a machine shared with
other jobs is longer by their share); then the worst ratio and the median wall time.

Run: python benchmarks/bench_identify.py [--robot stanford_arm] [--seeds 0 1 2 3 4]
"""

from __future__ import annotations

import argparse
import resource
import statistics
import tempfile
import time
from pathlib import Path

from csm_pipeline.identification import IdentifyRequest, identify_robot
from csm_pipeline.reports.identification import identify_documents


def cpu_seconds() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robot", default="stanford_arm")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    args = parser.parse_args()
    ratios, walls = [], []
    print("seed  datasheet  identified  ratio   condition  wall_s  cpu_s  per joint (datasheet / identified)")
    for seed in args.seeds:
        with tempfile.TemporaryDirectory() as scratch:
            started, cpu = time.perf_counter(), cpu_seconds()
            outcome = identify_robot(
                IdentifyRequest(args.robot, seed=seed), Path(scratch) / "identify", documents=identify_documents
            )
            wall, cpu = time.perf_counter() - started, cpu_seconds() - cpu
        summary = outcome.summary
        errors = summary["validation_error"]
        datasheet, identified = errors["datasheet"], errors["consistent"]
        joints = " ".join(
            f"{a:.2%}/{b:.2%}"
            for a, b in zip(datasheet["per_joint"].values(), identified["per_joint"].values(), strict=True)
        )
        ratios.append(summary["error_ratio"])
        walls.append(wall)
        print(
            f"{seed:<4d}  {datasheet['over_joints']:9.2%}  {identified['over_joints']:10.2%}  "
            f"{summary['error_ratio']:.3f}  {summary['excitation']['condition_number']:9.3g}  {wall:6.0f}  "
            f"{cpu:5.0f}  {joints}",
            flush=True,
        )
    print(
        f"worst ratio {max(ratios):.3f} (aim <= 0.333); wall time median {statistics.median(walls):.0f} s, "
        f"max {max(walls):.0f} s (target <= 180 s)"
    )


if __name__ == "__main__":
    main()
