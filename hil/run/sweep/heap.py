"""Sweep workers keep the memory a batch frees for the next batch instead of handing it back to the kernel.

A batch of 1024 points x 2000 periods writes 14 trace columns of 16 MB and its metrics make as many
temporaries of that size. With glibc's defaults such blocks go back to the kernel when freed (a block
above the mmap threshold is unmapped, the heap's top is trimmed), so every batch faults ~300 MB in
again and the kernel zeroes it: 9-28 page faults and 0.09-0.30 ms of system CPU a point, a sixth to a
third of the task's CPU, each fault up to twice as dear when two workers fault at once. Dask's nanny
even sets MALLOC_TRIM_THRESHOLD_=65536 in its workers, and its tasks run in a thread whose own malloc
arena unmaps its heaps as they empty.

Kept, a worker's memory stays at what its largest batch needed (~330 MB at 1024 points of 2000
periods) and later batches take no page faults: the batch loop's footprint is bounded by the batch,
so nothing grows. ``HEAP_ENV`` is for processes started fresh (Dask's nanny passes it to the worker
it spawns); ``keep_freed_memory`` does the same in a running process (forked pool workers, this
process), except the arena count, which a process fixes when a second thread first needs an arena.
Off glibc (macOS, musl) both are no-ops.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager

KEEP_BYTES = 1 << 30  # blocks below this come from (and go back to) the heap; mallopt takes a C int
HEAP_ENV = {
    "MALLOC_MMAP_THRESHOLD_": str(KEEP_BYTES),
    "MALLOC_TRIM_THRESHOLD_": str(KEEP_BYTES),
    "MALLOC_ARENA_MAX": "1",  # the task thread allocates from the main heap, which the thresholds govern
}
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD, _M_ARENA_MAX = -1, -3, -8  # glibc's malloc.h


def _libc() -> ctypes.CDLL | None:
    if not sys.platform.startswith("linux"):
        return None
    try:
        return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    except OSError:
        return None


def release_freed_memory() -> bool:
    """Give the heap's free memory back to the kernel now (glibc's malloc_trim). Before forking workers:
    a child writing into free memory it inherited takes a copy-on-write fault per page instead of
    none, so a parent that kept a batch's memory would hand its children that cost."""
    libc = _libc()
    trim = getattr(libc, "malloc_trim", None)
    if trim is None:
        return False
    trim.argtypes, trim.restype = (ctypes.c_size_t,), ctypes.c_int
    return bool(trim(0))


def keep_freed_memory() -> bool:
    """Set this process's glibc malloc to keep freed memory (``HEAP_ENV``'s thresholds); False off glibc."""
    mallopt = getattr(_libc(), "mallopt", None)
    if mallopt is None:  # not Linux, or a libc without it
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    ok = bool(mallopt(_M_MMAP_THRESHOLD, KEEP_BYTES)) and bool(mallopt(_M_TRIM_THRESHOLD, KEEP_BYTES))
    mallopt(_M_ARENA_MAX, 1)  # takes effect only where no second arena was made yet
    return ok


@contextmanager
def spawn_environ(keep: bool) -> Iterator[None]:
    """``HEAP_ENV`` in os.environ (``keep``) or none of its keys (the defaults) while workers are spawned.

    Dask's nanny takes a variable from os.environ before its config, and leaves what it set there:
    without this, the first private cluster of a process would decide the heap of every later one."""
    saved = {k: os.environ.get(k) for k in HEAP_ENV}
    for k, v in HEAP_ENV.items():
        if keep:
            os.environ[k] = v
        else:
            os.environ.pop(k, None)
    try:
        yield
    finally:
        for k, old in saved.items():
            if old is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = old
