"""Configuration-space table: evaluation cost per sample against exact dynamics, and build rate.

Prints figures measured in one run, each a median of ``--repeat`` (default 3) repetitions, the timed
candidates interleaved within each repetition (in slices of their samples, each candidate's fastest slice
kept) so that a noisy moment of the shared machine hits them alike; every ratio is formed within one
repetition, then its median taken:

* single-sample torque (the control loop's call), nearest and multilinear on the run's table (M = 16),
  against one ``pinocchio.rnea`` call and one Drake ``CalcInverseDynamics`` on the same samples; targets:
  nearest <= 2x and multilinear <= 4x rnea;
* batched torque, nearest and multilinear, against a per-sample loop of Drake calls (and Pinocchio's);
  targets: >= 25x (nearest) and >= 8x (multilinear) cheaper than the Drake loop;
* operations per evaluation (multiply-adds) next to the paper's n^3 + 3n^2;
* build wall time of the Stanford arm's table at M = 16 on all cores, without and with the payload terms;
  target <= 5 s for the bare arm.

Run: python benchmarks/bench_table.py [--robot stanford_arm] [--levels 16] [--samples 20000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

from csm_pipeline.robots import ExactInverseDynamics, load_robot
from csm_pipeline.robots.pinocchio_reference import pinocchio_model
from csm_pipeline.table import TableRequest, build_table
from csm_pipeline.table.accounting import accounting, paper_ops_per_eval, random_states


def pinocchio_rnea(robot):
    """One-sample ``pinocchio.rnea`` on the robot's URDF (armature as the model states it), in our joint order;
    None if Pinocchio (the test extra ``pin``) is not installed."""
    try:
        import pinocchio as pin
    except ImportError:
        return None
    model, order = pinocchio_model(pin, robot)
    data = model.createData()
    inverse = np.argsort(order)

    def rnea(q, v, a):
        return pin.rnea(model, data, q[inverse], v[inverse], a[inverse])[order]

    return rnea


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robot", default="stanford_arm")
    parser.add_argument("--levels", type=int, default=16)
    parser.add_argument("--samples", type=int, default=20000)
    parser.add_argument("--single-samples", type=int, default=5000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    repeat = max(3, args.repeat)

    robot = load_robot(args.robot)
    print(f"robot {args.robot}, {os.cpu_count()} cores, medians of {repeat}")

    table = build_table(robot, TableRequest(levels=args.levels))
    q, v, a = random_states(robot, args.samples, seed=0)
    k = min(args.samples, args.single_samples)
    exact = ExactInverseDynamics(robot.plant)
    rnea = pinocchio_rnea(robot)
    if rnea is not None:  # the same torques (a sanity check that the two references time the same thing)
        gap = np.max(
            np.abs(
                np.array([rnea(*s) for s in zip(q[:50], v[:50], a[:50], strict=True)])
                - exact.batch(q[:50], v[:50], a[:50])
            )
        )
        print(f"pinocchio.rnea vs Drake on 50 samples: max |difference| {gap:.2e} N·m")
    lookups = {mode: table.lookup(mode) for mode in ("nearest", "multilinear")}

    # Each repetition runs every candidate in ROUNDS interleaved slices of its samples, so that the machine's
    # load, which changes over seconds, weighs on all candidates alike; a candidate's time in a repetition is
    # its fastest slice per sample (the slice least disturbed by other processes).
    rounds = 20
    slices = [slice(start, start + args.samples // rounds) for start in range(0, args.samples, args.samples // rounds)]
    single_slices = [slice(start, start + k // rounds) for start in range(0, k, k // rounds)]

    def single(function):
        return lambda part: [function(q[i], v[i], a[i]) for i in range(part.start, part.stop)], single_slices

    def batched(function):
        return lambda part: function(q[part], v[part], a[part]), slices

    candidates = {"drake single": single(exact), "drake loop": batched(exact.batch)}
    if rnea is not None:
        candidates |= {
            "rnea single": single(rnea),
            "rnea loop": batched(lambda q, v, a: [rnea(*s) for s in zip(q, v, a, strict=True)]),
        }
    for mode, lookup in lookups.items():
        candidates |= {f"{mode} single": single(lookup.torque), f"{mode} batched": batched(lookup.torque_batch)}
    times: dict[str, list[float]] = {name: [] for name in candidates}
    for _ in range(repeat):
        fastest = dict.fromkeys(candidates, float("inf"))
        for r in range(rounds):
            for name, (function, parts) in candidates.items():
                start = time.perf_counter()
                function(parts[r])
                fastest[name] = min(fastest[name], (time.perf_counter() - start) / (parts[r].stop - parts[r].start))
        for name in candidates:
            times[name].append(fastest[name])

    def ratio(numerator: str, denominator: str) -> tuple[float, list[float]]:
        runs = [n / d for n, d in zip(times[numerator], times[denominator], strict=True)]
        return statistics.median(runs), runs

    def us(name: str) -> str:
        return f"{statistics.median(times[name]) * 1e6:6.2f} us"

    print(
        f"single sample: Drake CalcInverseDynamics {us('drake single')}"
        + ("" if rnea is None else f", pinocchio.rnea {us('rnea single')}")
    )
    for mode, bound in (("nearest", 2.0), ("multilinear", 4.0)):
        line = f"  {mode:>11} single {us(f'{mode} single')}/sample"
        drake, _ = ratio(f"{mode} single", "drake single")
        line += f" = {drake:.2f}x Drake's"
        if rnea is not None:
            value, runs = ratio(f"{mode} single", "rnea single")
            line += (
                f", {value:.2f}x rnea's (runs {', '.join(f'{r:.2f}' for r in runs)}; target <= {bound:g}x: "
                f"{'met' if value <= bound else 'NOT met'})"
            )
        print(line)
    print(
        f"batched ({args.samples} samples): Drake loop {us('drake loop')}/sample"
        + ("" if rnea is None else f", Pinocchio loop {us('rnea loop')}/sample")
    )
    for mode, bound in (("nearest", 25.0), ("multilinear", 8.0)):
        value, runs = ratio("drake loop", f"{mode} batched")
        line = (
            f"  {mode:>11} batched {us(f'{mode} batched')}/sample: {value:5.1f}x cheaper than the Drake loop "
            f"(runs {', '.join(f'{r:.1f}' for r in runs)}; "
            f"target >= {bound:g}x: {'met' if value >= bound else 'NOT met'})"
        )
        if rnea is not None:
            line += f", {ratio('rnea loop', f'{mode} batched')[0]:.1f}x the Pinocchio loop"
        print(line)

    counts = accounting(table)
    n = table.n
    corners = max(2**part.grid.ndim for part in table.tables)
    stored = sum(part.num_stored for part in table.tables)
    print(
        f"operations per torque evaluation (multiply-adds, n = {n}): nearest {counts['ops_per_eval']} "
        f"(the paper's n^3 + 3n^2 = {paper_ops_per_eval(n)}); multilinear adds {corners} x {stored} for "
        f"interpolating the stored coefficients = {counts['ops_per_eval'] + corners * stored}"
    )

    walls = {}
    for payload in (False, True):
        runs = []
        for _ in range(repeat):
            start = time.perf_counter()
            big = build_table(robot, TableRequest(levels=args.levels, payload=payload))
            runs.append(time.perf_counter() - start)
        walls[payload] = statistics.median(runs)
        cells = sum(part.grid.num_nodes for part in big.tables)
        what = "with payload terms" if payload else "bare arm"
        print(
            f"build M={args.levels}, {what}: {cells} cells in {walls[payload]:.2f} s wall (runs "
            f"{', '.join(f'{r:.2f}' for r in runs)}) = {cells / walls[payload]:.0f} cells/s"
            + ("" if payload else f" (target <= 5 s: {'met' if walls[payload] <= 5 else 'NOT met'})")
        )
    print(f"payload terms cost {walls[True] / walls[False]:.2f}x the bare arm's build")


if __name__ == "__main__":
    main()
