"""Sweeps and tunes on a real Dask cluster (a scheduler and two workers on 127.0.0.1, started here as the
``dask scheduler`` / ``dask worker`` commands), against the local pool; Monte Carlo statistics by hand."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from conftest import assert_usage_error, run_cli

distributed = pytest.importorskip("distributed")

DASK = Path(sys.executable).with_name("dask")
HELD_CLUSTER_SWEEP = Path(__file__).parent / "data" / "held_cluster_sweep.py"
# Small but a real Monte Carlo: a short pick (gross and fine moves, a part), one speed, two controllers, three
# seeded worlds of the ideal world.
SHORT_TASK = str(Path(__file__).parent / "data" / "short_pick_task.yaml")
SWEEP = (
    SHORT_TASK,
    "--speeds",
    "2",
    "--controller",
    "csm,computed-torque",
    "--levels",
    "3",
    "--world",
    "ideal",
    "--model-error-samples",
    "3",
    "--no-record",
)


PRELOAD = (
    ("--preload", "csm_pipeline.study.cluster"),
    (),
)  # as docs/clusters-and-monte-carlo.md starts workers; the second without


def _stop(process: subprocess.Popen) -> None:
    """Stop a server started here by its own pid (its process group: a worker's nanny and its child)."""
    if process.poll() is None:
        process.terminate()
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """The scheduler's address and a client of it; two one-thread workers."""
    folder = tmp_path_factory.mktemp("dask")
    scheduler_file = folder / "scheduler.json"
    env = dict(os.environ, CI="true")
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
            cwd=folder,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
    ]
    try:
        client = distributed.Client(scheduler_file=str(scheduler_file), timeout=120)  # waits for the file
        for k in range(2):
            servers.append(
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
                        "--name",
                        f"w{k}",
                        *PRELOAD[k],
                    ],
                    cwd=folder,
                    env=env,
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                    start_new_session=True,
                )
            )
        client.wait_for_workers(2, timeout=120)
        yield client.scheduler.address, client
        client.close()
    finally:
        for process in reversed(servers):
            _stop(process)


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("local") / "sweep"
    result = run_cli("sweep", *SWEEP, "--out", str(out), "--jobs", "2")
    assert result.returncode == 0, result.stderr
    return out


def _results(directory: Path) -> dict[str, bytes]:
    return {str(p.relative_to(directory)): p.read_bytes() for p in sorted((directory / "results").rglob("*.json"))}


def test_a_preloaded_worker_has_the_job_code_and_no_profiler_before_its_first_job(cluster):
    _, client = cluster

    def job_code_imported() -> bool:  # nested: it travels by value (this test module is not on the workers)
        import sys

        return "csm_pipeline.study.jobs" in sys.modules and "pydrake.multibody.plant" in sys.modules

    def profiled(dask_worker) -> bool:
        return any(name in dask_worker.periodic_callbacks for name in ("profile", "profile-cycle"))

    imported = client.run(job_code_imported)  # before any job of this module: the fixture's first use
    names = {address: info["name"] for address, info in client.scheduler_info()["workers"].items()}
    assert {names[address]: value for address, value in imported.items()} == {"w0": True, "w1": False}
    profilers = client.run(profiled)  # the preload stops the worker's statistical profiler
    assert {names[address]: value for address, value in profilers.items()} == {"w0": False, "w1": True}


def test_a_sweep_on_the_cluster_saves_the_local_pools_results_file_for_file(cluster, local_sweep, tmp_path):
    address, _ = cluster
    out = tmp_path / "cluster"
    result = run_cli("sweep", *SWEEP, "--out", str(out), "--scheduler", address)
    assert result.returncode == 0, result.stderr
    assert "6 runs done, 0 already saved" in result.stdout
    local = _results(local_sweep)
    assert len(local) == 6 and _results(out) == local  # same seeds, same numbers, byte for byte
    for name in ("results.json", "report.json", "metrics.csv", "monte_carlo.json", "monte_carlo_runs.csv"):
        assert (out / name).read_bytes() == (local_sweep / name).read_bytes(), name
    assert sorted(p.relative_to(out).as_posix() for p in (out / "logs").rglob("*.npz")) == [
        "logs/speed_2.0/seed_0/computed-torque.npz",
        "logs/speed_2.0/seed_0/csm.npz",
    ]  # the first seed's only


def test_a_worker_killed_mid_sweep_loses_no_job_and_runs_none_twice(cluster, local_sweep, tmp_path):
    address, client = cluster
    fifo, marker, completed = tmp_path / "held.fifo", tmp_path / "held.marker", tmp_path / "completed"
    os.mkfifo(fifo)
    out = tmp_path / "killed"
    process = subprocess.Popen(
        [
            sys.executable,
            str(HELD_CLUSTER_SWEEP),
            str(fifo),
            str(marker),
            str(completed),
            "2.0",
            "csm",
            "1",
            "sweep",
            *SWEEP,
            "--out",
            str(out),
            "--scheduler",
            address,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ, CI="true"),
    )
    held: list[str] = []
    reader = threading.Thread(target=lambda: held.append(fifo.read_text()), daemon=True)
    reader.start()
    try:
        reader.join(300)  # a bound on a hang, not a moment: the job says when it holds its worker
        assert held, process.poll()
        os.kill(int(held[0]), signal.SIGKILL)  # the worker process running the held job, mid-job
        stdout, stderr = process.communicate(timeout=300)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    assert process.returncode == 0, stderr
    assert "6 runs done, 0 already saved" in stdout
    assert _results(out) == _results(local_sweep)  # every job saved once, with the numbers of the local pool
    finished = completed.read_text().splitlines()
    assert finished.count("2.0 csm 1") == 1  # the held job: started twice, finished once (on another worker)
    assert {line for line in finished} == {f"2.0 {c} {s}" for c in ("csm", "computed-torque") for s in range(3)}
    client.wait_for_workers(2, timeout=120)  # the killed worker's nanny starts a new one


def test_monte_carlo_statistics_match_a_hand_computation_on_the_saved_results(local_sweep):
    stats = json.loads((local_sweep / "monte_carlo.json").read_text())
    assert stats["seeds"] == [0, 1, 2] and stats["percentile"] == 95
    for point in stats["points"]:
        runs = [
            json.loads(
                (local_sweep / "results" / "speed_2.0" / f"seed_{s}" / f"{point['controller']}.json").read_text()
            )["metrics"]
            for s in range(3)
        ]
        assert {r["success"] for r in runs} == {True}, runs  # so nothing counts as +inf here
        assert point["success_rate"] == 1.0 and point["passed"] == 3
        for field in ("cycle_time_s", "fine_max_error_mm"):
            values = sorted(r[field] for r in runs)
            # nearest rank of 3: the median is the ceil(1.5) = 2nd smallest, the 95th percentile the ceil(2.85) = 3rd
            assert point[field]["median"] == values[1] and point[field]["p95"] == values[2]
        worst = max(range(3), key=lambda s: runs[s]["fine_max_error_mm"])
        assert point["fine_max_error_mm"]["p95_seed"] == worst
    for name, front in stats["frontier_p95"].items():  # one speed: the frontier is that speed's point
        point = next(p for p in stats["points"] if p["controller"] == name)
        assert front == [
            {
                "speed": 2.0,
                "cycle_time_s": point["cycle_time_s"]["p95"],
                "fine_max_error_mm": point["fine_max_error_mm"]["p95"],
            }
        ]
    markdown = (local_sweep / "monte_carlo.md").read_text()
    assert "nearest rank" in markdown and "3/3 (100%)" in markdown


def test_report_regenerates_the_monte_carlo_statistics(local_sweep, tmp_path):
    copy = tmp_path / "copy"
    copy.mkdir()
    (copy / "results.json").write_text((local_sweep / "results.json").read_text())  # without its folders
    result = run_cli("report", str(copy))
    assert result.returncode == 0, result.stderr
    for name in ("report.json", "monte_carlo.json", "monte_carlo.md", "monte_carlo_runs.csv", "monte_carlo.png"):
        assert (copy / name).read_bytes() == (local_sweep / name).read_bytes(), name


def test_a_tune_on_the_cluster_judges_each_point_by_its_95th_percentile(cluster, tmp_path):
    address, _ = cluster
    out = tmp_path / "tune"
    result = run_cli(
        "tune",
        SHORT_TASK,
        "--precision",
        "0.0001",  # below any floor pd reaches on the ideal world
        "--controller",
        "pd",
        "--world",
        "ideal",
        "--max-speed",
        "0.5",
        "--levels",
        "3",
        "--model-error-samples",
        "2",
        "--scheduler",
        address,
        "--bandwidth",
        "max",
        "--out",
        str(out),
        "--json",
    )
    assert result.returncode == 0, result.stderr
    entry = json.loads(result.stdout)["controllers"]["pd"]
    assert not entry["met"] and entry["runs"] == 4  # the grid 0.25, 0.5 on seeds 0 and 1
    for run in entry["search_runs"]:
        name = f"gross_{run['gross_speed']!r}_fine_{run['fine_speed']!r}"
        seeds = [
            json.loads((out / "tune_runs" / "pd" / "bandwidth_max" / name / f"seed_{s}.json").read_text())["metrics"]
            for s in (0, 1)
        ]
        passed = [m["success"] for m in seeds]
        assert run["success_rate"] == sum(passed) / 2
        if all(passed):  # nearest rank of 2: the 95th percentile is the larger
            assert run["passed"] and run["fine_max_error_mm"] == max(m["fine_max_error_mm"] for m in seeds)
            assert run["cycle_time_s"] == max(m["cycle_time_s"] for m in seeds)
        else:
            assert not run["passed"]


def test_an_unusable_scheduler_address_is_a_one_line_error_and_writes_nothing(tmp_path):
    out = tmp_path / "s"
    result = run_cli("sweep", SHORT_TASK, "--speeds", "2", "--scheduler", "nonsense://127.0.0.1:1", "--out", str(out))
    assert_usage_error(result, "not a scheduler address", "tcp://scheduler-host:8786")
    assert not out.exists()


@pytest.mark.parametrize("address", ["tcp://", "nonsense://host:1", "ws://"])
def test_addresses_dask_cannot_use_are_refused_before_connecting(address):
    from csm_pipeline.errors import ClusterError
    from csm_pipeline.study import cluster

    with pytest.raises(ClusterError, match="not a scheduler address"), cluster.connect(address):
        pass


def test_an_unreachable_scheduler_is_an_error_after_the_bounded_wait(monkeypatch):
    from csm_pipeline.errors import ClusterError
    from csm_pipeline.study import cluster

    monkeypatch.setattr(cluster, "CONNECT_TIMEOUT_S", 0.5)
    with pytest.raises(ClusterError, match="cannot connect"), cluster.connect("tcp://127.0.0.1:9"):
        pass  # port 9 (discard): nothing listens on 127.0.0.1


@pytest.mark.parametrize(
    "options, fragment",
    [
        ({"jobs": 2, "scheduler": "tcp://127.0.0.1:8786"}, "--jobs"),
        ({"scheduler": " "}, "give the scheduler's address"),
        ({"model_error_samples": 0}, "model_error_samples"),
        ({"model_error_samples": 2.5}, "model_error_samples"),
        ({"model_error_samples": 3, "model_error": 0.0}, "every seed is the same world"),
    ],
)
def test_bad_cluster_and_monte_carlo_options_are_refused(options, fragment):
    from csm_pipeline.errors import ConfigError
    from csm_pipeline.study.requests import RunRequest, SweepRequest, TuneRequest

    run = RunRequest("assembly_task", model_error=options.pop("model_error", 0.1))
    for request in (SweepRequest(run, **options), TuneRequest(run, 1.0, **options)):
        with pytest.raises(ConfigError, match=fragment):
            request.validated()


def test_commands_without_a_scheduler_never_import_dask(tmp_path):
    code = (
        "import sys; from csm_pipeline import cli; from csm_pipeline.study import cluster, jobs, sweep, tune; "
        "from csm_pipeline.reports import directory; "
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed')))"
    )
    # not from the source tree (python -c puts the working directory first on the path): the installed package,
    # whose compiled kernel a plain install builds only there
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=tmp_path)
    assert done.stdout.strip() == "[]"


def test_workers_on_another_version_are_refused_naming_both(cluster, monkeypatch):
    from csm_pipeline.errors import ClusterError
    from csm_pipeline.study import cluster as dask_jobs

    address, _ = cluster
    monkeypatch.setattr(dask_jobs, "__version__", "0.0.0+other")  # this side; the workers import the real one
    with pytest.raises(ClusterError, match=r"runs csm-pipeline .*, this is 0\.0\.0\+other"), dask_jobs.connect(address):
        pass


@pytest.fixture
def lone_scheduler(tmp_path):
    """A scheduler of this test only, with no worker yet, that gives up on a job at the first worker death;
    yields (address, a function that starts a one-thread worker on it)."""
    scheduler_file = tmp_path / "scheduler.json"
    env = dict(os.environ, CI="true", DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES="0")
    quiet = {
        "cwd": tmp_path,
        "env": env,
        "stdout": subprocess.DEVNULL,
        "stderr": subprocess.DEVNULL,
        "start_new_session": True,
    }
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

    def start_worker():
        servers.append(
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
                    "--no-dashboard",
                ],
                **quiet,
            )
        )

    try:
        with distributed.Client(scheduler_file=str(scheduler_file), timeout=120) as client:
            yield client.scheduler.address, start_worker, client
    finally:
        for process in reversed(servers):
            _stop(process)


def test_a_scheduler_without_workers_is_an_error_after_the_bounded_wait(lone_scheduler, monkeypatch):
    from csm_pipeline.errors import ClusterError
    from csm_pipeline.study import cluster as dask_jobs

    address, _, _ = lone_scheduler
    monkeypatch.setattr(dask_jobs, "WORKER_WAIT_S", 0.5)  # no worker ever joins: the wait runs out; connecting
    # keeps its own (10 s) bound, which a loaded machine needs
    with pytest.raises(ClusterError, match=r"no worker joined within 0\.5 s; start some with `dask worker"):
        with dask_jobs.connect(address):
            pass


def test_a_job_whose_workers_keep_dying_stops_with_one_error_naming_it(lone_scheduler):
    from csm_pipeline.errors import ClusterError
    from csm_pipeline.study import cluster as dask_jobs

    address, start_worker, client = lone_scheduler
    start_worker()
    client.wait_for_workers(1, timeout=120)

    def dies(context, argument):  # nested: it travels by value
        import os

        os._exit(1)

    with dask_jobs.connect(address) as workers, workers.runner("the context", 1) as runner:
        runner.submit("k", dies, None, "speed 2 csm")
        with pytest.raises(ClusterError, match="speed 2 csm: the workers running it died too often"):
            runner.next_finished()
