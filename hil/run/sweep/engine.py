"""Running a sweep's batches: in this process, on the local cores, or on a Dask cluster.

Dask distributed rather than Ray: it is pure Python and pip-installable as the optional extra
``canhil[cluster]``, its LocalCluster runs on loopback for tests, and it retries a failed task by
itself (``retries=``); Ray brings a large native runtime and its own services for no gain here.
Results stream back as batches finish; each finished batch is written at once (see store.py).

An engine is opened (workers started and warmed: imports done, codec compiled), then runs tasks,
then closes; ``Engine.startup_s`` is the opening's wall time, so a benchmark can report the
cluster's start apart from the sweep's throughput. Every outcome carries the batch's timing inside
its worker (worker id, wall start/end, the task thread's CPU, system CPU, page faults and run-queue
delay), from which idle gaps per worker and the engine's own CPU (everything that is not a task)
follow. Every engine's workers are set up alike before their first task (``WorkerSetup``): they keep
the memory a batch frees for the next one (heap.py: otherwise each batch faults its ~300 MB of traces
in again), and run BLAS on the task's thread alone (blas.py: otherwise a helper thread spins on the
core the other worker needs).
"""

from __future__ import annotations

import logging
import os
import time
import uuid
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any

from hil.run.sweep.blas import one_blas_thread, set_blas_threads
from hil.run.sweep.heap import HEAP_ENV, keep_freed_memory, release_freed_memory, spawn_environ
from hil.run.sweep.task import Task, run_task
from hil.run.sweep.threadstat import thread_stat

ENGINES = ("local", "dask")  # hil/run/sweep/command.py lists them too, without importing this


class EngineError(RuntimeError):
    """The engine cannot start (Dask not installed, no cluster at --address)."""


@dataclass(frozen=True)
class BatchTiming:
    """One batch as its worker saw it."""

    worker: str  # host:pid of the process that ran it
    started: float  # time.time() when the task began in the worker
    finished: float
    cpu_s: float  # CPU seconds of the thread that ran the task
    sys_s: float = 0.0  # the part of cpu_s in the kernel (page faults show here)
    minflt: int = 0  # minor page faults of that thread
    run_delay_s: float = 0.0  # runnable but waiting for a core (other processes on it)


@dataclass(frozen=True)
class WorkerSetup:
    """What a worker sets before its first task; ``WorkerSetup(False, False)`` leaves the libraries'
    defaults (Dask's own included), to measure what the setup is worth."""

    keep_heap: bool = True  # heap.py
    one_blas_thread: bool = True  # blas.py


TUNED = WorkerSetup()


@dataclass
class BatchOutcome:
    task: Task
    rows: list[dict[str, Any]] | None
    error: str = ""
    attempts: int = 1
    timing: BatchTiming | None = None


def timed_run_task(task: Task) -> tuple[list[dict[str, Any]], BatchTiming]:
    """``run_task`` with its timing; top-level so worker processes can unpickle it."""
    started, s0 = time.time(), thread_stat()
    rows = run_task(task)
    finished, d = time.time(), thread_stat() - s0
    worker = f"{os.uname().nodename}:{os.getpid()}"
    return rows, BatchTiming(worker, started, finished, d.cpu_s, d.sys_s, d.minflt, d.run_delay_s)


def warm_worker(setup: WorkerSetup = TUNED) -> int:
    """What the first task would pay otherwise: the batch loop's imports and the codec's compilation;
    and the worker's ``setup``."""
    from hil.run.batch import run_batch  # noqa: F401  (the import is the point: numpy's BLAS is loaded)
    from hil.wire.profiles.canhil import CanhilCodec

    if setup.keep_heap:
        keep_freed_memory()
    if setup.one_blas_thread:
        one_blas_thread()
    CanhilCodec()
    return os.getpid()


class Engine:
    """Runs tasks, yielding each outcome as it finishes (any order)."""

    name = "engine"
    workers = 1
    startup_s = 0.0

    def run(self, tasks: Sequence[Task], retries: int = 2) -> Iterator[BatchOutcome]:
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __enter__(self) -> Engine:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_engine(
    engine: str = "local", workers: int | None = None, address: str | None = None, *, setup: WorkerSetup = TUNED
) -> Engine:
    """Start (and warm) the engine's workers; the caller closes it (``with open_engine(...) as e``)."""
    t0 = time.perf_counter()
    opened: Engine
    if engine == "local":
        n = workers or os.cpu_count() or 1
        opened = InProcess(setup) if n <= 1 else LocalPool(n, setup)
    elif engine == "dask":
        opened = DaskEngine(workers, address, setup)
    else:
        raise EngineError(f"--engine: expected one of {', '.join(ENGINES)}, got {engine!r}")
    opened.startup_s = time.perf_counter() - t0
    return opened


def run_batches(
    tasks: Sequence[Task],
    engine: str = "local",
    workers: int | None = None,
    address: str | None = None,
    retries: int = 2,
) -> Iterator[BatchOutcome]:
    """Yield every task's outcome as it finishes (any order); failed tasks after ``retries`` retries."""
    with open_engine(engine, workers, address) as opened:
        yield from opened.run(tasks, retries)


def _error(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


class InProcess(Engine):
    name = "in process"

    def __init__(self, setup: WorkerSetup = TUNED) -> None:
        self._blas = set_blas_threads({})  # this process's own counts, put back at close
        warm_worker(setup)  # the heap setting lasts the process's life (mallopt cannot be undone)

    def close(self) -> None:
        set_blas_threads(self._blas)
        release_freed_memory()  # what the batches kept goes back once the sweep is done

    def run(self, tasks: Sequence[Task], retries: int = 2) -> Iterator[BatchOutcome]:
        for task in tasks:
            error = ""
            for n in range(1, retries + 2):
                try:
                    rows, timing = timed_run_task(task)
                except Exception as exc:
                    error = _error(exc)
                    continue
                yield BatchOutcome(task, rows, attempts=n, timing=timing)
                break
            else:
                yield BatchOutcome(task, None, error, attempts=retries + 1)


class LocalPool(Engine):
    """Forked worker processes (they inherit this process's imports, so start-up is a fork)."""

    name = "local pool"

    def __init__(self, workers: int, setup: WorkerSetup = TUNED) -> None:
        self.workers = workers
        release_freed_memory()  # the workers fork from here: no kept heap for them to copy on write
        # the initializer runs once in every worker, however the warm-up submissions below are spread
        self.pool = ProcessPoolExecutor(max_workers=workers, initializer=warm_worker, initargs=(setup,))
        for fut in [self.pool.submit(os.getpid) for _ in range(workers)]:
            fut.result()

    def run(self, tasks: Sequence[Task], retries: int = 2) -> Iterator[BatchOutcome]:
        attempts: dict[Future, tuple[Task, int]] = {self.pool.submit(timed_run_task, t): (t, 1) for t in tasks}
        while attempts:
            done, _ = wait(attempts, return_when=FIRST_COMPLETED)
            for fut in done:
                task, n = attempts.pop(fut)
                try:
                    rows, timing = fut.result()
                except Exception as exc:
                    if n <= retries:
                        attempts[self.pool.submit(timed_run_task, task)] = (task, n + 1)
                    else:
                        yield BatchOutcome(task, None, _error(exc), attempts=n)
                    continue
                yield BatchOutcome(task, rows, attempts=n, timing=timing)

    def close(self) -> None:
        self.pool.shutdown(cancel_futures=True)


class DaskEngine(Engine):
    """A Dask cluster: the one at ``address``, or a private LocalCluster on loopback with one
    single-threaded worker process per core (Dask's nanny sets OMP/MKL/OPENBLAS_NUM_THREADS=1 in its
    workers, and warm_worker sets the loaded OpenBLAS to one thread: two workers never oversubscribe two
    cores with the metrics' one BLAS call a batch)."""

    name = "dask"

    def __init__(self, workers: int | None, address: str | None, setup: WorkerSetup = TUNED) -> None:
        try:
            import dask
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise EngineError("--engine dask needs Dask distributed: pip install 'canhil[cluster]'") from None
        self.cluster: Any = None
        self.client: Any = None
        try:
            if address:
                self.client = Client(address, timeout=10)
            else:
                # the worker's statistical profiler samples the task thread's stack every 10 ms under the GIL:
                # CPU taken from the sweep for a dashboard nobody looks at here. The nanny's environment
                # for the worker it spawns: Dask's own sets MALLOC_TRIM_THRESHOLD_=65536 (heap.py)
                settings: dict[str, Any] = {"distributed.worker.profile.enabled": False}
                if setup.keep_heap:
                    settings.update({f"distributed.nanny.pre-spawn-environ.{k}": v for k, v in HEAP_ENV.items()})
                with dask.config.set(settings), spawn_environ(setup.keep_heap):
                    self.cluster = LocalCluster(
                        n_workers=workers or os.cpu_count() or 1,
                        threads_per_worker=1,
                        processes=True,
                        host="127.0.0.1",
                        dashboard_address=None,
                        silence_logs=logging.ERROR,
                    )
                self.client = Client(self.cluster)
        except OSError as exc:
            raise EngineError(f"--address {address}: no Dask scheduler answers ({exc})") from exc
        try:
            if self.cluster is not None:
                self.client.wait_for_workers(len(self.cluster.workers), timeout=120)
            # every worker imports before the clock of a sweep; a cluster at --address was started without
            # HEAP_ENV: its workers get the thresholds now, their task thread's arena stays as it is
            self.workers = len(self.client.run(warm_worker, setup))
        except Exception:
            self.close()
            raise

    def run(self, tasks: Sequence[Task], retries: int = 2) -> Iterator[BatchOutcome]:
        from dask.distributed import as_completed

        run_id = uuid.uuid4().hex[:8]  # two sweeps on one cluster must not share task keys
        futures = {
            self.client.submit(timed_run_task, t, retries=retries, pure=False, key=f"canhil-{run_id}-{t.start}"): t
            for t in tasks
        }
        for fut in as_completed(futures):
            task = futures[fut]
            try:
                rows, timing = fut.result()
            except Exception as exc:
                yield BatchOutcome(task, None, _error(exc), attempts=retries + 1)
                continue
            yield BatchOutcome(task, rows, attempts=1, timing=timing)

    def close(self) -> None:
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()
