"""The sweep engines as the benchmark uses them: opened once, warmed, then tasks; every batch says
which worker ran it and what it cost, and a private Dask LocalCluster gives the in-process rows."""

from __future__ import annotations

import math
import os
import tomllib
from pathlib import Path

import pytest

from hil.run.sweep.engine import TUNED, EngineError, WorkerSetup, open_engine
from hil.run.sweep.spec import SweepSpec, parse_grid
from hil.run.sweep.task import Task

ROOT = Path(__file__).resolve().parents[2]
WINDUP = ROOT / "scenarios" / "windup.toml"


def _tasks() -> list[Task]:
    raw = tomllib.loads(WINDUP.read_text())
    points = SweepSpec(grid=(parse_grid("controller.Tt=0.05:5:12:log"), parse_grid("scenario.duration=1"))).points()
    return [Task(raw, str(WINDUP), "Tt=1", a, tuple(points[a : a + 3])) for a in range(0, len(points), 3)]


def _norm(rows: list[dict]) -> list[dict]:
    return [{k: ("nan" if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()} for r in rows]


def _run(engine: str, workers: int, setup: WorkerSetup = TUNED) -> tuple[list[dict], set[str], int]:
    tasks = _tasks()
    with open_engine(engine, workers, setup=setup) as opened:
        outcomes = list(opened.run(tasks, retries=0))
        seen = opened.workers
    assert len(outcomes) == len(tasks) and all(o.rows is not None for o in outcomes)
    rows = sorted((r for o in outcomes for r in o.rows or []), key=lambda r: r["point"])
    for o in outcomes:
        t = o.timing
        assert t is not None and t.started <= t.finished and t.cpu_s > 0
    return _norm(rows), {o.timing.worker for o in outcomes if o.timing}, seen


def test_in_process_runs_here() -> None:
    rows, workers, _ = _run("local", 1)
    assert [r["point"] for r in rows] == list(range(12))
    assert workers == {f"{os.uname().nodename}:{os.getpid()}"}


def test_local_pool_and_private_dask_cluster_give_the_in_process_rows() -> None:
    pytest.importorskip("dask.distributed")
    here, _, _ = _run("local", 1)
    pool, pool_workers, _ = _run("local", 2)
    dask_rows, dask_workers, dask_seen = _run("dask", 2)
    assert pool == here and dask_rows == here
    me = f"{os.uname().nodename}:{os.getpid()}"
    # the work ran in the workers, not in this process, and both workers of each engine were up
    assert me not in pool_workers and me not in dask_workers
    assert dask_seen == 2 and len(dask_workers) >= 1


def test_the_worker_setup_changes_no_figure() -> None:
    """Kept heap and one BLAS thread are about where the time goes, never about the results."""
    tuned, _, _ = _run("local", 2)
    defaults, _, _ = _run("local", 2, WorkerSetup(keep_heap=False, one_blas_thread=False))
    assert tuned == defaults


@pytest.mark.parametrize("engine, workers", [("local", 1), ("local", 2), ("dask", 2)])
def test_every_engines_workers_reuse_a_batchs_memory_for_the_next(engine: str, workers: int) -> None:
    """After its first batch a worker writes the next batch's traces into memory it already has:
    with the allocator's defaults (Dask's even more) each batch faulted them in again (heap.py)."""
    if engine == "dask":
        pytest.importorskip("dask.distributed")
    raw = tomllib.loads(WINDUP.read_text())
    n, cycles = 128, 500  # columns of 0.5 MB: glibc would map and unmap them per batch
    points = SweepSpec(
        grid=(parse_grid(f"controller.Tt=0.05:5:{6 * n}:log"), parse_grid("scenario.duration=5"))
    ).points()
    tasks = [Task(raw, str(WINDUP), "Tt=1", a, tuple(points[a : a + n])) for a in range(0, len(points), n)]
    with open_engine(engine, workers) as opened:
        outcomes = list(opened.run(tasks, retries=0))
    firsts: dict[str, float] = {}
    later = []
    for o in sorted(outcomes, key=lambda o: o.timing.started if o.timing else 0.0):
        assert o.rows is not None and o.timing is not None and len(o.rows) == n
        t = o.timing
        assert 0 <= t.sys_s <= t.cpu_s and t.run_delay_s >= 0
        if firsts.setdefault(t.worker, t.started) != t.started:
            later.append(t.minflt)
    trace_pages = 14 * cycles * n * 8 / os.sysconf("SC_PAGE_SIZE")  # the batch's trace columns
    assert later, "every batch ran on a fresh worker"
    assert sum(later) / len(later) < trace_pages / 5


def test_unknown_engine_is_named() -> None:
    with pytest.raises(EngineError, match="'ray'"):
        open_engine("ray")
