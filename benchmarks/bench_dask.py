"""The cost of running a sweep on Dask: the same 8 jobs on a 2-worker local Dask cluster vs the local pool.

Starts a scheduler and two one-thread workers on 127.0.0.1 (the ``dask scheduler`` / ``dask worker`` commands,
the workers with ``--preload csm_pipeline.study.cluster`` as docs/clusters-and-monte-carlo.md starts them, as
subprocesses in this process's session; stopped by their pid at the end), then per repetition (default 3) runs
one sweep of 8 jobs (``assembly_task``, speeds 1, 2, 3, 4 × csm, pd; default world) into a fresh directory on the
local pool of 2 processes and on the cluster. Both start cold each time: the pool forks new workers (which inherit this
process's imports), the cluster's workers are restarted (``Client.restart``, not timed; a restarted worker
process runs its preload, the imports, before it rejoins), so neither keeps a loaded robot, table or plan
between repetitions; the
tables are built once before the first. Timed: the whole ``run_sweep`` (the cluster's includes scattering the
task and tables to the workers, each job's round trip and the results' return; connecting is not: a user
connects once per command).

Prints per repetition and as medians: the wall times, the overhead (Dask − local) as a % of the local wall
time (the target: ≤ 10 %), the per-job scheduling overhead (the extra worker time per job: (Dask − local) ×
2 workers / 8 jobs), the round trip of a job that does nothing (submit to result, one at a time) and the time
to scatter the task and tables to the workers; and the CPU time (user + system) each sweep took in every
process it runs on (this one and the pool's workers; or this one, the scheduler and the cluster's workers), with
the overhead in those terms. On a shared machine the wall times swing by tens of per cent between repetitions
(a neighbour's load falls on one sweep and not the other); the CPU times and the last two figures measure the
overhead itself with much less of that noise.

Run: python benchmarks/bench_dask.py [--repeat 3] [--world ideal|realistic]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from csm_pipeline.study.cluster import connect
from csm_pipeline.study.jobs import prepare_context
from csm_pipeline.study.requests import RunRequest, SweepRequest
from csm_pipeline.study.sweep import run_sweep
from csm_pipeline.study.workers import LocalWorkers

DASK = Path(sys.executable).with_name("dask")
WORKERS = 2


def _nothing(context, argument):
    return argument


def start_cluster(folder: Path) -> tuple[str, list[subprocess.Popen]]:
    from distributed import Client

    scheduler_file = folder / "scheduler.json"
    # In this process's session, as the pool's workers are: with the kernel's autogroup scheduling a session is
    # one share of a loaded machine, and servers in sessions of their own would get more CPU than the pool.
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    servers = [
        subprocess.Popen(
            [
                str(DASK),
                "scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                "0",
                "--no-dashboard",
                "--scheduler-file",
                str(scheduler_file),
            ],
            **quiet,
        )
    ]
    with Client(scheduler_file=str(scheduler_file), timeout=120) as client:
        servers += [
            subprocess.Popen(
                [
                    str(DASK),
                    "worker",
                    "--scheduler-file",
                    str(scheduler_file),
                    "--host",
                    "127.0.0.1",
                    "--nthreads",
                    "1",
                    "--nworkers",
                    "1",
                    "--no-dashboard",
                    "--preload",
                    "csm_pipeline.study.cluster",
                ],
                **quiet,
            )
            for _ in range(WORKERS)
        ]
        client.wait_for_workers(WORKERS, timeout=120)
        return client.scheduler.address, servers


def stop(servers: list[subprocess.Popen]) -> None:
    for process in reversed(servers):
        process.terminate()  # a worker's nanny stops its worker process
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def _own_cpu_s() -> float:
    """This process's CPU time (user + system), s; run on a Dask worker, that worker's."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)  # the local pool's workers, once joined
    return usage.ru_utime + usage.ru_stime


def _process_cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime + stime


def cpu_s(workers, scheduler_pid: int | None) -> float:
    """The CPU time so far of everything a sweep on ``workers`` runs on: this process and the pool's workers,
    or this process, the scheduler and the cluster's worker processes."""
    if scheduler_pid is None:
        return _own_cpu_s() + _children_cpu_s()
    return _own_cpu_s() + _process_cpu_s(scheduler_pid) + sum(workers.client.run(_own_cpu_s).values())


def timed_sweep(request: SweepRequest, workers, scheduler_pid: int | None = None) -> tuple[float, float]:
    """The sweep's wall time and the CPU time it took (see :func:`cpu_s`), s."""
    with tempfile.TemporaryDirectory() as directory:
        cpu = cpu_s(workers, scheduler_pid)
        start = time.perf_counter()
        outcome = run_sweep(request, Path(directory) / "sweep", workers=workers)
        wall = time.perf_counter() - start
        cpu = cpu_s(workers, scheduler_pid) - cpu
    assert outcome.ran == 8, outcome.ran
    return wall, cpu


def round_trip_s(workers, context) -> tuple[float, float]:
    """The time to give every worker the context (the scatter a sweep starts with) and the median
    submit-to-result time of a job that does nothing, one at a time."""
    times = []
    start = time.perf_counter()
    with workers.runner(context, 1) as runner:
        scatter = time.perf_counter() - start
        for k in range(20):
            start = time.perf_counter()
            runner.submit(k, _nothing, k, f"nothing {k}")
            runner.next_finished()
            times.append(time.perf_counter() - start)
    return scatter, statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--world", choices=("ideal", "realistic"), default=None)
    args = parser.parse_args()
    request = SweepRequest(
        RunRequest("assembly_task", controllers=("csm", "pd"), world=args.world), speeds=(1.0, 2.0, 3.0, 4.0)
    )
    _, context = prepare_context(request.run)  # the tables, once (into the cache)
    local = LocalWorkers(WORKERS)
    with tempfile.TemporaryDirectory() as folder:
        address, servers = start_cluster(Path(folder))
        try:
            with connect(address) as cluster:
                scatter, trip = round_trip_s(cluster, context)
                walls, cpus = [], []
                for k in range(args.repeat):
                    cluster.client.restart()  # cold workers, as the pool's are
                    if k % 2:  # alternate which goes first: a drifting load falls on both alike
                        local_run, dask_run = timed_sweep(request, local), timed_sweep(request, cluster, servers[0].pid)
                    else:
                        dask_run, local_run = timed_sweep(request, cluster, servers[0].pid), timed_sweep(request, local)
                    walls.append((local_run[0], dask_run[0]))
                    cpus.append((local_run[1], dask_run[1]))
                    print(
                        f"repetition {k + 1}: local pool {local_run[0]:.2f} s, Dask {dask_run[0]:.2f} s, overhead "
                        f"{100 * (dask_run[0] - local_run[0]) / local_run[0]:+.1f} %; CPU time {local_run[1]:.2f} s, "
                        f"{dask_run[1]:.2f} s, {100 * (dask_run[1] - local_run[1]) / local_run[1]:+.1f} %",
                        flush=True,
                    )
        finally:
            stop(servers)
    local_median = statistics.median(w for w, _ in walls)
    dask_median = statistics.median(w for _, w in walls)
    overhead = statistics.median((dask - local) / local for local, dask in walls)  # paired, per repetition
    per_job = statistics.median((dask - local) * WORKERS / 8 for local, dask in walls)
    cpu_overhead = statistics.median((dask - local) / local for local, dask in cpus)
    cpu_per_job = statistics.median((dask - local) / 8 for local, dask in cpus)
    print(
        f"median of {args.repeat}: local pool {local_median:.2f} s, Dask {dask_median:.2f} s for 8 jobs on "
        f"{WORKERS} workers; overhead (median of the repetitions' ratios) {100 * overhead:+.1f} % of wall time "
        f"(target <= 10 %: {'met' if overhead <= 0.10 else 'NOT met'}); per-job scheduling overhead "
        f"{1000 * per_job:+.0f} ms (worker time: (Dask - local) x {WORKERS} / 8); a no-op job's round trip "
        f"{1000 * trip:.1f} ms; giving the workers the task and tables {1000 * scatter:.0f} ms"
    )
    print(
        "CPU time (less sensitive to a shared machine's load than wall time): "
        f"median {statistics.median(c for c, _ in cpus):.2f} s "
        f"local, {statistics.median(c for _, c in cpus):.2f} s Dask; overhead {100 * cpu_overhead:+.1f} %, "
        f"{1000 * cpu_per_job:+.0f} ms of CPU per job"
    )


if __name__ == "__main__":
    main()
