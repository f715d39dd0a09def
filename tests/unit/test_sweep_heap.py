"""Sweep workers keep the memory a batch frees (hil/run/sweep/heap.py) and run BLAS on the task's thread
alone (blas.py), and the per-thread counters the sweep benchmark reads (threadstat.py) count what they
say: CPU, faults, run-queue delay.

Fault counts are the kernel's, not a stopwatch: the same allocation pattern gives the same counts on a
busy machine. Each heap check runs in a fresh interpreter, since malloc settings last a process's life."""

from __future__ import annotations

import json
import mmap
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from hil.run.sweep.blas import one_blas_thread, set_blas_threads
from hil.run.sweep.heap import HEAP_ENV, spawn_environ
from hil.run.sweep.threadstat import thread_stat

ROOT = Path(__file__).resolve().parents[2]
GLIBC = sys.platform.startswith("linux") and os.confstr("CS_GNU_LIBC_VERSION") is not None
PAGE = mmap.PAGESIZE

# frees and re-allocates blocks of a batch's trace size (16 MB: 2000 periods x 1024 points), in the
# main thread or in a second one (a Dask worker's task thread); prints the faults of the later rounds
_CHURN = """
import ctypes, json, resource, sys, threading
import numpy as np
from hil.run.sweep.heap import keep_freed_memory
ctypes.CDLL(None).prctl(41, 1, 0, 0, 0)  # PR_SET_THP_DISABLE: 4 KiB pages, whatever THP mode the machine runs
kept = keep_freed_memory() if sys.argv[1] == "kept" else False
out = {}
def churn():
    blocks = [np.ones(2 * 2**20) for _ in range(4)]  # first round: faulted in once
    del blocks
    r0 = resource.getrusage(resource.RUSAGE_THREAD).ru_minflt
    for _ in range(3):
        blocks = [np.ones(2 * 2**20) for _ in range(4)]
        del blocks
    out["faults"] = resource.getrusage(resource.RUSAGE_THREAD).ru_minflt - r0
if sys.argv[2] == "thread":
    t = threading.Thread(target=churn); t.start(); t.join()
else:
    churn()
out["kept"] = kept
print(json.dumps(out))
"""


def _churn(heap: str, where: str, env: dict[str, str] | None = None) -> dict:
    full = {**os.environ, "PYTHONPATH": str(ROOT), **(env or {})}
    for k in HEAP_ENV:
        if env is None or k not in env:
            full.pop(k, None)
    done = subprocess.run(
        [sys.executable, "-c", _CHURN, heap, where], env=full, capture_output=True, text=True, timeout=120, check=True
    )
    return json.loads(done.stdout)


BLOCK_PAGES = 3 * 4 * 16 * 2**20 // PAGE  # pages the later rounds write


@pytest.mark.skipif(not GLIBC, reason="glibc malloc settings")
def test_kept_heap_rewrites_freed_blocks_without_faulting_them_in_again() -> None:
    default = _churn("default", "main")
    kept = _churn("kept", "main")
    assert kept["kept"] is True
    # glibc returns a freed 16 MB block to the kernel: every page faults in again, round after round
    assert default["faults"] >= BLOCK_PAGES // 2
    assert kept["faults"] < BLOCK_PAGES // 50


@pytest.mark.skipif(not GLIBC, reason="glibc malloc settings")
def test_a_worker_thread_keeps_its_memory_only_with_the_spawn_environment() -> None:
    # Dask's worker runs tasks in a thread, with the environment its nanny gives it
    dask_default = _churn("default", "thread", {"MALLOC_TRIM_THRESHOLD_": "65536"})
    spawned = _churn("default", "thread", HEAP_ENV)
    assert dask_default["faults"] >= BLOCK_PAGES // 2
    assert spawned["faults"] < BLOCK_PAGES // 50


def test_spawn_environ_sets_or_clears_the_heap_variables_and_puts_back_what_was_there() -> None:
    key = "MALLOC_TRIM_THRESHOLD_"
    before = {k: os.environ.get(k) for k in HEAP_ENV}
    os.environ[key] = "65536"  # what an earlier Dask cluster of this process leaves behind
    try:
        with spawn_environ(True):
            assert {k: os.environ[k] for k in HEAP_ENV} == HEAP_ENV
        assert os.environ[key] == "65536"
        with spawn_environ(False):
            assert not any(k in os.environ for k in HEAP_ENV)
        assert os.environ[key] == "65536"
    finally:
        for k, v in before.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def test_thread_stat_counts_this_threads_cpu_and_the_pages_it_touches() -> None:
    s0 = thread_stat()
    region = mmap.mmap(-1, 256 * PAGE)  # fresh anonymous pages: the first write to each faults
    for off in range(0, 256 * PAGE, PAGE):
        region[off] = 1
    sum(i * i for i in range(200_000))
    d = thread_stat() - s0
    region.close()
    assert d.cpu_s > 0 and 0 <= d.sys_s <= d.cpu_s and d.run_delay_s >= 0
    if sys.platform.startswith("linux"):
        assert d.minflt >= 256 // 512 + 1  # at least one fault, even if the kernel maps huge pages


def test_thread_stat_is_the_calling_threads_own() -> None:
    seen: dict[str, float] = {}

    def idle() -> None:
        s0 = thread_stat()
        threading.Event().wait(0.05)
        seen["cpu"] = (thread_stat() - s0).cpu_s

    s0 = thread_stat()
    t = threading.Thread(target=idle)
    t.start()
    sum(i * i for i in range(300_000))  # busy here while the other thread sleeps
    t.join()
    mine = (thread_stat() - s0).cpu_s
    assert seen["cpu"] < mine


def test_one_blas_thread_runs_a_batchs_least_squares_fit_on_the_calling_thread_alone() -> None:
    tw = np.arange(1500, 2000) * 0.01  # the last quarter of 2000 periods, 1024 points: limit_cycle's detrend
    xw = np.random.default_rng(1).normal(size=(500, 1024))
    np.polynomial.polynomial.polyfit(tw, xw, 1)  # the helper threads exist now, if the library has any
    before = one_blas_thread()
    if not before:
        pytest.skip("no OpenBLAS loaded (numpy built on another BLAS)")
    try:
        assert set(set_blas_threads({}).values()) == {1}
        threading.Event().wait(0.5)  # a helper still spinning after the warm-up call goes to sleep
        p0, t0 = time.process_time(), time.thread_time()
        for _ in range(3):
            fit = np.polynomial.polynomial.polyfit(tw, xw, 1)
            threading.Event().wait(0.05)  # where a helper thread would spin
        elsewhere = (time.process_time() - p0) - (time.thread_time() - t0)
        assert fit.shape == (2, 1024)
        assert elsewhere < 0.02  # no other thread of this process computed (or spun)
    finally:
        set_blas_threads(before)
    assert set_blas_threads({}) == before  # put back as it was
