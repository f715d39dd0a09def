"""Running a sweep's batches: in this process, on the local cores, or on a Dask cluster.

Dask distributed rather than Ray: it is pure Python and pip-installable as the optional extra
``canhil[cluster]``, its LocalCluster runs on loopback for tests, and it retries a failed task by
itself (``retries=``); Ray brings a large native runtime and its own services for no gain here.
Results stream back as batches finish; each finished batch is written at once (see store.py).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any

from hil.run.sweep.task import Task, run_task

ENGINES = ("local", "dask")  # hil/run/sweep/command.py lists them too, without importing this


class EngineError(RuntimeError):
    """The engine cannot start (Dask not installed, no cluster at --address)."""


@dataclass
class BatchOutcome:
    task: Task
    rows: list[dict[str, Any]] | None
    error: str = ""
    attempts: int = 1


def run_batches(
    tasks: Sequence[Task],
    engine: str = "local",
    workers: int | None = None,
    address: str | None = None,
    retries: int = 2,
) -> Iterator[BatchOutcome]:
    """Yield every task's outcome as it finishes (any order); failed tasks after ``retries`` retries."""
    if engine == "local":
        yield from _local(tasks, workers or os.cpu_count() or 1, retries)
    elif engine == "dask":
        yield from _dask(tasks, workers, address, retries)
    else:
        raise EngineError(f"--engine: expected one of {', '.join(ENGINES)}, got {engine!r}")


def _local(tasks: Sequence[Task], workers: int, retries: int) -> Iterator[BatchOutcome]:
    if workers <= 1:
        for task in tasks:
            yield _attempt(task, run_task, retries)
        return
    with ProcessPoolExecutor(max_workers=workers) as pool:
        attempts: dict[Future, tuple[Task, int]] = {pool.submit(run_task, t): (t, 1) for t in tasks}
        while attempts:
            done, _ = wait(attempts, return_when=FIRST_COMPLETED)
            for fut in done:
                task, n = attempts.pop(fut)
                try:
                    yield BatchOutcome(task, fut.result(), attempts=n)
                except Exception as exc:
                    if n <= retries:
                        attempts[pool.submit(run_task, task)] = (task, n + 1)
                    else:
                        yield BatchOutcome(task, None, f"{type(exc).__name__}: {exc}", attempts=n)


def _attempt(task: Task, fn: Callable[[Task], list[dict[str, Any]]], retries: int) -> BatchOutcome:
    error = ""
    for n in range(1, retries + 2):
        try:
            return BatchOutcome(task, fn(task), attempts=n)
        except Exception as exc:
            error = f"{type(exc).__name__}: {exc}"
    return BatchOutcome(task, None, error, attempts=retries + 1)


def _dask(tasks: Sequence[Task], workers: int | None, address: str | None, retries: int) -> Iterator[BatchOutcome]:
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise EngineError("--engine dask needs Dask distributed: pip install 'canhil[cluster]'") from None
    cluster = None
    try:
        if address:
            client = Client(address, timeout=10)
        else:
            # a private cluster on loopback, one single-threaded worker process per core
            cluster = LocalCluster(
                n_workers=workers or os.cpu_count() or 1,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
                silence_logs=logging.ERROR,
            )
            client = Client(cluster)
    except OSError as exc:
        raise EngineError(f"--address {address}: no Dask scheduler answers ({exc})") from exc
    try:
        futures = {
            client.submit(run_task, t, retries=retries, pure=False, key=f"canhil-sweep-{t.start}"): t for t in tasks
        }
        for fut in as_completed(futures):
            task = futures[fut]
            try:
                yield BatchOutcome(task, fut.result(), attempts=1)
            except Exception as exc:
                yield BatchOutcome(task, None, f"{type(exc).__name__}: {exc}", attempts=retries + 1)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
