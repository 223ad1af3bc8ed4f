"""Where jobs run, locally: a :class:`JobRunner` takes jobs ``function(context, argument)`` and hands back
``(key, result)`` as each finishes, in this process (:class:`InlineRunner`) or a local process pool
(:class:`PoolRunner`); the Dask cluster's runner is :mod:`.cluster`. The caller saves each result the moment it
comes back, in its own process, so workers need no access to the output directory.
"""

from __future__ import annotations

import collections
import multiprocessing
import os
import queue
import signal
from abc import ABC, abstractmethod
from collections.abc import Callable, Hashable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

from csm_pipeline.errors import CsmPipelineError, JobError
from csm_pipeline.study.jobs import JobContext


@contextmanager
def interrupts_to_this_thread() -> Iterator[None]:
    """Threads started inside (a pool's or a cluster client's helpers) never receive Ctrl-C: SIGINT is blocked
    while they start and they keep that mask, so the kernel delivers the signal to the thread that waits for
    the results. A SIGINT a helper thread took would only flag the interpreter while that wait, a lock no
    result ever releases, went on: the command would hang instead of stopping."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def ignore_interrupts() -> None:
    """Ctrl-C (SIGINT to the whole process group) is the parent's to handle; it stops the workers, so they
    print no traceback of their own."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


Job = Callable[[JobContext, object], object]  # a module-level function: it travels by name


def run_job(function: Job, context: JobContext, argument: object, label: str) -> object:
    """``function(context, argument)`` where a worker runs it; an error of ours comes back as one picklable
    :class:`JobError` naming the job (our errors' constructors take their data, which pickling would lose)."""
    try:
        return function(context, argument)
    except JobError:
        raise
    except CsmPipelineError as exc:
        raise JobError(label, str(exc)) from None


class JobRunner(ABC):
    """Runs jobs and hands back their results as they finish. Used as a context manager: leaving it normally
    waits for nothing (every submitted job was collected) and frees the workers; leaving it by an exception
    (Ctrl-C, a failed job) stops what is still running at once."""

    def __init__(self) -> None:
        self.running = 0

    @abstractmethod
    def submit(self, key: Hashable, function: Job, argument: object, label: str) -> None:
        """Start ``function(context, argument)``; ``label`` names the job in an error."""

    @abstractmethod
    def _next(self) -> tuple[Hashable, object]:
        """The key and result of a job that finished (blocking); raises the job's error."""

    def next_finished(self) -> tuple[Hashable, object]:
        if self.running <= 0:
            raise RuntimeError("no job is running")
        key, result = self._next()
        self.running -= 1
        return key, result

    @abstractmethod
    def close(self, completed: bool) -> None:
        """Free the workers (``completed``) or stop them at once."""

    def __enter__(self) -> JobRunner:
        return self

    def __exit__(self, kind, value, traceback) -> None:
        self.close(kind is None)


class InlineRunner(JobRunner):
    """One job at a time, in this process (``--jobs 1``), in the order submitted: each runs when its result is
    asked for, so the caller saves every result before the next job starts."""

    def __init__(self, context: JobContext):
        super().__init__()
        self._context = context
        self._waiting: collections.deque = collections.deque()

    def submit(self, key, function, argument, label) -> None:
        self._waiting.append((key, function, argument, label))
        self.running += 1

    def _next(self):
        key, function, argument, label = self._waiting.popleft()
        return key, run_job(function, self._context, argument, label)

    def close(self, completed: bool) -> None:
        self._waiting.clear()


_WORKER_CONTEXT: JobContext | None = None  # a pool worker's context, set once when it starts


def _start_pool_worker(context: JobContext) -> None:
    global _WORKER_CONTEXT
    ignore_interrupts()
    _WORKER_CONTEXT = context


def _pool_job(function: Job, argument: object, label: str) -> object:
    return run_job(function, _WORKER_CONTEXT, argument, label)


# How long the wait for a result blocks at a time. A Ctrl-C that comes just before that wait blocks (after the
# interpreter last looked for signals) flags the interpreter but interrupts nothing: an unbounded wait would go on
# for ever, and the command hang instead of stopping. A bounded one returns, and the interpreter raises it then.
INTERRUPT_CHECK_S = 0.2


class PoolRunner(JobRunner):
    """``workers`` local processes (forked where the platform allows: the context is then inherited, not
    copied), given the context once each as they start."""

    def __init__(self, context: JobContext, workers: int):
        super().__init__()
        method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
        with interrupts_to_this_thread():  # the pool's three handler threads start here
            self._pool = multiprocessing.get_context(method).Pool(
                workers, initializer=_start_pool_worker, initargs=(context,)
            )
        self._finished: queue.SimpleQueue = queue.SimpleQueue()  # (key, result, error) of each finished job

    def submit(self, key, function, argument, label) -> None:
        self._pool.apply_async(
            _pool_job,
            (function, argument, label),
            callback=lambda result: self._finished.put((key, result, None)),
            error_callback=lambda error: self._finished.put((key, None, error)),
        )
        self.running += 1

    def _next(self):
        while True:
            try:
                key, result, error = self._finished.get(timeout=INTERRUPT_CHECK_S)
                break
            except queue.Empty:
                continue  # back through the interpreter, which raises a Ctrl-C it was flagged
        if error is not None:
            raise error
        return key, result

    def close(self, completed: bool) -> None:
        if completed:
            self._pool.close()
            self._pool.join()
        else:
            self._pool.terminate()


class Workers(ABC):
    """Where a command's jobs run: :meth:`runner` starts a :class:`JobRunner` for one context."""

    @abstractmethod
    def runner(self, context: JobContext, jobs: int) -> JobRunner:
        """A runner for about ``jobs`` jobs sharing ``context``."""


@dataclass(frozen=True)
class LocalWorkers(Workers):
    processes: int | None = None  # None: one per core

    def runner(self, context: JobContext, jobs: int) -> JobRunner:
        workers = min(self.processes or os.cpu_count() or 1, max(jobs, 1))
        return InlineRunner(context) if workers == 1 else PoolRunner(context, workers)
