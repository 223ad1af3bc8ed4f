"""Where jobs run: :func:`job_workers` gives the local pool (:mod:`.workers`) or the workers of a Dask distributed
cluster (``sweep``/``tune --scheduler ADDRESS``; Dask itself is imported only then).

:func:`connect` reaches the scheduler within :data:`CONNECT_TIMEOUT_S` and its first worker within
:data:`WORKER_WAIT_S` (an unreachable one, one without workers, or workers without this version of
csm-pipeline: one :class:`~csm_pipeline.errors.ClusterError` line). :class:`DaskRunner` scatters the
:class:`~csm_pipeline.study.jobs.JobContext` (task and tables) to every worker once (``broadcast``), and each job
refers to it; a worker that joins later fetches it from a peer.
Jobs are submitted impure (each runs, none is deduplicated) and collected as they complete. A worker lost
mid-job is the scheduler's to handle: it reschedules the job on another worker (up to its
``distributed.scheduler.allowed-failures``, after which the job is a ``KilledWorker``: one error line). Jobs
are not retried on an exception: a job is deterministic, so it would fail the same way again.

**Preloading.** Start workers with ``dask worker ADDRESS --preload csm_pipeline.study.cluster``. Importing this
module imports the job code (Drake, the planner, the simulator and the table), so each worker process pays that
when it starts (or is restarted by its nanny), not when a command's first job reaches it; and
:func:`dask_setup` stops the worker's statistical profiler (see there). Without the preload a sweep runs the
same, only slower.
"""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from contextlib import contextmanager

from csm_pipeline import __version__
from csm_pipeline.errors import ClusterError, one_line, shorten
from csm_pipeline.study.jobs import JobContext
from csm_pipeline.study.workers import JobRunner, LocalWorkers, Workers, interrupts_to_this_thread, run_job

CONNECT_TIMEOUT_S = 10.0  # the longest wait for the scheduler
WORKER_WAIT_S = 10.0  # then the longest wait for its first worker


PROFILER_CALLBACKS = ("profile", "profile-cycle")  # a Dask worker's periodic callbacks of its profiler


def dask_setup(worker) -> None:
    """Called by Dask on a worker started with ``--preload csm_pipeline.study.cluster``: stop its statistical
    profiler, which walks the running job's Python stack every 10 ms and serves only the dashboard's profile page
    (its cost to a simulation: benchmarks/RESULTS.md, "Dask overhead")."""
    for name in PROFILER_CALLBACKS:
        callback = worker.periodic_callbacks.pop(name, None)
        if callback is not None:
            callback.stop()


def _worker_version() -> str:
    """Run on each worker: the csm-pipeline version it imports (it fails there if it has none)."""
    return __version__


@contextmanager
def connect(address: str) -> Iterator[DaskWorkers]:
    """A client of the scheduler at ``address``, checked to have at least one worker running this version."""
    try:
        from distributed import Client
    except ImportError:
        raise ClusterError(address, "--scheduler needs Dask: pip install 'csm-pipeline[cluster]'") from None
    from distributed.comm.addressing import parse_address
    from distributed.comm.registry import backends

    scheme, location = parse_address(address.strip(), strict=False)
    if scheme not in backends or not location:  # checked first: a client that fails to start this way hangs on exit
        raise ClusterError(
            address,
            f"not a scheduler address: give SCHEME://HOST:PORT with a scheme of "
            f"{', '.join(sorted(backends))} (e.g. tcp://scheduler-host:8786)",
        )
    try:
        with interrupts_to_this_thread():  # the client's event-loop thread starts here
            client = Client(address.strip(), timeout=CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError, ValueError, TypeError) as exc:
        raise ClusterError(
            address, f"cannot connect ({shorten(one_line(str(exc)), 160)}); is `dask scheduler` running there?"
        ) from None
    try:
        try:
            client.wait_for_workers(1, timeout=WORKER_WAIT_S)
        except TimeoutError:
            raise ClusterError(
                address, f"no worker joined within {WORKER_WAIT_S:g} s; start some with `dask worker {address}`"
            ) from None
        try:
            versions = client.run(_worker_version)
        except Exception as exc:  # a worker that cannot import csm_pipeline fails to unpickle the check
            raise ClusterError(
                address,
                f"a worker cannot run csm-pipeline ({type(exc).__name__}: "
                f"{shorten(one_line(str(exc)), 120)}); install it on every worker",
            ) from None
        other = {worker: v for worker, v in versions.items() if v != __version__}
        if other:
            worker, version = sorted(other.items())[0]
            raise ClusterError(
                address,
                f"worker {worker} runs csm-pipeline {version}, this is {__version__}; "
                "install the same version everywhere (results must not depend on where "
                "a job ran)",
            )
        yield DaskWorkers(client, address)
    finally:
        client.close()


class DaskWorkers(Workers):
    def __init__(self, client, address: str):
        self.client = client
        self.address = address

    def runner(self, context: JobContext, jobs: int) -> JobRunner:
        return DaskRunner(self.client, self.address, context)


class DaskRunner(JobRunner):
    """Jobs on the cluster's workers, each result handed back as it completes."""

    def __init__(self, client, address: str, context: JobContext):
        from distributed import as_completed

        super().__init__()
        self._client = client
        self._address = address
        self._context = client.scatter(context, broadcast=True, hash=False)  # once per worker
        self._completed = as_completed(loop=client.loop)
        self._jobs: dict[str, tuple[object, str]] = {}  # Dask key -> (our key, label), of the running jobs
        self._futures: dict[str, object] = {}

    def submit(self, key, function, argument, label) -> None:
        future = self._client.submit(
            run_job,
            function,
            self._context,
            argument,
            label,
            pure=False,
            key=f"csm-pipeline {label} {uuid.uuid4().hex[:8]}",
        )
        self._jobs[future.key] = (key, label)
        self._futures[future.key] = future
        self._completed.add(future)
        self.running += 1

    def _next(self):
        from distributed import KilledWorker

        future = next(self._completed)
        key, label = self._jobs.pop(future.key)
        del self._futures[future.key]
        try:
            result = future.result()
        except KilledWorker:
            raise ClusterError(
                self._address,
                f"{label}: the workers running it died too often (the scheduler's "
                "distributed.scheduler.allowed-failures); gave up",
            ) from None
        finally:
            future.release()
        return key, result

    def close(self, completed: bool) -> None:
        if self._futures:
            self._client.cancel(list(self._futures.values()))
        self._futures.clear()
        self._context.release()


@contextmanager
def job_workers(processes: int | None, scheduler: str | None) -> Iterator[Workers]:
    """The local pool, or the Dask cluster at ``scheduler`` (connected here: an unreachable one is a
    :class:`~csm_pipeline.errors.ClusterError` within :data:`~csm_pipeline.study.cluster.CONNECT_TIMEOUT_S` and
    :data:`~csm_pipeline.study.cluster.WORKER_WAIT_S`)."""
    if scheduler is None:
        yield LocalWorkers(processes)
        return
    with connect(scheduler) as workers:
        yield workers
