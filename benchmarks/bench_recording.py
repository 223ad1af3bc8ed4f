"""Recording cost: the size of a run's Rerun recording and the time to write it, beside the run itself.

Prints, measured in one process (the machine is shared and noisy, so only medians and same-run ratios mean
much): the run (``run_experiment``: plan + simulate every controller + metrics, with the configuration-space
table already in the cache, as on any run after the first); the recording of its logs (``record_run``: scene
geometry, forward kinematics, every series, the summary plot and tables, blueprint, flush, atomic rename),
written ``--repeats`` times: its size (MB, and bytes per control tick of all controllers), the median write
time, and the ratio write / run; the bytes per entity group (what the file spends where, read back with
``rerun.chunk.RrdReader``: decoded Arrow bytes of the temporal data, including each row's RowId and time column;
the file holds them LZ4-compressed, which leaves floating-point samples as they are, plus the static data and each
chunk's schema).
Targets: recording <= 12 MB for the default run (``assembly_task --speed 2``, every controller), write / run <= 0.20.

Run: python benchmarks/bench_recording.py [--task assembly_task] [--speed 2.0] [--repeats 3] [--scene-rate-hz 30]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from collections import Counter
from pathlib import Path

os.environ.setdefault("CI", "true")  # no analytics from Rerun

from csm_pipeline.recording import RECORDING_FILE, read_recording, record_run  # noqa: E402
from csm_pipeline.recording.run import SCENE_RATE_HZ  # noqa: E402
from csm_pipeline.study.requests import ALL_CONTROLLERS, RunRequest  # noqa: E402
from csm_pipeline.study.run import run_experiment

TARGET_MB = 12.0


def _group(entity: str) -> str:
    parts = entity.strip("/").split("/")
    if parts[0] == "world" and len(parts) > 2:
        return f"world/{'plan' if parts[1] == 'plan' else '*'}/{parts[2]}"
    if parts[0] == "controllers" and len(parts) > 2:
        return f"controllers/*/{parts[2]}"
    return "/".join(parts[:2])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="assembly_task")
    parser.add_argument("--speed", type=float, default=2.0)
    parser.add_argument("--controllers", default=",".join(ALL_CONTROLLERS))
    parser.add_argument("--repeats", type=int, default=3, help="recordings written and timed (the median is reported)")
    parser.add_argument(
        "--scene-rate-hz",
        type=float,
        default=SCENE_RATE_HZ,
        help=f"the 3D scene's rate (default {SCENE_RATE_HZ:g} Hz, the recording's default)",
    )
    args = parser.parse_args()
    request = RunRequest(args.task, args.speed, controllers=tuple(args.controllers.split(",")))

    start = time.perf_counter()
    run_experiment(request)  # warm-up: builds (or loads) the table into the cache
    warm_up = time.perf_counter() - start
    start = time.perf_counter()
    outcome = run_experiment(request)
    run = time.perf_counter() - start
    ticks = sum(log.t.size for log in outcome.logs.values())
    print(f"{args.task} at speed {args.speed:g}, controllers {', '.join(outcome.logs)}: {ticks} control ticks logged")
    print(f"run (table cached): {run:.2f} s   (first run, incl. table build or cache load: {warm_up:.2f} s)")

    times = []
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / RECORDING_FILE
        for _ in range(max(1, args.repeats)):
            start = time.perf_counter()
            record_run(outcome, path, scene_rate_hz=args.scene_rate_hz)
            times.append(time.perf_counter() - start)
        size = path.stat().st_size
        contents = read_recording(path)
    groups: Counter = Counter()
    chunks = 0
    for entity, batches in contents.temporal.items():
        groups[_group(entity)] += sum(batch.nbytes for batch in batches)
        chunks += len(batches)
    median = statistics.median(times)
    print(
        f"recording: {size / 1e6:.2f} MB ({size / ticks:.0f} bytes per control tick), target <= {TARGET_MB:g} MB: "
        f"{'met' if size / 1e6 <= TARGET_MB else 'NOT met'}"
    )
    samples = sum(log.t.size * ((log.q.shape[1] + log.tau_commanded.shape[1]) * 4 + 8) for log in outcome.logs.values())
    print(
        f"  of which the values at every tick (q_actual and effort_ratio in float32, tool_error_mm in float64): "
        f"{samples / 1e6:.2f} MB ({samples / ticks:.0f} bytes per tick; LZ4 leaves them as they are)"
    )
    print(
        f"write time: median {median:.2f} s of {', '.join(f'{t:.2f}' for t in times)} s; "
        f"{median / ticks * 1e6:.1f} us per tick"
    )
    ratio = median / run
    print(f"ratio write / run = {ratio:.3f} (median write; target <= 0.20: {'met' if ratio <= 0.20 else 'NOT met'})")
    print(
        f"decoded temporal data per entity group (MB; {sum(groups.values()) / 1e6:.2f} in all, {chunks} chunks; "
        f"the file: these LZ4-compressed + static data + schemas):"
    )
    for name, nbytes in groups.most_common():
        print(f"  {name:<32} {nbytes / 1e6:7.2f}")


if __name__ == "__main__":
    main()
