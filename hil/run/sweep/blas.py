"""Sweep workers run BLAS on their own thread only: one worker per core, and nothing else on the core.

A batch's figures make one BLAS call (the straight-line detrend of ``limit_cycle``: a least-squares fit
of the last quarter of every point's run). numpy's OpenBLAS starts a helper thread per core and, after
a call, keeps it spinning for its thread timeout (~0.1 s here) before it sleeps: 50-120 ms of CPU a
batch for 7 ms of work. Alone on a machine, the helper spins on an idle core and costs the one-core
baseline nothing; in two workers, each helper spins on the core the other worker needs. Dask's nanny
sets OPENBLAS_NUM_THREADS=1 before its workers start; a forked pool worker and this process load
numpy before any setting could reach it, so the count is set through OpenBLAS's own call.
"""

from __future__ import annotations

import ctypes
import os
import sys
from collections.abc import Callable
from pathlib import Path

# the names OpenBLAS builds export: numpy's and scipy's wheels prefix them (and 64-bit-int builds suffix them)
_PREFIXES = ("scipy_openblas", "openblas")
_SUFFIXES = ("64_", "")


def _loaded_openblas() -> list[str]:
    """Paths of the OpenBLAS libraries this process has loaded (Linux: /proc/self/maps)."""
    if not sys.platform.startswith("linux"):
        return []
    try:
        text = Path("/proc/self/maps").read_text()
    except OSError:
        return []
    paths = {line.split(maxsplit=5)[5] for line in text.splitlines() if line.count(" ") >= 5 and "openblas" in line}
    return sorted(p for p in paths if p.startswith("/"))


def _calls(lib: ctypes.CDLL) -> tuple[Callable[[], int], Callable[[int], None]] | None:
    for prefix in _PREFIXES:
        for suffix in _SUFFIXES:
            get = getattr(lib, f"{prefix}_get_num_threads{suffix}", None)
            put = getattr(lib, f"{prefix}_set_num_threads{suffix}", None)
            if get is not None and put is not None:
                get.argtypes, get.restype = (), ctypes.c_int
                put.argtypes, put.restype = (ctypes.c_int,), None
                return get, put
    return None


def set_blas_threads(counts: dict[str, int] | int) -> dict[str, int]:
    """Set every loaded OpenBLAS to ``counts`` threads (or each library to its own count, as returned
    before); returns each library's count before, so a caller can put it back."""
    before: dict[str, int] = {}
    for path in _loaded_openblas():
        try:  # RTLD_NOLOAD: the library already in this process, never a second copy
            lib = ctypes.CDLL(path, mode=os.RTLD_NOLOAD | os.RTLD_LAZY)
        except OSError:
            continue
        calls = _calls(lib)
        if calls is None:
            continue
        get, put = calls
        want = counts if isinstance(counts, int) else counts.get(path)
        before[path] = get()
        if want is not None:
            put(want)
    return before


def one_blas_thread() -> dict[str, int]:
    """Every loaded OpenBLAS on the calling thread alone; returns the counts before (empty: none loaded)."""
    return set_blas_threads(1)
